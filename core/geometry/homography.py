"""Plane homography: normalised DLT and maximum-likelihood refinement (seed 000 eq. 4).

``H`` maps plane coordinates ``(X, Y, 1)`` (mm) to ideal image pixels ``(u, v, 1)``
up to scale; it is stored with ``H[2, 2] = 1``.  The ML estimate minimises
``Σ (m_i − m̂_i)ᵀ Λ⁻¹ (m_i − m̂_i)`` with ``Λ = σ² I`` (eq. 4), i.e. the image-space
reprojection error, by Levenberg–Marquardt on the 8 degrees of freedom, started
from the normalised (Hartley) DLT.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from core.io.errors import InputError


def apply(H, xy) -> np.ndarray:
    """Map ``(..., 2)`` points through the homography ``H`` (3×3)."""
    H = np.asarray(H, float)
    xy = np.asarray(xy, float)
    x, y = xy[..., 0], xy[..., 1]
    w = H[2, 0] * x + H[2, 1] * y + H[2, 2]
    u = (H[0, 0] * x + H[0, 1] * y + H[0, 2]) / w
    v = (H[1, 0] * x + H[1, 1] * y + H[1, 2]) / w
    return np.stack([u, v], axis=-1)


def normalizing_transform(p) -> np.ndarray:
    """Hartley normalisation of ``(n, 2)`` points: centroid to 0, mean distance √2."""
    p = np.asarray(p, float)
    c = p.mean(axis=0)
    d = np.mean(np.hypot(*(p - c).T))
    s = np.sqrt(2.0) / d if d > 0 else 1.0
    return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1.0]])


def check_points(xy, uv, file: str | None = None, what: str = "points") -> None:
    """Refuse fewer than 4 correspondences, non-finite values, or a degenerate layout."""
    xy, uv = np.asarray(xy, float), np.asarray(uv, float)
    if len(xy) < 4:
        raise InputError(f"{len(xy)} {what}; a homography needs at least 4 (the nine-point "
                         "layout gives 9)", file)
    if not (np.all(np.isfinite(xy)) and np.all(np.isfinite(uv))):
        raise InputError(f"{what} hold NaN or infinite coordinates", file)
    for name, p in (("plane", xy), ("image", uv)):
        c = p - p.mean(0)
        sv = np.linalg.svd(c, compute_uv=False)
        if sv[1] < 1e-9 * max(sv[0], 1e-300) or sv[0] == 0:
            raise InputError(f"the {name} coordinates of the {what} are collinear; points "
                             "spread over the plane are needed", file)


def dlt(xy, uv) -> np.ndarray:
    """Normalised DLT homography plane → image from ≥ 4 correspondences (H[2,2] = 1)."""
    xy, uv = np.asarray(xy, float), np.asarray(uv, float)
    Tp, Ti = normalizing_transform(xy), normalizing_transform(uv)
    p = xy @ Tp[:2, :2].T + Tp[:2, 2]
    q = uv @ Ti[:2, :2].T + Ti[:2, 2]
    n = len(p)
    A = np.zeros((2 * n, 9))
    A[0::2, 0:2], A[0::2, 2] = p, 1.0
    A[0::2, 6:8] = -q[:, :1] * p
    A[0::2, 8] = -q[:, 0]
    A[1::2, 3:5], A[1::2, 5] = p, 1.0
    A[1::2, 6:8] = -q[:, 1:] * p
    A[1::2, 8] = -q[:, 1]
    _, _, Vt = np.linalg.svd(A)
    Hn = Vt[-1].reshape(3, 3)
    H = np.linalg.solve(Ti, Hn @ Tp)
    return H / H[2, 2]


@dataclass(frozen=True)
class HomographyFit:
    """An ML homography with its residuals.

    ``residuals``: ``(n, 2)`` image residuals (observed − predicted, px);
    ``sigma_hat``: noise 1σ estimated from them (``√(RSS / (2n − 8))``, px), NaN for 4
    points; ``covariance``: 8×8 covariance of ``H.ravel()[:8]`` for noise ``sigma``.
    """

    H: np.ndarray
    residuals: np.ndarray = field(repr=False)
    rms: float
    sigma_hat: float
    sigma: float
    covariance: np.ndarray = field(repr=False)
    iterations: int

    def as_dict(self) -> dict:
        return {"H": self.H.tolist(), "rms_px": self.rms, "sigma_hat_px": self.sigma_hat,
                "sigma_px": self.sigma, "residuals_px": self.residuals.tolist(),
                "iterations": self.iterations}


def _jacobian(h8, p):
    """Jacobian of the projected points (2n) w.r.t. the 8 free entries (h33 = 1)."""
    H = np.append(h8, 1.0).reshape(3, 3)
    x, y = p[:, 0], p[:, 1]
    w = H[2, 0] * x + H[2, 1] * y + 1.0
    u = (H[0, 0] * x + H[0, 1] * y + H[0, 2]) / w
    v = (H[1, 0] * x + H[1, 1] * y + H[1, 2]) / w
    n = len(p)
    J = np.zeros((2 * n, 8))
    J[0::2, 0], J[0::2, 1], J[0::2, 2] = x / w, y / w, 1.0 / w
    J[0::2, 6], J[0::2, 7] = -u * x / w, -u * y / w
    J[1::2, 3], J[1::2, 4], J[1::2, 5] = x / w, y / w, 1.0 / w
    J[1::2, 6], J[1::2, 7] = -v * x / w, -v * y / w
    return J, np.stack([u, v], -1)


def fit_ml(xy, uv, sigma: float | None = None, H0=None) -> HomographyFit:
    """Maximum-likelihood homography (eq. 4 with Λ = σ²I), LM started from the DLT.

    The optimisation runs in Hartley-normalised coordinates (for conditioning) with
    the residuals weighted back to pixels, so the criterion is exactly eq. (4).
    ``sigma`` (px) only scales the reported covariance; when ``None`` the residual
    estimate is used.
    """
    xy, uv = np.asarray(xy, float), np.asarray(uv, float)
    check_points(xy, uv)
    H0 = dlt(xy, uv) if H0 is None else np.asarray(H0, float) / H0[2, 2]
    Tp, Ti = normalizing_transform(xy), normalizing_transform(uv)
    s_img = Ti[0, 0]
    p = xy @ Tp[:2, :2].T + Tp[:2, 2]
    q = uv @ Ti[:2, :2].T + Ti[:2, 2]
    Hn0 = Ti @ H0 @ np.linalg.inv(Tp)
    Hn0 = Hn0 / Hn0[2, 2]

    def fun(h8):
        _, pred = _jacobian(h8, p)
        return (pred - q).ravel() / s_img

    def jac(h8):
        return _jacobian(h8, p)[0] / s_img

    sol = least_squares(fun, Hn0.ravel()[:8], jac=jac, method="lm",
                        xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=200)
    Hn = np.append(sol.x, 1.0).reshape(3, 3)
    H = np.linalg.solve(Ti, Hn @ Tp)
    H = H / H[2, 2]
    pred = apply(H, xy)
    res = uv - pred
    n = len(xy)
    rss = float(np.sum(res**2))
    sigma_hat = float(np.sqrt(rss / (2 * n - 8))) if n > 4 else float("nan")
    s = sigma if sigma is not None else sigma_hat
    # covariance of the pixel-space parameters: J in pixel parameters, by re-linearising
    Jp, _ = _jacobian(H.ravel()[:8], xy)
    try:
        cov = (s**2 if np.isfinite(s) else np.nan) * np.linalg.inv(Jp.T @ Jp)
    except np.linalg.LinAlgError:
        cov = np.full((8, 8), np.nan)
    return HomographyFit(H, res, float(np.sqrt(rss / n)), sigma_hat,
                         float(s) if s is not None else float("nan"), cov, int(sol.nfev))


def estimate_sigma(ids, uv) -> tuple[float, int]:
    """Feature-extraction noise 1σ (px) from repeated extractions of the same points.

    ``ids``: ``(m,)`` point ids, ``uv``: ``(m, 2)``; each id extracted several times.
    Returns the pooled per-coordinate standard deviation and its degrees of freedom.
    """
    ids = np.asarray(ids)
    uv = np.asarray(uv, float)
    ss, dof = 0.0, 0
    for i in np.unique(ids):
        g = uv[ids == i]
        if len(g) > 1:
            ss += float(np.sum((g - g.mean(0)) ** 2))
            dof += 2 * (len(g) - 1)
    if dof == 0:
        raise InputError("no point was extracted twice; repeated extractions of the same "
                         "points are needed to measure sigma")
    return float(np.sqrt(ss / dof)), dof
