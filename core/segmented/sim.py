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

    Frames: ``rig``, ``rig_true`` and ``line_truth`` are in the *survey* frame;
    ``survey_to_camera`` ``(R, t)`` is the true transform ``x_cam = R x_survey + t``
    (identity unless simulated with ``survey_frame``).  ``near_frame`` (N,) the camera's
    frame numbers (gaps: dropped frames); ``recorded``: the rings were really switched
    (dark frames in the data, :func:`simulate_segmented`); ``rig_cov`` (20, 20) the
    covariance of ``rig``'s extrinsics from its calibration
    (:func:`core.far.linecal.extrinsics_covariance`).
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
    survey_to_camera: tuple = (np.eye(3), np.zeros(3))
    near_frame: np.ndarray | None = None
    recorded: bool = False
    rig_cov: np.ndarray | None = None

    @property
    def pose(self) -> Pose:
        """The true pose ``(t_mm, euler)`` as a :class:`core.geometry.attitude.Pose`."""
        return Pose(self.t_mm, Attitude(self.euler))


def calibrated_line_rig(rng, line_sigma_px: float, cfg: FarConfig | None = None,
                        with_cov: bool = False):
    """The far segment's rig (:func:`core.far.sim.make_rig`) and its calibration from
    ``cfg.n_calibration`` surveyed points seen with ``line_sigma_px`` peak noise (and,
    ``with_cov``, the calibration's extrinsics covariance)."""
    cfg = FarConfig() if cfg is None else cfg
    rig = make_rig(rng, cfg)
    P = sample_points(rng, rig, cfg.n_calibration, cfg)
    S = survey(rng, P, cfg)
    U = rig.project(P) + rng.normal(0.0, line_sigma_px, (len(P), len(rig)))
    ids = np.array([f"C{i + 1:03d}" for i in range(len(P))])
    cal = calibrate_rig(tuple(c.intrinsics for c in rig.cameras), ids, S, U,
                        survey_sigma=cfg.survey_sigma)
    return (rig, cal.rig, cal.cov) if with_cov else (rig, cal.rig)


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
                       survey_frame: bool = False, recorded: bool = False,
                       inner_range_mm: float = 8000.0, drop_fraction: float = 0.005,
                       ) -> SegmentedSimulation:
    """Simulate the approach (see the module docstring); plain arrays out.

    ``survey_frame``: the far segment is surveyed in a frame rotated and shifted from
    the camera's (:data:`SURVEY_FRAME`) — rig and LED truth are given in it.
    ``recorded``: what hardware records — the rings really switched by the tracker's
    commands (found by running the chain on the always-lit data), so frames of a dark
    ring hold no LED; the inner ring unseen beyond ``inner_range_mm``;
    ``drop_fraction`` of the line-camera and of the area-camera frames dropped (absent
    from the data), as many line-camera peaks missed.  The always-lit part draws the
    same random numbers as without these options."""
    rng = np.random.default_rng(seed)
    cam = near_camera()
    inner = ring_target(INNER_RING_MM, INNER_NAMES)
    outer = outer_target()
    rig, rig_cal, rig_cov = calibrated_line_rig(rng, line_sigma_px, with_cov=True)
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
    sim = SegmentedSimulation(cam, inner, outer, rig_cal, rig, time, R, c, e, uv,
                              float(centroid_sigma_px), lt, counter, led, U, P,
                              float(line_sigma_px), tilt_time, tilt, off,
                              near_frame=np.arange(len(time)), rig_cov=rig_cov)
    if recorded:
        sim = _record_switched(sim, np.random.default_rng([seed, 11]), inner_range_mm,
                               drop_fraction)
    if survey_frame:
        sim = in_survey_frame(sim, *SURVEY_FRAME)
    return sim


#: the survey frame of ``simulate segmented --survey-frame``: ``x_cam = R x_survey + t``
#: (a total-station frame turned and shifted against the area camera's)
SURVEY_FRAME = (euler_to_matrix(np.radians([-95.0, 35.0, 8.0])),
                np.array([-4200.0, 1800.0, 9500.0]))


def in_survey_frame(sim: SegmentedSimulation, R, t) -> SegmentedSimulation:
    """The simulation with the far segment (rigs, LED truth) expressed in a survey frame
    with ``x_cam = R x_survey + t``; the line-camera pixels are unchanged (the same
    physical rig), so tracking with the true transform reproduces the camera-frame run."""
    from dataclasses import replace

    from core.segmented.frames import rig_covariance_in_frame, rig_in_frame
    R = np.asarray(R, float)
    t = np.asarray(t, float)
    cov = None if sim.rig_cov is None else rig_covariance_in_frame(sim.rig_cov, sim.rig, R, t)
    return replace(sim, rig=rig_in_frame(sim.rig, R, t), rig_true=rig_in_frame(sim.rig_true, R, t),
                   line_truth=(sim.line_truth - t) @ R, survey_to_camera=(R, t), rig_cov=cov)


def _record_switched(sim: SegmentedSimulation, rng, inner_range_mm, drop_fraction):
    """The always-lit simulation as hardware records it (see :func:`simulate_segmented`)."""
    from dataclasses import replace

    from core.segmented.chain import ChainInput, track

    run = track(ChainInput(sim.camera, sim.inner, sim.time, sim.near_uv, sim.centroid_sigma_px,
                           rig=sim.rig, line=line_frames(sim), outer=sim.outer,
                           line_sigma_px=sim.line_sigma_px))
    ts = run.track.time

    def lit_at(times, state):
        i = np.searchsorted(ts, times, side="right") - 1
        return np.where(i >= 0, state[np.maximum(i, 0)], state[0])

    outer_on = lit_at(sim.line_time, run.track.outer_lit)
    inner_on = lit_at(sim.time, run.track.inner_lit)
    U = np.where(outer_on[:, None], sim.line_u, np.nan)
    U[rng.random(U.shape) < drop_fraction] = np.nan          # missed peaks
    truth = np.where(outer_on[:, None], sim.line_truth, np.nan)
    led = np.where(outer_on, sim.line_led, -1)
    far_range = np.linalg.norm(sim.t_mm, axis=1) > inner_range_mm
    uv = np.where((inner_on & ~far_range)[:, None, None], sim.near_uv, np.nan)
    keep_l = rng.random(len(sim.line_time)) >= drop_fraction
    keep_n = rng.random(len(sim.time)) >= drop_fraction
    return replace(sim, line_time=sim.line_time[keep_l], line_counter=sim.line_counter[keep_l],
                   line_led=led[keep_l], line_u=U[keep_l], line_truth=truth[keep_l],
                   time=sim.time[keep_n], R=sim.R[keep_n], t_mm=sim.t_mm[keep_n],
                   euler=sim.euler[keep_n], near_uv=uv[keep_n],
                   near_frame=sim.near_frame[keep_n], recorded=True)


def line_frames(sim: SegmentedSimulation):
    """The simulation's line-camera frames as the chain takes them
    (:class:`core.segmented.chain.LineFrames`), the LED of each frame told from its
    counter and the strobe pattern."""
    from core.segmented.chain import LineFrames

    return LineFrames.from_counter(sim.line_counter, sim.line_time, sim.line_u, STROBE_PATTERN)


def chain_input(sim: SegmentedSimulation, sigma_px: float | None = None,
                survey_to_camera=None):
    """The simulation as the chain's input (:class:`core.segmented.chain.ChainInput`);
    ``survey_to_camera`` a :class:`core.segmented.frames.SurveyToCamera` (default: the
    simulation's true transform)."""
    from core.segmented.chain import ChainInput
    from core.segmented.frames import SurveyToCamera

    if survey_to_camera is None:
        survey_to_camera = SurveyToCamera(*sim.survey_to_camera)
    return ChainInput(sim.camera, sim.inner, sim.time, sim.near_uv,
                      sim.centroid_sigma_px if sigma_px is None else sigma_px,
                      near_frame=sim.near_frame, rig=sim.rig, line=line_frames(sim),
                      outer=sim.outer, line_sigma_px=sim.line_sigma_px,
                      survey_to_camera=survey_to_camera, pattern=STROBE_PATTERN,
                      rig_cov=sim.rig_cov)


def streams_from_simulation(sim: SegmentedSimulation, sigma_px: float | None = None):
    """Both segments' measurements on the area camera's clock (:class:`SegmentStreams`,
    both rings taken as always lit): far = ``locate`` + strobe alignment + absolute
    orientation; near = planar P4P (the chain's steps, :mod:`core.segmented.chain`)."""
    from core.segmented.chain import segment_streams

    return segment_streams(chain_input(sim, sigma_px))


def accuracy(res, sim: SegmentedSimulation) -> dict:
    """Figures of a chain result (:class:`core.segmented.chain.ChainResult`) against the
    simulation's truth interpolated to each row's time: ``far_max``/``far_mean`` relative
    position error δ (%, eq. 25) over the far rows measured, ``near_rel`` (%) and ``att``
    (3,) max attitude error (°) over the near segment's own epochs, ``rows``, ``ok`` (the
    share of rows with quality ok), ``far_rows``, ``near_rows``."""
    from core.stats import relative_error, wrap_angle

    tb = res.table(degrees=False)
    t = tb["t"]
    ok = (tb["quality"] == "ok") & (t >= sim.time[0]) & (t <= sim.time[-1])
    P = np.stack([np.interp(t, sim.time, sim.t_mm[:, k]) for k in range(3)], -1)
    E = np.stack([np.interp(t, sim.time, sim.euler[:, k]) for k in range(3)], -1)
    pos = np.stack([tb["X"], tb["Y"], tb["Z"]], -1)
    eul = np.stack([tb["pitch"], tb["yaw"], tb["roll"]], -1)
    far = ok & (tb["segment"] == "far")
    near = ok & (tb["segment"] == "near") & (tb["epoch"] == "near")
    rel = 100 * relative_error(pos, P)
    att = np.degrees(np.abs(wrap_angle(eul - E)))
    return {"rows": len(t), "ok": float(np.mean(tb["quality"] == "ok")),
            "far_rows": int(np.sum(tb["segment"] == "far")),
            "near_rows": int(np.sum(tb["segment"] == "near")),
            "far_max": float(rel[far].max()), "far_mean": float(rel[far].mean()),
            "near_rel": float(rel[near].max()), "att": att[near].max(0)}
