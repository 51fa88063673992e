"""Sub-pixel peak location in line-CCD signals, vectorised over frames.

Seed 001 §5: the LED image on a line CCD is located by its grey-level peak with
sub-pixel refinement.  For every frame (row of ``signals``, shape ``(frames,
pixels)``):

1. background and noise from a sparse sample of the row (median and MAD of every
   16th pixel: the LED covers ~10 of 2048 pixels and does not move them);
2. the brightest pixel ``k``; a frame whose peak is less than ``min_snr`` noise σ
   above the background holds no LED and gives no peak;
3. sub-pixel refinement in a window ``k ± half_window`` (default ≈ 2.5 LED σ, from
   the median peak curvature of the whole batch) by one of

   * ``"parabola"`` — 3-point parabola through the peak and its neighbours;
   * ``"gauss3"``   — 3-point parabola on the logarithm (exact for a Gaussian);
   * ``"centroid"`` — background-subtracted centroid over the window;
   * ``"fit"`` (default) — least-squares Gaussian + background fit over the window
     (Gauss–Newton started from ``gauss3``).

   The comparison on simulated signals of known centre is in ``docs/far_segment.md``:
   ``fit`` is the best or within 10 % of the best everywhere (0.025 px on the usual
   LED); the 3-point estimators are 3–4× worse; the centroid is close to ``fit``
   when the background is well estimated, but biased by any background error.
4. frames with a pixel at or above the saturation level are flagged and located by
   the window centroid around the centre of the clipped plateau (a clipped top has
   no shape to fit; the centroid of a symmetric image is unbiased).

Pixel coordinates follow the project convention: 0 is the centre of the first pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ESTIMATORS = ("fit", "gauss3", "parabola", "centroid")
DEFAULT_ESTIMATOR = "fit"
#: common ADC full scales; integer data saturate at the smallest one ≥ their maximum
_ADC_LEVELS = (255, 1023, 4095, 16383, 65535)


@dataclass(frozen=True, eq=False)
class Peaks:
    """Peaks of the frames that hold one.

    ``frame`` row index, ``u`` sub-pixel position (px), ``amplitude`` peak height
    above the background (signal units), ``saturated`` flag, ``snr`` amplitude over
    the noise σ, ``width`` Gaussian σ (px; NaN unless ``estimator="fit"``).
    """

    frame: np.ndarray
    u: np.ndarray
    amplitude: np.ndarray
    saturated: np.ndarray
    snr: np.ndarray
    width: np.ndarray

    def __len__(self) -> int:
        return len(self.frame)


def saturation_level(signals) -> float | None:
    """Default saturation level: for integer data the smallest common ADC full scale
    (8/10/12/14/16 bit) at or above the data's maximum; None for float data."""
    a = np.asarray(signals)
    if a.dtype.kind not in "iu" or a.size == 0:
        return None
    top = int(a.max())
    for lv in _ADC_LEVELS:
        if top <= lv:
            return float(lv)
    return float(top)


def _three_point(yl, y0, yr):
    den = yl - 2.0 * y0 + yr
    with np.errstate(divide="ignore", invalid="ignore"):
        d = 0.5 * (yl - yr) / den
    return np.where((den < 0) & np.isfinite(d), np.clip(d, -0.5, 0.5), 0.0)


def _auto_half_window(raw, rows, k, bg, noise, P) -> int:
    """Window half-width ≈ 2.5 LED σ, from the median log-curvature of the peaks
    (the LED width is a property of the optics, the same in every frame)."""
    if not len(rows):
        return 5
    kk = np.clip(k, 1, P - 2)
    y = [np.log(np.maximum(raw[rows, kk + o].astype(float) - bg, noise)) for o in (-1, 0, 1)]
    with np.errstate(divide="ignore", invalid="ignore"):
        s2 = -1.0 / (y[0] - 2.0 * y[1] + y[2])
    s2 = s2[np.isfinite(s2) & (s2 > 0)]
    if not s2.size:
        return 5
    return int(np.clip(np.ceil(2.5 * np.sqrt(np.median(s2))), 4, 16))


def _vertex(yl, y0, yr, d):
    """Value at offset ``d`` of the parabola through (−1, yl), (0, y0), (1, yr)."""
    return y0 + 0.5 * (yr - yl) * d + 0.5 * (yl - 2.0 * y0 + yr) * d * d


def find_peaks(signals, estimator: str = DEFAULT_ESTIMATOR, min_snr: float = 8.0,
               half_window: int | None = None, saturation: float | None = None,
               iterations: int = 5) -> Peaks:
    """Locate the brightest LED image of every frame (see the module docstring).

    ``signals`` ``(frames, pixels)`` (or one ``(pixels,)`` line), any real dtype.
    ``saturation``: level at or above which a pixel is saturated (default
    :func:`saturation_level`).
    """
    if estimator not in ESTIMATORS:
        raise ValueError(f"estimator must be one of {ESTIMATORS}, got {estimator!r}")
    raw = np.asarray(signals)
    if raw.ndim == 1:
        raw = raw[None, :]
    if raw.ndim != 2 or raw.shape[1] < 3:
        raise ValueError(f"signals must be (frames, pixels ≥ 3), got {raw.shape}")
    if saturation is None:
        saturation = saturation_level(raw)
    F, P = raw.shape
    sub = raw[:, ::16].astype(np.float32)
    mid = sub.shape[1] // 2
    bg = np.partition(sub, mid, axis=1)[:, mid]                 # (upper) median
    noise = 1.4826 * np.partition(np.abs(sub - bg[:, None]), mid, axis=1)[:, mid]   # MAD
    floor = 0.5 if raw.dtype.kind in "iu" else 1e-12
    noise = np.maximum(noise, floor).astype(float)
    bg = bg.astype(float)
    k = np.argmax(raw, axis=1)
    rows = np.arange(F)
    top = raw[rows, k].astype(float) - bg
    has = top >= min_snr * noise
    rows, k, bg, noise, top = rows[has], k[has], bg[has], noise[has], top[has]
    half = np.zeros(len(rows))
    if saturation is not None:
        # a clipped top: centre the window on the plateau, not on its first pixel
        srow = np.flatnonzero(raw[rows, k] >= saturation)
        if srow.size:
            clip = raw[rows[srow]] >= saturation
            left = np.argmax(clip, axis=1)
            right = P - 1 - np.argmax(clip[:, ::-1], axis=1)
            k[srow] = (left + right) // 2
            half[srow] = 0.5 * ((left + right) % 2)
    if half_window is None:
        h = _auto_half_window(raw, rows, k, bg, noise, P)
    else:
        h = int(half_window)
    offs = np.arange(-h, h + 1)
    idx = k[:, None] + offs
    inside = (idx >= 0) & (idx < P)
    W = raw[rows[:, None], np.clip(idx, 0, P - 1)].astype(float)
    sat_px = (W >= saturation) if saturation is not None else np.zeros_like(inside)
    saturated = sat_px.any(axis=1) if len(rows) else np.zeros(0, bool)
    Y = W - bg[:, None]
    yl, y0, yr = Y[:, h - 1], Y[:, h], Y[:, h + 1]
    edge = (k == 0) | (k == P - 1)
    width = np.full(len(rows), np.nan)
    amp = top.copy()
    w = np.where(inside, np.clip(Y, 0.0, None), 0.0)
    centroid = (w * offs).sum(axis=1) / np.maximum(w.sum(axis=1), 1e-300)
    if estimator == "parabola":
        d = _three_point(yl, y0, yr)
        u = k + d
        amp = _vertex(yl, y0, yr, d)
    elif estimator == "centroid":
        u = k + centroid
    else:
        lo = np.maximum(noise, 1e-300)
        ll, l0, lr = (np.log(np.maximum(y, lo)) for y in (yl, y0, yr))
        d = _three_point(ll, l0, lr)
        d = np.where(half > 0, half, d)
        u = k + d
        amp = np.exp(_vertex(ll, l0, lr, d))
        if estimator == "fit":
            with np.errstate(divide="ignore", invalid="ignore"):
                s2 = -1.0 / (ll - 2.0 * l0 + lr)
            sig0 = np.sqrt(np.where(np.isfinite(s2) & (s2 > 0.09), s2, 1.0))
            sig0 = np.clip(sig0, 0.5, h)
            u_fit, a_fit, s_fit, ok = _gauss_fit(Y, offs, inside, d, y0, sig0, iterations, h)
            u = np.where(ok, k + u_fit, k + centroid)
            amp = np.where(ok & ~saturated, a_fit, amp)
            width = np.where(ok, s_fit, np.nan)
    # a clipped top carries no shape: saturated frames are located by the centroid
    u = np.where(saturated, k + centroid, u)
    u = np.where(edge, k.astype(float), u)
    return Peaks(rows, u.astype(float), amp, saturated.astype(bool), top / noise, width)


def _gauss_fit(Y, x, mask, mu0, a0, s0, iterations, h):
    """Gauss–Newton for ``y = a exp(−(x−μ)²/2σ²) + b`` per row, weights ``mask``."""
    n = len(Y)
    p = np.stack([a0, mu0, s0, np.zeros(n)], axis=1)      # a, μ, σ, b
    m = mask.astype(float)
    for _ in range(iterations):
        a, mu, s, b = p[:, 0:1], p[:, 1:2], p[:, 2:3], p[:, 3:4]
        z = (x - mu) / s
        g = np.exp(-0.5 * z * z)
        r = (Y - (a * g + b)) * m
        gm = g * m
        J = np.stack([gm, a * gm * z / s, a * gm * z * z / s, m], axis=1)    # (n, 4, w)
        JtJ = J @ J.transpose(0, 2, 1)
        JtJ += 1e-9 * np.eye(4) * np.trace(JtJ, axis1=1, axis2=2)[:, None, None]
        Jtr = (J @ r[..., None])[..., 0]
        try:
            dp = np.linalg.solve(JtJ, Jtr[..., None])[..., 0]
        except np.linalg.LinAlgError:
            dp = np.zeros_like(p)
        dp = np.where(np.isfinite(dp), dp, 0.0)
        dp[:, 1] = np.clip(dp[:, 1], -0.5, 0.5)
        p = p + dp
        p[:, 2] = np.clip(p[:, 2], 0.3, 2.0 * h)
    # the brightest pixel of a wide, noisy image can sit > 1 px off its centre
    ok = (np.abs(p[:, 1]) <= 0.5 * h) & (p[:, 0] > 0) & np.all(np.isfinite(p), axis=1)
    return p[:, 1], p[:, 0], p[:, 2], ok


# --------------------------------------------------------------------------- simulation


def simulate_lines(u, amplitude, width, pixels: int = 2048, background: float = 60.0,
                   read_noise: float = 3.0, gain: float = 1.0, bits: int | None = 12,
                   rng=None) -> np.ndarray:
    """Line-CCD frames of one LED image each: ``(F, pixels)``.

    The LED image is a Gaussian of σ ``width`` px integrated over each pixel,
    ``amplitude`` counts at its peak (before integration), centred at ``u`` (px; NaN =
    no LED in that frame), on ``background`` counts, with shot noise (``gain``
    electrons per count) and ``read_noise`` counts; quantised and clipped to
    ``bits`` (uint16 output) or left as float64 when ``bits`` is None.
    """
    from scipy.special import erf
    rng = np.random.default_rng() if rng is None else rng
    u = np.atleast_1d(np.asarray(u, float))
    F = len(u)
    amplitude = np.broadcast_to(np.asarray(amplitude, float), (F,))
    width = np.broadcast_to(np.asarray(width, float), (F,))
    x = np.arange(pixels, dtype=float)
    lit = np.isfinite(u)
    sig = np.full((F, pixels), float(background))
    if lit.any():
        s = width[lit, None] * np.sqrt(2.0)
        d = x - u[lit, None]
        # pixel-integrated Gaussian, normalised so the continuous peak is `amplitude`
        area = 0.5 * (erf((d + 0.5) / s) - erf((d - 0.5) / s))
        sig[lit] += amplitude[lit, None] * area * np.sqrt(2.0 * np.pi) * width[lit, None]
    sig = sig + rng.normal(size=sig.shape) * np.sqrt(np.maximum(sig, 0) / gain + read_noise ** 2)
    if bits is None:
        return sig
    return np.clip(np.rint(sig), 0, 2 ** bits - 1).astype(np.uint16)
