"""Simulated full approach of System B: 35 m → 1 m through the hand-over at 5 m.

The rig (one measuring frame, the area camera's: ``x`` right, ``y`` down, ``z`` along
the optical axes, mm): the area camera of :mod:`core.near.sim` at the origin, the
middle of the far segment's baseline, and the far segment's four line cameras as
:func:`core.far.sim.make_rig` builds them (baseline 1.2 m, ``1L``/``2L`` horizontal
angle, ``1R``/``2R`` vertical angle, mounting errors, their own intrinsics).  The far
segment is calibrated as the paper does it (:func:`core.far.linecal.calibrate_rig` on 109
surveyed points, total station ``2 mm + 2 ppm``), and the approach is located with the
*calibrated* rig, so its errors include the calibration's.

The target: outer ring 4 LEDs ``O1..O4`` on 440 mm (at 45°, 135°, … so they sit
between the inner LEDs), inner ring ``I1..I4`` on 280 mm, tilt sensor at the centre.

Both segments are simulated as if both rings were always lit (the tracker's ring
commands are applied afterwards, see :func:`core.segmented.tracker.track`): the line cameras at
``line_rate_hz`` with one outer LED lit per frame in the far segment's strobe pattern
(``core.far.sim.STROBE_PATTERN``, a dark slot per cycle; the LEDs are told apart by
``core.far.strobe.identify`` from the frame counter), Gaussian peak noise
``line_sigma_px`` (raw line signals are not rendered: 10⁵ frames × 4 × 2048 px would
dominate the run); the area camera at ``rate_hz`` with centroid noise
``centroid_sigma_px``.  LEDs outside a sensor give NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.far.linecal import calibrate_rig
from core.far.linecam import LineRig
from core.far.sim import STROBE_PATTERN, FarConfig, make_rig, sample_points, survey
from core.geometry.attitude import Attitude, Pose
from core.geometry.camera import PinholeCamera
from core.geometry.rotation import euler_to_matrix
from core.near.pnp import PlanarTarget, ring_target
from core.near.sim import INNER_NAMES, INNER_RING_MM, near_camera

OUTER_RING_MM = 440.0
OUTER_NAMES = ("O1", "O2", "O3", "O4")


@dataclass(frozen=True)
class SegmentedSimulation:
    """One simulated approach.

    Tracker clock (area-camera frames, N): ``time`` (N,) s; truth ``R`` (N, 3, 3)
    target → measuring frame, ``t_mm`` (N, 3) mm (ring centre), ``euler`` (N, 3) rad;
    ``near_uv`` (N, 4, 2) px noisy inner-LED centroids (NaN outside the image).
    Line-camera frames (M): ``line_time`` (M,) s, ``line_counter`` (M,) frame counter,
    ``line_led`` (M,) index of the lit outer LED (−1: the dark slot), ``line_u``
    (M, 4) px noisy peaks per camera (NaN: not seen), ``line_truth`` (M, 3) mm the lit
    LED's true position.  ``rig`` is the line-camera rig as the far segment's
    calibration found it (what measuring uses), ``rig_true`` the simulated physical
    rig the LEDs were imaged through.
    ``tilt_time`` (T,), ``tilt`` (T, 2) rad [pitch, roll] with ``tilt_offset`` (2,).
    """

    camera: PinholeCamera
    inner: PlanarTarget
    outer: PlanarTarget
    rig: LineRig
    rig_true: LineRig
    time: np.ndarray
    R: np.ndarray
    t_mm: np.ndarray
    euler: np.ndarray
    near_uv: np.ndarray
    centroid_sigma_px: float
    line_time: np.ndarray
    line_counter: np.ndarray
    line_led: np.ndarray
    line_u: np.ndarray
    line_truth: np.ndarray
    line_sigma_px: float
    tilt_time: np.ndarray
    tilt: np.ndarray
    tilt_offset: np.ndarray

    @property
    def pose(self) -> Pose:
        """The true pose ``(t_mm, euler)`` as a :class:`core.geometry.attitude.Pose`."""
        return Pose(self.t_mm, Attitude(self.euler))


def calibrated_line_rig(rng, line_sigma_px: float, cfg: FarConfig | None = None):
    """The far segment's rig (:func:`core.far.sim.make_rig`) and its calibration from
    ``cfg.n_calibration`` surveyed points seen with ``line_sigma_px`` peak noise."""
    cfg = FarConfig() if cfg is None else cfg
    rig = make_rig(rng, cfg)
    P = sample_points(rng, rig, cfg.n_calibration, cfg)
    S = survey(rng, P, cfg)
    U = rig.project(P) + rng.normal(0.0, line_sigma_px, (len(P), len(rig)))
    ids = np.array([f"C{i + 1:03d}" for i in range(len(P))])
    cal = calibrate_rig(tuple(c.intrinsics for c in rig.cameras), ids, S, U)
    return rig, cal.rig


def outer_target() -> PlanarTarget:
    a = np.radians(45.0 + 90.0 * np.arange(4))
    r = OUTER_RING_MM / 2
    return PlanarTarget(OUTER_NAMES, np.stack([r * np.cos(a), r * np.sin(a), 0 * a], -1))


def approach(time, duration_s: float, start_mm: float = 35000.0, end_mm: float = 1000.0):
    """True pose along the approach: range falls smoothly (cosine velocity profile)
    from ``start_mm`` to ``end_mm``; the centre sways sideways within the fields;
    attitude within ±10° (pitch, roll) and ±6° (yaw).  Returns ``(euler, centre)``."""
    tt = np.asarray(time, float)
    s = 0.5 * (1.0 - np.cos(np.pi * np.clip(tt / duration_s, 0.0, 1.0)))
    z = start_mm + (end_mm - start_mm) * s
    x = 0.04 * z * np.sin(2 * np.pi * 0.013 * tt) + 20.0
    y = 0.03 * z * np.cos(2 * np.pi * 0.011 * tt) - 15.0
    e = np.stack([np.radians(10.0) * np.sin(2 * np.pi * 0.031 * tt + 0.3),
                  np.radians(6.0) * np.sin(2 * np.pi * 0.023 * tt + 1.0),
                  np.radians(10.0) * np.sin(2 * np.pi * 0.017 * tt + 0.5)], -1)
    return e, np.stack([x, y, z], -1)


def _project_or_nan(camera: PinholeCamera, R, t, P):
    from core.geometry.camera import normalized_to_pixels
    xc = np.einsum("fij,nj->fni", R, P) + t[:, None, :]
    z = xc[..., 2]
    with np.errstate(all="ignore"):
        uv = normalized_to_pixels(camera, xc[..., :2] / np.where(z > 0, z, np.nan)[..., None])
    W, H = camera.image_size
    inside = (z > 0) & (uv[..., 0] >= 0) & (uv[..., 0] <= W - 1) & (uv[..., 1] >= 0) \
        & (uv[..., 1] <= H - 1)
    return np.where(inside[..., None], uv, np.nan)


def simulate_segmented(seed: int = 0, duration_s: float = 80.0, rate_hz: float = 20.0,
                       line_rate_hz: float = 400.0, line_sigma_px: float = 0.1,
                       centroid_sigma_px: float = 0.03, start_mm: float = 35000.0,
                       end_mm: float = 1000.0, tilt_rate_hz: float = 50.0,
                       tilt_sigma_deg: float = 0.005, tilt_offset_deg=(0.3, -0.2),
                       ) -> SegmentedSimulation:
    """Simulate the approach (see the module docstring); plain arrays out."""
    rng = np.random.default_rng(seed)
    cam = near_camera()
    inner = ring_target(INNER_RING_MM, INNER_NAMES)
    outer = outer_target()
    rig, rig_cal = calibrated_line_rig(rng, line_sigma_px)
    time = np.arange(0.0, duration_s + 1e-9, 1.0 / rate_hz)
    e, c = approach(time, duration_s, start_mm, end_mm)
    R = euler_to_matrix(e)
    uv = _project_or_nan(cam, R, c, inner.points)
    uv = uv + rng.normal(0.0, centroid_sigma_px, uv.shape)
    # line cameras: frame j lights outer LED STROBE_PATTERN[j mod 5] (−1: all dark);
    # they start two cycles early so every LED brackets the first sample
    period = len(STROBE_PATTERN)
    counter = np.arange(int((duration_s + 2 * period / line_rate_hz) * line_rate_hz) + 1)
    lt = (counter - 2 * period) / line_rate_hz
    led = np.asarray(STROBE_PATTERN)[counter % period]
    el, cl = approach(lt, duration_s, start_mm, end_mm)
    Rl = euler_to_matrix(el)
    P = np.einsum("fij,fj->fi", Rl, outer.points[np.maximum(led, 0)]) + cl
    P[led < 0] = np.nan
    U = np.full((len(lt), len(rig)), np.nan)
    lit = led >= 0
    U[lit] = rig.project(P[lit]) + rng.normal(0.0, line_sigma_px, (int(lit.sum()), len(rig)))
    pixels = np.array([cam_.pixels for cam_ in rig.cameras])
    U[(U < 0) | (U > pixels - 1)] = np.nan
    tilt_time = np.arange(0.007, duration_s, 1.0 / tilt_rate_hz)
    et, _ = approach(tilt_time, duration_s, start_mm, end_mm)
    off = np.radians(np.asarray(tilt_offset_deg, float))
    tilt = et[:, [0, 2]] + off + rng.normal(0.0, np.radians(tilt_sigma_deg), (len(tilt_time), 2))
    return SegmentedSimulation(cam, inner, outer, rig_cal, rig, time, R, c, e, uv,
                               float(centroid_sigma_px), lt, counter, led, U, P,
                               float(line_sigma_px), tilt_time, tilt, off)


def line_frames(sim: SegmentedSimulation):
    """The simulation's line-camera frames as the chain takes them
    (:class:`core.segmented.chain.LineFrames`), the LED of each frame told from its
    counter and the strobe pattern."""
    from core.segmented.chain import LineFrames

    return LineFrames.from_counter(sim.line_counter, sim.line_time, sim.line_u, STROBE_PATTERN)


def streams_from_simulation(sim: SegmentedSimulation, sigma_px: float | None = None):
    """Both segments' measurements on the tracker's clock (:class:`SegmentStreams`):
    far = ``locate`` + strobe alignment + absolute orientation; near = planar P4P
    (:func:`core.segmented.chain.segment_streams`)."""
    from core.segmented.chain import segment_streams

    sig = sim.centroid_sigma_px if sigma_px is None else sigma_px
    streams, _ = segment_streams(sim.time, sim.camera, sim.inner, sim.near_uv, sigma_px=sig,
                                 rig=sim.rig, line=line_frames(sim), outer=sim.outer,
                                 line_sigma_px=sim.line_sigma_px)
    return streams
