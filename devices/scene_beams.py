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

    def spots_uv(self, name: str, t) -> np.ndarray:
        from core.system_a.sim import spots_on_walls
        w = self.walls[name]
        P = spots_on_walls(self.attitude(t), self.body, self.config.wall_distance / 2)
        k = [i - 1 for i in self.spot_ids[name]]
        p = (P[..., k, :] - w.t_pw) @ w.R_pw          # world → plane: R_pwᵀ (x − t)
        return w.camera.project(p[..., :2])

    def feature_uv(self, name: str) -> np.ndarray:
        """The nine feature marks' true pixels on that wall's camera."""
        w = self.walls[name]
        return w.camera.project(w.feature_xy_true)
