"""The simulated twins driven by the core's System B simulator (``core.segmented.sim``).

:class:`CoreScene` has the interface of :class:`devices.scene.SimpleScene` (what the
fake boards, the fake inclinometer and the simulated area camera ask), but its
geometry and motion are the core's: the four line cameras of the core's far
rig simulator (with their mounting errors; ``rig`` is the calibration of that rig
by the paper's procedure, which the far pipeline uses, ``true_rig`` what the fake
boards image through), the area camera of
``core.near.sim.near_camera()`` (with its distortion), the target's outer and
inner rings, and the approach trajectory ``core.segmented.sim.approach`` (35 m →
1 m), played back and forth so that a live rig runs indefinitely.  The tilt
sensor feels the same attitude: pitch and roll plus its mounting offset.

Poses follow ``core``: ``R`` maps target → measuring frame, ``x = R P + c``.
Above ``switch_mm`` the outer ring is lit, one LED per line frame in the core's
strobe cycle ``pattern`` (LED ``pattern[counter mod len]``, −1 a dark slot); below
it the inner ring.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.geometry.camera import normalized_to_pixels
from core.geometry.rotation import euler_to_matrix
from core.near.pnp import ring_target
from core.near.sim import INNER_NAMES, INNER_RING_MM, near_camera
from core.segmented.sim import approach, outer_target

try:  # the far segment's strobe cycle (one dark slot); plain 4-LED cycle otherwise
    from core.far.sim import STROBE_PATTERN
except ImportError:  # pragma: no cover - depends on the core version
    STROBE_PATTERN = (0, 1, 2, 3)


def _line_rigs(seed: int, sigma_px: float):
    """(true rig, calibrated rig): the core's simulated far rig with its mounting errors
    and the calibration the paper's procedure gives; one perfect rig on older cores."""
    import core.segmented.sim as seg
    if hasattr(seg, "calibrated_line_rig"):
        return seg.calibrated_line_rig(np.random.default_rng(seed), sigma_px)
    rig = seg.line_rig()  # pragma: no cover - older core
    return rig, rig


@dataclass
class CoreScene:
    seed: int = 0
    t0: float = 0.0
    duration_s: float = 80.0
    start_mm: float = 35000.0
    end_mm: float = 1000.0
    switch_mm: float = 5000.0
    tilt_offset_deg: tuple[float, float] = (0.3, -0.2)
    calibration_sigma_px: float = 0.05
    pattern: tuple[int, ...] = STROBE_PATTERN
    camera: object = field(default_factory=near_camera)

    def __post_init__(self):
        self.true_rig, self.rig = _line_rigs(self.seed, self.calibration_sigma_px)
        self.outer = outer_target().points
        self.inner = ring_target(INNER_RING_MM, INNER_NAMES).points
        self.linecams = {c.name: c for c in self.true_rig.cameras}
        self.area_size = tuple(self.camera.image_size)
        self.tilt_offset = np.radians(np.asarray(self.tilt_offset_deg, float))

    def scene_time(self, t) -> np.ndarray:
        """Time along the approach: forth then back, period ``2 * duration_s``."""
        tau = np.mod(np.asarray(t, float) - self.t0, 2 * self.duration_s)
        return np.where(tau <= self.duration_s, tau, 2 * self.duration_s - tau)

    def pose(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(euler (..., 3) rad, R (..., 3, 3) target → measuring, centre (..., 3) mm)``."""
        e, c = approach(self.scene_time(t), self.duration_s, self.start_mm, self.end_mm)
        return e, euler_to_matrix(e), c

    def position(self, t) -> np.ndarray:
        return self.pose(t)[2]

    def attitude(self, t) -> np.ndarray:
        return self.pose(t)[0]

    def far_lit(self, t) -> np.ndarray:
        return self.position(t)[..., 2] >= self.switch_mm

    def outer_leds(self, t, led) -> np.ndarray:
        """(n, 3) world position of outer LED ``led[i]`` at ``t[i]``."""
        _, R, c = self.pose(np.atleast_1d(t))
        return np.einsum("fij,fj->fi", R, self.outer[np.asarray(led) % 4]) + c

    def led_of(self, counter) -> np.ndarray:
        """Outer LED lit in line frame ``counter`` (−1: the strobe cycle's dark slot)."""
        return np.asarray(self.pattern)[np.asarray(counter) % len(self.pattern)]

    def line_spots(self, camera: str, t, counter) -> tuple:
        """True spot ``u`` (px) on ``camera`` (the true, uncalibrated rig), relative
        brightness (0: dark), lit LED (−1: none — the cycle's dark slot, or the whole outer
        ring off under ``switch_mm``) per frame."""
        t = np.atleast_1d(np.asarray(t, float))
        led = self.led_of(counter)
        P = self.outer_leds(t, led)
        cam = self.linecams[camera]
        u = cam.project(P)
        z = P[:, 2]
        ring_on = z >= self.switch_mm
        bright = np.where(ring_on, np.minimum((15000.0 / z) ** 2, 1.2), 0.0)
        bright = np.where((u > -10) & (u < cam.pixels + 10) & (led >= 0), bright, 0.0)
        # under switch_mm the ring controller has the outer ring off: the boards report
        # no lit slot, and the far segment's health does not count the frame (it showed
        # "FAR segment FAULT" through every near pass)
        return u, bright, np.where(ring_on, led, -1)

    def tilt(self, t) -> np.ndarray:
        e = self.attitude(t)
        return np.stack([e[..., 0], e[..., 2]], axis=-1) + self.tilt_offset

    def image_points(self, t) -> np.ndarray:
        _, R, c = self.pose(np.asarray(t, float))
        if c[2] >= self.switch_mm:
            return np.empty((0, 2))
        xc = self.inner @ R.T + c
        if np.any(xc[:, 2] <= 0):
            return np.empty((0, 2))
        uv = normalized_to_pixels(self.camera, xc[:, :2] / xc[:, 2:3])
        W, H = self.area_size
        ok = (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)
        return uv[ok]

    def truth(self, t) -> dict:
        e, _, c = self.pose(t)
        return {"position_mm": c, "attitude_rad": e}


def make_scene(kind: str, seed: int = 0, t0: float = 0.0, **kw):
    """``"core"`` (this module), ``"beams"`` (System A, :class:`devices.scene_beams.BeamsScene`)
    or ``"simple"`` (:class:`devices.scene.SimpleScene`)."""
    if kind == "core":
        return CoreScene(seed=seed, t0=t0, **kw)
    if kind == "simple":
        from devices.scene import SimpleScene
        return SimpleScene(seed=seed, t0=t0)
    if kind == "beams":
        from devices.scene_beams import BeamsScene
        return BeamsScene(seed=seed, t0=t0, **kw)
    raise ValueError(f"scene must be 'core', 'beams' or 'simple', got {kind!r}")
