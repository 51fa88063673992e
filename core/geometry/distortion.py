"""One-parameter radial distortion of seed 000 eq. (3) (also Tsai's model).

Pixels ``(u, v)`` (u right, v down, origin at the centre of the top-left pixel).
With distortion centre ``c`` and real (distorted, as extracted) offset
``d = (u, v) − c``, the ideal (distortion-free) point is::

    ideal = c + d · (1 + k1 · |d|²)          (seed 000 eq. 3)

``k1`` is in px⁻² (about 1e-8 for a few pixels at the corner of a 1280×1024 image).
:func:`undistort` is that formula; :func:`distort` inverts it by Newton's method on
the radial cubic ``k1 r³ + r − ρ = 0``.
"""

from __future__ import annotations

import numpy as np

from core.io.errors import InputError


def undistort(uv, k1: float, center) -> np.ndarray:
    """Real pixels ``(..., 2)`` → ideal pixels (seed 000 eq. 3), exact and vectorised."""
    uv = np.asarray(uv, dtype=float)
    c = np.asarray(center, dtype=float)
    d = uv - c
    r2 = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]
    return c + d * (1.0 + k1 * r2)[..., None]


def distort(uv_ideal, k1: float, center, iterations: int = 8) -> np.ndarray:
    """Ideal pixels ``(..., 2)`` → real pixels: the inverse of :func:`undistort`.

    Solves ``r (1 + k1 r²) = ρ`` for the real radius ``r`` of each point (ρ its ideal
    radius) by Newton from ``r = ρ``; 8 steps reach machine precision for
    ``|k1| ρ² < 0.2``.  Raises ``ValueError`` where the model is not invertible
    (``1 + 3 k1 r² ≤ 0``, a fold of the lens model).
    """
    e = np.asarray(uv_ideal, dtype=float) - np.asarray(center, dtype=float)
    rho = np.hypot(e[..., 0], e[..., 1])
    r = rho.copy()
    if k1 != 0.0:
        for _ in range(iterations):
            r2 = r * r
            fp = 1.0 + 3.0 * k1 * r2
            if np.any(fp <= 0):
                raise ValueError("radial model folds over (1 + 3 k1 r² ≤ 0): k1 too large "
                                 "for these radii")
            r = r - (r * (1.0 + k1 * r2) - rho) / fp
    scale = np.where(rho > 0, r / np.where(rho > 0, rho, 1.0), 1.0)
    return np.asarray(center, dtype=float) + e * scale[..., None]


def check_invertible(k1: float, r_max: float, file: str | None = None) -> None:
    """Refuse a ``k1`` whose model folds inside the image (``1 + 3 k1 r_max² ≤ 0``)."""
    if not np.isfinite(k1) or 1.0 + 3.0 * k1 * r_max * r_max <= 0.05:
        raise InputError(f"radial distortion k1 = {k1:g} px^-2 folds the image within radius "
                         f"{r_max:.0f} px; the points do not fit a radial model", file)


# --------------------------------------------------------------------------- Brown model
def brown_distort_normalized(xn, k1: float, k2: float = 0.0) -> np.ndarray:
    """OpenCV's radial-only model on normalised coordinates: ``x_d = x_n (1 + k1 r² + k2 r⁴)``."""
    xn = np.asarray(xn, dtype=float)
    r2 = xn[..., 0] ** 2 + xn[..., 1] ** 2
    return xn * (1.0 + k1 * r2 + k2 * r2 * r2)[..., None]


def brown_undistort_normalized(xd, k1: float, k2: float = 0.0, iterations: int = 10) -> np.ndarray:
    """Inverse of :func:`brown_distort_normalized` by Newton on the radius.

    (``cv2.undistortPoints`` is a fixed-point iteration, wrong by pixels for strong
    distortion; see PITFALLS.md.)
    """
    xd = np.asarray(xd, dtype=float)
    rd = np.hypot(xd[..., 0], xd[..., 1])
    r = rd.copy()
    for _ in range(iterations):
        r2 = r * r
        f = r * (1.0 + k1 * r2 + k2 * r2 * r2) - rd
        fp = 1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r2 * r2
        r = r - f / np.where(np.abs(fp) < 1e-12, 1e-12, fp)
    scale = np.where(rd > 0, r / np.where(rd > 0, rd, 1.0), 1.0)
    return xd * scale[..., None]
