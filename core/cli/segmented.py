"""The segmented tracker on the command line: ``track`` (far above 5 m, near below,
hysteresis hand-over; ``docs/near_segment.md``)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from core.cli import argtypes as at
from core.cli.near import DEFAULT_SIGMA
from core.cli.registry import Command
from core.io.errors import InputError
from core.io.fileio import read_table, write_table
from core.near.files import read_observations


def _add_track(p: argparse.ArgumentParser) -> None:
    p.add_argument("session", metavar="DIR",
                   help="a segmented SESSION.h5, or a directory as 'simulate segmented' writes "
                        "it: rig.json, camera.json, "
                        "target.json (inner ring), outer.json, far_obs.csv (id,camera,u,t,counter), "
                        "far_frames.csv (counter,t), obs.csv (frame,point,u,v,t); without "
                        "rig.json and far_obs.csv a "
                        "near-only session (as 'simulate near' writes it)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv",
                   help="t,X,Y,Z,pitch,yaw,roll,segment,handover,quality,sd_*,outer,inner,command")
    p.add_argument("--handover", type=at.positive_float, default=5000.0, metavar="MM",
                   help="hand-over range (default 5000)")
    p.add_argument("--band", type=at.nonnegative_float, default=200.0, metavar="MM",
                   help="hysteresis half-width (default 200: near below 4800, far above 5200)")
    p.add_argument("--confirm", type=at.positive_int, default=3,
                   help="good samples of the incoming segment before switching (default 3)")
    p.add_argument("--no-filter", action="store_true",
                   help="output each sample's raw measurement instead of the Kalman filter")
    p.add_argument("--recorded", action="store_true",
                   help="the data were recorded with the rings really switched (do not "
                        "apply the tracker's ring commands to them)")
    p.add_argument("--sigma", type=at.positive_float, default=DEFAULT_SIGMA, metavar="PX",
                   help=f"area-camera centroid noise 1σ (default {DEFAULT_SIGMA})")
    p.add_argument("--line-sigma", type=at.positive_float, default=0.1, metavar="PX",
                   help="line-camera peak noise 1σ (default 0.1)")
    p.add_argument("--reference", metavar="REF.csv",
                   help="tilt sensor (t,pitch,roll) or turntable file: print the near segment's "
                        "per-axis errors after zero-offset estimation")
    p.add_argument("--truth", metavar="TRUTH.csv",
                   help="print errors against a truth file t,X,Y,Z,pitch,yaw,roll per segment")


def _line_frames(rig, path, frames_path):
    """The line-camera frames (:class:`core.segmented.chain.LineFrames`) from
    ``far_obs.csv`` (``id,camera,u,t,counter``): the LED of each line frame from its
    counter and the strobe pattern.  ``far_frames.csv`` (``counter,t``, every
    received frame, lit or dark) tells dark frames from dropped ones; without it the
    counters are taken as contiguous."""
    from core.far.linecam import observation_matrix
    from core.segmented.chain import LineFrames

    tab = read_table(path, ["id", "camera", "u", "t", "counter"], numeric=["u", "t", "counter"],
                     integer=["counter"])
    ids, U = observation_matrix(rig, tab["id"], tab["camera"], tab["u"], file=str(path),
                                lines=tab.lines)
    first = {}
    for k, i in enumerate(tab["id"].tolist()):
        first.setdefault(i, k)
    rows = np.array([first[i] for i in ids.tolist()])
    counter = tab["counter"][rows].astype(np.int64)
    t = tab["t"][rows]
    order = np.argsort(counter, kind="stable")
    counter, t, U = counter[order], t[order], U[order]
    dup = np.flatnonzero(np.diff(counter) == 0)
    if dup.size:
        raise tab.error(f"frame counter {counter[dup[0]]} belongs to two ids; one id per "
                        "line frame is needed", int(rows[order][dup[0] + 1]))
    if frames_path.exists():
        fr = read_table(frames_path, ["counter", "t"], integer=["counter"])
        all_c = fr["counter"].astype(np.int64)
        all_t = fr["t"]
    else:
        all_c = np.arange(counter[0], counter[-1] + 1)
        all_t = np.interp(all_c, counter, t)
    pos = np.searchsorted(all_c, counter)
    if np.any(pos >= len(all_c)) or np.any(all_c[np.minimum(pos, len(all_c) - 1)] != counter):
        raise InputError("far_obs.csv has frame counters that far_frames.csv does not list",
                         str(path))
    U_all = np.full((len(all_c), U.shape[1]), np.nan)
    U_all[pos] = U
    return LineFrames.from_counter(all_c, all_t, U_all)


def _run_track(args: argparse.Namespace) -> int:
    from core.far.linecam import rig_from_dict
    from core.geometry.camera import load_camera
    from core.io.fileio import read_json
    from core.near.pnp import load_target
    from core.segmented.chain import track
    from core.segmented.tracker import QUALITY_NAMES, SEGMENT_NAMES, TrackerConfig

    d = Path(args.session)
    if not (args.band >= 0 and args.handover > args.band and args.confirm >= 1):
        raise InputError("--handover must exceed --band ≥ 0 and --confirm must be ≥ 1")
    if d.is_file():
        return _track_recorded_session(args, d)
    if not d.is_dir():
        raise InputError("not a directory or a session file; a session directory (see "
                         "'simulate segmented') or a segmented SESSION.h5 is needed", str(d))
    camera = load_camera(d / "camera.json")
    inner = load_target(d / "target.json")
    frames, uv, times = read_observations(d / "obs.csv", inner)
    if times is None or np.any(np.diff(times) <= 0):
        raise InputError("obs.csv needs a t column (s) increasing with the frame number",
                         str(d / "obs.csv"))
    far = {}
    if (d / "rig.json").exists() or (d / "far_obs.csv").exists():
        rig = rig_from_dict(read_json(d / "rig.json"), str(d / "rig.json"))
        far = {"rig": rig, "outer": load_target(d / "outer.json"),
               "line": _line_frames(rig, d / "far_obs.csv", d / "far_frames.csv")}
    # else a near-only session (as 'simulate near' writes it)
    cfg = TrackerConfig(handover_mm=args.handover, band_mm=args.band, confirm=args.confirm,
                        filter=not args.no_filter)
    tr = track(times, camera, inner, uv, sigma_px=args.sigma, line_sigma_px=args.line_sigma,
               config=cfg, recorded=args.recorded, **far)
    if np.all(tr.quality == 2):
        raise InputError("neither segment measured the target in any sample; far_obs.csv "
                         "and obs.csv hold no solvable sample", str(d))
    deg = np.degrees
    cmd = np.full(len(tr.time), "", dtype=object)
    for k, _, name in tr.commands:
        cmd[k] = (cmd[k] + ";" + name).lstrip(";")
    write_table(args.output, {
        "frame": frames, "t": tr.time, "X": tr.position[:, 0], "Y": tr.position[:, 1],
        "Z": tr.position[:, 2], "pitch": deg(tr.euler[:, 0]), "yaw": deg(tr.euler[:, 1]),
        "roll": deg(tr.euler[:, 2]), "segment": np.array(SEGMENT_NAMES)[tr.segment],
        "handover": tr.handover.astype(int), "quality": np.array(QUALITY_NAMES)[tr.quality],
        "sd_X": tr.sd[:, 0], "sd_Y": tr.sd[:, 1], "sd_Z": tr.sd[:, 2],
        "sd_pitch": deg(tr.sd[:, 3]), "sd_yaw": deg(tr.sd[:, 4]), "sd_roll": deg(tr.sd[:, 5]),
        "outer": tr.outer_lit.astype(int), "inner": tr.inner_lit.astype(int),
        "command": cmd.astype(str)})
    counts = np.bincount(tr.segment, minlength=2)
    print(f"{len(tr.time)} samples: {counts[0]} far, {counts[1]} near, "
          f"{int(tr.handover.sum())} with both rings lit, "
          f"{int(np.sum(tr.quality == 1))} coasting, {int(np.sum(tr.quality == 2))} lost")
    for k, t, name in tr.commands:
        print(f"command at t = {t:.3f} s (sample {k}): {name}")
    if args.truth:
        print(track_summary(tr, args.truth))
    if args.reference:
        from core.near.reference import compare, format_comparison, load_reference
        ref = load_reference(args.reference)
        near = tr.segment == 1
        if near.sum() >= 2:
            c = compare(tr.time[near], tr.euler[near], ref)
            print(format_comparison(c, f"near segment against {args.reference} after "
                                       "zero-offset estimation (arcmin)"))
    return 0


def _track_recorded_session(args: argparse.Namespace, path: Path) -> int:
    """``track SESSION.h5``: re-run the segmented pipeline of a recorded session (its
    raw line peaks and LED centroids, its calibrations) with this command's tracker
    settings, and write the track as CSV."""
    from core.session import get_pipeline, read_session

    if args.truth:
        raise InputError("--truth is for session directories; a recorded session holds its "
                         "own reference (see 'posemeter report')", str(path))
    s = read_session(path)
    if s.kind != "segmented":
        raise InputError(f"the session is of kind {s.kind!r}; track needs a 'segmented' "
                         "session (far and near segments)", str(path))
    if not s.streams:
        raise InputError("the session holds no raw streams to track", str(path))
    config = dict(s.config)
    config["tracker"] = {**dict(config.get("tracker", {})), "handover_mm": args.handover,
                         "band_mm": args.band, "confirm": args.confirm,
                         "filter": not args.no_filter}
    if args.recorded:
        config["simulate_rings"] = False
    spec = get_pipeline(s.kind, str(path))
    pose = spec.fn({g: dict(c) for g, c in s.streams.items()}, s.calibrations, config)["pose"]
    deg = np.degrees
    cols = {"t": pose["t"], "X": pose["X"], "Y": pose["Y"], "Z": pose["Z"],
            "pitch": deg(pose["pitch"]), "yaw": deg(pose["yaw"]), "roll": deg(pose["roll"]),
            "segment": np.asarray(pose["segment"]).astype(str),
            "handover": np.asarray(pose["handover"]).astype(int),
            "quality": np.asarray(pose["quality"]).astype(str)}
    for n in ("sd_X", "sd_Y", "sd_Z"):
        cols[n] = pose[n]
    for n in ("sd_pitch", "sd_yaw", "sd_roll"):
        cols[n] = deg(pose[n])
    write_table(args.output, cols)
    seg = cols["segment"]
    print(f"{len(seg)} samples from {path}: {int(np.sum(seg == 'far'))} far, "
          f"{int(np.sum(seg == 'near'))} near, {int(cols['handover'].sum())} with both rings lit")
    if args.reference and np.sum(seg == "near") >= 2:
        from core.near.reference import compare, format_comparison, load_reference
        near = seg == "near"
        e = np.stack([pose["pitch"], pose["yaw"], pose["roll"]], -1)[near]
        c = compare(np.asarray(pose["t"])[near], e, load_reference(args.reference))
        print(format_comparison(c, f"near segment against {args.reference} after "
                                   "zero-offset estimation (arcmin)"))
    return 0


def track_summary(tr, truth_path) -> str:
    """Errors of a :class:`core.segmented.tracker.Track` against a truth CSV, per segment."""
    from core.stats import relative_error, wrap_angle

    tab = read_table(truth_path, ["t", "X", "Y", "Z", "pitch", "yaw", "roll"])
    if len(tab) != len(tr.time) or np.max(np.abs(tab["t"] - tr.time)) > 1e-6:
        raise InputError("the truth file's times do not match the track's samples", truth_path)
    P = np.stack([tab["X"], tab["Y"], tab["Z"]], -1)
    E = np.radians(np.stack([tab["pitch"], tab["yaw"], tab["roll"]], -1))
    rel = relative_error(tr.position, P) * 100
    att = np.degrees(np.abs(wrap_angle(tr.euler - E)))
    lines = []
    for s, name in ((0, "far"), (1, "near")):
        m = tr.segment == s
        if m.any():
            lines.append(f"{name}: {int(m.sum())} samples, relative position error max "
                         f"{np.nanmax(rel[m]):.3f} % mean {np.nanmean(rel[m]):.3f} %, attitude "
                         f"error max pitch {np.nanmax(att[m, 0]):.3f}° yaw "
                         f"{np.nanmax(att[m, 1]):.3f}° roll {np.nanmax(att[m, 2]):.3f}°")
    u5 = np.linalg.norm(P, axis=1) < 5000
    if u5.any():
        lines.append(f"under 5 m: attitude error max pitch {np.nanmax(att[u5, 0]):.3f}° yaw "
                     f"{np.nanmax(att[u5, 1]):.3f}° roll {np.nanmax(att[u5, 2]):.3f}°")
    return "\n".join(lines)


COMMANDS = [
    Command(("track",), "segmented tracker (far above 5 m, near below, hysteresis hand-over)",
            _add_track, _run_track),
]
