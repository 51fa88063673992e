"""System B near-segment sessions (kind ``near``): replay pipeline and simulated session.

Session content (``docs/session_format.md``, "kind near"):

* ``streams/area_camera``: ``t`` (s), ``u``, ``v`` ``(N, 4)`` px inner-LED centroids
  (NaN: not seen) in the target's point order, ``block`` (the operator's label of
  the station, e.g. ``1 m``); ``streams/tilt``: ``t``, ``pitch``, ``roll`` (rad);
  ``streams/images``: ``t``, ``frame``, ``image`` ``(I, H, W)`` (a few raw frames);
* ``calibrations``: ``camera`` (pinhole CAMERA.json), ``target`` (TARGET.json);
* ``config``: ``{"centroid_sigma_px"}``;
* ``results/pose``: ``t``, ``X``, ``Y``, ``Z`` (mm), ``pitch``, ``yaw``, ``roll``
  (rad), ``rms_px``, ``ambiguous``, ``segment`` (= the block label, so the report
  gives one table per station as seed 001 Fig. 14–15 do);
* ``reference/pose``: the truth (simulations); ``reference/pose_tilt``: the tilt sensor.

The pipeline is :func:`core.near.pnp.solve_planar_pose` (linear start + LM, both planar
candidates, tracking continuity) on the recorded centroids.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from core.geometry.attitude import Attitude, Pose
from core.io.errors import InputError
from core.near.pnp import solve_planar_pose
from core.session.pipeline_segmented import (
    camera_from_record,
    pose_reference,
    target_from_record,
    target_record,
)
from core.session.record import record_simulation
from core.session.replay import register_pipeline

KIND = "near"
UNITS = {"rms_px": "px", "ambiguous": "1", "block": "1", "image": "DN"}


def near_pipeline(streams, calibrations, config):
    """Near segment: inner-LED centroids → planar P4P pose per frame."""
    for name in ("camera", "target"):
        if name not in calibrations:
            raise InputError(f"a near session needs the calibration record {name!r}")
    cam = camera_from_record(calibrations["camera"])
    target = target_from_record(calibrations["target"])
    ac = streams["area_camera"]
    uv = np.stack([np.asarray(ac["u"], float), np.asarray(ac["v"], float)], -1)
    res = solve_planar_pose(cam, target, uv, sigma_px=max(float(config["centroid_sigma_px"]),
                                                          1e-3), track=True)
    out = {"t": np.asarray(ac["t"], float), **Pose(res.t, Attitude(res.euler)).columns(),
           "rms_px": res.rms_px,
           "ambiguous": np.asarray(res.ambiguous, np.uint8)}
    if "block" in ac:
        out["segment"] = np.asarray(ac["block"])
    return {"pose": out}


register_pipeline(KIND, near_pipeline, units=UNITS)


def record_near_simulation(path, sim, provenance: Mapping | None = None) -> str:
    """Record a simulated near-segment run (``simulate near`` → ``DIR/session.h5``).

    ``sim`` is a :class:`core.near.sim.NearSimulation`.  Returns the session uuid.
    """
    block = np.array([f"{d / 1000:g} m" for d in sim.distance_mm])
    config = {"centroid_sigma_px": float(sim.centroid_sigma_px),
              "points": list(sim.target.names)}
    calibrations = {"camera": sim.camera.as_json(), "target": target_record(sim.target)}
    streams = {"area_camera": {"t": sim.time, "u": sim.uv[..., 0], "v": sim.uv[..., 1],
                               "block": block},
               "tilt": {"t": sim.tilt_time, "pitch": sim.tilt[:, 0], "roll": sim.tilt[:, 1]}}
    if len(sim.image_frames):
        streams["images"] = {"t": sim.time[sim.image_frames],
                             "frame": np.asarray(sim.image_frames, np.int64),
                             "image": sim.images}
    results = near_pipeline(streams, calibrations, config)
    reference = pose_reference(sim)
    descriptions = {
        "streams/area_camera": "inner-LED centroids on the area camera "
                               f"({', '.join(sim.target.names)}); block = station",
        "streams/tilt": "tilt sensor at the target centre (pitch, roll)",
        "streams/images": "a few raw area-camera frames",
        "results/pose": "near-segment pose (planar P4P, linear start + LM)",
        "reference/pose": "true pose of the simulated target (target -> camera)",
        "reference/pose_tilt": "tilt-sensor reading (pitch, roll; has a zero offset)"}
    return record_simulation(path, KIND, config, calibrations, streams, results, reference,
                             provenance=provenance, units=UNITS, descriptions=descriptions)
