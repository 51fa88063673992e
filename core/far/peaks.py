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
4. a clipped top is read from the signal, never from its data type (the same
   numbers as ``uint16`` or ``float32`` give the same peaks): a run of ≥ 3 equal
   samples at the frame's maximum, or of 2 at the batch's highest value, or (option
   ``full_scale``) a maximum at the ADC's full scale.  Such frames are flagged and
   located by a Gaussian + background fit to the *unclipped* samples around the
   plateau (inverse-variance weights for shot noise; start from a log-parabola
   through the flanks; Gauss–Newton in ln a, which the clipped top makes
   exponential in σ).  On frames clipped 2–6× over full scale this reaches the
   Cramér–Rao bound of those samples (0.012 px at 1 e⁻/count, 0.006 px at 4 e⁻/count)
   where the plateau centroid gave 0.077 px (``docs/benchmarks.md``).

Pixel coordinates follow the project convention: 0 is the centre of the first pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ESTIMATORS = ("fit", "gauss3", "parabola", "centroid")
DEFAULT_ESTIMATOR = "fit"
#: longest plateau (samples) looked for at a frame's maximum
_MAX_RUN = 32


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


def clipped_top(raw, rows, k, full_scale: float | None = None, max_run: int = _MAX_RUN):
    """Which frames have a clipped top, read from the signal.

    ``raw`` ``(F, P)``; ``rows``/``k`` the frames with a peak and their (first) brightest
    pixel.  A frame is clipped when its maximum is held by a run of ≥ 3 equal samples,
    or of 2 equal samples at the batch's highest value (an ADC clips every frame at the
    same level; two equal samples at a noisy top happen by chance, three do not), or —
    with ``full_scale`` — when its maximum reaches ``full_scale``.  Returns ``(flag,
    run, level)``: the flag, the plateau's length from ``k`` (samples) and the level at or
    above which a sample is clipped (per frame; ``inf`` where not clipped).
    """
    n = len(rows)
    P = raw.shape[1]
    if not n:
        return np.zeros(0, bool), np.zeros(0, np.int64), np.zeros(0)
    top = raw[rows, k]
    offs = np.arange(max_run)
    idx = k[:, None] + offs
    eq = (raw[rows[:, None], np.minimum(idx, P - 1)] == top[:, None]) & (idx < P)
    run = np.where(eq.all(axis=1), max_run, np.argmin(eq, axis=1))
    flag = (run >= 3) | ((run >= 2) & (top == top.max()))
    level = np.where(flag, top.astype(float), np.inf)
    if full_scale is not None:
        fs = top >= full_scale
        flag |= fs
        level = np.where(fs, np.minimum(level, float(full_scale)), level)
        # the plateau at or above the full scale (samples may differ above it)
        over = (raw[rows[:, None], np.minimum(idx, P - 1)] >= full_scale) & (idx < P)
        run = np.where(fs, np.where(over.all(axis=1), max_run, np.argmin(over, axis=1)), run)
    return flag, run, level


def find_peaks(signals, estimator: str = DEFAULT_ESTIMATOR, min_snr: float = 8.0,
               half_window: int | None = None, full_scale: float | None = None,
               iterations: int = 5, saturation: float | None = None) -> Peaks:
    """Locate the brightest LED image of every frame (see the module docstring).

    ``signals`` ``(frames, pixels)`` (or one ``(pixels,)`` line), any real dtype: the
    same numbers give the same peaks whatever type holds them.  A clipped top is found
    in the signal (:func:`clipped_top`); ``full_scale`` (the ADC's full scale in signal
    units, e.g. 4095) also flags a frame whose maximum reaches it.  ``saturation`` is
    the old name of ``full_scale``.
    """
    if estimator not in ESTIMATORS:
        raise ValueError(f"estimator must be one of {ESTIMATORS}, got {estimator!r}")
    if full_scale is None:
        full_scale = saturation
    raw = np.asarray(signals)
    if raw.ndim == 1:
        raw = raw[None, :]
    if raw.ndim != 2 or raw.shape[1] < 3:
        raise ValueError(f"signals must be (frames, pixels ≥ 3), got {raw.shape}")
    F, P = raw.shape
    sub = raw[:, ::16].astype(np.float32)
    mid = sub.shape[1] // 2
    bg = np.partition(sub, mid, axis=1)[:, mid]                 # (upper) median
    noise = 1.4826 * np.partition(np.abs(sub - bg[:, None]), mid, axis=1)[:, mid]   # MAD
    # quantised data (integers in any type) cannot resolve less than half a count
    quantised = raw.dtype.kind in "iub" or bool(np.all(sub == np.rint(sub)))
    noise = np.maximum(noise, 0.5 if quantised else 1e-12).astype(float)
    bg = bg.astype(float)
    k = np.argmax(raw, axis=1)
    rows = np.arange(F)
    top = raw[rows, k].astype(float) - bg
    has = top >= min_snr * noise
    rows, k, bg, noise, top = rows[has], k[has], bg[has], noise[has], top[has]
    saturated, run, level = clipped_top(raw, rows, k, full_scale)
    ok = ~saturated
    if half_window is None:
        h = _auto_half_window(raw, rows[ok], k[ok], bg[ok], noise[ok], P) if ok.any() else None
    else:
        h = int(half_window)
    u = np.empty(len(rows))
    amp = top.copy()
    width = np.full(len(rows), np.nan)
    if saturated.any():
        s = saturated
        us, a_s, w_s, h_s = _fit_clipped(raw, rows[s], k[s], run[s], level[s], bg[s], noise[s],
                                         h, iterations, estimator)
        u[s], amp[s], width[s] = us, a_s, w_s
        h = h_s if h is None else h
    if ok.any():
        u[ok], amp[ok], width[ok] = _locate(raw, rows[ok], k[ok], bg[ok], noise[ok], top[ok],
                                            h, estimator, iterations)
    return Peaks(rows, u.astype(float), amp, saturated.astype(bool), top / noise, width)


def _window(raw, rows, centre, h):
    P = raw.shape[1]
    offs = np.arange(-h, h + 1)
    idx = centre[:, None] + offs
    inside = (idx >= 0) & (idx < P)
    W = raw[rows[:, None], np.clip(idx, 0, P - 1)].astype(float)
    return offs, inside, W


def _locate(raw, rows, k, bg, noise, top, h, estimator, iterations):
    """Unclipped frames: ``(u, amplitude, width)`` by ``estimator`` in ``k ± h``."""
    P = raw.shape[1]
    offs, inside, W = _window(raw, rows, k, h)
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
        u = k + d
        amp = np.exp(_vertex(ll, l0, lr, d))
        if estimator == "fit":
            with np.errstate(divide="ignore", invalid="ignore"):
                s2 = -1.0 / (ll - 2.0 * l0 + lr)
            sig0 = np.sqrt(np.where(np.isfinite(s2) & (s2 > 0.09), s2, 1.0))
            sig0 = np.clip(sig0, 0.5, h)
            u_fit, a_fit, s_fit, ok = _gauss_fit(Y, offs, inside, d, y0, sig0, iterations, h)
            u = np.where(ok, k + u_fit, k + centroid)
            amp = np.where(ok, a_fit, amp)
            width = np.where(ok, s_fit, np.nan)
    u = np.where(edge, k.astype(float), u)
    return u, amp, width


def _fit_clipped(raw, rows, k, run, level, bg, noise, h, iterations, estimator):
    """Clipped frames: a Gaussian + background fitted to the unclipped samples around
    the plateau (the clipped ones carry no shape, only a lower bound).  The start comes
    from a weighted log-parabola through the flanks (weights y², Caruana/Guo); the
    window reaches ``h`` beyond the plateau's ends.  ``estimator="centroid"`` keeps the
    background-subtracted centroid (unbiased for a symmetric image).
    Returns ``(u, amplitude, σ, h)``."""
    P = raw.shape[1]
    half_run = (run - 1) / 2.0
    centre = k + (run - 1) // 2
    mu0 = half_run - (run - 1) // 2               # 0 or 0.5: the plateau's middle
    if h is None:     # every frame clipped: the LED width from the flanks of a wide window
        offs, inside, W = _window(raw, rows, centre, 16)
        s0 = _flank_sigma(W - bg[:, None], offs, inside, W >= level[:, None], mu0, noise)
        good = np.isfinite(s0)
        h = int(np.clip(np.ceil(2.5 * np.median(s0[good])), 4, 16)) if good.any() else 5
    H = int(min(h + int(np.ceil(run.max() / 2.0)), 64))
    offs, inside, W = _window(raw, rows, centre, H)
    clipped = W >= level[:, None]
    Y = W - bg[:, None]
    use = inside & ~clipped
    wpos = np.where(inside, np.clip(Y, 0.0, None), 0.0)
    centroid = (wpos * offs).sum(axis=1) / np.maximum(wpos.sum(axis=1), 1e-300)
    amp = level - bg
    if estimator == "centroid":
        return centre + centroid, amp, np.full(len(rows), np.nan), h
    s0 = _flank_sigma(Y, offs, inside, clipped, mu0, noise)
    s0 = np.where(np.isfinite(s0), s0, h / 2.5)
    s0 = np.clip(s0, 0.5, H)
    # the peak that clips at `level` with a plateau of half-width half_run
    a0 = (level - bg) * np.exp(np.minimum(0.5 * ((half_run + 0.5) / s0) ** 2, 5.0))
    # shot noise: a sample's variance grows with its signal (noise² at the background)
    wt = 1.0 / np.sqrt(noise[:, None] ** 2 * (1.0 + np.clip(Y, 0.0, None) / np.maximum(bg, 1.0)[:, None]))
    u_fit, a_fit, s_fit, ok = _gauss_fit(Y, offs, use, mu0, a0, s0, max(iterations, 8), H, wt,
                                        log_amplitude=True)
    ok &= np.abs(u_fit - mu0) <= half_run + 1.0
    u = np.where(ok, centre + u_fit, centre + centroid)
    edge = (k == 0) | (k + run - 1 >= P - 1)
    u = np.where(edge, centre + mu0, u)
    return u, np.where(ok, a_fit, amp), np.where(ok, s_fit, np.nan), h


def _flank_sigma(Y, x, inside, clipped, mu0, noise):
    """σ of the weighted log-parabola ``ln y = c0 + c1 x + c2 x²`` through the samples
    that are neither clipped nor within 3 noise σ of the background (weights y²)."""
    use = inside & ~clipped & (Y > 3.0 * noise[:, None])
    w = np.where(use, Y * Y, 0.0)
    ly = np.log(np.where(use, Y, 1.0))
    xx = x - mu0[:, None] if np.ndim(mu0) else x
    X = np.stack([np.ones_like(xx), xx, xx * xx], axis=1)        # (n, 3, w)
    A = (X * w[:, None, :]) @ X.transpose(0, 2, 1)
    b = ((X * w[:, None, :]) @ ly[..., None])[..., 0]
    A += 1e-12 * np.eye(3) * np.trace(A, axis1=1, axis2=2)[:, None, None] + 1e-300 * np.eye(3)
    c = np.linalg.solve(A, b[..., None])[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        s2 = -0.5 / c[:, 2]
    enough = use.sum(axis=1) >= 3
    return np.where(enough & (s2 > 0.09) & np.isfinite(s2), np.sqrt(np.abs(s2)), np.nan)


def _gauss_fit(Y, x, mask, mu0, a0, s0, iterations, h, weight=None, log_amplitude=False):
    """Gauss–Newton for ``y = a exp(−(x−μ)²/2σ²) + b`` per row over the samples in
    ``mask``, each residual scaled by ``weight`` (1/σ of the sample; default 1).

    ``log_amplitude``: iterate on ``ln a`` instead of ``a`` (steps limited to a factor
    e).  A clipped top is extrapolated from its flanks, ``a`` grows like
    ``exp(½(plateau/σ)²)`` with σ, and in ``a`` Gauss–Newton needs 40–80 iterations
    where in ``ln a`` it needs 8 (``docs/benchmarks.md``, saturated frames)."""
    n = len(Y)
    a_start = np.log(np.maximum(a0, 1e-300)) if log_amplitude else a0
    p = np.stack([a_start, mu0, s0, np.zeros(n)], axis=1)      # a (or ln a), μ, σ, b
    m = mask.astype(float) if weight is None else mask * weight
    for _ in range(iterations):
        a, mu, s, b = p[:, 0:1], p[:, 1:2], p[:, 2:3], p[:, 3:4]
        if log_amplitude:
            a = np.exp(np.minimum(a, 700.0))
        z = (x - mu) / s
        g = np.exp(-0.5 * z * z)
        r = (Y - (a * g + b)) * m
        gm = g * m
        J = np.stack([a * gm if log_amplitude else gm, a * gm * z / s, a * gm * z * z / s, m],
                     axis=1)                                                  # (n, 4, w)
        JtJ = J @ J.transpose(0, 2, 1)
        JtJ += 1e-9 * np.eye(4) * np.trace(JtJ, axis1=1, axis2=2)[:, None, None]
        Jtr = (J @ r[..., None])[..., 0]
        try:
            dp = np.linalg.solve(JtJ, Jtr[..., None])[..., 0]
        except np.linalg.LinAlgError:
            dp = np.zeros_like(p)
        dp = np.where(np.isfinite(dp), dp, 0.0)
        dp[:, 1] = np.clip(dp[:, 1], -0.5, 0.5)
        if log_amplitude:
            dp[:, 0] = np.clip(dp[:, 0], -1.0, 1.0)
        p = p + dp
        p[:, 2] = np.clip(p[:, 2], 0.3, 2.0 * h)
    if log_amplitude:
        p[:, 0] = np.exp(np.minimum(p[:, 0], 700.0))
    # the brightest pixel of a wide, noisy image can sit > 1 px off its centre
    ok = (np.abs(p[:, 1]) <= 0.5 * h) & (p[:, 0] > 0) & np.all(np.isfinite(p), axis=1)
    return p[:, 1], p[:, 0], p[:, 2], ok


# --------------------------------------------------------------------------- simulation


def centre_bound(u, amplitude, width, gain=1.0, read_noise=3.0, full_scale=4095.0,
                 background=60.0):
    """Cramér–Rao bound (px) on the centre of each frame made by :func:`simulate_lines`
    (pixel-integrated Gaussian + background, shot noise ``gain`` e⁻/count and
    ``read_noise`` counts; ``a, μ, σ, b`` free) from its samples below ``full_scale``:
    what any unbiased estimator can reach on a clipped frame."""
    from scipy.special import erf
    x = np.arange(-24.0, 25.0)
    k = np.rint(u)

    def model(p):
        a, mu, s, b = (p[:, i:i + 1] for i in range(4))
        ss, d = s * np.sqrt(2.0), x - mu
        return b + a * 0.5 * (erf((d + 0.5) / ss) - erf((d - 0.5) / ss)) * np.sqrt(2 * np.pi) * s

    p = np.column_stack([amplitude, u - k, width, np.full(len(u), background)])
    y = model(p)
    J = []
    for i in range(4):
        dp = np.zeros_like(p)
        dp[:, i] = 1e-5 * np.maximum(1.0, np.abs(p[:, i]))
        J.append((model(p + dp) - model(p - dp)) / (2 * dp[:, i:i + 1]))
    J = np.stack(J, axis=1)                                       # (n, 4, w)
    w = np.where(y < full_scale - 0.5, 1.0 / (y / gain + read_noise ** 2), 0.0)
    F = (J * w[:, None, :]) @ J.transpose(0, 2, 1)
    return np.sqrt(np.linalg.inv(F)[:, 1, 1])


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
