"""System B sessions (kind ``segmented``): replay pipeline and the simulated session.

Session content (``docs/session_format.md``, "kind segmented"):

* ``streams/line_peaks``: ``t`` (s), ``led`` (index of the lit outer LED, strobe
  phase), ``u`` ``(M, 4)`` px peak per line camera in the rig's camera order (NaN:
  not seen);
* ``streams/area_camera``: ``t``, ``u``, ``v`` ``(N, 4)`` px inner-LED centroids
  (NaN: not seen), in the inner target's point order;
* ``streams/tilt``: ``t``, ``pitch``, ``roll`` (rad) of the tilt sensor;
* ``calibrations``: ``camera`` (pinhole CAMERA.json), ``line_rig`` (RIG.json of the
  line cameras), ``inner_target`` / ``outer_target`` (TARGET.json);
* ``config``: ``{"tracker": TrackerConfig fields, "line_sigma_px", "centroid_sigma_px",
  "simulate_rings"}``;
* ``results/pose``: the tracker output ``t``, ``X``, ``Y``, ``Z`` (mm), ``pitch``,
  ``yaw``, ``roll`` (rad), ``segment`` (far/near), ``handover``, ``quality``
  (ok/coast/lost), ``sd_*``; ``reference/pose`` the truth (simulations),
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
from core.near.pnp import PlanarTarget
from core.segmented.chain import LineFrames
from core.segmented.chain import track as chain_track
from core.segmented.tracker import QUALITY_NAMES, SEGMENT_NAMES, TrackerConfig
from core.session.record import record_simulation
from core.session.replay import register_pipeline

KIND = "segmented"
SD_NAMES = ("sd_X", "sd_Y", "sd_Z", "sd_pitch", "sd_yaw", "sd_roll")
UNITS = {"handover": "1", "led": "1", **{n: "mm" for n in SD_NAMES[:3]},
         **{n: "rad" for n in SD_NAMES[3:]}}


def camera_from_record(rec: Mapping, file: str | None = None) -> PinholeCamera:
    """A pinhole CAMERA.json record (as ``PinholeCamera.as_json`` writes it)."""
    K = json_get(rec, "K", file, "array", (3, 3), where="calibrations.camera")
    dist = json_get(rec, "dist", file, "array", where="calibrations.camera")
    size = json_get(rec, "image_size", file, "array", (2,), where="calibrations.camera")
    return PinholeCamera(K, np.concatenate([dist, np.zeros(5 - dist.size)]),
                         (int(size[0]), int(size[1])))


def target_record(target: PlanarTarget) -> dict:
    return {"points": {n: p.tolist() for n, p in zip(target.names, target.points)}}


def target_from_record(rec: Mapping, file: str | None = None) -> PlanarTarget:
    pts = json_get(rec, "points", file, "object", where="target")
    return PlanarTarget(tuple(pts), np.asarray([pts[n] for n in pts], float))


def _tracker_config(cfg: Mapping) -> TrackerConfig:
    known = {f.name for f in fields(TrackerConfig)}
    return TrackerConfig(**{k: v for k, v in dict(cfg).items() if k in known})


def segmented_pipeline(streams, calibrations, config):
    """System B: line peaks + LED centroids → far and near segments → tracker."""
    for name in ("camera", "line_rig", "inner_target", "outer_target"):
        if name not in calibrations:
            raise InputError(f"a segmented session needs the calibration record {name!r}")
    cam = camera_from_record(calibrations["camera"])
    rig = rig_from_dict(calibrations["line_rig"])
    inner = target_from_record(calibrations["inner_target"])
    outer = target_from_record(calibrations["outer_target"])
    lp, ac = streams["line_peaks"], streams["area_camera"]
    uv = np.stack([np.asarray(ac["u"], float), np.asarray(ac["v"], float)], -1)
    line = LineFrames(np.asarray(lp["t"], float), np.asarray(lp["u"], float),
                      np.asarray(lp["led"]))
    tr = chain_track(np.asarray(ac["t"], float), cam, inner, uv,
                     sigma_px=float(config["centroid_sigma_px"]), rig=rig, line=line,
                     outer=outer, line_sigma_px=float(config["line_sigma_px"]),
                     config=_tracker_config(config.get("tracker", {})),
                     recorded=not bool(config.get("simulate_rings", True)))
    out = {"t": tr.time, "X": tr.position[:, 0], "Y": tr.position[:, 1], "Z": tr.position[:, 2],
           "pitch": tr.euler[:, 0], "yaw": tr.euler[:, 1], "roll": tr.euler[:, 2],
           "segment": np.array(SEGMENT_NAMES)[tr.segment],
           "handover": tr.handover.astype(np.uint8),
           "quality": np.array(QUALITY_NAMES)[tr.quality]}
    out.update({n: tr.sd[:, k] for k, n in enumerate(SD_NAMES)})
    return {"pose": out}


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
              "centroid_sigma_px": float(sim.centroid_sigma_px), "simulate_rings": True,
              "line_cameras": list(sim.rig.names), "inner_points": list(sim.inner.names)}
    calibrations = {"camera": sim.camera.as_json(), "line_rig": sim.rig.as_dict(),
                    "inner_target": target_record(sim.inner),
                    "outer_target": target_record(sim.outer)}
    streams = {"line_peaks": {"t": sim.line_time, "led": np.asarray(sim.line_led, np.int16),
                              "u": sim.line_u},
               "area_camera": {"t": sim.time, "u": sim.near_uv[..., 0], "v": sim.near_uv[..., 1]},
               "tilt": {"t": sim.tilt_time, "pitch": sim.tilt[:, 0], "roll": sim.tilt[:, 1]}}
    results = segmented_pipeline(streams, calibrations, config)
    reference = pose_reference(sim)
    descriptions = {
        "streams/line_peaks": "sub-pixel peak of the lit outer LED on each line camera "
                              f"({', '.join(sim.rig.names)}), one LED per frame (strobe)",
        "streams/area_camera": "inner-LED centroids on the area camera "
                               f"({', '.join(sim.inner.names)})",
        "streams/tilt": "tilt sensor at the target centre (pitch, roll)",
        "results/pose": "tracker output: far segment above the hand-over range, near below",
        "reference/pose": "true pose of the simulated target (target -> measuring frame)",
        "reference/pose_tilt": "tilt-sensor reading (pitch, roll; has a zero offset)"}
    return record_simulation(path, KIND, config, calibrations, streams, results, reference,
                             provenance=provenance, units=UNITS, descriptions=descriptions)
