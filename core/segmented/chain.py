"""The segmented chain of seed 001 as one library function: line peaks + LED centroids →
far and near segments on one clock → tracker → one row per epoch.

Every caller — ``posemeter track`` on a directory, the simulated session, the session
pipeline and its replay, ``calibrate frames``, the benchmarks — runs the chain through
:func:`track`, so a fix is made once.  Steps:

1. **Far segment** (seed 001 §3): the lit outer LED of each line-camera frame (its
   strobe slot, from the frame counter by :func:`core.far.strobe.identify` or as
   recorded; slot ``k`` is the outer target's ``strobe[k]``), its position by
   :func:`core.far.linecam.locate` (survey frame), its variance by linearisation; the
   LEDs' own series are aligned onto the tracker's clock and the ring pose is their
   absolute orientation (:func:`core.segmented.tracker.far_streams`), mapped into the
   area camera's frame by ``survey_to_camera`` (``x_cam = R x_survey + t``,
   :mod:`core.segmented.frames`).
2. **Near segment** (§4): planar P4P of the inner ring on every area-camera frame
   (:func:`core.near.pnp.solve_planar_pose`, tracking continuity), its covariance.
3. **Epochs.**  The tracker's clock is the union of the far segment's epochs (one per
   strobe cycle of the line cameras, at the cycle's middle) and the near segment's (one
   per area-camera frame, dark frames included).  The output has one row per epoch of
   the active segment — far epochs while far, near epochs while near, both while both
   rings are lit — solved or not (``quality``), never silently left out.
4. **Tracker** (§2): hysteresis hand-over and filter (:func:`core.segmented.tracker.track`).
5. **Diagnosis**: per segment the solved fraction of the epochs where it should see the
   target (its ring lit); under :data:`MIN_SOLVED` a warning naming the likely cause.

Units: mm, px, s, rad.

Length (over 400 lines): the far and near measurement steps, the epoch clock and the
quality warnings are the one chain every caller shares; the estimators are elsewhere.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from core.far.linecam import LineRig, locate
from core.far.strobe import DEFAULT_PATTERN, identify
from core.geometry.absorient import align_strobe
from core.geometry.attitude import Attitude
from core.geometry.camera import PinholeCamera
from core.near import pnp
from core.near.pnp import PlanarTarget, PoseResult, solve_planar_pose
from core.segmented import tracker as _tracker
from core.segmented.frames import SurveyToCamera
from core.segmented.tracker import (
    FAR,
    NEAR,
    QUALITY_NAMES,
    SEGMENT_NAMES,
    SegmentStreams,
    Track,
    TrackerConfig,
    far_point_covariance,
    far_streams,
)

#: a segment solving fewer of its epochs than this (where its ring is lit) is a fault
MIN_SOLVED = 0.5


@dataclass(frozen=True)
class LineFrames:
    """Line-camera frames (M), every received frame lit or dark: ``time`` (M,) s; ``u``
    (M, C) px sub-pixel peak per camera in the rig's camera order (NaN: not seen);
    ``led`` (M,) strobe slot of the lit outer LED (index into the outer target's
    ``strobe`` order; −1: dark or unknown); ``counter`` (M,) the frame counter (None:
    the frames are contiguous)."""

    time: np.ndarray
    u: np.ndarray
    led: np.ndarray
    counter: np.ndarray | None = None

    @classmethod
    def from_counter(cls, counter, time, u, pattern=DEFAULT_PATTERN) -> "LineFrames":
        """Frames whose LED is told from the frame counter and the strobe pattern
        (:func:`core.far.strobe.identify`; a frame is lit when any camera saw a peak)."""
        u = np.asarray(u, float)
        lit = np.any(np.isfinite(u), axis=1)
        c = np.asarray(counter, np.int64)
        return cls(np.asarray(time, float), u, identify(c, lit, pattern).led, c)


@dataclass(frozen=True)
class ChainInput:
    """Everything the chain reads.  Near: ``camera``, ``inner`` (LEDs in their ``ids``
    order), ``near_time`` (N,) s of every area-camera frame, ``near_uv`` (N, n, 2) px
    (NaN: LED not seen; a dark frame is all NaN), ``near_frame`` (N,) frame numbers,
    ``sigma_px`` centroid noise.  Far (all None for a near-only input): ``rig`` (survey
    frame), ``line``, ``outer`` (LEDs in ``strobe`` order), ``line_sigma_px``;
    ``survey_to_camera`` (None: the survey frame is the camera's); ``pattern`` the
    strobe pattern (LED slot per frame slot, −1 dark); ``rig_cov`` the covariance of the
    rig's extrinsics from its calibration (RIG.json ``extrinsics_cov``; for
    ``calibrate frames``)."""

    camera: PinholeCamera
    inner: PlanarTarget
    near_time: np.ndarray
    near_uv: np.ndarray
    sigma_px: float = 0.03
    near_frame: np.ndarray | None = None
    rig: LineRig | None = None
    line: LineFrames | None = None
    outer: PlanarTarget | None = None
    line_sigma_px: float = 0.1
    survey_to_camera: SurveyToCamera | None = None
    pattern: tuple = DEFAULT_PATTERN
    rig_cov: np.ndarray | None = None

    @property
    def has_far(self) -> bool:
        return self.rig is not None and self.line is not None and self.outer is not None


def near_variance(res: PoseResult) -> np.ndarray:
    """(F, 6) variances of the near pose in the tracker's order ``X, Y, Z`` (mm²),
    ``pitch, yaw, roll`` (rad²) from the P4P covariance (ordered angles first)."""
    v = np.diagonal(res.cov, axis1=1, axis2=2)
    return np.concatenate([v[:, 3:], v[:, :3]], 1)


def far_led_series(rig: LineRig, line: LineFrames, sigma_px: float, n_leds: int = 4,
                   survey_to_camera: SurveyToCamera | None = None, full: bool = False):
    """Per outer LED ``(time, position, variance)`` from the lit line-camera frames of
    ``line``: positions in the survey frame, or in the camera frame when
    ``survey_to_camera`` is given; variances mm² per axis of that frame (the linearised
    3×3 covariance rotated as a whole, then its diagonal), or the (M, 3, 3) covariance
    with ``full=True``."""
    use = np.asarray(line.led) >= 0
    loc = locate(rig, np.asarray(line.u, float)[use])
    P = loc.points
    C = far_point_covariance(rig, P, sigma_px)
    if survey_to_camera is not None:
        R = survey_to_camera.R
        P = survey_to_camera.apply(P)
        C = np.einsum("ij,njk,lk->nil", R, C, R)
    var = C if full else np.diagonal(C, axis1=1, axis2=2)
    t, li = np.asarray(line.time, float)[use], np.asarray(line.led)[use]
    return [(t[li == k], P[li == k], var[li == k]) for k in range(n_leds)]


def far_epochs(line: LineFrames, pattern=DEFAULT_PATTERN) -> tuple[np.ndarray, np.ndarray]:
    """The far segment's epochs: one per strobe cycle that has at least one received
    frame.  The cycle of a labelled frame starts at ``counter − slot``; unlabelled
    (dark, unseen) frames take the phase of the nearest labelled one.  Returns
    ``(time (E,) s at the cycle's middle, first counter of each cycle (E,))``."""
    p = np.asarray(pattern)
    P = len(p)
    c = np.arange(len(line.time)) if line.counter is None else np.asarray(line.counter, np.int64)
    led = np.asarray(line.led)
    slot_of = {int(v): i for i, v in enumerate(p) if v >= 0}
    lab = np.flatnonzero(led >= 0)
    if lab.size == 0 or len(c) < 2:
        return np.zeros(0), np.zeros(0, np.int64)
    phase = (c[lab] - np.array([slot_of.get(int(v), 0) for v in led[lab]])) % P
    # nearest labelled frame's phase for every frame
    j = np.clip(np.searchsorted(lab, np.arange(len(c))), 0, lab.size - 1)
    jm = np.maximum(j - 1, 0)
    near = np.where(np.abs(lab[jm] - np.arange(len(c))) < np.abs(lab[j] - np.arange(len(c))),
                    jm, j)
    ph = phase[near]
    start = c - ((c - ph) % P)
    starts = np.unique(start)
    mid = starts + (P - 1) / 2.0
    t = np.interp(mid, c, np.asarray(line.time, float))
    return t, starts


@dataclass(frozen=True)
class ChainResult:
    """The chain's output.  ``track``: the tracker over the union clock (S samples);
    ``rows`` (R,) the samples that are output rows (epochs of the active segment);
    per sample: ``epoch`` (S,) FAR/NEAR (whose epoch it is), ``frame`` (S,) area-camera
    frame number (−1: a far epoch), ``cycle`` (S,) first line-frame counter of the strobe
    cycle (−1: a near epoch), ``far_solved``/``near_solved`` (S,) that segment measured
    the target at this sample (far: ring pose from ≥ 3 LEDs; near: P4P solved),
    ``near_status`` (S,) P4P status (:data:`core.near.pnp.STATUS`, −1: not a near
    epoch).  ``solved``: per segment ``(solved, expected)`` over its epochs with its
    ring lit; ``warnings``: lines for stderr."""

    track: Track
    rows: np.ndarray
    epoch: np.ndarray
    frame: np.ndarray
    cycle: np.ndarray
    far_solved: np.ndarray
    near_solved: np.ndarray
    near_status: np.ndarray
    near_rms_px: np.ndarray
    solved: dict
    warnings: tuple

    def table(self, degrees: bool = True) -> dict:
        """The output columns of the rows (``docs/track_files.md``): ``frame, cycle, t,
        X, Y, Z, pitch, yaw, roll, segment, epoch, handover, quality, measured,
        far_solved, near_solved, sd_X … sd_roll, outer, inner, command`` (angles in
        degrees, or rad with ``degrees=False``)."""
        tr, r = self.track, self.rows
        cmd = np.full(len(tr.time), "", dtype=object)
        for k, _, name in tr.commands:
            cmd[k] = (cmd[k] + ";" + name).lstrip(";")
        # a command issued at a sample that is not a row goes on the next row
        moved = np.full(len(r), "", dtype=object)
        pos = np.searchsorted(r, np.flatnonzero(cmd != ""))
        for k, p in zip(np.flatnonzero(cmd != ""), pos):
            if p < len(r):
                moved[p] = (moved[p] + ";" + cmd[k]).lstrip(";")
        meas = tr.measured if tr.measured is not None else tr.quality == _tracker.OK
        return {"frame": self.frame[r], "cycle": self.cycle[r], "t": tr.time[r],
                "X": tr.position[r, 0], "Y": tr.position[r, 1], "Z": tr.position[r, 2],
                **Attitude(tr.euler[r]).columns(degrees),
                "segment": np.array(SEGMENT_NAMES)[tr.segment[r]],
                "epoch": np.array(SEGMENT_NAMES)[self.epoch[r]],
                "handover": tr.handover[r].astype(int),
                "quality": np.array(QUALITY_NAMES)[tr.quality[r]],
                "measured": meas[r].astype(int),
                "far_solved": self.far_solved[r].astype(int),
                "near_solved": self.near_solved[r].astype(int),
                "sd_X": tr.sd[r, 0], "sd_Y": tr.sd[r, 1], "sd_Z": tr.sd[r, 2],
                **Attitude(tr.sd[r, 3:]).columns(degrees, prefix="sd_"),
                "outer": tr.outer_lit[r].astype(int), "inner": tr.inner_lit[r].astype(int),
                "command": moved.astype(str)}


def _near_poses(inp: ChainInput) -> PoseResult:
    return solve_planar_pose(inp.camera, inp.inner, inp.near_uv,
                             sigma_px=max(float(inp.sigma_px), 1e-3), track=True)


def _clock(inp: ChainInput):
    """Union clock: (time, epoch FAR/NEAR, near index (−1), cycle (−1))."""
    tn = np.asarray(inp.near_time, float)
    if inp.has_far:
        te, ce = far_epochs(inp.line, inp.pattern)
    else:
        te, ce = np.zeros(0), np.zeros(0, np.int64)
    time = np.concatenate([tn, te])
    epoch = np.concatenate([np.full(len(tn), NEAR), np.full(len(te), FAR)])
    near_i = np.concatenate([np.arange(len(tn)), np.full(len(te), -1)])
    cycle = np.concatenate([np.full(len(tn), -1, np.int64), ce])
    order = np.argsort(time, kind="stable")
    return time[order], epoch[order], near_i[order], cycle[order]


#: a ring fit whose median residual exceeds this many times what the LEDs' noise
#: predicts means the LEDs are not where the target file says (order, rig)
MAX_FIT_RATIO = 5.0


#: in recorded data, a ring dark in more than this share of the epochs where the run has
#: it lit means the recording switched the rings otherwise than this run
MAX_DARK_SHARE = 0.1


def _ring_seen(inp: ChainInput, time, epoch):
    """Recorded data: per sample, whether the data show the outer ring (a line-camera
    peak within the sample's strobe cycle) and the inner ring (an inner LED in the
    frame)."""
    outer = np.zeros(len(time), bool)
    inner = np.zeros(len(time), bool)
    if inp.has_far:
        lt = np.asarray(inp.line.time, float)
        seen_t = lt[np.any(np.isfinite(np.asarray(inp.line.u, float)), 1)]
        fe = np.flatnonzero(epoch == FAR)
        if seen_t.size and fe.size > 1:
            half = 0.6 * np.median(np.diff(time[fe]))
            j = np.clip(np.searchsorted(seen_t, time[fe]), 1, max(seen_t.size - 1, 1))
            d = np.minimum(np.abs(seen_t[j] - time[fe]), np.abs(seen_t[j - 1] - time[fe]))
            outer[fe] = d <= half
    return outer, inner


def _diagnose(tr: Track, epoch, far_ok, near_ok, near_status, near_rms, sigma_px, has_far,
              far_fit=(), seen=None):
    """Solved fractions per segment over its epochs with its ring lit, and the warnings.
    ``seen``: recorded data, per segment the samples where the data show its ring."""
    solved, warnings = {}, []
    if seen is not None:
        for seg, name, lit in ((FAR, "far", tr.outer_lit), (NEAR, "near", tr.inner_lit)):
            if seg == FAR and not has_far:
                continue
            m = (epoch == seg) & lit
            dark = m & ~seen[name]
            if m.any() and dark.sum() > MAX_DARK_SHARE * m.sum():
                ring = "outer" if seg == FAR else "inner"
                warnings.append(
                    f"the {ring} ring is dark in the recording at {int(dark.sum())} of "
                    f"{int(m.sum())} {name} epochs where this run has it lit (from t = "
                    f"{tr.time[dark][0]:.2f} s): the recording switched the rings otherwise "
                    "than this run does (its hand-over, or a ring that went dark)")
    if len(far_fit) == 2 and np.any(far_ok):
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = far_fit[0][far_ok] / far_fit[1][far_ok]
        ratio = ratio[np.isfinite(ratio)]
        if ratio.size and np.median(ratio) > MAX_FIT_RATIO:
            warnings.append(
                f"the outer ring fits badly: median residual "
                f"{np.nanmedian(far_fit[0][far_ok]):.3g} mm, {np.median(ratio):.0f}× what the "
                "LEDs' noise predicts; likely cause: the strobe order (outer.json \"strobe\") "
                "is wrong or rig.json is not this rig's")
    for seg, name, ok, lit in ((FAR, "far", far_ok, tr.outer_lit),
                               (NEAR, "near", near_ok, tr.inner_lit)):
        if seg == FAR and not has_far:
            continue
        m = (epoch == seg) & lit
        solved[name] = (int(np.sum(ok & m)), int(m.sum()))
    for name, (k, n) in solved.items():
        if n == 0 or k >= MIN_SOLVED * n:
            continue
        frac = f"{name} segment solved {k} of {n} epochs ({100.0 * k / n:.0f} %) with its ring lit"
        if name == "near":
            m = (epoch == NEAR) & tr.inner_lit
            st = near_status[m]
            few = np.mean(st == pnp.TOO_FEW)
            rms = near_rms[m & np.isfinite(near_rms)]
            if few > 0.5:
                cause = ("most frames hold fewer than four inner LEDs: the inner ring is dark, "
                         "out of view, or obs.csv names LEDs the target's \"ids\" do not")
            elif rms.size and np.median(rms) > 10 * sigma_px:
                cause = (f"the poses fit badly (median reprojection error {np.median(rms):.2g} px "
                         f"against a centroid noise of {sigma_px:g} px): LED ids swapped "
                         "(target.json \"ids\" / obs.csv point names) or a wrong camera file")
            else:
                cause = ("P4P failed (" + ", ".join(
                    f"{pnp.STATUS[s]}: {int(np.sum(st == s))}" for s in np.unique(st)
                    if s != pnp.OK) + "): LED ids swapped or a wrong camera file")
        else:
            cause = ("fewer than three outer LEDs located in most strobe cycles: the outer ring "
                     "is dark or out of the line cameras' fields, the strobe order (outer.json "
                     "\"strobe\") is wrong, or rig.json is not this rig's")
        warnings.append(f"{frac}; likely cause: {cause}")
    return solved, warnings


def segment_streams(inp: ChainInput, time=None, near_index=None,
                    near: PoseResult | None = None, far_fit: list | None = None,
                    ) -> SegmentStreams:
    """Both segments' measurements on the clock ``time`` (default: the area-camera
    frames): the far ring pose interpolated to every sample (camera frame), the near
    pose at the samples whose ``near_index`` (index into the area-camera frames) is ≥ 0
    (NaN elsewhere).  ``near``: the P4P result of the frames, if already solved;
    ``far_fit``: a list that receives the ring fit's ``(rms, expected)`` mm per sample
    (:func:`core.segmented.tracker.far_streams`)."""
    if time is None:
        time = np.asarray(inp.near_time, float)
        near_index = np.arange(len(time))
    S = len(time)
    res = _near_poses(inp) if near is None else near
    isn = near_index >= 0
    nt = np.full((S, 3), np.nan)
    ne = np.full((S, 3), np.nan)
    nvar = np.full((S, 6), np.nan)
    nt[isn], ne[isn], nvar[isn] = (res.t[near_index[isn]], res.euler[near_index[isn]],
                                   near_variance(res)[near_index[isn]])
    if inp.has_far:
        series = far_led_series(inp.rig, inp.line, inp.line_sigma_px, len(inp.outer.names),
                                inp.survey_to_camera)
        ft, fe, fv, rms, expected = far_streams(
            time, [s[0] for s in series], [s[1] for s in series], [s[2] for s in series],
            inp.outer.points, fit_residual=True)
        if far_fit is not None:
            far_fit.extend([rms, expected])
    else:
        ft = fe = np.full((S, 3), np.nan)
        fv = np.full((S, 6), np.nan)
    return SegmentStreams(np.asarray(time, float), ft, fe, fv, nt, ne, nvar)


def track(inp: ChainInput, config: TrackerConfig | None = None,
          recorded: bool = False) -> ChainResult:
    """The whole segmented chain (module docstring) → :class:`ChainResult`.

    ``recorded``: the data were recorded with the rings really switched (the tracker's
    ring commands are logged, not applied); otherwise both rings are taken as always lit
    in the data (a simulation) and the tracker switches them.  A near-only input (no far
    segment) starts and stays on the near segment."""
    config = config or TrackerConfig()
    time, epoch, near_i, cycle = _clock(inp)
    S = len(time)
    res = _near_poses(inp)
    fit: list = []
    streams = segment_streams(inp, time, near_i, res, fit)
    isn = near_i >= 0
    status = np.full(S, -1)
    status[isn] = res.status[near_i[isn]]
    rms = np.full(S, np.nan)
    rms[isn] = res.rms_px[near_i[isn]]
    ft, nt, ne = streams.far_t, streams.near_t, streams.near_euler
    tr = _tracker.track(streams, config, simulate_rings=not recorded and inp.has_far,
                        start_outer=inp.has_far, far_epoch=epoch == FAR, near_epoch=isn)
    far_ok = np.all(np.isfinite(ft), 1)
    near_ok = np.all(np.isfinite(nt), 1) & np.all(np.isfinite(ne), 1)
    if not recorded and inp.has_far:      # simulated rings: a dark ring measures nothing
        far_ok &= tr.outer_lit
        near_ok &= tr.inner_lit
    far_e, near_e = epoch == FAR, epoch == NEAR
    rows = np.flatnonzero((far_e & ((tr.segment == FAR) | tr.handover))
                          | (near_e & ((tr.segment == NEAR) | tr.handover)))
    frame_no = np.full(S, -1, np.int64)
    frames = np.arange(len(inp.near_time)) if inp.near_frame is None else np.asarray(inp.near_frame)
    frame_no[isn] = frames[near_i[isn]]
    seen = None
    if recorded:
        outer_seen, inner_seen = _ring_seen(inp, time, epoch)
        lit_frame = np.any(np.isfinite(np.asarray(inp.near_uv, float)), axis=(1, 2))
        inner_seen[isn] = lit_frame[near_i[isn]]
        seen = {"far": outer_seen, "near": inner_seen}
    solved, warnings = _diagnose(tr, epoch, far_ok & far_e, near_ok & near_e, status, rms,
                                 float(inp.sigma_px), inp.has_far, fit, seen)
    un = []
    for seg, name, ok in ((FAR, "far", far_ok), (NEAR, "near", near_ok)):
        m = epoch[rows] == seg
        if m.any():
            un.append(f"{int(np.sum(~ok[rows][m]))} of {int(m.sum())} {name} epochs")
    lost = int(np.sum(tr.quality[rows] != _tracker.OK))
    if any(not u.startswith("0 of") for u in un):
        warnings.insert(0, f"unsolved epochs in the output: {', '.join(un)} "
                           f"({lost} rows without a measurement of the source segment: "
                           "quality coast or lost)")
    return ChainResult(tr, rows, epoch, frame_no, cycle, far_ok & far_e, near_ok & near_e,
                       status, rms, solved, tuple(warnings))


def _far_leds_at(inp: ChainInput, rig: LineRig, times):
    """Outer-LED positions (survey frame) ``(F, n, 3)`` and covariances ``(F, n, 3, 3)``
    of the far segment measured with ``rig``, interpolated to ``times``."""
    series = far_led_series(rig, inp.line, inp.line_sigma_px, len(inp.outer.names), full=True)
    cyc = np.max([np.median(np.diff(s[0])) for s in series if len(s[0]) > 1])
    Y = align_strobe([s[0] for s in series], [s[1] for s in series], times, max_gap=2.5 * cyc)
    V = np.concatenate([align_strobe([s[0] for s in series],
                                     [s[2].reshape(-1, 9)[:, 3 * r:3 * r + 3] for s in series],
                                     times, max_gap=2.5 * cyc) for r in range(3)], -1)
    return Y, V.reshape(V.shape[:2] + (3, 3))


def calibrate_frames(inp: ChainInput, max_range_mm: float = 8000.0,
                     min_range_mm: float = 3000.0) -> SurveyToCamera:
    """``survey_to_camera`` from the area-camera frames where both segments see the
    target within ``[min_range_mm, max_range_mm]`` of the camera
    (:func:`core.segmented.frames.estimate_from_handover`): the far segment's outer-LED
    positions interpolated to each frame's time, the near P4P pose of the frame.  With
    ``inp.rig_cov`` the far rig's calibration error is carried into the covariance
    (derivatives of the LED positions by central differences, one standard deviation
    per parameter)."""
    from core.io.errors import InputError
    from core.segmented.frames import estimate_from_handover, perturbed_rig

    if not inp.has_far:
        raise InputError("calibrate frames needs both segments (rig.json, outer.json, "
                         "far_obs.csv and the area camera's obs.csv)")
    res = _near_poses(inp)
    rng = np.linalg.norm(res.t, axis=1)
    with np.errstate(invalid="ignore"):
        m = res.ok & (rng <= max_range_mm) & (rng >= min_range_mm)
    if not m.any():
        raise InputError(f"no frames where both segments measure the target within "
                         f"{min_range_mm:g}–{max_range_mm:g} mm; a run through the hand-over "
                         "band is needed")
    times = np.asarray(inp.near_time, float)[m]
    # only the line frames around those times matter
    lt = np.asarray(inp.line.time, float)
    win = (lt >= times.min() - 0.5) & (lt <= times.max() + 0.5)
    sub = replace(inp, line=LineFrames(lt[win], np.asarray(inp.line.u)[win],
                                       np.asarray(inp.line.led)[win],
                                       None if inp.line.counter is None
                                       else np.asarray(inp.line.counter)[win]))
    Y, V = _far_leds_at(sub, inp.rig, times)
    jac = None
    if inp.rig_cov is not None:
        sd = np.sqrt(np.maximum(np.diag(inp.rig_cov), 0.0))
        jac = np.zeros((len(sd),) + Y.shape)
        for j, h in enumerate(sd):
            if h <= 0:
                continue
            e = np.zeros(len(sd))
            e[j] = h
            Yp, _ = _far_leds_at(sub, perturbed_rig(inp.rig, e), times)
            Ym, _ = _far_leds_at(sub, perturbed_rig(inp.rig, -e), times)
            jac[j] = np.nan_to_num((Yp - Ym) / (2 * h))
    return estimate_from_handover(Y, V, res.R[m], res.t[m], res.cov[m], inp.outer.points,
                                  survey_jac=jac, param_cov=inp.rig_cov)
