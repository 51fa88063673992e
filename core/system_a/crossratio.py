"""Radial distortion ``k1`` from cross-ratio invariance (seed 000 §2.1, eq. 1–3).

Four collinear plane points keep their cross ratio
``CR = ((x1 − x3)(x2 − x4)) / ((x2 − x3)(x1 − x4))`` under the ideal projection; the
real (distorted) image points do not.  ``k1`` is the value that makes the cross ratio
of the undistorted image points equal that of the plane points, in the least-squares
sense over every 4-point subset of every collinear set.

Two forms of the equation:

* ``"paper"`` — eq. (2): one equation for the x and one for the y image coordinates.
  An image line nearly parallel to an axis makes that axis's ratio 0/0: such
  equations (spread of that coordinate below ``min_spread`` px) are dropped.
* ``"line"`` (default) — the cross ratio of the positions measured *along* the image
  line (its principal direction), well conditioned whatever the line's slope.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations
from typing import Sequence

import numpy as np
from scipy.optimize import least_squares

from core.geometry.distortion import undistort
from core.io.errors import InputError


def cross_ratio(p) -> np.ndarray:
    """Cross ratio of scalar positions ``p[..., 0:4]``: ((p1−p3)(p2−p4))/((p2−p3)(p1−p4))."""
    p = np.asarray(p, dtype=float)
    x1, x2, x3, x4 = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    return ((x1 - x3) * (x2 - x4)) / ((x2 - x3) * (x1 - x4))


@dataclass(frozen=True)
class CollinearSet:
    """Points known to lie on one straight line of the plane.

    ``uv``: ``(n, 2)`` real image pixels; ``xy``: ``(n, 2)`` plane coordinates (mm),
    used only for their cross ratios.  ``label`` names the set in messages.
    """

    label: str
    uv: np.ndarray
    xy: np.ndarray


@dataclass(frozen=True)
class CrossRatioResult:
    """``k1`` (px⁻²) and how well the cross-ratio equations are met."""

    k1: float
    k1_std: float                 # 1σ from the residual scatter and the Jacobian
    center: tuple[float, float]
    form: str
    n_sets: int
    n_equations: int
    residuals: np.ndarray = field(repr=False)   # CR_image(k1) − CR_plane per equation
    rms_residual: float = 0.0

    def as_dict(self) -> dict:
        return {"k1": self.k1, "k1_std": self.k1_std, "center": list(self.center),
                "form": self.form, "n_sets": self.n_sets, "n_equations": self.n_equations,
                "rms_cr_residual": self.rms_residual}


def _along_line(xy: np.ndarray) -> np.ndarray:
    """Scalar positions of ``(m, n, 2)`` nearly collinear points along their principal axis."""
    c = xy - xy.mean(axis=-2, keepdims=True)
    # principal direction of each set from its 2×2 scatter matrix (closed form)
    sxx = np.sum(c[..., 0] ** 2, -1)
    syy = np.sum(c[..., 1] ** 2, -1)
    sxy = np.sum(c[..., 0] * c[..., 1], -1)
    theta = 0.5 * np.arctan2(2 * sxy, sxx - syy)
    d = np.stack([np.cos(theta), np.sin(theta)], -1)
    return np.einsum("mnk,mk->mn", c, d)


def _quadruples(sets: Sequence[CollinearSet]):
    """Every 4-subset of every set, ordered along the plane line: (uv (q,4,2), xy (q,4,2))."""
    uvs, xys = [], []
    for s in sets:
        order = np.argsort(_along_line(np.asarray(s.xy, float)[None])[0])
        uv, xy = np.asarray(s.uv, float)[order], np.asarray(s.xy, float)[order]
        for q in combinations(range(len(uv)), 4):
            uvs.append(uv[list(q)])
            xys.append(xy[list(q)])
    return np.asarray(uvs), np.asarray(xys)


#: two image points closer than this (px) are taken as one mark clicked twice
MIN_SEPARATION_PX = 1.0


def check_distinct_pixels(uv, names: Sequence[str], what: str, file: str | None = None,
                          min_px: float = MIN_SEPARATION_PX) -> None:
    """Refuse two image points of ``uv`` (n, 2) px closer than ``min_px``: distinct
    surveyed points cannot share a pixel (one mark clicked for two points), and the
    cross ratio of coincident points divides by zero.  The error names both points
    (``names``) and where they are."""
    uv = np.asarray(uv, float)
    if len(uv) < 2:
        return
    d = np.hypot(uv[:, None, 0] - uv[None, :, 0], uv[:, None, 1] - uv[None, :, 1])
    d[np.tril_indices(len(uv))] = np.inf
    d[~np.isfinite(d)] = np.inf
    i, j = np.unravel_index(int(np.argmin(d)), d.shape)
    if d[i, j] < min_px:
        raise InputError(f"{what} {names[i]} and {names[j]} are at the same pixel "
                         f"(({uv[i, 0]:.2f}, {uv[i, 1]:.2f}) and ({uv[j, 0]:.2f}, "
                         f"{uv[j, 1]:.2f}) px, {d[i, j]:.2f} px apart; distinct points need "
                         f"≥ {min_px:g} px): one mark was taken for both — give each point "
                         "the pixels of its own mark", file)


def validate_sets(sets: Sequence[CollinearSet], file: str | None = None,
                  tol_mm: float = 1e-3) -> None:
    """Refuse sets with fewer than 4 points, repeated points (plane or image), or plane
    points off a line."""
    if not sets:
        raise InputError("no collinear set of 4 or more points; the nine-point layout needs "
                         "three lines of four points (column 'lines' or --collinear)", file)
    for s in sets:
        xy = np.asarray(s.xy, float)
        if len(xy) < 4:
            raise InputError(f"collinear set {s.label!r} has {len(xy)} points; at least 4 are "
                             "needed", file)
        c = xy - xy.mean(0)
        sv = np.linalg.svd(c, compute_uv=False)
        if sv[0] < 1e-6:
            raise InputError(f"collinear set {s.label!r}: its points coincide", file)
        off = sv[1] / np.sqrt(len(xy))
        span = sv[0] / np.sqrt(len(xy))
        if off > max(tol_mm, 1e-3 * span):
            raise InputError(f"collinear set {s.label!r}: the plane points are not on a "
                             f"straight line (RMS off-line {off:.3g} mm); check the survey or "
                             "the line labels", file)
        pos = np.sort(_along_line(xy[None])[0])
        if np.min(np.diff(pos)) < 1e-6 * max(span, 1.0):
            raise InputError(f"collinear set {s.label!r} repeats a point; 4 distinct points "
                             "are needed", file)
        check_distinct_pixels(s.uv, [f"point {k + 1}" for k in range(len(xy))],
                              f"collinear set {s.label!r}:", file)


def estimate_k1(sets: Sequence[CollinearSet], center, form: str = "line",
                min_spread: float = 20.0, scale: float | None = None) -> CrossRatioResult:
    """Least-squares ``k1`` over all collinear sets (seed 000 eq. 2–3).

    Parameters
    ----------
    sets: the collinear sets (≥ 1 set of ≥ 4 points).
    center: distortion centre ``(cx, cy)`` px (the image centre by default upstream).
    form: ``"line"`` (along-the-line cross ratio) or ``"paper"`` (per-axis, eq. 2).
    min_spread: for ``"paper"``, drop an axis's equation when its image coordinates of
        the quadruple span less than this many pixels (ill-conditioned ratio).
    scale: radius (px) used to make the unknown dimensionless (``κ = k1 scale²``);
        defaults to the largest point radius.
    """
    if form not in ("line", "paper"):
        raise ValueError(f"form must be 'line' or 'paper', got {form!r}")
    validate_sets(sets)
    uv, xy = _quadruples(sets)
    c = np.asarray(center, float)
    if scale is None:
        scale = float(np.max(np.hypot(*(uv.reshape(-1, 2) - c).T))) or 1.0
    if form == "line":
        cr_plane = cross_ratio(_along_line(xy))

        def image_cr(k1):
            return cross_ratio(_along_line(undistort(uv, k1, c)))
    else:
        keep_x = np.ptp(uv[..., 0], axis=-1) >= min_spread
        keep_y = np.ptp(uv[..., 1], axis=-1) >= min_spread
        # the plane ratio of the points' positions along their line: the same value
        # that the per-axis plane ratios of eq. (1) give when those are defined
        cr_line = cross_ratio(_along_line(xy))
        cr_plane = np.concatenate([cr_line[keep_x], cr_line[keep_y]])

        def image_cr(k1):
            u = undistort(uv, k1, c)
            return np.concatenate([cross_ratio(u[keep_x][..., 0]), cross_ratio(u[keep_y][..., 1])])
    if cr_plane.size == 0:
        raise InputError("no usable cross-ratio equation: every set is too short in the image")

    def fun(kappa):
        return image_cr(kappa[0] / scale**2) - cr_plane

    sol = least_squares(fun, x0=[0.0], method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    k1 = float(sol.x[0] / scale**2)
    res = fun(sol.x)
    n_eq = res.size
    J = sol.jac[:, 0] * scale**2   # d residual / d k1
    dof = max(n_eq - 1, 1)
    s2 = float(res @ res) / dof
    jj = float(J @ J)
    k1_std = float(np.sqrt(s2 / jj)) if jj > 0 else float("inf")
    return CrossRatioResult(k1, k1_std, (float(c[0]), float(c[1])), form, len(sets), n_eq, res,
                            float(np.sqrt(np.mean(res**2))))
