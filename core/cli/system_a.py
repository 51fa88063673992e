"""System A commands: calibrate plane, map plane, attitude, measure beams, simulate beams,
and the main job ``demo beams`` (the whole simulated chain with the paper's tables)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from core.cli.common import warn
from core.cli.registry import Command
from core.geometry.homography import estimate_sigma
from core.geometry.rotation import euler_to_matrix, matrix_to_euler
from core.io.errors import InputError
from core.io.fileio import json_get, read_json, read_table, write_json, write_table
from core.system_a import beams as beams_mod
from core.system_a.crossratio import CollinearSet
from core.system_a.planecal import METHODS as PLANE_METHODS
from core.system_a.planecal import Features, calibrate_plane, load_mapping, plane_to_world


# --------------------------------------------------------------------------- readers
def read_features(path: str) -> Features:
    """FEATURES.csv: ``id,u,v,X,Y[,lines]``; ids unique; ``lines`` labels split on ``;``."""
    t = read_table(path, ["id", "u", "v", "X", "Y"], numeric=["u", "v", "X", "Y"],
                   optional=["lines"])
    ids = t["id"]
    _, first, counts = np.unique(ids, return_index=True, return_counts=True)
    if np.any(counts > 1):
        dup = ids[np.sort(first[counts > 1])[0]]
        row = int(np.flatnonzero(ids == dup)[1])
        raise t.error(f"duplicate point id {dup!r}; every feature needs its own id", row)
    lines = tuple(tuple(x.strip() for x in s.split(";") if x.strip())
                  for s in (t["lines"] if "lines" in t else [""] * len(t)))
    return Features(ids, np.c_[t["u"], t["v"]], np.c_[t["X"], t["Y"]], lines)


def read_collinear(path: str) -> list[CollinearSet]:
    """COLLINEAR.csv: ``set,u,v,X,Y``; sets of ≥ 4 points."""
    t = read_table(path, ["set", "u", "v", "X", "Y"], numeric=["u", "v", "X", "Y"])
    sets = []
    for lab in dict.fromkeys(t["set"].tolist()):
        idx = np.flatnonzero(t["set"] == lab)
        if len(idx) < 4:
            raise t.error(f"collinear set {lab!r} has {len(idx)} points; at least 4 are needed",
                          int(idx[0]))
        sets.append(CollinearSet(str(lab), np.c_[t["u"][idx], t["v"][idx]],
                                 np.c_[t["X"][idx], t["Y"][idx]]))
    return sets


def read_check(path: str) -> tuple[np.ndarray, np.ndarray]:
    t = read_table(path, ["u", "v", "X", "Y"])
    return np.c_[t["u"], t["v"]], np.c_[t["X"], t["Y"]]


def read_beams(path: str) -> np.ndarray:
    obj = read_json(path)
    v = json_get(obj, "beams", path, "array")
    return beams_mod.check_body_beams(v, path)


# --------------------------------------------------------------------------- calibrate plane
def _add_calibrate(p: argparse.ArgumentParser) -> None:
    p.add_argument("features", metavar="FEATURES.csv", help="id,u,v,X,Y[,lines] (px, wall mm)")
    p.add_argument("--image-size", nargs=2, type=int, required=True, metavar=("W", "H"),
                   help="image width and height in pixels")
    p.add_argument("-o", "--output", required=True, metavar="CAMERA.json")
    p.add_argument("--collinear", metavar="COLLINEAR.csv", help="more collinear sets: set,u,v,X,Y")
    p.add_argument("--grid", type=int, default=20, metavar="N",
                   help="flexible target of about N×N points (default 20)")
    p.add_argument("--sigma", type=float, metavar="PX",
                   help="feature-extraction noise 1σ in px (default: from --repeats, else from "
                        "the homography residuals)")
    p.add_argument("--repeats", metavar="REPEATS.csv",
                   help="repeated extractions id,u,v of the same points, to measure σ")
    p.add_argument("--check", metavar="CHECK.csv",
                   help="verification points id,u,v,X,Y not used in calibration; they select "
                        "the mapping model and are reported")
    p.add_argument("--center", nargs=2, type=float, metavar=("CX", "CY"),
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
    feats = read_features(features_path)
    extra = read_collinear(collinear) if collinear else []
    sig_src = None
    if sigma is not None:
        if not np.isfinite(sigma) or sigma <= 0:
            raise InputError(f"--sigma {sigma} must be a positive number of pixels")
        sig_src = "given (--sigma)"
    elif repeats:
        t = read_table(repeats, ["id", "u", "v"], numeric=["u", "v"])
        try:
            sigma, dof = estimate_sigma(t["id"], np.c_[t["u"], t["v"]])
        except InputError as exc:
            raise exc.located(repeats) from None
        sig_src = f"repeated extractions ({repeats}, {dof} degrees of freedom)"
    chk = read_check(check) if check else None
    W, H = image_size
    if W < 2 or H < 2:
        raise InputError(f"--image-size {W} {H}: width and height must be at least 2 px")
    cal = calibrate_plane(feats, (W, H), extra_sets=extra, grid=grid, sigma=sigma,
                          sigma_source=sig_src, check=chk, center=center, cr_form=cr_form,
                          method=method, file=features_path)
    rec = dict(cal.record)
    rec["inputs"] = {"features": str(features_path), "collinear": collinear, "repeats": repeats,
                     "check": check}
    write_json(output, rec)
    return cal


def format_calibration(rec: dict, title: str = "") -> str:
    lines = [title] if title else []
    ts = rec["tsai"]
    lines.append(f"  k1 (cross ratio) = {rec['k1']:.6e} px^-2 ± {rec['crossratio']['k1_std']:.1e}"
                 f"   sigma = {rec['sigma_px']:.4f} px ({rec['sigma_source']})")
    lines.append(f"  Tsai: f = {ts['f_px']:.3f} px, k1 = {ts['k1']:.6e}, Tz = {ts['T'][2]:.1f} mm, "
                 f"residual {ts['rms_px']:.4f} px RMS on {rec['flexible_target']['n_points']} "
                 "target points")
    lines.append(f"  {'model':<11} {'features RMS/px':>15} {'check max/mm':>13} {'check RMS/mm':>13}")
    for name, m in rec["methods"].items():
        c = m.get("check")
        cs = f"{c['max_mm']:13.3f} {c['rms_mm']:13.3f}" if c else f"{'-':>13} {'-':>13}"
        mark = "  <- mapping" if name == rec["mapping"] else ""
        lines.append(f"  {name:<11} {m['features_rms_px']:15.4f} {cs}{mark}")
    return "\n".join(lines)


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
    rec = read_json(args.camera)
    m = load_mapping(rec, args.method, args.camera)
    t = read_table(args.points, ["id", "u", "v"], numeric=["u", "v"])
    xy = m.image_to_plane(np.c_[t["u"], t["v"]])
    write_table(args.output, {"id": t["id"], "X": xy[:, 0], "Y": xy[:, 1]})
    return 0


# --------------------------------------------------------------------------- attitude
def _angles_table(t, R) -> dict:
    e = np.rad2deg(matrix_to_euler(R))
    return {"t": t, "pitch": e[:, 0], "yaw": e[:, 1], "roll": e[:, 2]}


def _solve_and_write(t, spots, body, method, output, source: str) -> np.ndarray:
    bad = beams_mod.degenerate_samples(spots)
    n_bad = int(bad.sum())
    if n_bad == len(spots):
        raise InputError(f"no sample can be solved ({n_bad} of {n_bad} have missing, coincident "
                         "or parallel spots); four distinct spots per sample are needed", source)
    if n_bad:
        warn(f"{n_bad} of {len(spots)} samples left out (missing, coincident or parallel spots)")
    R = beams_mod.attitude(spots[~bad], body, method)
    write_table(output, _angles_table(t[~bad], R))
    return ~bad


def _add_attitude(p: argparse.ArgumentParser) -> None:
    p.add_argument("beams", metavar="BEAMS.json", help='{"beams": [[ax,ay,az],[bx,by,bz]]}')
    p.add_argument("spots", metavar="SPOTS.csv", help="t,x1,y1,z1,...,x4,y4,z4 (world mm)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv", help="t,pitch,yaw,roll (deg)")
    p.add_argument("--method", default="optimal", choices=beams_mod.METHODS,
                   help="optimal (default: best rotation for both beams) or paper (eq. 14)")


def _run_attitude(args) -> int:
    body = read_beams(args.beams)
    cols = ["t"] + [f"{a}{k}" for k in range(1, 5) for a in "xyz"]
    t = read_table(args.spots, cols)
    spots = np.stack([np.c_[t[f"x{k}"], t[f"y{k}"], t[f"z{k}"]] for k in range(1, 5)], axis=1)
    _solve_and_write(t["t"], spots, body, args.method, args.output, args.spots)
    return 0


# --------------------------------------------------------------------------- measure beams
def load_rig(path: str):
    """RIG.json → (mapping per camera, (R, t) per camera, spot → camera, body beams)."""
    rig = read_json(path)
    base = Path(path).parent
    cams = json_get(rig, "cameras", path, "object")
    if not cams:
        raise InputError("'cameras' is empty; at least one camera is needed", path)
    mappings, poses = {}, {}
    for name, c in cams.items():
        where = f"cameras.{name}"
        calib = json_get(c, "calibration", path, "string", where=where)
        cpath = str(base / calib)
        mappings[name] = load_mapping(read_json(cpath), None, cpath)
        pw = json_get(c, "plane_to_world", path, "object", where=where)
        R = json_get(pw, "R", path, "array", (3, 3), where=where + ".plane_to_world")
        tt = json_get(pw, "t", path, "array", (3,), where=where + ".plane_to_world")
        if np.max(np.abs(R.T @ R - np.eye(3))) > 1e-6 or np.linalg.det(R) < 0:
            raise InputError(f"{where}.plane_to_world.R is not a rotation matrix (orthonormal, "
                             "det +1)", path)
        poses[name] = (R, tt)
    spots = json_get(rig, "spots", path, "object")
    spot_cam = {}
    for k in ("1", "2", "3", "4"):
        if k not in spots:
            raise InputError(f"'spots' must name the camera of spots 1-4; spot {k} is missing", path)
        if spots[k] not in cams:
            raise InputError(f"spot {k} names camera {spots[k]!r}, which 'cameras' does not define",
                             path)
        spot_cam[int(k)] = spots[k]
    body = beams_mod.check_body_beams(json_get(rig, "beams", path, "array"), path)
    return mappings, poses, spot_cam, body


def spots_to_world(table, mappings, poses, spot_cam) -> tuple[np.ndarray, np.ndarray]:
    """``t,spot,u,v`` rows → sample times ``(N,)`` and world spots ``(N, 4, 3)`` (NaN when
    a spot is missing).  Vectorised per camera."""
    spot = table["spot"]
    bad = np.flatnonzero(~np.isin(spot, [1, 2, 3, 4]))
    if bad.size:
        raise table.error(f"spot {spot[bad[0]]:g} is not 1-4", int(bad[0]))
    times, inv = np.unique(table["t"], return_inverse=True)
    key = inv * 4 + (spot.astype(int) - 1)
    _, first, counts = np.unique(key, return_index=True, return_counts=True)
    if np.any(counts > 1):
        row = int(np.sort(first[counts > 1])[0])
        dup_rows = np.flatnonzero(key == key[row])
        raise table.error(f"spot {int(spot[row])} appears twice at t = {table['t'][row]:g}; one "
                          "row per spot per sample is needed", int(dup_rows[1]))
    P = np.full((len(times), 4, 3), np.nan)
    uv = np.c_[table["u"], table["v"]]
    for k in range(1, 5):
        rows = np.flatnonzero(spot == k)
        name = spot_cam[k]
        xy = mappings[name].image_to_plane(uv[rows])
        R, t = poses[name]
        P[inv[rows], k - 1] = plane_to_world(xy, R, t)
    return times, P


def _add_measure(p: argparse.ArgumentParser) -> None:
    p.add_argument("rig", metavar="RIG.json")
    p.add_argument("spots", metavar="SPOTS.csv", help="t,spot,u,v (spot 1-4, px)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv", help="t,pitch,yaw,roll (deg)")
    p.add_argument("--method", default="optimal", choices=beams_mod.METHODS)
    p.add_argument("--reference", metavar="REFERENCE.csv",
                   help="t,pitch,yaw,roll reference attitude (turntable, deg): print the error "
                        "table, raw and with the fixed misalignment removed")


def run_measure(rig_path, spots_path, output, method="optimal"):
    mappings, poses, spot_cam, body = load_rig(rig_path)
    t = read_table(spots_path, ["t", "spot", "u", "v"], integer=["spot"])
    times, P = spots_to_world(t, mappings, poses, spot_cam)
    ok = _solve_and_write(times, P, body, method, output, spots_path)
    return times[ok], beams_mod.attitude(P[ok], body, method)


def read_reference(path: str, times: np.ndarray) -> np.ndarray:
    """Reference angles (deg file → rad) at ``times`` (linear interpolation inside its span)."""
    r = read_table(path, ["t", "pitch", "yaw", "roll"])
    order = np.argsort(r["t"])
    rt = r["t"][order]
    if np.any(np.diff(rt) <= 0):
        raise InputError("reference times must be distinct", path)
    if times.min() < rt[0] - 1e-9 or times.max() > rt[-1] + 1e-9:
        raise InputError(f"reference covers t = {rt[0]:g}..{rt[-1]:g} s but the measurement "
                         f"spans {times.min():g}..{times.max():g} s", path)
    ang = np.stack([np.interp(times, rt, np.unwrap(np.deg2rad(r[k][order])))
                    for k in ("pitch", "yaw", "roll")], -1)
    return ang


def _run_measure(args) -> int:
    times, R = run_measure(args.rig, args.spots, args.output, args.method)
    if args.reference:
        from core.stats import attitude_report, format_attitude_table
        ref = read_reference(args.reference, times)
        rep = attitude_report(R, euler_to_matrix(ref))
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
    from core.system_a.demo import run_demo
    return run_demo(args)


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
    Command(("demo", "beams"), "main job: simulate, calibrate both walls, measure a sweep, "
            "print the paper's tables", _add_demo, _run_demo),
]
