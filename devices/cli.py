"""``posemeter acquire``: run the acquisition engine on a rig and record the session.

    posemeter acquire [RIG] --seconds N -o DIR [--no-record] [--image-every K]

``RIG`` defaults to the simulated rig (``resources/rig_simulated.json``).
Writes ``DIR/acquisition.json`` (per-device counters: received, delivered,
dropped, corrupt, missing ...; latency median and p99; shutdown time) and, unless
``--no-record``, ``DIR/session.h5`` (a posemeter session of kind
``acquisition`` with every stream, see ``devices/recorder.py``).  When the rig's
line-camera calibration is known (``calibrations.linecams``, or the simulated
rig's own), the far pipeline locates the lit outer LED of every aligned set of
line frames (``results/far_points``; on the simulated rig the truth goes to
``reference/far_points`` and the errors to ``acquisition.json``); likewise, with
the area camera's model known, the near pipeline gives the target's pose
(``results/near_pose``, compared with the truth and with the tilt sensor,
``reference/near_pose_tilt``).  A summary line per device goes to stderr.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from core.cli import argtypes as at
from core.cli.registry import Command
from core.geometry.attitude import Attitude, Pose
from core.io.errors import InputError
from core.io.fileio import write_json


def _add(p: argparse.ArgumentParser) -> None:
    p.add_argument("rig", nargs="?", default=None,
                   help="rig configuration (.json or .toml); default: the simulated rig")
    p.add_argument("--seconds", type=at.positive_float, default=5.0, help="acquisition time (s, default 5)")
    p.add_argument("-o", "--output", required=True, help="output directory (created if needed)")
    p.add_argument("--no-record", action="store_true", help="do not write session.h5")
    p.add_argument("--image-every", type=at.positive_int, default=None,
                   help="record every K-th camera image (default 6: 10 of 60 fps; on a System A "
                        "rig 100: one wall image pair per second at 100 fps)")
    p.add_argument("--line-every", type=at.positive_int, default=1,
                   help="record every K-th raw line (default 1: all)")


class _Latency:
    """Latency of every frame from device time to delivery (s), kept in a preallocated buffer."""

    def __init__(self, n: int = 1 << 21):
        self.buf = np.empty(n)
        self.n = 0
        self.first: dict[str, float] = {}

    def __call__(self, frames) -> None:
        now = time.time()
        k = len(frames)
        if self.n + k <= len(self.buf):
            self.buf[self.n:self.n + k] = [now - f.t_device for f in frames]
            self.n += k

    def summary(self) -> dict:
        v = self.buf[:self.n]
        if not len(v):
            return {"frames": 0}
        return {"frames": int(len(v)), "median_ms": float(np.median(v) * 1e3),
                "p99_ms": float(np.percentile(v, 99) * 1e3), "max_ms": float(v.max() * 1e3)}


def _far_pipeline(rig, eng, rec, errors: list):
    """Locate the outer LEDs from the aligned line boards when a line-camera rig is known.

    Results go to ``results/far_points``; on a simulated rig the true LED positions at
    the same times go to ``reference/far_points`` and the errors to ``errors``."""
    from devices.pipeline import FAR_UNITS, FarPipeline, far_located, far_reference, far_truth

    far_rig = rig.linecam_rig()
    if far_rig is None or eng.aligner is None or set(far_rig.names) - set(eng.devices):
        return None
    truth = far_truth(rig, far_rig)

    def on_result(r: dict) -> None:
        res = far_located(r)
        if res is None:
            return
        if rec is not None:
            rec.append("results", "far_points", res, units=FAR_UNITS)
        if truth is not None:
            ref = far_reference(res, truth)
            if rec is not None:
                rec.append("reference", "far_points", ref)
            P = np.column_stack([ref["X"], ref["Y"], ref["Z"]])
            errors.append((np.column_stack([res["X"], res["Y"], res["Z"]]) - P, P))

    fp = FarPipeline(far_rig, on_result, survey_to_camera=rig.survey_to_camera())
    eng.subscribe(fp, "aligned", own_thread=True)
    return fp


def _near_pipeline(rig, eng, rec, errors: list, tilt_names: list):
    """Pose from the area camera when its model is known: ``results/near_pose``; truth
    (simulated rig) in ``reference/near_pose``; the tilt sensor's pitch and roll in
    ``reference/near_pose_tilt`` (the paper's §5.2 comparison)."""
    from devices.pipeline import NEAR_FACTORY, NEAR_UNITS, area_cameras, near_solved, near_truth
    from devices.pipeline_process import PipelineProcess

    cams = area_cameras(rig)
    model = rig.area_camera_model()
    if not cams or model is None:
        return None
    pose = near_truth(rig, model)

    def on_result(r: dict) -> None:
        res = near_solved(r)
        if res is None:
            return
        if rec is not None:
            rec.append("results", "near_pose", res, units=NEAR_UNITS)
        if pose is not None:
            e, _, c = pose(res["t"])
            if rec is not None:
                rec.append("reference", "near_pose",
                           {"t": res["t"], **Pose(c, Attitude(e)).columns()})
            errors.append((np.column_stack([res["X"], res["Y"], res["Z"]]) - c,
                           np.column_stack([res["pitch"], res["yaw"], res["roll"]]) - e))

    # in a process of its own, as in the GUI's worker (devices/pipeline_process.py), fed
    # the camera's batches only (routed here, on the dispatch thread)
    npl = PipelineProcess(NEAR_FACTORY, (model, rig.near_target()),
                          name="near", on_result=on_result)

    def near(frames) -> None:
        if frames[0].device in cams:
            npl(frames)

    eng.subscribe(near)

    if rec is not None and tilt_names:
        def tilt_ref(frames) -> None:
            if frames[0].device == tilt_names[0]:
                d = np.array([f.data for f in frames])
                rec.append("reference", "near_pose_tilt",
                           {"t": np.array([f.t_device for f in frames]), "pitch": d[:, 0],
                            "roll": d[:, 1]})
        eng.subscribe(tilt_ref)
    return npl


def _near_summary(npl, errors: list) -> dict | None:
    if npl is None:
        return None
    # the pipeline's own counters, and the process's (batches, merged, dropped_items)
    out: dict = {k.removeprefix("pipeline."): v for k, v in npl.stats.items()}
    if errors:
        p = np.concatenate([x[0] for x in errors])
        a = np.concatenate([x[1] for x in errors])
        out.update(position_rmse_mm=np.sqrt(np.mean(p ** 2, axis=0)).tolist(),
                   attitude_rmse_deg=np.degrees(np.sqrt(np.mean(a ** 2, axis=0))).tolist())
    return out


def _far_summary(fp, errors: list) -> dict | None:
    if fp is None:
        return None
    out: dict = dict(fp.stats)
    if errors:
        from core.stats import position_stats
        e = np.concatenate([x[0] for x in errors])
        P = np.concatenate([x[1] for x in errors])
        ps = position_stats(P + e, P)     # seed 001 Table 1 figures, eq. (25)
        out.update(rmse_mm=list(ps.rmse), rel_error_max=ps.delta_max,
                   rel_error_mean=ps.delta_mean,
                   range_mm=[float(P[:, 2].min()), float(P[:, 2].max())])
    return out


def _run_engine(eng, seconds: float) -> None:
    """Acquire for ``seconds`` with progress on a terminal; Ctrl-C stops cleanly."""
    from core.io.progress import Progress

    eng.start()
    try:
        with Progress("acquiring", total=max(1, int(seconds * 10))) as p:
            end = time.monotonic() + seconds
            while (left := end - time.monotonic()) > 0:
                time.sleep(min(0.2, left))
                p.update(int((seconds - max(0.0, end - time.monotonic())) * 10))
    except BaseException:
        eng.stop()
        raise
    eng.stop()


def _run(args: argparse.Namespace) -> int:
    from devices.recorder import SessionSink
    from devices.rigconfig import Rig, load_rig

    if not (args.seconds > 0):
        raise InputError(f"--seconds must be positive, got {args.seconds}")
    if (args.image_every is not None and args.image_every < 1) or args.line_every < 1:
        raise InputError("--image-every and --line-every must be at least 1")
    cfg = load_rig(args.rig)
    if args.image_every is None:
        args.image_every = 100 if cfg.raw.get("beams") else 6
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    session = out / "session.h5"
    tmp = out / ".session.h5.partial"
    rec = None
    if not args.no_record:
        from core.session.recorder_process import RecorderProcess
        if tmp.exists():
            tmp.unlink()
        from devices.rig_beams import session_kind
        kind, config = session_kind(cfg)
        # in a process of its own, as the GUI's recording: its compression and writes do
        # not hold up the drivers and pipelines (core.session.recorder_process)
        rec = RecorderProcess(tmp, kind, config=config,
                              title=f"acquisition on {cfg.name}",
                              provenance={"command": " ".join(sys.argv)})
    lat = _Latency()
    far_errors: list = []
    near_errors: list = []
    far = near = beams_live = None
    sink = None
    status = "failed"
    try:
        with Rig(cfg) as rig:
            if rec is not None:
                for name, record in rig.calibration_records().items():
                    rec.add_calibration(name, record)
            eng = rig.engine()
            eng.subscribe(lat)
            events: list = []
            eng.subscribe(lambda ev: events.append(ev) if ev.kind in ("error", "warning") else None,
                          "events")
            if rec is not None:
                sink = SessionSink(rec, image_every=args.image_every, line_every=args.line_every)
                eng.subscribe(sink)
            far = _far_pipeline(rig, eng, sink, far_errors)
            near = _near_pipeline(rig, eng, sink, near_errors,
                                  [d.name for d in rig.devices if d.KIND == "tilt"])
            if cfg.raw.get("beams"):
                from devices.rig_beams import BeamsLive
                beams_live = BeamsLive(rig, eng, sink, rig.calibration_records())
            try:
                _run_engine(eng, args.seconds)
            finally:
                if near is not None:        # its last results, before the recording ends
                    near.close(10.0)
            if sink is not None:
                sink.close()
                if sink.error is not None:
                    raise sink.error
        stats = eng.stats()
        status = "success"
    except KeyboardInterrupt:
        status = "aborted"           # the engine stopped cleanly; keep what was recorded
        raise
    finally:
        if sink is not None and status != "success":
            sink.close()
        if rec is not None:
            rec.close(status, note="interrupted by the operator" if status == "aborted" else None)
            if status in ("success", "aborted"):
                os.replace(tmp, session)
            elif tmp.exists():
                tmp.unlink()
    summary = {"rig": cfg.path, "seconds": args.seconds, "devices": stats,
               "latency": lat.summary(),
               "far": _far_summary(far, far_errors),
               "near": _near_summary(near, near_errors),
               "beams": beams_live.summary() if beams_live is not None else None,
               "recorder": dict(sink.stats) if sink is not None else None,
               "errors": [{"device": e.device, "kind": e.kind, "message": e.message}
                          for e in events[:200]],
               "session": str(session) if rec is not None else None}
    write_json(out / "acquisition.json", summary)
    for name, c in stats.items():
        if name == "engine":
            continue
        lost = {k: v for k, v in c.items() if k in ("missing", "ring_dropped", "crc_error",
                                                      "truncated", "bad_header", "timeouts",
                                                      "garbage_bytes") and v}
        print(f"{name}: {c.get('delivered', 0)} frames delivered, state {c['state']}"
              + (f", losses {lost}" if lost else ""), file=sys.stderr)
    return 0


DESCRIPTION = """Run the acquisition engine on a rig and record the session.

RIG is a rig configuration (.json or .toml, see docs/devices.md); without it the
simulated System B rig (resources/rig_simulated.json) runs: four line-CCD boards,
the tilt sensor and the area camera, simulated twins driven by the real drivers.

Writes DIR/acquisition.json (per device: frames received, delivered, missing,
dropped, corrupt; latency median and p99; pipeline statistics and, on the
simulated rig, errors against the truth) and, unless --no-record, DIR/session.h5
(kind "acquisition": raw streams; far-segment LED positions and near-segment pose
when the calibrations are known; truth and tilt-sensor reference), which
`posemeter report` summarises. Ctrl-C stops cleanly and keeps the session as
"aborted"."""

COMMANDS = [Command(("acquire",), "run the acquisition engine on a rig and record the session",
                    _add, _run, description=DESCRIPTION)]
