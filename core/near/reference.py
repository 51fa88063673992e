"""Attitude reference series (tilt sensor, turntable) and the comparison with a measurement.

Seed 001 §5.2 compares the near segment's pitch and roll with a two-axis tilt sensor
after zeroing both by hand (step 1).  Here the zero offset is *estimated*: the constant
per-axis difference that best explains measurement − reference over the whole run
(least squares: the mean difference; ``robust=True``: the median).  Optionally the
reference clock's lag is estimated too (the lag minimising the residual variance).

Files (degrees, seconds):

* tilt sensor: ``t,pitch,roll``
* turntable:   ``t,pitch,yaw,roll``

A series holds ``(M, 3)`` angles in radians ``[pitch, yaw, roll]`` with NaN on axes the
reference does not measure (a tilt sensor has no yaw).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.io.errors import InputError
from core.io.fileio import read_table
from core.stats import AXES, AxisStats, attitude_errors_arcmin, attitude_table, wrap_angle


@dataclass(frozen=True)
class ReferenceSeries:
    """``time`` (M,) s, strictly increasing; ``angles`` (M, 3) rad [pitch, yaw, roll]
    (NaN on unmeasured axes); ``kind`` ``"tilt"`` or ``"turntable"``."""

    time: np.ndarray
    angles: np.ndarray
    kind: str

    @property
    def axes(self) -> tuple[bool, bool, bool]:
        return tuple(bool(np.any(np.isfinite(self.angles[:, k]))) for k in range(3))


def tilt_series(time, pitch, roll) -> ReferenceSeries:
    """A tilt-sensor series from arrays (s, rad)."""
    t = np.asarray(time, float)
    a = np.stack([np.asarray(pitch, float), np.full(len(t), np.nan), np.asarray(roll, float)], -1)
    return ReferenceSeries(t, a, "tilt")


def load_reference(path) -> ReferenceSeries:
    """Read a tilt-sensor (``t,pitch,roll``) or turntable (``t,pitch,yaw,roll``) CSV."""
    tab = read_table(path, ["t", "pitch", "roll"], numeric=["t", "pitch", "yaw", "roll"],
                     optional=["yaw"], min_rows=2)
    t = tab["t"]
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        raise tab.error("times must increase strictly from row to row", int(bad[0]) + 1)
    yaw = np.radians(tab["yaw"]) if "yaw" in tab else np.full(len(t), np.nan)
    ang = np.stack([np.radians(tab["pitch"]), yaw, np.radians(tab["roll"])], -1)
    return ReferenceSeries(t, ang, "turntable" if "yaw" in tab else "tilt")


def resample(ref: ReferenceSeries, times) -> np.ndarray:
    """Reference angles linearly interpolated onto ``times`` (N,) s → (N, 3) rad; NaN
    outside the reference's time span (no extrapolation)."""
    times = np.asarray(times, float)
    out = np.full((len(times), 3), np.nan)
    inside = (times >= ref.time[0]) & (times <= ref.time[-1])
    for k in range(3):
        a = ref.angles[:, k]
        if np.all(np.isfinite(a)):
            # unwrap so interpolation never crosses ±180° the long way
            out[inside, k] = wrap_angle(np.interp(times[inside], ref.time, np.unwrap(a)))
    return out


@dataclass(frozen=True)
class Comparison:
    """Measurement vs reference.  ``offset`` (3,) rad, the estimated zero offset
    (measurement − reference; NaN on unmeasured axes); ``lag`` s, reference clock lag
    used; ``errors`` / ``errors_raw`` (N, 3) arcmin after / before removing the offset;
    ``stats`` per-axis :class:`AxisStats` (arcmin) after alignment."""

    offset: np.ndarray
    lag: float
    errors: np.ndarray
    errors_raw: np.ndarray
    stats: dict[str, AxisStats]
    stats_raw: dict[str, AxisStats]
    reference: np.ndarray


def _offsets(d, robust):
    f = np.isfinite(d)
    out = np.full(3, np.nan)
    for k in range(3):
        if f[:, k].any():
            out[k] = np.median(d[f[:, k], k]) if robust else np.mean(d[f[:, k], k])
    return out


def compare(times, measured, ref: ReferenceSeries, *, robust: bool = False,
            max_lag: float = 0.0) -> Comparison:
    """Compare measured Euler angles ``(N, 3)`` rad at ``times`` (N,) s with ``ref``.

    The zero offset is estimated per axis; with ``max_lag > 0`` the reference lag in
    ``[−max_lag, max_lag]`` s that minimises the aligned residual is found first
    (golden-section search on the summed residual variance).
    """
    times = np.asarray(times, float)
    m = np.asarray(measured, float)

    def cost(lag):
        d = wrap_angle(m - resample(ref, times + lag))
        have = np.isfinite(d).sum(0) > 1
        return float(np.sum(np.nanvar(d[:, have], axis=0))) if have.any() else np.inf

    lag = 0.0
    if max_lag > 0:
        a, b = -max_lag, max_lag
        g = (np.sqrt(5) - 1) / 2
        c, e = b - g * (b - a), a + g * (b - a)
        fc, fe = cost(c), cost(e)
        for _ in range(40):
            if fc < fe:
                b, e, fe = e, c, fc
                c = b - g * (b - a)
                fc = cost(c)
            else:
                a, c, fc = c, e, fe
                e = a + g * (b - a)
                fe = cost(e)
        lag = 0.5 * (a + b)
    r = resample(ref, times + lag)
    d = wrap_angle(m - r)
    if not np.any(np.isfinite(d)):
        raise InputError("the reference does not overlap the measurement in time; a "
                         "reference covering the measurement times is needed")
    off = _offsets(d, robust)
    raw = attitude_errors_arcmin(m, r)
    al = attitude_errors_arcmin(m - np.nan_to_num(off), r)
    return Comparison(off, lag, al, raw, attitude_table(al), attitude_table(raw), r)


def format_comparison(c: Comparison, title: str = "") -> str:
    """Per-axis table (arcmin, and max |e| in degrees) of a :class:`Comparison`."""
    lines = [title] if title else []
    lines.append(f"{'axis':<6} {'offset/°':>9} {'mean/′':>9} {'1σ/′':>9} {'RMS/′':>9} "
                 f"{'max|e|/′':>9} {'max|e|/°':>9} {'n':>6}")
    for k, name in enumerate(AXES):
        s = c.stats[name]
        if s.n == 0:
            continue
        lines.append(f"{name:<6} {np.degrees(c.offset[k]):9.4f} {s.mean:9.3f} {s.std:9.3f} "
                     f"{s.rms:9.3f} {s.max_abs:9.3f} {s.max_abs / 60:9.4f} {s.n:6d}")
    return "\n".join(lines)
