"""The segmented tracker: far segment above the hand-over range, near segment below.

Seed 001 §2: above 5 m the outer LED ring is lit and the line cameras track the
target's position (far segment); under 5 m the outer ring goes dark, the inner ring
lights and the area camera tracks the full pose (near segment).  The tracker joins
the two into one continuous output:

* **Hysteresis.**  Going in, the hand-over starts when the range falls below
  ``handover_mm − band_mm``; going out, when it rises above ``handover_mm + band_mm``.
  Inside the band nothing changes, so the tracker never chatters.
* **Make before break.**  The tracker first commands the incoming ring on (both
  rings lit: the sample is labelled ``handover``), switches its source only after
  ``confirm`` consecutive good samples of the incoming segment, cross-fades the
  measurement from the outgoing to the incoming segment over ``fade`` samples, then
  commands the outgoing ring off.  There is never a sample without a measuring
  segment, and a systematic offset between the segments (their calibrations) is spread
  over the fade instead of appearing as a step.
* **No jump.**  The output is a constant-velocity Kalman filter per axis (X, Y, Z,
  pitch, yaw, roll) fed by whichever segment is the source, each measurement
  weighted by its own covariance (the near segment's P4P covariance, the far
  segment's line-camera covariance), so a change of source changes only the weights.
  Through a drop-out the filter coasts for ``coast`` samples (quality ``coast``), then
  the output is NaN (quality ``lost``) until a segment measures again.

Units: mm, radians, seconds.  Positions are the target centre in the measuring frame
(the area camera's frame; the far segment's world frame is mapped into it by the
rig's ``world_to_camera`` transform before tracking).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.stats import wrap_angle

FAR, NEAR = 0, 1
SEGMENT_NAMES = ("far", "near")
OK, COAST, LOST = 0, 1, 2
QUALITY_NAMES = ("ok", "coast", "lost")
#: commands to the target's LED controller
INNER_ON, INNER_OFF, OUTER_ON, OUTER_OFF = "inner-on", "inner-off", "outer-on", "outer-off"


@dataclass(frozen=True)
class TrackerConfig:
    """Tracker settings.  ``q_pos`` mm²/s³ and ``q_att`` rad²/s³: white-acceleration
    process noise of the filter; ``fade``: samples over which the output cross-fades from
    the outgoing to the incoming segment (both rings lit meanwhile); ``filter=False``
    outputs the source's raw measurement;
    an innovation beyond ``reset_sigma`` standard deviations restarts that axis of the
    filter at the measurement (the target was moved)."""

    handover_mm: float = 5000.0
    band_mm: float = 200.0
    confirm: int = 3
    fade: int = 20
    coast: int = 5
    q_pos: float = 1.0e4
    q_att: float = 2.0e-4
    filter: bool = True
    reset_sigma: float = 20.0


@dataclass(frozen=True)
class SegmentStreams:
    """Both segments' measurements on the tracker's clock (N samples).

    ``far_t`` (N, 3) mm and ``far_euler`` (N, 3) rad with variances ``far_var`` (N, 6);
    ``near_*`` likewise; NaN rows where a segment has no measurement (ring dark, LED
    lost, pose not solvable).  ``time`` (N,) s.
    """

    time: np.ndarray
    far_t: np.ndarray
    far_euler: np.ndarray
    far_var: np.ndarray
    near_t: np.ndarray
    near_euler: np.ndarray
    near_var: np.ndarray


@dataclass(frozen=True)
class Track:
    """Tracker output, one row per sample: ``position`` (N, 3) mm, ``euler`` (N, 3) rad,
    ``sd`` (N, 6) (mm, rad) from the filter; ``segment`` (N,) FAR/NEAR (the source);
    ``handover`` (N,) both rings lit; ``quality`` (N,) OK/COAST/LOST; ``outer_lit``,
    ``inner_lit`` (N,); ``commands``: list of ``(sample, time, command)``; ``measured``
    (N,) a measurement fed the output at this sample."""

    time: np.ndarray
    position: np.ndarray
    euler: np.ndarray
    sd: np.ndarray
    segment: np.ndarray
    handover: np.ndarray
    quality: np.ndarray
    outer_lit: np.ndarray
    inner_lit: np.ndarray
    commands: list = field(default_factory=list)
    measured: np.ndarray | None = None


class _Filter:
    """Six independent constant-velocity Kalman filters (state value, rate)."""

    def __init__(self, q, reset_sigma=np.inf):
        self.q = np.asarray(q, float)
        self.reset_sigma = float(reset_sigma)
        self.x = None
        self.P = None

    def predict(self, dt):
        if self.x is None or dt <= 0:
            return
        self.x[:, 0] += dt * self.x[:, 1]
        Fm = np.array([[1.0, dt], [0.0, 1.0]])
        Q = self.q[:, None, None] * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
        self.P = Fm @ self.P @ Fm.T + Q

    def update(self, z, var, angular):
        have = np.isfinite(z) & np.isfinite(var)
        if self.x is None:
            if not have[:3].all():
                return
            self.x = np.stack([np.where(have, z, 0.0), np.zeros(6)], -1)
            self.P = np.zeros((6, 2, 2))
            self.P[:, 0, 0] = np.where(have, var, np.where(angular, 1.0, 1e12))
            self.P[:, 1, 1] = np.where(angular, 1e-2, 1e6)
            return
        for k in np.flatnonzero(have):
            y = z[k] - self.x[k, 0]
            if angular[k]:
                y = float(wrap_angle(y))
            S = self.P[k, 0, 0] + var[k]
            if y * y > self.reset_sigma ** 2 * S:
                # the target jumped (or the filter lost it): restart this axis there
                self.x[k] = (z[k], 0.0)
                self.P[k] = np.diag([var[k], 1e-2 if angular[k] else 1e6])
                continue
            K = self.P[k, :, 0] / S
            self.x[k] += K * y
            self.P[k] = self.P[k] - np.outer(K, self.P[k, 0])


def track(streams: SegmentStreams, config: TrackerConfig = TrackerConfig(),
          simulate_rings: bool = True, latency: int = 1, start_outer: bool = True,
          far_epoch=None, near_epoch=None) -> Track:
    """Run the tracker over ``streams``.

    ``simulate_rings``: the streams hold both segments as if both rings were always lit
    (a simulation); the tracker's commands then switch the rings after ``latency``
    samples and a segment is seen only while its ring is lit.  With recorded data
    (``False``) the streams already are what the rings allowed; commands are logged.

    ``far_epoch``, ``near_epoch`` (N,) bool: which samples are epochs of each segment
    (a complete strobe cycle of the line cameras; an area-camera frame) when the clock
    is the union of both (None: every sample is an epoch of both).  The far stream may
    be valid between its epochs (it is interpolated), the near stream only at its own.
    A segment is fed to the filter at its own epochs only; while the output cross-fades
    it is fed at near epochs (where both exist); ``confirm``, ``fade`` and ``coast``
    count epochs of the segment concerned.  ``Track.measured`` says which samples fed
    the filter.
    """
    tm = np.asarray(streams.time, float)
    N = len(tm)
    angular = np.array([False, False, False, True, True, True])
    far_z = np.concatenate([streams.far_t, streams.far_euler], 1)
    near_z = np.concatenate([streams.near_t, streams.near_euler], 1)
    far_ok = np.all(np.isfinite(far_z[:, :3]), 1)
    near_ok = np.all(np.isfinite(near_z), 1)
    far_has = np.ones(N, bool) if far_epoch is None else np.asarray(far_epoch, bool)
    near_has = np.ones(N, bool) if near_epoch is None else np.asarray(near_epoch, bool)
    near_ok = near_ok & near_has
    measured = np.zeros(N, bool)

    q = np.array([config.q_pos] * 3 + [config.q_att] * 3)
    kf = _Filter(q, config.reset_sigma)
    pos = np.full((N, 3), np.nan)
    eul = np.full((N, 3), np.nan)
    sd = np.full((N, 6), np.nan)
    seg = np.zeros(N, int)
    hand = np.zeros(N, bool)
    qual = np.full(N, LOST)
    outer_lit = np.zeros(N, bool)
    inner_lit = np.zeros(N, bool)
    commands: list = []
    pending: list = []  # (effective sample, ring, state)
    outer, inner = bool(start_outer), not start_outer
    mode = FAR if start_outer else NEAR
    confirm_count = 0
    fade_k = -1          # samples into a cross-fade (−1: none)
    missed = 0
    last_t = None
    rng = np.nan

    def command(k, name):
        commands.append((k, float(tm[k]), name))
        ring, state = name.split("-")
        pending.append((k + latency, ring, state == "on"))

    for k in range(N):
        for item in [p for p in pending if p[0] <= k]:
            pending.remove(item)
            if item[1] == "outer":
                outer = item[2]
            else:
                inner = item[2]
        if not simulate_rings:
            outer = outer or far_ok[k]
            inner = inner or near_ok[k]
        outer_lit[k], inner_lit[k] = outer, inner
        f_ok = far_ok[k] and (outer or not simulate_rings)
        n_ok = near_ok[k] and (inner or not simulate_rings)

        # ------------------------------------------------ segment logic (hysteresis)
        # the same rule in both directions: light the other segment's ring when the range is
        # beyond the band towards it, switch after `confirm` good samples of it (or at once
        # when the own segment is lost), then cross-fade or put the own ring out
        lo, hi = config.handover_mm - config.band_mm, config.handover_mm + config.band_mm
        if mode == FAR:
            own, other, new_mode, toward, away = "outer", "inner", NEAR, rng < lo, rng > hi
            own_lit, other_lit, own_ok, other_ok = outer, inner, f_ok, n_ok
            other_epoch = near_has[k]
        else:
            own, other, new_mode, toward, away = "inner", "outer", FAR, rng > hi, rng < lo
            own_lit, other_lit, own_ok, other_ok = inner, outer, n_ok, f_ok
            other_epoch = far_has[k]
        toward, away = bool(np.isfinite(rng) and toward), bool(np.isfinite(rng) and away)
        other_pending = any(p[1] == other for p in pending)
        if toward and not other_lit and not other_pending:
            command(k, f"{other}-on")
        if away and other_lit and fade_k < 0 and not other_pending:
            command(k, f"{other}-off")
        if other_epoch:          # confirm counts epochs of the incoming segment
            confirm_count = confirm_count + 1 if (toward and other_lit and other_ok) else 0
        if confirm_count >= config.confirm or (not own_ok and other_ok and not own_lit):
            mode, confirm_count = new_mode, 0
            if own_lit and config.fade > 0 and own_ok:
                fade_k = 0
            elif own_lit:
                command(k, f"{own}-off")
        hand[k] = outer and inner

        # ------------------------------------------------ measurement of the source
        src_has = far_has[k] if mode == FAR else near_has[k]
        if mode == FAR:
            z, var, ok = far_z[k], streams.far_var[k], f_ok and src_has
            if src_has and not ok and n_ok:   # fall back on the other segment if it measures
                z, var, ok = near_z[k], streams.near_var[k], True
        else:
            z, var, ok = near_z[k], streams.near_var[k], n_ok
            if src_has and not ok and f_ok:
                z, var, ok = far_z[k], streams.far_var[k], True
        if fade_k >= 0 and not near_has[k]:
            ok = src_has = False          # cross-fading: fed at near epochs only
        elif fade_k >= 0:
            # cross-fade from the outgoing to the incoming segment over `fade` samples
            # (both rings lit), so a systematic difference between the segments is
            # spread out instead of stepped in
            z_in, v_in, ok_in = (near_z[k], streams.near_var[k], n_ok) if mode == NEAR \
                else (far_z[k], streams.far_var[k], f_ok)
            z_out, v_out, ok_out = (far_z[k], streams.far_var[k], f_ok) if mode == NEAR \
                else (near_z[k], streams.near_var[k], n_ok)
            if ok_in and ok_out:
                wgt = (fade_k + 1.0) / (config.fade + 1.0)
                d = z_in - z_out
                d[3:] = wrap_angle(d[3:])
                both = np.isfinite(d)
                z = np.where(both, z_out + wgt * d, z_in)
                var = np.where(both, (1 - wgt) ** 2 * v_out + wgt ** 2 * v_in, v_in)
                ok = True
            fade_k += 1
            if fade_k >= config.fade or not ok_out:
                ring_lit = outer if mode == NEAR else inner
                ring = "outer" if mode == NEAR else "inner"
                if ring_lit and not any(p[1] == ring for p in pending):
                    command(k, OUTER_OFF if mode == NEAR else INNER_OFF)
                fade_k = -1
        seg[k] = mode
        if config.filter:
            if last_t is not None:
                kf.predict(tm[k] - last_t)
            last_t = tm[k]
            if ok:
                kf.update(z, var, angular)
                missed = 0
            elif src_has:
                missed += 1
            if kf.x is not None and missed <= config.coast:
                pos[k], eul[k] = kf.x[:3, 0], wrap_angle(kf.x[3:, 0])
                sd[k] = np.sqrt(kf.P[:, 0, 0])
                qual[k] = OK if missed == 0 else COAST
        else:
            missed = 0 if ok else missed + int(src_has)
            if not ok and not src_has:
                # not an epoch of the source: this sample's own segment, raw
                if far_has[k] and f_ok:
                    z, var, ok = far_z[k], streams.far_var[k], True
                elif near_has[k] and n_ok:
                    z, var, ok = near_z[k], streams.near_var[k], True
            if ok:
                pos[k], eul[k], sd[k], qual[k] = z[:3], z[3:], np.sqrt(var), OK
        measured[k] = ok
        if np.isfinite(pos[k, 0]):
            rng = float(np.linalg.norm(pos[k]))
    return Track(tm, pos, eul, sd, seg, hand, qual, outer_lit, inner_lit, commands, measured)


# --------------------------------------------------------------------------- streams
def far_point_covariance(rig, P, sigma_px: float, h: float = 1e-3) -> np.ndarray:
    """(N, 3, 3) covariance (mm²) of line-camera-located points ``P`` (N, 3) for pixel
    noise ``sigma_px`` on every camera that sees them (linearised: ``σ² (JᵀJ)⁻¹`` with
    ``J = ∂u/∂P`` by central differences through ``rig.project``)."""
    P = np.asarray(P, float)
    J = np.empty((len(P), len(rig), 3))
    for c in range(3):
        e = np.zeros(3)
        e[c] = h
        J[:, :, c] = (rig.project(P + e) - rig.project(P - e)) / (2 * h)
    J = np.where(np.isfinite(J), J, 0.0)
    A = np.einsum("nci,ncj->nij", J, J)
    with np.errstate(all="ignore"):
        good = np.linalg.det(A) > 0
        C = np.full_like(A, np.nan)
        C[good] = np.linalg.inv(A[good])
    return sigma_px ** 2 * C


def far_streams(times, led_time, led_pos, led_var, outer_points, world_to_camera=None,
                fit_residual: bool = False):
    """Far-segment pose on the tracker's clock from the outer LEDs' own series.

    ``led_time``/``led_pos``/``led_var``: per LED k, (M_k,) s, (M_k, 3) mm and (M_k, 3)
    mm² (per-axis variance); ``outer_points`` (K, 3) target frame.  Strobe times are
    aligned (:func:`core.geometry.absorient.align_strobe`), then absolute orientation gives the
    ring pose; ``world_to_camera`` = ``(R, t)`` maps the far world frame into the
    measuring frame.  Returns ``(t (N, 3), euler (N, 3), var (N, 6))``, and with
    ``fit_residual`` also ``(rms (N,) mm, expected (N,) mm)``: the ring fit's RMS point
    residual and what the LEDs' variances predict for it (a wrong LED order or rig shows
    as rms ≫ expected).
    """
    from core.geometry.absorient import absolute_orientation, align_strobe
    from core.geometry.rotation import matrix_to_euler

    times = np.asarray(times, float)
    cycle = np.max([np.median(np.diff(t)) for t in led_time if len(t) > 1])
    Y = align_strobe(led_time, led_pos, times, max_gap=2.5 * cycle)
    V = align_strobe(led_time, led_var, times, max_gap=2.5 * cycle)
    if world_to_camera is not None:
        Rw, tw = (np.asarray(a, float) for a in world_to_camera)
        Y = Y @ Rw.T + tw
        V = np.abs(V @ (Rw * Rw).T)
    fit = absolute_orientation(outer_points, Y)
    n = np.maximum(np.sum(np.isfinite(V[..., 0]), 1), 1)
    v_c = np.nansum(V, 1) / n[:, None] ** 2               # variance of the ring centre
    with np.errstate(invalid="ignore"):
        v_led = np.nansum(V, 1) / n[:, None]
    r2 = float(np.mean(np.sum(np.asarray(outer_points, float)[:, :2] ** 2, -1)))
    # out-of-plane angles from the LEDs' depth errors, roll from their lateral errors
    v_att = np.stack([v_led[:, 2], v_led[:, 2], v_led[:, 0]], -1) / (0.5 * n[:, None] * r2)
    var = np.concatenate([v_c, v_att], 1)
    var[~fit.ok] = np.nan
    if fit_residual:
        k = np.sum(np.isfinite(Y[..., 0]), 1)
        with np.errstate(invalid="ignore", divide="ignore"):
            # E[Σ r²] ≈ (3k − 6)/(3k) Σ σ² for a rigid fit of k points
            expected = np.sqrt(np.nansum(V, (1, 2)) * np.maximum(3 * k - 6, 0) / (3 * k)
                               / np.maximum(k, 1))
        return fit.t, matrix_to_euler(fit.R), var, np.where(fit.ok, fit.rms, np.nan), expected
    return fit.t, matrix_to_euler(fit.R), var
