"""Far-segment pose: absolute orientation of the outer LED ring, strobe times aligned.

The far segment measures the 3-D positions of the four outer LEDs (440 mm ring) one
at a time: each LED is lit in its own phase of the strobe cycle (seed 001 §3.1), so
the four positions of one cycle belong to four different instants.  When the target
moves, each LED's position series is first resampled onto the common output times
(:func:`align_strobe`), then the ring's pose is the least-squares rigid transform
between the known ring (target frame) and the measured points (Horn 1987 /
Umeyama 1991, :func:`absolute_orientation`).

Frames: ``measured ≈ R model + t`` — ``R`` maps target coordinates into the measuring
(world) frame, ``t`` is the ring centre there (mm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RigidFit:
    """``R`` (F, 3, 3), ``t`` (F, 3) mm, ``scale`` (F,) (1 unless estimated), ``rms``
    (F,) mm point residual, ``n_points`` (F,), ``ok`` (F,): at least three points that
    are not collinear."""

    R: np.ndarray
    t: np.ndarray
    scale: np.ndarray
    rms: np.ndarray
    n_points: np.ndarray
    ok: np.ndarray


def absolute_orientation(model, measured, with_scale: bool = False,
                         min_spread: float = 1e-3) -> RigidFit:
    """Least-squares ``measured ≈ s R model + t`` for every frame (Umeyama's SVD form).

    ``model`` (n, 3) or (F, n, 3); ``measured`` (F, n, 3) with NaN rows for points not
    measured in a frame.  A frame needs ≥ 3 points whose spread is not degenerate
    (second singular value of the centred model points above ``min_spread`` of the
    first); other frames get NaN and ``ok = False``.
    """
    Y = np.asarray(measured, float)
    F, n = Y.shape[:2]
    X = np.broadcast_to(np.asarray(model, float), (F, n, 3))
    w = np.all(np.isfinite(Y), -1) & np.all(np.isfinite(X), -1)
    wf = w.astype(float)
    cnt = wf.sum(-1)
    safe = np.maximum(cnt, 1.0)[:, None]
    Xz = np.where(w[..., None], X, 0.0)
    Yz = np.where(w[..., None], Y, 0.0)
    mx = Xz.sum(1) / safe
    my = Yz.sum(1) / safe
    dx = np.where(w[..., None], X - mx[:, None], 0.0)
    dy = np.where(w[..., None], Y - my[:, None], 0.0)
    S = np.einsum("fni,fnj->fij", dy, dx) / safe[..., None]   # Σ_yx
    U, D, Vt = np.linalg.svd(S)
    sign = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    sign = np.where(sign == 0, 1.0, sign)
    E = np.ones((F, 3))
    E[:, 2] = sign
    R = (U * E[:, None, :]) @ Vt
    var_x = np.einsum("fni,fni->f", dx, dx) / safe[:, 0]
    s = np.ones(F)
    if with_scale:
        s = np.where(var_x > 0, (D * E).sum(-1) / np.where(var_x > 0, var_x, 1.0), np.nan)
    t = my - s[:, None] * np.einsum("fij,fj->fi", R, mx)
    resid = Yz - (s[:, None, None] * np.einsum("fij,fnj->fni", R, Xz) + t[:, None])
    rms = np.sqrt(np.einsum("fni,fni->f", resid * w[..., None], resid) / safe[:, 0])
    sx = np.linalg.svd(dx, compute_uv=False)                  # spread of the model points
    ok = (cnt >= 3) & (sx[:, 1] > min_spread * np.maximum(sx[:, 0], 1e-300))
    R[~ok], t[~ok], rms[~ok], s[~ok] = np.nan, np.nan, np.nan, np.nan
    return RigidFit(R, t, s, rms, cnt.astype(int), ok)


def align_strobe(led_time, led_pos, times, max_gap: float = np.inf) -> np.ndarray:
    """Resample each LED's own position series onto common ``times``.

    ``led_time``: sequence of K arrays (M_k,) s (increasing); ``led_pos``: K arrays
    (M_k, 3) mm (NaN where a measurement failed).  Linear interpolation between the
    LED's two nearest valid samples — the LEDs' strobe phase offsets disappear for any
    motion that is linear over one cycle.  Returns (F, K, 3), NaN outside an LED's
    span or where its bracketing samples are more than ``max_gap`` s apart.
    """
    times = np.asarray(times, float)
    out = np.full((len(times), len(led_time), 3), np.nan)
    for k, (tk, pk) in enumerate(zip(led_time, led_pos)):
        tk = np.asarray(tk, float)
        pk = np.asarray(pk, float)
        good = np.all(np.isfinite(pk), -1)
        tk, pk = tk[good], pk[good]
        if len(tk) < 2:
            continue
        inside = (times >= tk[0]) & (times <= tk[-1])
        j = np.clip(np.searchsorted(tk, times, side="right"), 1, len(tk) - 1)
        gap = tk[j] - tk[j - 1]
        inside &= gap <= max_gap
        for c in range(3):
            out[inside, k, c] = np.interp(times[inside], tk, pk[:, c])
    return out
