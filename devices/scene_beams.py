"""What the System A twins see: the turntable's attitude sweep in real time.

:class:`Sweep` is the motion of ``core.system_a.sim`` (seed 000 §4.2) as a function
of host time: the table → body angles ``A sin(2π f (t − t0) + φ)`` per axis
(pitch, yaw, roll; ±10° at 0.10, 0.13, 0.17 Hz by default; the table holds its
start attitude for ``hold_s`` first, so that a tracker finds the spots where the
rig's ``spot_start`` says) and the true attitude
``R = R_table · Q`` (world → body) with ``Q`` the fixed world → table-base
misalignment.  The turntable twin reads ``table(t)``; the wall-camera twins
render the spots of ``attitude(t)``.
"""

from __future__ import annotations

import time

import numpy as np

from core.geometry.rotation import euler_to_matrix, rotvec_to_matrix
from core.system_a.sim import BeamsRigConfig


class Sweep:
    def __init__(self, config: BeamsRigConfig | None = None, t0: float | None = None,
                 hold_s: float = 0.0):
        self.config = config or BeamsRigConfig()
        self.t0 = time.time() if t0 is None else t0
        self.hold_s = float(hold_s)
        c = self.config
        self.amp = np.deg2rad(np.asarray(c.amplitude_deg, float))
        self.freq = np.asarray(c.frequency_hz, float)
        self.phase = np.asarray(c.phase_rad, float)
        self.Q = rotvec_to_matrix(np.deg2rad(np.asarray(c.misalignment_arcmin) / 60.0))

    def table(self, t) -> np.ndarray:
        """True table → body angles (pitch, yaw, roll) at host time(s) ``t``: ``(..., 3)`` rad.
        The table holds its start attitude for ``hold_s`` after ``t0``, then sweeps."""
        t = np.maximum(np.asarray(t, float)[..., None] - self.t0 - self.hold_s, 0.0)
        return self.amp * np.sin(2 * np.pi * self.freq * t + self.phase)

    def attitude(self, t) -> np.ndarray:
        """True attitude world → body at ``t``: ``(..., 3, 3)``."""
        return euler_to_matrix(self.table(t)) @ self.Q


class BeamsScene:
    """The simulated System A rig in real time: the walls and their true cameras of
    :func:`core.system_a.sim.simulate_beams` (``seed``), the sweep, and where the four
    spots are at any instant.

    ``wall_cameras``: camera name → (true camera, wall plane → world ``R``, ``t``);
    ``spots_uv(name, t)``: ``(..., 2, 2)`` true pixels of the two spots on that wall
    (spots 1, 2 on ``wall1``; 3, 4 on ``wall2``).
    """

    def __init__(self, seed: int = 0, config: BeamsRigConfig | None = None,
                 t0: float | None = None, hold_s: float = 0.0):
        from core.system_a.sim import simulate_beams
        self.seed = seed
        self.sim = simulate_beams(seed, config)
        self.config = self.sim.config
        self.sweep = Sweep(self.config, t0, hold_s)
        self.body = self.sim.beams_body
        self.walls = {w.name: w for w in self.sim.walls}
        self.spot_ids = {"wall1": (1, 2), "wall2": (3, 4)}

    def table(self, t) -> np.ndarray:
        return self.sweep.table(t)

    def attitude(self, t) -> np.ndarray:
        return self.sweep.attitude(t)

    def _plane(self, name: str, R) -> np.ndarray:
        """The two spots of wall ``name`` on its plane, ``(..., 2, 2)`` mm, for attitudes R."""
        from core.system_a.sim import spots_on_walls
        w = self.walls[name]
        P = spots_on_walls(R, self.body, self.config.wall_distance / 2)
        k = [i - 1 for i in self.spot_ids[name]]
        return ((P[..., k, :] - w.t_pw) @ w.R_pw)[..., :2]   # world → plane: R_pwᵀ (x − t)

    def spots_uv(self, name: str, t) -> np.ndarray:
        return self.walls[name].camera.project(self._plane(name, self.attitude(t)))

    def spots(self, name: str, t, beam_sigma_mm=(10.0, 6.5)):
        """The two spots of wall ``name`` at host time(s) ``t`` (scalar or array of shape
        ``T``) as the renderer draws them (:func:`core.system_a.render.beam_spots`):
        ``uv`` (T…, 2, 2) px, image covariance ``cov`` (T…, 2, 2, 2) px² (the elliptical
        beam cross-section projected obliquely onto the wall and through the true
        camera), and the relative peak (T…, 2) — the beam's power is fixed, so the peak
        scales with 1 / the spot's area, 1 at the start attitude.  One call for many
        instants costs about what one instant does (a twin computes its next frames'
        spots at once)."""
        area0 = self._area0.get(name) if hasattr(self, "_area0") else None
        if area0 is None:
            self._area0 = getattr(self, "_area0", {})
            _, c0 = self._spots(name, self.sweep.t0, beam_sigma_mm)
            area0 = self._area0[name] = np.sqrt(np.linalg.det(c0))
        uv, cov = self._spots(name, t, beam_sigma_mm)
        return uv, cov, area0 / np.sqrt(np.linalg.det(cov))

    def _spots(self, name: str, t, beam_sigma_mm):
        from core.system_a.render import spot_covariance
        w = self.walls[name]
        R = self.attitude(np.asarray(t, float))                         # (T…, 3, 3)
        xy = self._plane(name, R)                                       # (T…, 2 spots, 2)
        lead = xy.shape[:-2]
        n = int(np.prod(lead, dtype=int))
        Cwm = np.broadcast_to(np.swapaxes(R, -1, -2).reshape(n, 1, 3, 3), (n, 2, 3, 3))
        body = np.broadcast_to(np.asarray(self.body, float), (n, 2, 3))
        xyf = xy.reshape(2 * n, 2)
        cov = spot_covariance(w.camera, w.R_pw, xyf, Cwm.reshape(2 * n, 3, 3),
                              body.reshape(2 * n, 3), beam_sigma_mm)
        return (w.camera.project(xyf).reshape(lead + (2, 2)),
                cov.reshape(lead + (2, 2, 2)))

    def feature_uv(self, name: str) -> np.ndarray:
        """The nine feature marks' true pixels on that wall's camera."""
        w = self.walls[name]
        return w.camera.project(w.feature_xy_true)
