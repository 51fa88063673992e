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

The pipeline is the ``measure beams`` chain, :func:`core.system_a.chain.measure_attitude`:
pixels → undistort + plane homography → world through ``plane_to_world`` → beam attitude.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from core.geometry.attitude import Attitude
from core.io.errors import InputError
from core.session.record import record_simulation
from core.session.replay import register_pipeline
from core.system_a.chain import (
    calibrate_simulated_walls,
    check_residuals,
    measure_attitude,
    rig_from_dict,
)
from core.system_a.planecal import load_mapping
from core.system_a.sim import rig_record

KIND = "beams"


def beams_pipeline(streams, calibrations, config):
    """System A: spot pixels → world spots → attitude (:func:`core.system_a.chain.measure_attitude`)."""
    rig = config.get("rig")
    if not isinstance(rig, Mapping) or "cameras" not in rig or "spots" not in rig:
        raise InputError("a beams session needs config.rig with 'cameras', 'spots' and 'beams'")
    s = streams["spots"]
    uv = np.stack([np.asarray(s["u"], float), np.asarray(s["v"], float)], axis=-1)
    m = measure_attitude(rig_from_dict(rig, calibrations), uv, config.get("method", "optimal"))
    return {"attitude": {"t": np.asarray(s["t"], float), **m.attitude.columns(),
                         "valid": m.valid.astype(np.uint8)}}


register_pipeline(KIND, beams_pipeline)


# --------------------------------------------------------------------------- simulations
def record_beams_simulation(path, sim, calibrations: Mapping[str, Mapping] | None = None,
                            provenance: Mapping | None = None, method: str = "optimal") -> str:
    """Record a simulated System A run as a session (``simulate beams`` → ``DIR/session.h5``).

    ``calibrations`` (camera name → CAMERA.json record) default to calibrating each wall
    from the simulated features here.  The results are the replay pipeline's output, so
    replaying the file reproduces them bit for bit.  Returns the session uuid.
    """
    if calibrations is None:
        cals = calibrate_simulated_walls(sim)
        calibrations = {n: dict(c.record) for n, c in cals.items()}
        mappings = {n: c.mapping for n, c in cals.items()}
    else:
        mappings = {n: load_mapping(c) for n, c in calibrations.items()}
    # the check-point residuals of the calibrations (seed 000 Fig. 8)
    residuals = {w.name: check_residuals(mappings[w.name], w.check_uv, w.check_xy)
                 for w in sim.walls if w.name in mappings}
    config = {"rig": rig_record(sim), "method": method, "simulation": {
        "seed": int(sim.seed), **{k: (list(v) if isinstance(v, tuple) else v)
                                  for k, v in sim.config.__dict__.items()}}}
    streams = {"spots": {"t": sim.t_s, "u": sim.spots_uv[:, :, 0], "v": sim.spots_uv[:, :, 1]}}
    results = beams_pipeline(streams, calibrations, config)
    reference = {"attitude": {"t": sim.t_s, **Attitude(sim.table_angles).columns()},
                 "attitude_truth": {"t": sim.t_s, **Attitude(sim.angles_true).columns()}}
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
