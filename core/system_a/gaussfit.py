"""Least-squares fits of a rotated elliptical Gaussian on a tilted-plane background.

Model of a window's grey levels at pixel offsets ``(x, y)`` (px from the window
centre, x right, y down)::

    m(x, y) = b0 + bx·x + by·y + A · exp(−½ dᵀ Σ⁻¹ d),   d = (x − x0, y − y0)

with ``Σ⁻¹ = [[a, b], [b, c]]`` (px⁻²).  Pixels with weight 0 (saturated, outside the
image, on a known feature mark) are left out of the sum of squares.

* :func:`fit_batch` — Levenberg–Marquardt on all nine parameters
  ``(x0, y0, A, a, b, c, b0, bx, by)``, vectorised over a batch of equal-sized
  windows with a fixed number of iterations (the spot tracker's sub-pixel step; its
  start comes from the previous frame, so a few iterations converge).
* :func:`reference_fit` — the same model parameterised by the axes and the angle of
  the ellipse, solved to convergence by ``scipy.optimize.least_squares``, one window
  at a time: the slow reference the tracker is measured against.
* :func:`fit_mark` — one compact mark near a given pixel (the wall wizard's click):
  the brightest blob-scale response there, then :func:`fit_batch` to convergence with
  the pixels the model does not explain (a neighbouring mark or plumb-line dot, the
  dark line itself) found from the residuals and left out, in a window sized to the
  mark.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

#: parameter order of :func:`fit_batch`
PARAMS = ("x0", "y0", "A", "a", "b", "c", "b0", "bx", "by")


@functools.lru_cache(maxsize=64)
def _grid(h: int, w: int):
    """Pixel offsets ``X``, ``Y`` (h·w,) of an h × w window from its centre and the
    rows ``(1, X, Y)`` (3, h·w) of the background plane's derivatives (read-only)."""
    y, x = np.mgrid[:h, :w]
    X = (x - (w - 1) / 2).ravel().astype(float)
    Y = (y - (h - 1) / 2).ravel().astype(float)
    C = np.stack([np.ones_like(X), X, Y])
    for a in (X, Y, C):
        a.flags.writeable = False
    return X, Y, C


def _model(p, X, Y, jac: bool = True):
    """Model ``m`` (S, P) at parameters ``p`` (S, 9) and, with ``jac``, its derivatives
    with respect to the Gaussian's six parameters ``x0 … c``, as rows ``(S, 6, P)``
    (those with respect to ``b0, bx, by`` are the constant rows ``1, X, Y``)."""
    dx = X[None] - p[:, 0:1]
    dy = Y[None] - p[:, 1:2]
    a, b, c = p[:, 3:4], p[:, 4:5], p[:, 5:6]
    ex = a * dx + b * dy                           # (Σ⁻¹ d)ₓ
    ey = b * dx + c * dy                           # (Σ⁻¹ d)ᵧ
    g = np.exp(-0.5 * (dx * ex + dy * ey))
    Ag = p[:, 2:3] * g
    m = p[:, 6:7] + p[:, 7:8] * X[None] + p[:, 8:9] * Y[None] + Ag
    if not jac:
        return m, None
    J = np.empty((len(p), 6, X.size))
    np.multiply(Ag, ex, out=J[:, 0])
    np.multiply(Ag, ey, out=J[:, 1])
    J[:, 2] = g
    Agdx = Ag * dx
    np.multiply(Agdx, dx, out=J[:, 3])
    J[:, 3] *= -0.5
    np.multiply(Agdx, dy, out=J[:, 4])
    J[:, 4] *= -1.0
    Agdy = Ag * dy
    np.multiply(Agdy, dy, out=J[:, 5])
    J[:, 5] *= -0.5
    return m, J


def _valid(p) -> np.ndarray:
    return (p[:, 3] > 0) & (p[:, 5] > 0) & (p[:, 3] * p[:, 5] > p[:, 4] ** 2) & \
        np.all(np.isfinite(p), axis=1)


def fit_batch(z, w, p0, iterations: int = 5):
    """Fit the model to windows ``z`` (S, h, w) with weights ``w`` (S, h, w) from
    starts ``p0`` (S, 9) (order :data:`PARAMS`, centre offsets relative to the window
    centre).  Returns ``(p, rms, ok)``: parameters (S, 9), weighted RMS residual (S,)
    and a flag that the fit is a proper Gaussian (positive-definite ``Σ⁻¹``, finite).

    Each iteration is a Levenberg–Marquardt step on the normal equations
    ``(JᵀWJ + λ diag(JᵀWJ)) δ = JᵀW r``; the plane's three columns of ``J`` are the
    constant ``1, X, Y``, so their block of ``JᵀWJ`` is formed once per fit.
    """
    S, h, wd = z.shape
    X, Y, C = _grid(h, wd)
    zf = z.reshape(S, -1).astype(float)
    wf = w.reshape(S, -1).astype(float)
    p = np.array(p0, float, copy=True)
    m, J = _model(p, X, Y)
    r = zf - m
    cost = ((wf * r) * r).sum(1)
    lam = np.full(S, 1e-3)
    eye = np.eye(9)
    H = np.empty((S, 9, 9))
    H[:, 6:, 6:] = (wf[:, None, :] * C[None]) @ C.T       # the plane's block: fixed
    gr = np.empty((S, 9))
    for it in range(iterations):
        JW = J * wf[:, None, :]
        H[:, :6, :6] = JW @ J.transpose(0, 2, 1)
        H[:, :6, 6:] = JW @ C.T
        H[:, 6:, :6] = H[:, :6, 6:].transpose(0, 2, 1)
        wr = wf * r
        gr[:, :6] = (J @ wr[..., None])[..., 0]
        gr[:, 6:] = wr @ C.T
        D = H * eye
        try:
            step = np.linalg.solve(H + lam[:, None, None] * D + 1e-12 * eye,
                                   gr[..., None])[..., 0]
        except np.linalg.LinAlgError:
            break
        pn = p + step
        last = it == iterations - 1                    # no Jacobian needed after the last
        mn, Jn = _model(pn, X, Y, jac=not last)
        rn = zf - mn
        cn = ((wf * rn) * rn).sum(1)
        better = (cn < cost) & _valid(pn)
        if better.all():
            p, r, cost = pn, rn, cn
            if not last:
                J = Jn
        else:
            p[better], r[better], cost[better] = pn[better], rn[better], cn[better]
            if not last:
                J[better] = Jn[better]
        lam = np.where(better, lam * 0.2, lam * 10.0)
    n = np.maximum(wf.sum(1) - 9, 1)
    return p, np.sqrt(cost / n), _valid(p)


def shape_of(p) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """σ major, σ minor (px) and the major axis angle (rad from +u towards +v) of fitted
    parameters ``p`` (S, 9)."""
    a, b, c = p[:, 3], p[:, 4], p[:, 5]
    with np.errstate(all="ignore"):       # not a proper Gaussian: NaN, judged by the caller
        det = a * c - b * b
        sxx, sxy, syy = c / det, -b / det, a / det            # Σ = (Σ⁻¹)⁻¹
        tr, dd = sxx + syy, np.sqrt(np.maximum(((sxx - syy) / 2) ** 2 + sxy ** 2, 0))
        l1, l2 = tr / 2 + dd, np.maximum(tr / 2 - dd, 0)
        return np.sqrt(l1), np.sqrt(l2), 0.5 * np.arctan2(2 * sxy, sxx - syy)


def inverse_cov(sig_major, sig_minor, angle) -> np.ndarray:
    """``(a, b, c)`` of ``Σ⁻¹`` for ellipses given by their axes and angle, (S, 3)."""
    cs, sn = np.cos(angle), np.sin(angle)
    i1, i2 = 1.0 / np.square(sig_major), 1.0 / np.square(sig_minor)
    return np.stack([i1 * cs * cs + i2 * sn * sn, (i1 - i2) * cs * sn,
                     i1 * sn * sn + i2 * cs * cs], axis=-1)


def reference_fit(z, w, start) -> np.ndarray:
    """The reference estimator: least squares of the model (ellipse by its 1σ axes
    ``s1, s2`` and angle ``θ``) over the pixels with ``w > 0`` of one window ``z``
    (h, w), to convergence (``scipy.optimize.least_squares``, trust region).
    ``start``: ``(x0, y0, A, s1, s2, θ, b0)``.  Returns ``(x0, y0, A, s1, s2, θ, b0,
    bx, by)``, offsets from the window centre."""
    from scipy.optimize import least_squares

    h, wd = z.shape
    X, Y, _ = _grid(h, wd)
    keep = w.ravel() > 0
    X, Y, zz = X[keep], Y[keep], z.ravel()[keep].astype(float)

    def resid(q):
        x0, y0, A, s1, s2, th, b0, bx, by = q
        cs, sn = np.cos(th), np.sin(th)
        dx, dy = X - x0, Y - y0
        u1, u2 = cs * dx + sn * dy, -sn * dx + cs * dy
        return b0 + bx * X + by * Y + A * np.exp(-0.5 * ((u1 / s1) ** 2 + (u2 / s2) ** 2)) - zz

    q0 = np.r_[np.asarray(start, float)[:7], 0.0, 0.0]
    res = least_squares(resid, q0, method="trf", x_scale="jac", xtol=1e-12, ftol=1e-12,
                        gtol=1e-12, max_nfev=2000)
    return res.x


def window(img, cu: int, cv: int, h: int):
    """(2h+1)² window of ``img`` centred on pixel (cu, cv), zero-padded outside the
    image, and its in-image mask."""
    H, W = img.shape
    n = 2 * h + 1
    z = np.zeros((n, n), np.float32)
    m = np.zeros((n, n), bool)
    u0, v0 = cu - h, cv - h
    a0, a1, b0, b1 = max(u0, 0), min(u0 + n, W), max(v0, 0), min(v0 + n, H)
    if a0 < a1 and b0 < b1:
        z[b0 - v0:b1 - v0, a0 - u0:a1 - u0] = img[b0:b1, a0:a1]
        m[b0 - v0:b1 - v0, a0 - u0:a1 - u0] = True
    return z, m


@dataclass(frozen=True)
class MarkFit:
    """:func:`fit_mark`'s result: centre ``(u, v)`` px, amplitude ``A`` above the
    background plane (grey levels), the ellipse's 1σ axes ``sigma`` (major, minor) px,
    the residual noise 1σ of the pixels kept, the number of pixels left out as not the
    mark's, and ``ok`` (a proper Gaussian, centred in its window)."""

    u: float
    v: float
    A: float
    sigma: tuple[float, float]
    noise: float
    n_rejected: int
    ok: bool


def _plane_removed(z, m):
    """``z`` minus the least-squares plane through its in-image border pixels."""
    n = z.shape[0]
    yy, xx = np.mgrid[:n, :n]
    b = m.copy()
    b[1:-1, 1:-1] = False
    A = np.c_[np.ones(b.sum()), xx[b], yy[b]]
    c, *_ = np.linalg.lstsq(A, z[b].astype(float), rcond=None)
    return z - (c[0] + c[1] * xx + c[2] * yy)


def fit_mark(img, u: float, v: float, search: int = 6, reject_k: float = 4.0,
             rounds: int = 3, iterations: int = 40) -> MarkFit:
    """The compact bright mark nearest in brightness-weighted terms to ``(u, v)`` px.

    1. **where**: in the ``(2·search+1)²`` window around the click, the maximum of the
       window minus its border plane, blurred (σ 1 px): the mark's pixel;
    2. **start**: its amplitude and its width from the second moments of the positive
       part within 3 px;
    3. **fit**: :func:`fit_batch` (rotated elliptical Gaussian + tilted plane) in a
       window of half-size ``clip(ceil(3.5 σ), 4, 16)`` px centred on that pixel,
       ``iterations`` LM steps; then ``rounds`` times: the pixels whose residual exceeds
       ``reject_k`` × the residuals' robust σ (MAD; at least 0.3 grey levels, the
       quantisation, and 1 % of the amplitude) — a neighbouring mark, a plumb-line
       dot, the dark line through the window, a saturated plateau — get weight 0 and the
       fit is repeated from the last parameters (pixels come back when they fit).

    Pixels as SYSTEM.md.  ``ok`` is False when the window holds nothing brighter than
    its plane, the fit is not a proper Gaussian, its centre leaves the window or its
    amplitude is under 3 × the residual noise (≥ ½ LSB); the caller decides (the
    wizard keeps its click)."""
    import cv2

    a = np.asarray(img)
    if a.ndim != 2:
        raise ValueError(f"fit_mark needs a grey (H, W) image, got shape {a.shape}")
    iu, iv = int(round(u)), int(round(v))
    z, m = window(a, iu, iv, search)
    if m.sum() < 9:
        return MarkFit(float(u), float(v), 0.0, (0.0, 0.0), 0.0, 0, False)
    r = np.where(m, _plane_removed(z, m), 0).astype(np.float32)
    sm = cv2.GaussianBlur(r, (0, 0), 1.0)
    sm[~m] = -np.inf
    pv, pu = np.unravel_index(int(np.argmax(sm)), sm.shape)
    if not sm[pv, pu] > 0:                       # nothing brighter than the plane
        return MarkFit(float(u), float(v), 0.0, (0.0, 0.0), 0.0, 0, False)
    cu, cv = iu - search + int(pu), iv - search + int(pv)
    # start shape: second moments of the positive part within 3 px of the maximum
    z3, m3 = window(a, cu, cv, 3)
    r3 = np.clip(np.where(m3, _plane_removed(z3, m3), 0), 0, None)
    yy, xx = np.mgrid[-3:4, -3:4]
    s0 = float(r3.sum())
    A0 = float(r3.max())
    s = float(np.sqrt(max((r3 * (xx ** 2 + yy ** 2)).sum() / s0 / 2, 0.25))) if s0 > 0 else 1.0
    s = min(max(s, 0.6), 6.0)
    p = None
    for _attempt in range(2):            # once more when the mark is wider than its window
        h = int(np.clip(np.ceil(3.5 * s), 4, 16))
        zf, mf = window(a, cu, cv, h)
        w = mf.astype(np.float32)
        border = np.r_[zf[0][mf[0]], zf[-1][mf[-1]], zf[:, 0][mf[:, 0]], zf[:, -1][mf[:, -1]]]
        b0 = float(np.median(border))
        p = np.array([[0.0, 0.0, max(A0, 1.0), 1 / s ** 2, 0.0, 1 / s ** 2, b0, 0.0, 0.0]]) \
            if p is None else p
        X, Y, _ = _grid(2 * h + 1, 2 * h + 1)
        zz = zf.astype(float).ravel()
        rejected = np.zeros(zz.size, bool)
        for k in range(rounds + 1):
            with np.errstate(all="ignore"):
                p, _rms, ok = fit_batch(zf[None], w[None], p, iterations)
            res = zz - _model(p, X, Y, jac=False)[0][0]
            keep = mf.ravel()
            if k == rounds:
                break
            d = res[keep & ~rejected]
            sig = max(1.4826 * float(np.median(np.abs(d - np.median(d)))),
                      0.3, 0.01 * abs(float(p[0, 2])))   # floor: quantisation, 1 % of A
            rejected = keep & (np.abs(res) > reject_k * sig)
            w = (mf.ravel() & ~rejected).astype(np.float32).reshape(w.shape)
        s1, s2, _ = shape_of(p)
        if not (np.isfinite(s1[0]) and 3.5 * s1[0] > h + 0.5 and h < 16):
            break
        # re-centre the window on the fit and widen it
        cu, cv = cu + int(round(p[0, 0])), cv + int(round(p[0, 1]))
        p[0, :2] -= np.round(p[0, :2])
        s = float(s1[0])
    keep = (w.ravel() > 0)
    d = res[keep]
    noise = 1.4826 * float(np.median(np.abs(d - np.median(d)))) if d.size else 0.0
    ok = bool(ok[0]) and bool(np.all(np.abs(p[0, :2]) <= h)) and \
        p[0, 2] > 3 * max(noise, 0.5)            # above the noise (½ LSB at least)
    return MarkFit(float(cu + p[0, 0]), float(cv + p[0, 1]), float(p[0, 2]),
                   (float(s1[0]), float(s2[0])), noise, int(rejected.sum()), ok)
