"""System B far-segment sessions (kind ``far``): replay pipeline and simulated session.

Session content (``docs/session_format.md``, "kind far"):

* ``streams/line_<camera>``: ``t`` (s), ``frame``, ``led`` (strobe slot's LED, −1
  dark), ``signal`` ``(F, pixels)`` raw line (DN), one group per line camera;
* ``calibrations/rig``: the calibrated line-camera RIG.json (``calibrate linecams``);
* ``config``: ``{"cameras": [names in rig order], "frame_rate_hz", "peak_estimator"}``;
* ``results/position``: per frame ``t``, ``X``, ``Y``, ``Z`` (mm, NaN where not
  located), ``led``, ``n_cams``;
* ``reference/position``: the lit LED's true position (simulations);
* ``residuals/calibration_points``, ``residuals/verification_points``: per point
  ``dX``, ``dY``, ``dZ`` (mm) reconstructed − surveyed (seed 001 Fig. 13, Tables 1–2).

The pipeline is the far chain, :func:`core.far.chain.locate_lines` (``detect peaks`` +
``locate``): :func:`core.far.peaks.find_peaks` on each camera's raw lines, then
:func:`core.far.linecam.locate` on the frames' pixel rows.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from core.far.chain import locate_lines
from core.far.linecal import calibrate_rig
from core.far.linecam import locate, rig_from_dict
from core.far.peaks import DEFAULT_ESTIMATOR
from core.io.errors import InputError
from core.session.record import record_simulation
from core.session.replay import register_pipeline

KIND = "far"
#: frame clock of the simulated boards (the far simulator counts frames only)
SIM_FRAME_RATE_HZ = 2000.0
UNITS = {"led": "1", "n_cams": "1", "dX": "mm", "dY": "mm", "dZ": "mm"}


def far_pipeline(streams, calibrations, config):
    """Far segment: raw lines → sub-pixel peaks per camera → located LED per frame."""
    if "rig" not in calibrations:
        raise InputError("a far session needs the calibration record 'rig' (RIG.json)")
    rig = rig_from_dict(calibrations["rig"])
    names = list(config.get("cameras", rig.names))
    first = streams[f"line_{names[0]}"]
    F = len(first["frame"])
    lines = {n: (np.arange(F), streams[f"line_{n}"]["signal"]) for n in names
             if f"line_{n}" in streams}
    _, loc = locate_lines(rig, lines, F, config.get("peak_estimator", DEFAULT_ESTIMATOR))
    P = loc.points                       # NaN where not located
    return {"position": {"t": np.asarray(first["t"], float), "X": P[:, 0], "Y": P[:, 1],
                         "Z": P[:, 2], "led": np.asarray(first["led"], np.int16),
                         "n_cams": np.asarray(loc.n_cams, np.int16)}}


register_pipeline(KIND, far_pipeline, units=UNITS)


def _residuals(rig, U, surveyed) -> dict[str, np.ndarray]:
    d = locate(rig, U).points - surveyed   # NaN where not located
    return {"point": np.arange(len(d)), "dX": d[:, 0], "dY": d[:, 1], "dZ": d[:, 2]}


def record_far_simulation(path, sim, provenance: Mapping | None = None,
                          frame_rate_hz: float = SIM_FRAME_RATE_HZ) -> str:
    """Record a simulated far-segment run (``simulate far`` → ``DIR/session.h5``).

    ``sim`` is a :class:`core.far.sim.FarSimulation`.  The rig is calibrated here from
    the simulated survey as ``calibrate linecams`` does (default refinement); the
    results are the replay pipeline's output.  Returns the session uuid.
    """
    cal = calibrate_rig(sim.intrinsics, sim.cal_ids, sim.cal_surveyed, sim.cal_u)
    names = list(sim.rig.names)
    config = {"cameras": names, "frame_rate_hz": float(frame_rate_hz),
              "peak_estimator": DEFAULT_ESTIMATOR, "strobe_pattern": list(sim.strobe_pattern),
              "seed": int(sim.seed)}
    t = np.asarray(sim.track_frame, float) / frame_rate_hz
    streams = {f"line_{n}": {"t": t, "frame": np.asarray(sim.track_frame, np.int64),
                             "led": np.asarray(sim.track_led, np.int16),
                             "signal": sim.signals[c]} for c, n in enumerate(names)}
    calibrations = {"rig": cal.as_dict()}
    results = far_pipeline(streams, calibrations, config)
    reference = {"position": {"t": t, "X": sim.track_true[:, 0], "Y": sim.track_true[:, 1],
                              "Z": sim.track_true[:, 2]}}
    residuals = {"calibration_points": _residuals(cal.rig, sim.cal_u, sim.cal_surveyed),
                 "verification_points": _residuals(cal.rig, sim.ver_u, sim.ver_surveyed)}
    descriptions = {**{f"streams/line_{n}": f"raw 2048-px lines of line camera {n}, one "
                                            "strobed outer LED per frame" for n in names},
                    "results/position": "lit outer LED located from the four line cameras",
                    "reference/position": "true position of the lit LED (simulation)",
                    "residuals/calibration_points": "calibration points: reconstructed − "
                                                    "surveyed (seed 001 Fig. 13)",
                    "residuals/verification_points": "verification points: reconstructed − "
                                                     "surveyed (seed 001 Table 2)"}
    return record_simulation(path, KIND, config, calibrations, streams, results, reference,
                             provenance=provenance, residuals=residuals, units=UNITS,
                             descriptions=descriptions, seed=sim.seed)
