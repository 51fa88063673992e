"""The segmented tracker on the command line: ``track`` (far above 5 m, near below,
hysteresis hand-over) and ``calibrate frames`` (the far segment's survey frame → the area
camera's); ``docs/near_segment.md``, ``docs/track_files.md``."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from core.cli import argtypes as at
from core.cli.common import warn
from core.cli.near import DEFAULT_SIGMA
from core.cli.registry import Command
from core.io.errors import InputError
from core.io.fileio import read_table, write_json, write_table
from core.near.files import read_observations


def _noise_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sigma", type=at.positive_float, default=DEFAULT_SIGMA, metavar="PX",
                   help=f"area-camera centroid noise 1σ (default {DEFAULT_SIGMA})")
    p.add_argument("--line-sigma", type=at.positive_float, default=0.1, metavar="PX",
                   help="line-camera peak noise 1σ (default 0.1)")


def _add_track(p: argparse.ArgumentParser) -> None:
    p.add_argument("session", metavar="DIR",
                   help="a segmented SESSION.h5, or a directory as 'simulate segmented' writes "
                        "it (docs/track_files.md): rig.json, outer.json (with \"strobe\"), "
                        "far_obs.csv (id,camera,u,t,counter), far_frames.csv (counter,t), "
                        "camera.json, target.json (with \"ids\"), obs.csv (frame,point,u,v[,t]), "
                        "near_frames.csv (frame,t), survey_to_camera.json; without rig.json and "
                        "far_obs.csv a near-only session (as 'simulate near' writes it)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv",
                   help="one row per epoch: frame,cycle,t,X,Y,Z,pitch,yaw,roll,segment,epoch,"
                        "handover,quality,measured,far_solved,near_solved,sd_*,outer,inner,command")
    p.add_argument("--survey-to-camera", metavar="SURVEY_TO_CAMERA.json",
                   help="the far segment's survey frame → area camera transform (default "
                        "DIR/survey_to_camera.json, or the session's own record)")
    p.add_argument("--handover", type=at.positive_float, default=5000.0, metavar="MM",
                   help="hand-over range (default 5000)")
    p.add_argument("--band", type=at.nonnegative_float, default=200.0, metavar="MM",
                   help="hysteresis half-width (default 200: near below 4800, far above 5200)")
    p.add_argument("--confirm", type=at.positive_int, default=3,
                   help="good epochs of the incoming segment before switching (default 3)")
    p.add_argument("--no-filter", action="store_true",
                   help="output each sample's raw measurement instead of the Kalman filter")
    p.add_argument("--recorded", action="store_true",
                   help="the data were recorded with the rings really switched (do not "
                        "apply the tracker's ring commands to them)")
    _noise_options(p)
    p.add_argument("--reference", metavar="REF.csv",
                   help="tilt sensor (t,pitch,roll) or turntable file: print the near segment's "
                        "per-axis errors after zero-offset estimation")
    p.add_argument("--truth", metavar="TRUTH.csv",
                   help="print errors against a truth file t,X,Y,Z,pitch,yaw,roll per segment")


def _tracker_config(args):
    from core.segmented.tracker import TrackerConfig

    if not (args.band >= 0 and args.handover > args.band and args.confirm >= 1):
        raise InputError("--handover must exceed --band ≥ 0 and --confirm must be ≥ 1")
    return TrackerConfig(handover_mm=args.handover, band_mm=args.band, confirm=args.confirm,
                         filter=not args.no_filter)


def _chain_input(args):
    """``track``/``calibrate frames`` input: a directory or a recorded session →
    ``(ChainInput, warnings, session or None)``."""
    from core.segmented.files import read_track_dir

    for name in ("sigma", "line_sigma"):
        v = getattr(args, name)
        if not (v >= 0 and np.isfinite(v)):
            raise InputError(f"--{name.replace('_', '-')} is {v}; a non-negative number of "
                             "pixels is needed")
    d = Path(args.session)
    s2c = getattr(args, "survey_to_camera", None)
    if d.is_file():
        from core.session import read_session
        from core.session.pipeline_segmented import chain_input_from_session

        s = read_session(d)
        if s.kind != "segmented":
            raise InputError(f"the session is of kind {s.kind!r}; a 'segmented' session (far "
                             "and near segments) is needed", str(d))
        if not s.streams:
            raise InputError("the session holds no raw streams to track", str(d))
        inp = chain_input_from_session(s.streams, s.calibrations, s.config, str(d))
        if s2c:
            from dataclasses import replace

            from core.segmented.frames import load_survey_to_camera
            inp = replace(inp, survey_to_camera=load_survey_to_camera(s2c))
        return inp, [], s
    if not d.is_dir():
        raise InputError("not a directory or a session file; a session directory (see "
                         "'simulate segmented') or a segmented SESSION.h5 is needed", str(d))
    inp, warnings = read_track_dir(d, args.sigma, args.line_sigma, s2c)
    return inp, warnings, None


def _run_track(args: argparse.Namespace) -> int:
    from core.segmented.chain import track

    cfg = _tracker_config(args)
    inp, warnings, session = _chain_input(args)
    if session is not None and args.truth:
        raise InputError("--truth is for session directories; a recorded session holds its "
                         "own reference (see 'posemeter report')", args.session)
    recorded = args.recorded or (session is not None
                                 and not bool(session.config.get("simulate_rings", True)))
    res = track(inp, cfg, recorded=recorded)
    tr, rows = res.track, res.rows
    if not np.any(tr.quality[rows] == 0):
        raise InputError("neither segment measured the target in any epoch; far_obs.csv "
                         "and obs.csv hold no solvable sample", args.session)
    cols = res.table()
    write_table(args.output, cols)
    for w in warnings + list(res.warnings):
        warn(w)
    seg = cols["segment"]
    print(f"{len(rows)} epochs: {int(np.sum(seg == 'far'))} far, {int(np.sum(seg == 'near'))} "
          f"near, {int(cols['handover'].sum())} with both rings lit, "
          f"{int(np.sum(cols['quality'] == 'coast'))} coasting, "
          f"{int(np.sum(cols['quality'] == 'lost'))} lost")
    for name, (k, n) in res.solved.items():
        if n:
            print(f"{name} segment: solved {k} of {n} epochs with its ring lit "
                  f"({100.0 * k / n:.1f} %)")
    for _, t, name in tr.commands:
        print(f"command at t = {t:.3f} s: {name}")
    if args.truth:
        from core.segmented.files import truth_errors
        print(truth_errors(cols, args.truth))
    if args.reference:
        from core.near.reference import compare, format_comparison, load_reference
        ref = load_reference(args.reference)
        near = (seg == "near") & (cols["epoch"] == "near")
        if near.sum() >= 2:
            e = np.radians(np.stack([cols["pitch"], cols["yaw"], cols["roll"]], -1))[near]
            c = compare(cols["t"][near], e, ref)
            print(format_comparison(c, f"near segment against {args.reference} after "
                                       "zero-offset estimation (arcmin)"))
    return 0


# --------------------------------------------------------------------------- calibrate frames
def _add_calibrate_frames(p: argparse.ArgumentParser) -> None:
    p.add_argument("session", metavar="DIR|SESSION.h5",
                   help="a segmented run (as for 'track'), or with --points a directory "
                        "holding camera.json and the area camera's view of a surveyed target")
    p.add_argument("-o", "--output", required=True, metavar="SURVEY_TO_CAMERA.json",
                   help="the transform x_cam = R x_survey + t, its covariance and residuals")
    p.add_argument("--max-range", type=at.nonnegative_float, default=8000.0, metavar="MM",
                   help="use frames where the target is within this range (default 8000)")
    p.add_argument("--min-range", type=at.nonnegative_float, default=3000.0, metavar="MM",
                   help="and beyond this range (default 3000; the far rig is calibrated on "
                        "5-35 m and extrapolates poorly much closer)")
    _noise_options(p)
    p.add_argument("--points", metavar="POINTS.csv",
                   help="instead: surveyed points id,X,Y,Z (survey frame, mm) of a flat target "
                        "that the area camera sees; with --obs")
    p.add_argument("--obs", metavar="OBS.csv",
                   help="with --points: the area camera's observations frame,point,u,v of "
                        "those points (point = the id in POINTS.csv)")
    p.add_argument("--camera", metavar="CAMERA.json",
                   help="with --points: the area camera (default DIR/camera.json)")


def _run_calibrate_frames(args: argparse.Namespace) -> int:
    from core.segmented.chain import calibrate_frames

    for name in ("max_range", "min_range"):
        v = getattr(args, name)
        if not (v >= 0 and np.isfinite(v)):
            raise InputError(f"--{name.replace('_', '-')} is {v}; a non-negative number is needed")
    if args.points or args.obs:
        est = _frames_from_surveyed_target(args)
    else:
        if not args.max_range > args.min_range:
            raise InputError("--max-range must exceed --min-range")
        args.survey_to_camera = None
        inp, _, _ = _chain_input(args)
        est = calibrate_frames(inp, args.max_range, args.min_range)
    write_json(args.output, est.as_json())
    sr, st = est.sd()
    info = est.info
    print(f"survey_to_camera from {info.get('source')}: {info.get('frames_used')} frames used"
          + (f", {info['frames_rejected']} rejected as outliers" if "frames_rejected" in info
             else ""))
    if "rms_mm" in info:
        print(f"residual RMS {info['rms_mm']:.2f} mm, max {info['max_mm']:.2f} mm, "
              f"chi2/dof {info['chi2_per_dof']:.2f}")
    print("1 sigma: rotation " + ", ".join(f"{x * 60:.2f}'" for x in sr)
          + "; translation " + ", ".join(f"{x:.2f}" for x in st) + " mm")
    return 0


def _frames_from_surveyed_target(args):
    from core.geometry.camera import load_camera
    from core.near.pnp import PlanarTarget
    from core.segmented.frames import estimate_from_surveyed_target

    if not (args.points and args.obs):
        raise InputError("--points and --obs go together (surveyed points and the area "
                         "camera's observations of them)")
    if not args.sigma > 0:
        raise InputError(f"--sigma is {args.sigma}; a positive number of pixels is needed")
    pts = read_table(args.points, ["id", "X", "Y", "Z"], numeric=["X", "Y", "Z"])
    names = [str(n) for n in pts["id"]]
    if len(set(names)) != len(names):
        raise InputError("a point id appears twice; one row per surveyed point is needed",
                         args.points)
    cam_path = args.camera or str(Path(args.session) / "camera.json")
    camera = load_camera(cam_path)
    tgt = PlanarTarget(tuple(names), np.zeros((len(names), 3)))
    _, uv, _ = read_observations(args.obs, tgt)
    X = np.stack([pts["X"], pts["Y"], pts["Z"]], -1)
    return estimate_from_surveyed_target(camera, names, X, uv, sigma_px=args.sigma)


COMMANDS = [
    Command(("track",), "segmented tracker (far above 5 m, near below, hysteresis hand-over)",
            _add_track, _run_track),
    Command(("calibrate", "frames"), "survey frame → area-camera frame (from the hand-over band "
            "or a surveyed target)", _add_calibrate_frames, _run_calibrate_frames),
]
