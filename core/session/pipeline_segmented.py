"""System B sessions (kind ``segmented``): replay pipeline and the simulated session.

Session content (``docs/session_format.md``, "kind segmented"):

* ``streams/line_peaks``: ``t`` (s), ``led`` (strobe slot of the lit outer LED: index
  into the outer target's ``strobe`` list; −1 dark), ``u`` ``(M, 4)`` px peak per line
  camera in the rig's camera order (NaN: not seen), ``counter`` (frame counter: the
  chain tells each frame's LED from it, as for a directory; absent in older sessions:
  frames contiguous, ``led`` as recorded) — every received line frame, lit or dark;
* ``streams/area_camera``: ``t``, ``u``, ``v`` ``(N, 4)`` px inner-LED centroids
  (NaN: not seen; a dark frame is all NaN), in the inner target's ``ids`` order,
  ``frame`` (camera frame number) — every received camera frame;
* ``streams/tilt``: ``t``, ``pitch``, ``roll`` (rad) of the tilt sensor;
* ``calibrations``: ``camera`` (pinhole CAMERA.json), ``line_rig`` (RIG.json of the
  line cameras, survey frame), ``inner_target`` / ``outer_target`` (TARGET.json with
  ``"ids"`` / ``"strobe"``), ``survey_to_camera`` (``x_cam = R x_survey + t``,
  :mod:`core.segmented.frames`; absent: the survey frame is the camera's);
* ``config``: ``{"tracker": TrackerConfig fields, "line_sigma_px", "centroid_sigma_px",
  "simulate_rings"}``;
* ``results/pose``: the tracker output, one row per epoch
  (:meth:`core.segmented.chain.ChainResult.table`: ``t``, ``X``, ``Y``, ``Z`` (mm),
  ``pitch``, ``yaw``, ``roll`` (rad), ``segment``, ``epoch`` (far/near), ``handover``,
  ``quality`` (ok/coast/lost), ``measured``, ``far_solved``, ``near_solved``, ``sd_*``,
  ``frame``, ``cycle``, ``outer``, ``inner``); ``results/status``: per segment the
  epochs with its ring lit, how many it solved and ``fault`` (solved < 50 %: the
  dashboard's fault); ``reference/pose`` the truth (simulations),
  ``reference/pose_tilt`` the tilt sensor (pitch, roll).

The pipeline is the chain of ``posemeter track``, :func:`core.segmented.chain.track`.  The
segment's owners may register a pipeline of their own for this kind, which then
replaces this one.
"""

from __future__ import annotations

from dataclasses import asdict, fields
from typing import Mapping

import numpy as np

from core.far.linecam import rig_from_dict
from core.geometry.camera import PinholeCamera
from core.io.errors import InputError
from core.io.fileio import json_get
from core.near.pnp import PlanarTarget, target_from_json, target_json
from core.segmented.chain import MIN_SOLVED, ChainInput, LineFrames
from core.segmented.chain import track as chain_track
from core.segmented.frames import (
    SurveyToCamera,
    rig_covariance_from_dict,
    survey_to_camera_from_json,
)
from core.segmented.tracker import TrackerConfig
from core.session.record import record_simulation
from core.session.replay import register_pipeline

KIND = "segmented"
SD_NAMES = ("sd_X", "sd_Y", "sd_Z", "sd_pitch", "sd_yaw", "sd_roll")
UNITS = {"handover": "1", "led": "1", "counter": "1", "frame": "1", "cycle": "1", "epoch": "1",
         "measured": "1", "far_solved": "1", "near_solved": "1", "outer": "1", "inner": "1",
         "solved": "1", "expected": "1", "fraction": "1", "fault": "1", **{n: "mm" for n in SD_NAMES[:3]},
         **{n: "rad" for n in SD_NAMES[3:]}}


def camera_from_record(rec: Mapping, file: str | None = None) -> PinholeCamera:
    """A pinhole CAMERA.json record (as ``PinholeCamera.as_json`` writes it)."""
    K = json_get(rec, "K", file, "array", (3, 3), where="calibrations.camera")
    dist = json_get(rec, "dist", file, "array", where="calibrations.camera")
    size = json_get(rec, "image_size", file, "array", (2,), where="calibrations.camera")
    return PinholeCamera(K, np.concatenate([dist, np.zeros(5 - dist.size)]),
                         (int(size[0]), int(size[1])))


def target_record(target: PlanarTarget, order: str | None = None) -> dict:
    """A TARGET.json record (``order``: ``"ids"``/``"strobe"``, the explicit LED order)."""
    return target_json(target, order)


def target_from_record(rec: Mapping, file: str | None = None, order: str | None = None,
                       ) -> PlanarTarget:
    return target_from_json(rec, file, order, where="target")


def _tracker_config(cfg: Mapping) -> TrackerConfig:
    known = {f.name for f in fields(TrackerConfig)}
    return TrackerConfig(**{k: v for k, v in dict(cfg).items() if k in known})


def chain_input_from_session(streams, calibrations, config, file: str | None = None,
                             ) -> ChainInput:
    """The chain's input from a segmented session's streams, calibrations and config."""
    for name in ("camera", "line_rig", "inner_target", "outer_target"):
        if name not in calibrations:
            raise InputError(f"a segmented session needs the calibration record {name!r}", file)
    cam = camera_from_record(calibrations["camera"], file)
    rig = rig_from_dict(calibrations["line_rig"])
    rig_cov = rig_covariance_from_dict(dict(calibrations["line_rig"]), rig, file)
    inner = target_from_record(calibrations["inner_target"], file, "ids")
    outer = target_from_record(calibrations["outer_target"], file, "strobe")
    s2c = None
    if "survey_to_camera" in calibrations:
        s2c = survey_to_camera_from_json(dict(calibrations["survey_to_camera"]), file)
    lp, ac = streams["line_peaks"], streams["area_camera"]
    uv = np.stack([np.asarray(ac["u"], float), np.asarray(ac["v"], float)], -1)
    if "counter" in lp:
        # the LED of each frame from the counter and the strobe pattern, as for a
        # directory (the recorded ``led`` is the controller's label, kept in the stream)
        line = LineFrames.from_counter(np.asarray(lp["counter"], np.int64),
                                       np.asarray(lp["t"], float), np.asarray(lp["u"], float))
    else:   # an older session: frames contiguous, the recorded labels
        line = LineFrames(np.asarray(lp["t"], float), np.asarray(lp["u"], float),
                          np.asarray(lp["led"]))
    frames = np.asarray(ac["frame"], np.int64) if "frame" in ac else None
    return ChainInput(cam, inner, np.asarray(ac["t"], float), uv,
                      float(config["centroid_sigma_px"]), near_frame=frames, rig=rig, line=line,
                      outer=outer, line_sigma_px=float(config["line_sigma_px"]),
                      survey_to_camera=s2c, rig_cov=rig_cov)


def run_chain(streams, calibrations, config, file: str | None = None):
    """The session's chain run (:class:`core.segmented.chain.ChainResult`)."""
    inp = chain_input_from_session(streams, calibrations, config, file)
    return chain_track(inp, _tracker_config(config.get("tracker", {})),
                       recorded=not bool(config.get("simulate_rings", True)))


def segmented_pipeline(streams, calibrations, config):
    """System B: line peaks + LED centroids → far and near segments → tracker; the
    results are the chain's table (one row per epoch, angles in rad) and the solved
    fraction of each segment (``results/status``, the dashboard's fault data)."""
    res = run_chain(streams, calibrations, config)
    cols = res.table(degrees=False)
    cols.pop("command")
    return {"pose": cols, "status": segment_status(res)}


def segment_status(res) -> dict:
    """Per segment: epochs with its ring lit, how many it solved, and ``fault`` (1 when
    under :data:`core.segmented.chain.MIN_SOLVED`)."""
    names = [n for n in ("far", "near") if n in res.solved]
    k = np.array([res.solved[n][0] for n in names], np.int64)
    n = np.array([res.solved[n][1] for n in names], np.int64)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(n > 0, k / np.maximum(n, 1), np.nan)
    return {"segment": np.array(names), "solved": k, "expected": n, "fraction": frac,
            "fault": ((n > 0) & (frac < MIN_SOLVED)).astype(np.uint8)}


register_pipeline(KIND, segmented_pipeline, units=UNITS)


def pose_reference(sim) -> dict:
    """The reference groups of a simulated near or segmented run: the true pose
    (``pose``) and the tilt-sensor reading (``pose_tilt``)."""
    return {"pose": {"t": sim.time, **sim.pose.columns()},
            "pose_tilt": {"t": sim.tilt_time, "pitch": sim.tilt[:, 0], "roll": sim.tilt[:, 1]}}


def record_segmented_simulation(path, sim, provenance: Mapping | None = None,
                                tracker: TrackerConfig | None = None) -> str:
    """Record a simulated System B approach (``simulate segmented`` → ``DIR/session.h5``).

    ``sim`` is a :class:`core.segmented.sim.SegmentedSimulation`; the results are the
    replay pipeline's output (so a replay reproduces them bit for bit).  Returns the uuid.
    """
    config = {"tracker": asdict(tracker or TrackerConfig()),
              "line_sigma_px": float(sim.line_sigma_px),
              "centroid_sigma_px": float(sim.centroid_sigma_px),
              "simulate_rings": not sim.recorded,
              "line_cameras": list(sim.rig.names), "inner_points": list(sim.inner.names)}
    from core.segmented.files import rig_record
    calibrations = {"camera": sim.camera.as_json(), "line_rig": rig_record(sim),
                    "inner_target": target_record(sim.inner, "ids"),
                    "outer_target": target_record(sim.outer, "strobe")}
    frames = np.arange(len(sim.time)) if sim.near_frame is None else sim.near_frame
    streams = {"line_peaks": {"t": sim.line_time, "led": np.asarray(sim.line_led, np.int16),
                              "u": sim.line_u, "counter": np.asarray(sim.line_counter, np.int64)},
               "area_camera": {"t": sim.time, "u": sim.near_uv[..., 0], "v": sim.near_uv[..., 1],
                               "frame": np.asarray(frames, np.int64)},
               "tilt": {"t": sim.tilt_time, "pitch": sim.tilt[:, 0], "roll": sim.tilt[:, 1]}}
    R, t = sim.survey_to_camera
    if np.array_equal(R, np.eye(3)) and not np.any(t):
        calibrations["survey_to_camera"] = SurveyToCamera(R, t, None,
                                                          {"source": "simulation"}).as_json()
    else:
        # a survey frame of its own: the transform as 'calibrate frames' finds it from
        # the run's own hand-over band (what an operator would record)
        from core.segmented.chain import calibrate_frames
        inp = chain_input_from_session(streams, calibrations, config)
        calibrations["survey_to_camera"] = calibrate_frames(inp).as_json()
    results = segmented_pipeline(streams, calibrations, config)
    reference = pose_reference(sim)
    descriptions = {
        "streams/line_peaks": "sub-pixel peak of the lit outer LED on each line camera "
                              f"({', '.join(sim.rig.names)}), one LED per frame (strobe)",
        "streams/area_camera": "inner-LED centroids on the area camera "
                               f"({', '.join(sim.inner.names)})",
        "streams/tilt": "tilt sensor at the target centre (pitch, roll)",
        "results/pose": "tracker output, one row per epoch: far segment above the hand-over "
                        "range, near below",
        "results/status": "per segment: epochs with its ring lit, solved, fraction, fault",
        "reference/pose": "true pose of the simulated target (target -> measuring frame)",
        "reference/pose_tilt": "tilt-sensor reading (pitch, roll; has a zero offset)"}
    return record_simulation(path, KIND, config, calibrations, streams, results, reference,
                             provenance=provenance, units=UNITS, descriptions=descriptions)
