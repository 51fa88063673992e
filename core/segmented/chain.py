"""The segmented chain of seed 001 as one library function: line peaks + LED centroids →
far and near segments on one clock → tracker.

Every caller — ``posemeter track`` on a directory, the simulated session, the session
pipeline and its replay, the benchmarks — runs the chain through :func:`track`, so a fix
is made once.  Steps:

1. **Far segment** (seed 001 §3): the lit outer LED of each line-camera frame (its
   strobe slot; from the frame counter by :func:`core.far.strobe.identify`, or as
   recorded), its position by :func:`core.far.linecam.locate` (survey frame), its
   variance by linearisation (:func:`core.segmented.tracker.far_point_covariance`); the
   LEDs' own series are aligned onto the tracker's clock and the ring pose is their
   absolute orientation (:func:`core.segmented.tracker.far_streams`), mapped into the
   area camera's frame by ``survey_to_camera`` (``x_cam = R x_survey + t``).
2. **Near segment** (§4): planar P4P of the inner ring on every area-camera frame
   (:func:`core.near.pnp.solve_planar_pose`, tracking continuity), its covariance.
3. **Tracker** (§2): hysteresis hand-over and filter (:func:`core.segmented.tracker.track`).

Units: mm, px, s, rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.far.linecam import LineRig, locate
from core.far.strobe import DEFAULT_PATTERN, identify
from core.geometry.camera import PinholeCamera
from core.near.pnp import PlanarTarget, PoseResult, solve_planar_pose
from core.segmented import tracker as _tracker
from core.segmented.tracker import (
    SegmentStreams,
    Track,
    TrackerConfig,
    far_point_covariance,
    far_streams,
)


@dataclass(frozen=True)
class LineFrames:
    """Line-camera frames (M): ``time`` (M,) s; ``u`` (M, C) px sub-pixel peak per camera
    in the rig's camera order (NaN: not seen); ``led`` (M,) strobe slot of the lit outer
    LED (index into the outer target's ``strobe`` order; −1: dark or unknown)."""

    time: np.ndarray
    u: np.ndarray
    led: np.ndarray

    @classmethod
    def from_counter(cls, counter, time, u, pattern=DEFAULT_PATTERN) -> "LineFrames":
        """Frames whose LED is told from the frame counter and the strobe pattern
        (:func:`core.far.strobe.identify`; a frame is lit when any camera saw a peak)."""
        u = np.asarray(u, float)
        lit = np.any(np.isfinite(u), axis=1)
        return cls(np.asarray(time, float), u, identify(counter, lit, pattern).led)


def near_variance(res: PoseResult) -> np.ndarray:
    """(F, 6) variances of the near pose in the tracker's order ``X, Y, Z`` (mm²),
    ``pitch, yaw, roll`` (rad²) from the P4P covariance (ordered angles first)."""
    v = np.diagonal(res.cov, axis1=1, axis2=2)
    return np.concatenate([v[:, 3:], v[:, :3]], 1)


def far_led_series(rig: LineRig, line: LineFrames, sigma_px: float, n_leds: int = 4):
    """Per outer LED ``(time, position, variance)`` (survey frame, mm, mm² per axis) from
    the lit line-camera frames of ``line``."""
    use = np.asarray(line.led) >= 0
    loc = locate(rig, np.asarray(line.u, float)[use])
    var = np.diagonal(far_point_covariance(rig, loc.points, sigma_px), axis1=1, axis2=2)
    t, li = np.asarray(line.time, float)[use], np.asarray(line.led)[use]
    return [(t[li == k], loc.points[li == k], var[li == k]) for k in range(n_leds)]


def segment_streams(time, camera: PinholeCamera, inner: PlanarTarget, near_uv, *,
                    sigma_px: float, rig: LineRig | None = None, line: LineFrames | None = None,
                    outer: PlanarTarget | None = None, line_sigma_px: float = 0.1,
                    survey_to_camera=None) -> tuple[SegmentStreams, PoseResult]:
    """Both segments' measurements on the tracker's clock ``time`` (N,) s, and the near
    segment's per-frame P4P result.  ``near_uv`` (N, n, 2) px inner-LED centroids in
    ``inner.names`` order (NaN: not seen).  Without ``rig``/``line``/``outer`` the far
    segment is absent (a near-only session).  ``survey_to_camera``: ``(R, t)`` mapping
    the line rig's survey frame into the area camera's (None: the same frame)."""
    time = np.asarray(time, float)
    N = len(time)
    if rig is not None and line is not None and outer is not None:
        series = far_led_series(rig, line, line_sigma_px, n_leds=len(outer.names))
        ft, fe, fv = far_streams(time, [s[0] for s in series], [s[1] for s in series],
                                 [s[2] for s in series], outer.points,
                                 world_to_camera=survey_to_camera)
    else:
        ft = fe = np.full((N, 3), np.nan)
        fv = np.full((N, 6), np.nan)
    res = solve_planar_pose(camera, inner, near_uv, sigma_px=max(float(sigma_px), 1e-3),
                            track=True)
    return SegmentStreams(time, ft, fe, fv, res.t, res.euler, near_variance(res)), res


def track(time, camera: PinholeCamera, inner: PlanarTarget, near_uv, *, sigma_px: float,
          rig: LineRig | None = None, line: LineFrames | None = None,
          outer: PlanarTarget | None = None, line_sigma_px: float = 0.1,
          survey_to_camera=None, config: TrackerConfig | None = None,
          recorded: bool = False) -> Track:
    """The whole segmented chain (module docstring) → :class:`core.segmented.tracker.Track`.

    ``recorded``: the data were recorded with the rings really switched (the tracker's
    ring commands are logged, not applied); otherwise both rings are taken as always lit
    in the data (a simulation) and the tracker switches them.  A near-only input (no far
    segment) starts and stays on the near segment."""
    streams, _ = segment_streams(time, camera, inner, near_uv, sigma_px=sigma_px, rig=rig,
                                 line=line, outer=outer, line_sigma_px=line_sigma_px,
                                 survey_to_camera=survey_to_camera)
    has_far = rig is not None and line is not None and outer is not None
    return _tracker.track(streams, config or TrackerConfig(), simulate_rings=not recorded and has_far,
                          start_outer=has_far)
