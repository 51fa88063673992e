"""What the System A twins see: the turntable's attitude sweep in real time.

:class:`Sweep` is the motion of ``core.system_a.sim`` (seed 000 §4.2) as a function
of host time: the table → body angles ``A sin(2π f (t − t0) + φ)`` per axis
(pitch, yaw, roll; ±10° at 0.10, 0.13, 0.17 Hz by default) and the true attitude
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
    def __init__(self, config: BeamsRigConfig | None = None, t0: float | None = None):
        self.config = config or BeamsRigConfig()
        self.t0 = time.time() if t0 is None else t0
        c = self.config
        self.amp = np.deg2rad(np.asarray(c.amplitude_deg, float))
        self.freq = np.asarray(c.frequency_hz, float)
        self.phase = np.asarray(c.phase_rad, float)
        self.Q = rotvec_to_matrix(np.deg2rad(np.asarray(c.misalignment_arcmin) / 60.0))

    def table(self, t) -> np.ndarray:
        """True table → body angles (pitch, yaw, roll) at host time(s) ``t``: ``(..., 3)`` rad."""
        t = np.asarray(t, float)[..., None] - self.t0
        return self.amp * np.sin(2 * np.pi * self.freq * t + self.phase)

    def attitude(self, t) -> np.ndarray:
        """True attitude world → body at ``t``: ``(..., 3, 3)``."""
        return euler_to_matrix(self.table(t)) @ self.Q
