"""What the simulated twins see: one target moving in front of the measuring head.

:class:`SimpleScene` is posemeter's own physically plausible stand-in for the
core rig simulators: the cooperative target of seed 001 (outer ring of four LEDs
on 440 mm, inner ring of four on 280 mm, tilt sensor at the centre) moves along a
slow trajectory 4–20 m in front of the head, with a slow sinusoidal attitude.
All twins ask the same scene, so the line boards, the area camera and the tilt
sensor see one pose at one time.

Times are absolute (``time.time()`` seconds); ``t0`` is the scene's start.
Frames: world = measuring head (x right, y down, z along the optical axes, mm).
The target attitude uses the project convention: ``R = euler_to_matrix(pitch, yaw,
roll)`` maps world → target, so a target point ``P_t`` is at ``p + Rᵀ P_t`` in
the world.  Above ``switch_mm`` the outer ring is lit, one LED per line frame
(strobe phase = frame counter mod 4); below it the inner ring is lit, all four.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.geometry.rotation import euler_to_matrix

DEG = np.pi / 180.0


def ring(diameter_mm: float, n: int = 4) -> np.ndarray:
    """(n, 3) LED positions on a ring in the target plane Z = 0 (mm)."""
    a = np.arange(n) * 2 * np.pi / n
    return np.stack([np.cos(a), np.sin(a), np.zeros(n)], axis=1) * (diameter_mm / 2)


@dataclass(frozen=True)
class LineCamModel:
    """Ideal line camera: measures ``axis`` ('x' or 'y') over depth, from ``centre``."""

    axis: str
    centre: tuple[float, float, float]
    f_px: float = 2196.0           # 50° field on 2048 px
    u0: float = 1023.5
    pixels: int = 2048

    def project(self, P: np.ndarray) -> np.ndarray:
        """Pixel ``u`` of world points ``P`` (..., 3) mm."""
        d = P - np.asarray(self.centre)
        k = 0 if self.axis == "x" else 1
        return self.u0 + self.f_px * d[..., k] / d[..., 2]


@dataclass
class SimpleScene:
    """Trajectory, attitude and the camera models the twins render from."""

    seed: int = 0
    t0: float = 0.0                 # scene time 0 (s since the Unix epoch): the rig's start
    switch_mm: float = 5000.0
    outer: np.ndarray = field(default_factory=lambda: ring(440.0))
    inner: np.ndarray = field(default_factory=lambda: ring(280.0))
    linecams: dict = field(default_factory=lambda: {
        "1L": LineCamModel("x", (-500.0, 0.0, 0.0)), "1R": LineCamModel("x", (500.0, 0.0, 0.0)),
        "2L": LineCamModel("y", (-420.0, 0.0, 0.0)), "2R": LineCamModel("y", (580.0, 0.0, 0.0))})
    area_K: np.ndarray = field(default_factory=lambda: np.array(
        [[1100.0, 0, 639.5], [0, 1100.0, 359.5], [0, 0, 1]]))
    area_size: tuple[int, int] = (1280, 720)

    def position(self, t: np.ndarray) -> np.ndarray:
        """Target centre (..., 3) in mm at times ``t`` (s since the Unix epoch)."""
        t = np.asarray(t, dtype=float) - self.t0
        ph = self.seed * 0.7
        z = 12000.0 + 8000.0 * np.sin(2 * np.pi * t / 40.0 + ph)
        x = 300.0 * np.sin(2 * np.pi * t / 13.0 + ph)
        y = 150.0 * np.sin(2 * np.pi * t / 17.0 + 2 * ph)
        return np.stack([x, y, z], axis=-1)

    def attitude(self, t: np.ndarray) -> np.ndarray:
        """(pitch, yaw, roll) in radians (..., 3) at times ``t`` (s since the Unix epoch)."""
        t = np.asarray(t, dtype=float) - self.t0
        return np.stack([3 * DEG * np.sin(2 * np.pi * 0.05 * t),
                         2 * DEG * np.sin(2 * np.pi * 0.03 * t + 0.5),
                         4 * DEG * np.sin(2 * np.pi * 0.04 * t + 1.0)], axis=-1)

    def leds_world(self, t: np.ndarray, which: str) -> np.ndarray:
        """(..., 4, 3) world positions of the ``outer`` or ``inner`` LEDs."""
        R = euler_to_matrix(self.attitude(t))                 # world -> target
        pts = self.outer if which == "outer" else self.inner
        return self.position(t)[..., None, :] + np.einsum("...ji,kj->...ki", R, pts)

    def far_lit(self, t: np.ndarray) -> np.ndarray:
        return self.position(t)[..., 2] >= self.switch_mm

    def line_spots(self, camera: str, t: np.ndarray, counter: np.ndarray) -> tuple:
        """Per frame: true spot position u (px), relative brightness (0 when dark), LED
        index (-1 while the outer ring is dark: the strobe slot the board reports)."""
        t = np.asarray(t, dtype=float)
        led = np.asarray(counter) % 4
        P = self.leds_world(t, "outer")[np.arange(t.size), led]
        cam = self.linecams[camera]
        u = cam.project(P)
        z = P[:, 2]
        lit = self.far_lit(t)
        bright = np.where(lit, (8000.0 / z) ** 2, 0.0)
        bright = np.where((u > -10) & (u < cam.pixels + 10), bright, 0.0)
        return u, bright, np.where(lit, led, -1)      # -1: ring dark, no slot lit

    def tilt(self, t: np.ndarray) -> np.ndarray:
        """What a dual-axis inclinometer on the target reads: (x, y) = (pitch, roll) rad."""
        a = self.attitude(t)
        return np.stack([a[..., 0], a[..., 2]], axis=-1)

    def image_points(self, t: float) -> np.ndarray:
        """(k, 2) pixel positions of the lit inner LEDs seen by the area camera (maybe 0)."""
        if self.far_lit(t):
            return np.empty((0, 2))
        P = self.leds_world(np.asarray(t), "inner")
        uvw = P @ self.area_K.T
        uv = uvw[:, :2] / uvw[:, 2:3]
        W, H = self.area_size
        ok = (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)
        return uv[ok]

    def truth(self, t: np.ndarray) -> dict:
        return {"position_mm": self.position(t), "attitude_rad": self.attitude(t)}


class LineRenderer:
    """Renders raw 12-bit line signals: background + noise + one Gaussian LED spot.

    Noise comes from a bank of pre-drawn rows (cycled by frame counter) so that a
    simulated board at 10 kHz costs a copy, not a random draw, per line: the bank is kept
    already clipped and converted to ``uint16`` with each row's maximum, so a line is one
    row copy and only the spot's 25-pixel window is computed (in ``float32`` from the
    noise row, as adding the spot to the whole float row and converting it would give —
    :meth:`render_full`, the reference, gives the same bytes).
    """

    def __init__(self, pixels: int = 2048, seed: int = 0, background: float = 150.0,
                 noise: float = 12.0, sigma_px: float = 2.5, bank: int = 256):
        rng = np.random.default_rng(seed)
        self.pixels = pixels
        self.sigma = sigma_px
        self.bank = (rng.normal(background, noise, (bank, pixels))).astype(np.float32)
        self.bank_u16 = np.clip(self.bank, 0, 4095).astype(np.uint16)
        self.bank_max = self.bank.max(axis=1)
        self.rng = rng
        self._win = np.arange(-12, 13)

    def _spot(self, u: np.ndarray, amp: np.ndarray):
        """Rows (lit frames), columns and float32 values of the spots' windows."""
        lit = np.flatnonzero(amp > 0)
        cols = np.floor(u[lit]).astype(int)[:, None] + self._win
        vals = amp[lit, None] * np.exp(-0.5 * ((cols - u[lit, None]) / self.sigma) ** 2)
        ok = (cols >= 0) & (cols < self.pixels)
        rows = np.broadcast_to(lit[:, None], cols.shape)
        return lit, rows, cols, vals.astype(np.float32), ok

    def render(self, u: np.ndarray, amp: np.ndarray, counter: np.ndarray) -> tuple:
        """(n, pixels) uint16 lines and (n,) saturated flags."""
        b = np.asarray(counter) % len(self.bank)
        lines = self.bank_u16[b]                                    # fancy index: a copy
        sat = self.bank_max[b] >= 4095
        if np.any(amp > 0):
            lit, rows, cols, vals, ok = self._spot(u, amp)
            # the window in float32 from the noise row, as in the whole row (columns
            # outside the line: -inf, left out)
            win = np.where(ok, self.bank[b[rows], np.clip(cols, 0, self.pixels - 1)] + vals,
                           np.float32(-np.inf))
            lines[rows[ok], cols[ok]] = np.clip(win[ok], 0, 4095).astype(np.uint16)
            sat[lit] |= win.max(axis=1) >= 4095
        return lines, sat

    def render_full(self, u: np.ndarray, amp: np.ndarray, counter: np.ndarray) -> tuple:
        """:meth:`render` the direct way (whole float rows): the reference of the tests."""
        lines = self.bank[np.asarray(counter) % len(self.bank)]     # fancy index: a copy
        if np.any(amp > 0):
            lit, rows, cols, vals, ok = self._spot(u, amp)
            np.add.at(lines, (rows[ok], cols[ok]), vals[ok])
        sat = lines.max(axis=1) >= 4095
        return np.clip(lines, 0, 4095).astype(np.uint16), sat

    def peaks(self, u: np.ndarray, amp: np.ndarray, threshold: float) -> tuple:
        """What the board's peak detector reports per frame: ``(n, 3)`` position px,
        amplitude counts, width (FWHM) px, and ``(n,)`` whether the frame has a peak."""
        noisy = u + self.rng.normal(0.0, 0.03, u.shape)
        has = (amp > threshold) & (noisy >= 0) & (noisy <= self.pixels - 1)
        pk = np.column_stack([np.clip(noisy, 0, self.pixels - 1), np.minimum(amp, 4095.0),
                              np.full(u.shape, 2.3548 * self.sigma)])
        return pk, has
