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
"""

from __future__ import annotations

import numpy as np

#: parameter order of :func:`fit_batch`
PARAMS = ("x0", "y0", "A", "a", "b", "c", "b0", "bx", "by")


def _grid(h: int, w: int):
    y, x = np.mgrid[:h, :w]
    return (x - (w - 1) / 2).ravel().astype(float), (y - (h - 1) / 2).ravel().astype(float)


def _model(p, X, Y, jac: bool = True):
    dx = X[None] - p[:, 0:1]
    dy = Y[None] - p[:, 1:2]
    a, b, c = p[:, 3:4], p[:, 4:5], p[:, 5:6]
    g = np.exp(-0.5 * (a * dx * dx + 2 * b * dx * dy + c * dy * dy))
    Ag = p[:, 2:3] * g
    m = p[:, 6:7] + p[:, 7:8] * X[None] + p[:, 8:9] * Y[None] + Ag
    if not jac:
        return m, None
    J = np.empty(m.shape + (9,))
    J[..., 0] = Ag * (a * dx + b * dy)
    J[..., 1] = Ag * (b * dx + c * dy)
    J[..., 2] = g
    J[..., 3] = -0.5 * Ag * dx * dx
    J[..., 4] = -Ag * dx * dy
    J[..., 5] = -0.5 * Ag * dy * dy
    J[..., 6] = 1.0
    J[..., 7] = X[None]
    J[..., 8] = Y[None]
    return m, J


def _valid(p) -> np.ndarray:
    return (p[:, 3] > 0) & (p[:, 5] > 0) & (p[:, 3] * p[:, 5] > p[:, 4] ** 2) & \
        np.all(np.isfinite(p), axis=1)


def fit_batch(z, w, p0, iterations: int = 5):
    """Fit the model to windows ``z`` (S, h, w) with weights ``w`` (S, h, w) from
    starts ``p0`` (S, 9) (order :data:`PARAMS`, centre offsets relative to the window
    centre).  Returns ``(p, rms, ok)``: parameters (S, 9), weighted RMS residual (S,)
    and a flag that the fit is a proper Gaussian (positive-definite ``Σ⁻¹``, finite).
    """
    S, h, wd = z.shape
    X, Y = _grid(h, wd)
    zf = z.reshape(S, -1).astype(float)
    wf = w.reshape(S, -1).astype(float)
    p = np.array(p0, float, copy=True)
    m, J = _model(p, X, Y)
    r = zf - m
    cost = ((wf * r) * r).sum(1)
    lam = np.full(S, 1e-3)
    eye = np.eye(9)
    for _ in range(iterations):
        JW = J * wf[..., None]
        JWt = JW.transpose(0, 2, 1)
        Hm = JWt @ J
        g = (JWt @ r[..., None])[..., 0]
        D = Hm * eye
        try:
            step = np.linalg.solve(Hm + lam[:, None, None] * D + 1e-12 * eye, g[..., None])[..., 0]
        except np.linalg.LinAlgError:
            break
        pn = p + step
        mn, Jn = _model(pn, X, Y)
        rn = zf - mn
        cn = ((wf * rn) * rn).sum(1)
        better = (cn < cost) & _valid(pn)
        p[better], J[better], r[better], cost[better] = pn[better], Jn[better], rn[better], cn[better]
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
    X, Y = _grid(h, wd)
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
