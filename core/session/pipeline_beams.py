"""System A sessions (kind ``beams``): the replay pipeline and the simulated session.

Session content (``docs/session_format.md``, "kind beams"):

* ``config``: ``{"rig": RIG.json content, "method": "optimal"|"paper"}``; each camera's
  calibration record is ``calibrations/<camera name>`` (the rig's ``calibration``
  file names are kept for reference only).
* ``streams/spots``: ``t`` (s), ``u``, ``v`` ``(N, 4)`` px of spots 1–4 (NaN where a
  spot was not extracted).
* ``results/attitude``: ``t``, ``pitch``, ``yaw``, ``roll`` (rad, world → body, NaN
  where the sample cannot be solved) and ``valid``.
* ``reference/attitude``: the turntable read-out (table → body, rad);
  ``reference/attitude_truth``: the true attitude (simulations only).
* ``residuals/<wall>``: per check point the wall-plane reconstruction error
  ``dX``, ``dY``, ``error`` (mm) of the mapping used (seed 000 Fig. 8).

The pipeline is the ``measure beams`` chain, from the public System A functions:
pixels → undistort + plane homography (:func:`core.system_a.planecal.load_mapping`) →
world through ``plane_to_world`` → beam attitude (:func:`core.system_a.beams.attitude`).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from core.geometry.homography import estimate_sigma
from core.geometry.rotation import matrix_to_euler
from core.io.errors import InputError
from core.session.record import record_simulation
from core.session.replay import register_pipeline
from core.system_a import beams as beams_mod
from core.system_a.planecal import Features, calibrate_plane, load_mapping

KIND = "beams"


def _rig_parts(config: Mapping, file: str | None = None):
    rig = config.get("rig")
    if not isinstance(rig, Mapping) or "cameras" not in rig or "spots" not in rig:
        raise InputError("a beams session needs config.rig with 'cameras', 'spots' and 'beams'",
                         file)
    body = beams_mod.check_body_beams(rig["beams"], file)
    return rig, body


def spots_world(u, v, calibrations: Mapping[str, Mapping], rig: Mapping,
                file: str | None = None) -> np.ndarray:
    """``(N, 4)`` spot pixels → ``(N, 4, 3)`` world mm through each wall's calibration."""
    P = np.full(np.shape(u) + (3,), np.nan)
    mappings = {}
    for k in range(4):
        cam = rig["spots"][str(k + 1)]
        if cam not in calibrations:
            raise InputError(f"spot {k + 1} is seen by camera {cam!r}, which has no calibration "
                             "in the session", file)
        if cam not in mappings:
            mappings[cam] = load_mapping(calibrations[cam], None, file)
        pw = rig["cameras"][cam]["plane_to_world"]
        R, t = np.asarray(pw["R"], float), np.asarray(pw["t"], float)
        uv = np.stack([u[:, k], v[:, k]], axis=-1)
        ok = np.all(np.isfinite(uv), axis=1)
        xy = mappings[cam].image_to_plane(uv[ok])
        P[ok, k] = xy[:, 0:1] * R[:, 0] + xy[:, 1:2] * R[:, 1] + t
    return P


def beams_pipeline(streams, calibrations, config):
    """System A: spot pixels → world spots → attitude (the ``measure beams`` chain)."""
    rig, body = _rig_parts(config)
    s = streams["spots"]
    P = spots_world(np.asarray(s["u"], float), np.asarray(s["v"], float), calibrations, rig)
    bad = beams_mod.degenerate_samples(P)
    ang = np.full((len(P), 3), np.nan)
    if np.any(~bad):
        R = beams_mod.attitude(P[~bad], body, config.get("method", "optimal"))
        ang[~bad] = matrix_to_euler(R)
    return {"attitude": {"t": np.asarray(s["t"], float), "pitch": ang[:, 0], "yaw": ang[:, 1],
                         "roll": ang[:, 2], "valid": (~bad).astype(np.uint8)}}


register_pipeline(KIND, beams_pipeline)


# --------------------------------------------------------------------------- simulations
def calibrate_simulated_walls(sim) -> tuple[dict[str, dict], dict[str, dict[str, np.ndarray]]]:
    """Calibrate each simulated wall as ``calibrate plane`` would (features, σ from the
    repeats, the check points); returns the records and the check-point residuals."""
    records, residuals = {}, {}
    for w in sim.walls:
        sigma, dof = estimate_sigma(w.repeat_ids, w.repeat_uv)
        lines = tuple(tuple(x for x in s.split(";") if x) for s in w.feature_lines)
        cal = calibrate_plane(Features(np.asarray(w.feature_ids), w.feature_uv, w.feature_xy,
                                       lines), sim.config.image_size, sigma=sigma,
                              sigma_source=f"repeated extractions ({dof} degrees of freedom)",
                              check=(w.check_uv, w.check_xy))
        records[w.name] = dict(cal.record)
        residuals[w.name] = check_residuals(cal.mapping, w.check_uv, w.check_xy)
    return records, residuals


def check_residuals(mapping, uv, xy) -> dict[str, np.ndarray]:
    """Per check point: reconstruction error on the wall (mm), seed 000 Fig. 8."""
    d = mapping.image_to_plane(uv) - np.asarray(xy, float)
    return {"point": np.arange(len(d)), "dX": d[:, 0], "dY": d[:, 1], "error": np.hypot(*d.T)}


def beams_rig(sim) -> dict:
    """The RIG.json content of a simulation (as ``write_beams_simulation`` writes it)."""
    return {"cameras": {w.name: {"calibration": f"{w.name}_camera.json",
                                 "plane_to_world": {"R": w.R_pw.tolist(), "t": w.t_pw.tolist()}}
                        for w in sim.walls},
            "spots": {"1": "wall1", "2": "wall1", "3": "wall2", "4": "wall2"},
            "beams": sim.beams_body.tolist()}


def record_beams_simulation(path, sim, calibrations: Mapping[str, Mapping] | None = None,
                            provenance: Mapping | None = None, method: str = "optimal") -> str:
    """Record a simulated System A run as a session (``simulate beams`` → ``DIR/session.h5``).

    ``calibrations`` (camera name → CAMERA.json record) default to calibrating each wall
    from the simulated features here.  The results are the replay pipeline's output, so
    replaying the file reproduces them bit for bit.  Returns the session uuid.
    """
    if calibrations is None:
        calibrations, residuals = calibrate_simulated_walls(sim)
    else:   # the check-point residuals of the calibrations given (seed 000 Fig. 8)
        residuals = {w.name: check_residuals(load_mapping(calibrations[w.name]), w.check_uv,
                                             w.check_xy)
                     for w in sim.walls if w.name in calibrations}
    config = {"rig": beams_rig(sim), "method": method, "simulation": {
        "seed": int(sim.seed), **{k: (list(v) if isinstance(v, tuple) else v)
                                  for k, v in sim.config.__dict__.items()}}}
    streams = {"spots": {"t": sim.t, "u": sim.spots_uv[:, :, 0], "v": sim.spots_uv[:, :, 1]}}
    results = beams_pipeline(streams, calibrations, config)
    ref = sim.table_angles
    reference = {"attitude": {"t": sim.t, "pitch": ref[:, 0], "yaw": ref[:, 1], "roll": ref[:, 2]},
                 "attitude_truth": {"t": sim.t, "pitch": sim.angles_true[:, 0],
                           "yaw": sim.angles_true[:, 1], "roll": sim.angles_true[:, 2]}}
    descriptions = {
        "streams/spots": "laser-spot centres of spots 1-4 in the wall-camera images (NaN: not "
                         "extracted)",
        "results/attitude": "attitude of the object, world -> body (measure beams chain)",
        "reference/attitude": "turntable read-out, table -> body (its base is misaligned from "
                              "the world frame by a fixed rotation)",
        "reference/attitude_truth": "true attitude of the simulation, world -> body",
        "residuals/wall1": "wall 1: reconstruction error of the 95 check points on the wall",
        "residuals/wall2": "wall 2: reconstruction error of the 95 check points on the wall"}
    return record_simulation(path, KIND, config, dict(calibrations), streams, results, reference,
                             provenance=provenance, residuals=residuals, seed=sim.seed,
                             units={"error": "mm"}, descriptions=descriptions)
