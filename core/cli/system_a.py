"""System A commands: calibrate plane, map plane, attitude, measure beams, and the main
job ``demo beams`` (the whole simulated chain with the paper's tables).  Each handler
reads its files (:mod:`core.system_a.files`), calls the chain
(:mod:`core.system_a.chain`) and writes."""

from __future__ import annotations

import argparse

import numpy as np

from core.cli import argtypes as at
from core.cli.common import warn
from core.cli.registry import Command
from core.geometry.attitude import Attitude
from core.io.errors import InputError
from core.io.fileio import read_json, read_table, write_json, write_table
from core.system_a import beams as beams_mod
from core.system_a.chain import (
    AttitudeMeasurement,
    calibrate_wall,
    format_calibration,
    measure_attitude,
    solve_attitude,
)
from core.system_a.files import (
    load_rig,
    read_beams,
    read_check,
    read_collinear,
    read_features,
    read_reference,
    read_repeats,
    read_spot_pixels,
    read_world_spots,
)
from core.system_a.planecal import METHODS as PLANE_METHODS
from core.system_a.planecal import load_mapping


# --------------------------------------------------------------------------- calibrate plane
def _add_calibrate(p: argparse.ArgumentParser) -> None:
    p.add_argument("features", metavar="FEATURES.csv", help="id,u,v,X,Y[,lines] (px, wall mm)")
    p.add_argument("--image-size", nargs=2, type=at.int_at_least(2), required=True, metavar=("W", "H"),
                   help="image width and height in pixels")
    p.add_argument("-o", "--output", required=True, metavar="CAMERA.json")
    p.add_argument("--collinear", metavar="COLLINEAR.csv", help="more collinear sets: set,u,v,X,Y")
    p.add_argument("--grid", type=at.int_at_least(2), default=20, metavar="N",
                   help="flexible target of about N×N points (default 20)")
    p.add_argument("--sigma", type=at.positive_float, metavar="PX",
                   help="feature-extraction noise 1σ in px (default: from --repeats, else from "
                        "the homography residuals)")
    p.add_argument("--repeats", metavar="REPEATS.csv",
                   help="repeated extractions id,u,v of the same points, to measure σ")
    p.add_argument("--check", metavar="CHECK.csv",
                   help="verification points id,u,v,X,Y not used in calibration; they select "
                        "the mapping model and are reported")
    p.add_argument("--center", nargs=2, type=at.finite_float, metavar=("CX", "CY"),
                   help="distortion centre in px (default: image centre ((W-1)/2, (H-1)/2))")
    p.add_argument("--method", default="auto", choices=("auto",) + PLANE_METHODS,
                   help="mapping model to use (default auto: best on --check, else joint)")
    p.add_argument("--cr-form", default="line", choices=("line", "paper"),
                   help="cross-ratio equations: along the image line (default) or per axis "
                        "(seed 000 eq. 2)")


def run_calibrate_plane(features_path: str, image_size, output: str, collinear: str | None = None,
                        grid: int = 20, sigma: float | None = None, repeats: str | None = None,
                        check: str | None = None, center=None, method: str = "auto",
                        cr_form: str = "line"):
    """``calibrate plane`` from its files to CAMERA.json; returns the calibration."""
    feats = read_features(features_path)
    extra = read_collinear(collinear) if collinear else []
    sig_src = None
    if sigma is not None:
        if not np.isfinite(sigma) or sigma <= 0:
            raise InputError(f"--sigma {sigma} must be a positive number of pixels")
        sig_src = "given (--sigma)"
    rep = read_repeats(repeats) if repeats and sigma is None else None
    chk = read_check(check) if check else None
    W, H = image_size
    if W < 2 or H < 2:
        raise InputError(f"--image-size {W} {H}: width and height must be at least 2 px")
    if center is not None and not (-0.5 <= center[0] <= W - 0.5 and -0.5 <= center[1] <= H - 0.5):
        raise InputError(f"--center {center[0]:g} {center[1]:g} is outside the {W}×{H} image; a "
                         "distortion centre on the image is needed")
    cal = calibrate_wall(feats, (W, H), repeats=rep, repeats_file=repeats, sigma=sigma,
                         sigma_source=sig_src, check=chk, extra_sets=extra, grid=grid,
                         center=center, cr_form=cr_form, method=method, file=features_path)
    rec = dict(cal.record)
    rec["inputs"] = {"features": str(features_path), "collinear": collinear, "repeats": repeats,
                     "check": check}
    write_json(output, rec)
    return cal


def _run_calibrate(args) -> int:
    cal = run_calibrate_plane(args.features, args.image_size, args.output, args.collinear,
                              args.grid, args.sigma, args.repeats, args.check, args.center,
                              args.method, args.cr_form)
    print(format_calibration(cal.record, f"{args.output}: {cal.record['mapping_reason']}"))
    return 0


# --------------------------------------------------------------------------- map plane
def _add_map(p: argparse.ArgumentParser) -> None:
    p.add_argument("camera", metavar="CAMERA.json")
    p.add_argument("points", metavar="POINTS.csv", help="id,u,v (px)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv", help="id,X,Y (wall mm)")
    p.add_argument("--method", choices=PLANE_METHODS,
                   help="mapping model (default: the one the calibration chose)")


def _run_map(args) -> int:
    m = load_mapping(read_json(args.camera), args.method, args.camera)
    t = read_table(args.points, ["id", "u", "v"], numeric=["u", "v"])
    xy = m.image_to_plane(np.c_[t["u"], t["v"]])
    write_table(args.output, {"id": t["id"], "X": xy[:, 0], "Y": xy[:, 1]})
    return 0


# --------------------------------------------------------------------------- attitude
def _write_attitude(times, m: AttitudeMeasurement, output: str, source: str) -> None:
    """The solved samples as ``t,pitch,yaw,roll`` (deg); the others counted in one warning;
    none solved is bad input."""
    n, n_bad = len(m.valid), m.n_left_out
    if n_bad == n:
        raise InputError(f"no sample can be solved ({n_bad} of {n_bad} have missing, coincident "
                         "or parallel spots); four distinct spots per sample are needed", source)
    if n_bad:
        warn(f"{n_bad} of {n} samples left out (missing, coincident or parallel spots)")
    att = Attitude.from_matrix(m.R[m.valid])
    write_table(output, {"t": times[m.valid], **att.columns(degrees=True)})


def _add_attitude(p: argparse.ArgumentParser) -> None:
    p.add_argument("beams", metavar="BEAMS.json", help='{"beams": [[ax,ay,az],[bx,by,bz]]}')
    p.add_argument("spots", metavar="SPOTS.csv", help="t,x1,y1,z1,...,x4,y4,z4 (world mm)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv", help="t,pitch,yaw,roll (deg)")
    p.add_argument("--method", default="optimal", choices=beams_mod.METHODS,
                   help="optimal (default: best rotation for both beams) or paper (eq. 14)")


def _run_attitude(args) -> int:
    body = read_beams(args.beams)
    times, spots = read_world_spots(args.spots)
    _write_attitude(times, solve_attitude(spots, body, args.method), args.output, args.spots)
    return 0


# --------------------------------------------------------------------------- measure beams
def _add_measure(p: argparse.ArgumentParser) -> None:
    p.add_argument("rig", metavar="RIG.json")
    p.add_argument("spots", metavar="SPOTS.csv", help="t,spot,u,v (spot 1-4, px)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv", help="t,pitch,yaw,roll (deg)")
    p.add_argument("--method", default="optimal", choices=beams_mod.METHODS)
    p.add_argument("--reference", metavar="REFERENCE.csv",
                   help="t,pitch,yaw,roll reference attitude (turntable, deg): print the error "
                        "table, raw and with the fixed misalignment removed")


def _run_measure(args) -> int:
    rig = load_rig(args.rig)
    times, uv = read_spot_pixels(args.spots)
    m = measure_attitude(rig, uv, args.method)
    _write_attitude(times, m, args.output, args.spots)
    if args.reference:
        from core.stats import attitude_report, format_attitude_table
        ref = Attitude(read_reference(args.reference, times[m.valid]))
        rep = attitude_report(m.R[m.valid], ref.as_matrix())
        print(format_attitude_table(rep["raw"], "attitude error vs reference, raw (arcmin)"))
        print(format_attitude_table(rep["aligned"], "with the fixed misalignment removed "
                                    f"(pitch, yaw, roll = {np.round(rep['alignment_euler_deg'] * 60, 3).tolist()} arcmin)"))
    return 0


# --------------------------------------------------------------------------- demo
def _add_demo(p: argparse.ArgumentParser) -> None:
    from core.cli.simulate import KINDS, add_common_options

    add_common_options(p)
    next(k for k in KINDS if k.name == "beams").add_options(p)


def _run_demo(args) -> int:
    from core.cli.simulate import beams_config
    from core.session.pipeline_beams import record_beams_simulation
    from core.system_a.demo import run_demo

    return run_demo(args.output, args.seed, beams_config(args),
                    record=None if args.no_session else record_beams_simulation)


# --------------------------------------------------------------------------- detect spots
def _add_detect_spots(p: argparse.ArgumentParser) -> None:
    p.add_argument("rig", metavar="RIG.json",
                   help="the measure-beams rig plus \"spot_start\": {\"1\": [u, v], ...} (px, first "
                        "frame, within 40 px)")
    p.add_argument("images", nargs="+", metavar="IMAGES.h5",
                   help="one file per wall camera: datasets 'images' (N, H, W) and 't' (N,) s, "
                        "attribute 'camera' (a camera of the rig)")
    p.add_argument("-o", "--output", required=True, metavar="SPOTS.csv",
                   help="t,spot,u,v (+ amplitude, sigma_major, sigma_minor, angle, saturated)")
    p.add_argument("--saturation", type=at.positive_float, metavar="LEVEL",
                   help="grey level at which the camera saturates (default: a plateau at a "
                        "window's maximum is taken as saturated)")


def _run_detect_spots(args) -> int:
    from core.io.progress import Progress
    from core.system_a.detect_spots import detect_spots, match_files, read_spot_rig
    from core.system_a.spots import SpotParams
    from core.system_a.wallimages import open_wall_images

    if args.saturation is not None and not np.isfinite(args.saturation):
        raise InputError(f"--saturation {args.saturation}: a finite grey level is needed")
    rig = read_spot_rig(args.rig)
    files = []
    try:
        for path in args.images:
            files.append(open_wall_images(path))
        by_cam = match_files(rig, files, args.rig)
        total = 2 * sum(len(f) for f in by_cam.values())
        with Progress("detecting spots", total) as prog:
            table = detect_spots(rig, by_cam, SpotParams(saturation=args.saturation),
                                 progress=prog.update)
    finally:
        for f in files:
            f.close()
    n, kept = table.n_samples, table.n_kept
    lost = ", ".join(f"spot {k} in {m}" for k, m in table.missing.items())
    if kept == 0:
        raise InputError(f"no sample has all four spots (not found: {lost}, of {n} samples); "
                         "check spot_start and the images", args.images[0])
    if kept < n:
        warn(f"{n - kept} of {n} samples left out (a spot not found: {lost})")
    write_table(args.output, table.columns)
    print(f"{4 * kept} spots in {kept} of {n} samples")
    return 0


COMMANDS = [
    Command(("calibrate", "plane"), "wall-camera calibration from nine (or more) surveyed points",
            _add_calibrate, _run_calibrate,
            "Nine-point wall-camera calibration (seed 000 §2): cross-ratio k1, ML homography,\n"
            "flexible target, Tsai two-step; OpenCV and a joint ML fit for comparison."),
    Command(("map", "plane"), "map image points to the wall plane", _add_map, _run_map),
    Command(("attitude",), "attitude from world spot coordinates (seed 000 §3)", _add_attitude,
            _run_attitude),
    Command(("measure", "beams"), "the whole System A chain from spot pixels", _add_measure,
            _run_measure),
    Command(("detect", "spots"), "laser spots in wall-camera images, identified by beam",
            _add_detect_spots, _run_detect_spots,
            "Laser spots in the wall cameras' images (HDF5, one file per camera, frames\n"
            "paired by t), each spot followed from its spot_start by continuity; sub-pixel\n"
            "centres from an elliptical-Gaussian fit on the flat-fielded window of the learned\n"
            "wall. The output is the input of measure beams."),
    Command(("demo", "beams"), "main job: simulate, calibrate both walls, measure a sweep, "
            "print the paper's tables", _add_demo, _run_demo),
]
