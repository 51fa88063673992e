"""Monocular pose of a planar target from n ≥ 4 points (seed 001 §4, the near segment).

Frames and units
----------------
Target frame: the target plane is ``Z = 0``, origin at the ring centre (mm).  The pose
``(R, t)`` maps target coordinates into the camera frame, ``x_cam = R x_target + t``
(mm), and its Euler angles ``(pitch, yaw, roll)`` are the project's (seed 001 eq. 11,
``core.geometry.rotation``).  Observations are observed (distorted) pixels.

Method
------
1. Linear start (eq. 15–18): normalised DLT for the homography ``H`` between
   ``(X, Y, 1)`` and the ideal normalised image points, ``H = τ [n1 n2 t]``; SVD of
   ``[h1 h2]`` gives the nearest orthonormal pair, ``τ = (s1 + s2)/2``,
   ``R = [n1 n2 n1×n2]``, ``t = h3/τ``, with the sign of ``H`` chosen so ``t3 > 0``.
2. The second candidate of the planar two-fold ambiguity: the linear pose with its
   plane normal reflected about the line of sight to the target centre,
   ``R' = (I − 2 v vᵀ) R diag(1, 1, −1)`` (exact under weak perspective; the refinement
   below moves it onto the true second minimum).
3. Levenberg–Marquardt on the pixel reprojection error (through the distortion model)
   over ``(α, β, γ, t1, t2, t3)`` (eq. 19–24), both candidates, all frames at once.
   The damping is Marquardt's ``λ diag(JᵀJ)`` rather than eq. 23's ``λ I``, so angles
   (rad) and translations (mm) are damped alike.
4. The candidate with the lower residual is kept; a frame is flagged ``ambiguous`` when
   the two differ in attitude yet their residuals differ by less than
   ``ambiguity_chi2 · σ²``; there, while tracking, the candidate closer to the previous
   frame's attitude is kept.
5. Covariance ``σ² (JᵀJ)⁻¹`` at the solution, and the RMS reprojection error.

Length (over 400 lines): one estimation problem (planar P4P, seed 001 §4) — the linear
start, the LM refinement, the planar ambiguity and the covariance, vectorised over frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.geometry.camera import PinholeCamera, distort_planes, undistort_pixels
from core.geometry.rotation import angle_between, euler_to_matrix, matrix_to_euler
from core.io.errors import InputError
from core.io.fileio import json_get, read_json

#: why a frame could not be solved (index = ``PoseResult.status``)
STATUS = ("ok", "fewer than four points", "collinear points", "points behind the camera",
          "no convergence")
OK, TOO_FEW, COLLINEAR, BEHIND, NO_CONVERGENCE = range(5)

#: smallest/largest spread ratio (std of the points along their two principal axes)
#: below which a set of points is taken as collinear
COLLINEAR_RATIO = 1e-3


@dataclass(frozen=True)
class PlanarTarget:
    """Named target points in the target frame (mm), all with ``Z = 0``."""

    names: tuple[str, ...]
    points: np.ndarray  # (n, 3)

    def index(self) -> dict[str, int]:
        return {n: i for i, n in enumerate(self.names)}


def ring_target(diameter_mm: float, names=("I1", "I2", "I3", "I4")) -> PlanarTarget:
    """LEDs equally spaced on a circle, the first on +X, going towards +Y."""
    k = np.arange(len(names))
    a = 2 * np.pi * k / len(names)
    r = diameter_mm / 2.0
    pts = np.stack([r * np.cos(a), r * np.sin(a), np.zeros_like(a)], -1)
    pts[np.abs(pts) < 1e-9 * r] = 0.0
    return PlanarTarget(tuple(names), pts)


#: the explicit LED order a target file must carry for the segmented tracker:
#: ``"strobe"`` (outer ring) names the LED lit in each strobe slot, slot 0 first;
#: ``"ids"`` (inner ring) names the LEDs as ``obs.csv`` and the session's area-camera
#: stream use them.  Example values, for the refusal message.
ORDER_KEYS = {"strobe": ("O1", "O2", "O3", "O4"), "ids": ("I1", "I2", "I3", "I4")}


def target_from_json(obj, file: str | None = None, order: str | None = None,
                     where: str = "") -> PlanarTarget:
    """A :class:`PlanarTarget` from a TARGET.json object (``{"points": {"<name>": [X, Y,
    0], ...}}``).  ``order``: ``None`` keeps the points in the file's key order (``pose``,
    where every observation names its point); ``"strobe"`` or ``"ids"`` requires that
    list in the file (see :data:`ORDER_KEYS`) and orders the points by it, so the
    LEDs' identity never depends on JSON key order."""
    spath = None if file is None else str(file)
    pts = json_get(obj, "points", spath, "object", where=where)
    if len(pts) < 4:
        raise InputError(f"the target has {len(pts)} points; a planar pose needs at least 4",
                         spath)
    names = [str(n) for n in pts]
    if order is not None:
        example = ", ".join(f'"{n}"' for n in (names if len(names) == 4 else ORDER_KEYS[order]))
        what = ("the LED lit in each strobe slot of the line cameras, slot 0 first"
                if order == "strobe" else "the id of each inner LED as obs.csv names it")
        if not isinstance(obj, dict) or order not in obj:
            raise InputError(f'the target file has no "{order}" list; add "{order}": '
                             f"[{example}] naming {what}", spath)
        lst = obj[order]
        if not isinstance(lst, list) or not all(isinstance(n, str) for n in lst):
            raise InputError(f'"{order}" must be a list of point names, e.g. [{example}]', spath)
        if len(set(lst)) != len(lst) or set(lst) != set(names):
            extra = sorted(set(lst) - set(names))
            missing = sorted(set(names) - set(lst))
            dup = sorted({n for n in lst if lst.count(n) > 1})
            detail = "; ".join(x for x in (
                f"not points of the target: {', '.join(extra)}" if extra else "",
                f"missing: {', '.join(missing)}" if missing else "",
                f"listed twice: {', '.join(dup)}" if dup else "") if x)
            raise InputError(f'"{order}" must name every point of "points" exactly once '
                             f"({detail})", spath)
        names = list(lst)
    rows = []
    for name in names:
        a = json_get(pts, name, spath, "array", shape=(3,), where="points")
        if a[2] != 0.0:
            raise InputError(f"point {name!r} has Z = {a[2]:g}; the target must be planar "
                             "with Z = 0 for every point", spath)
        rows.append(a)
    P = np.asarray(rows)
    if _spread_ratio(P[None, :, :2], np.ones((1, len(P)), bool))[0] < COLLINEAR_RATIO:
        raise InputError("the target points are collinear; a planar pose needs points "
                         "spanning the plane", spath)
    return PlanarTarget(tuple(names), P)


def load_target(path, order: str | None = None) -> PlanarTarget:
    """Read ``TARGET.json`` (``{"points": {"<name>": [X, Y, 0], ...}}``); ``order`` as
    :func:`target_from_json`."""
    return target_from_json(read_json(path), str(path), order)


def target_json(target: PlanarTarget, order: str | None = None) -> dict:
    """The TARGET.json object of ``target`` (with its ``order`` list when given)."""
    out: dict = {"points": {n: p.tolist() for n, p in zip(target.names, target.points)}}
    if order is not None:
        out[order] = list(target.names)
    return out


@dataclass(frozen=True)
class PoseResult:
    """Poses of ``F`` frames (arrays over frames; unsolved frames hold NaN).

    ``R`` (F, 3, 3), ``t`` (F, 3) mm, ``euler`` (F, 3) rad [pitch, yaw, roll];
    ``rms_px`` RMS reprojection error (px, over the 2n residuals);
    ``cov`` (F, 6, 6) covariance of (pitch, yaw, roll [rad], t1, t2, t3 [mm]);
    ``status`` (F,) index into :data:`STATUS`; ``ambiguous`` (F,) the two candidates
    could not be told apart by their residuals; ``alt_*`` the other candidate;
    ``linear_*`` the linear start (eq. 15–18) alone; ``n_points`` points used;
    ``iterations`` LM iterations of the kept candidate.
    """

    R: np.ndarray
    t: np.ndarray
    euler: np.ndarray
    rms_px: np.ndarray
    cov: np.ndarray
    status: np.ndarray
    ambiguous: np.ndarray
    alt_R: np.ndarray
    alt_t: np.ndarray
    alt_rms_px: np.ndarray
    linear_R: np.ndarray
    linear_t: np.ndarray
    linear_euler: np.ndarray
    linear_rms_px: np.ndarray
    n_points: np.ndarray
    iterations: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        return self.status == OK

    @property
    def sd(self) -> np.ndarray:
        """(F, 6) standard deviations from ``cov`` (rad, mm)."""
        return np.sqrt(np.diagonal(self.cov, axis1=-2, axis2=-1))


# --------------------------------------------------------------------------- helpers
def _spread_ratio(pts, w) -> np.ndarray:
    """Ratio of the minor to the major principal spread of weighted 2-D points
    ``(F, n, 2)`` (0 for collinear or coincident points)."""
    wf = w.astype(float)
    n = np.maximum(wf.sum(-1), 1.0)
    p = np.where(w[..., None], pts, 0.0)
    c = p.sum(1) / n[:, None]
    d = np.where(w[..., None], pts - c[:, None, :], 0.0)
    C = np.einsum("fni,fnj->fij", d, d) / n[:, None, None]
    ev = np.linalg.eigvalsh(C)
    big = np.sqrt(np.maximum(ev[:, 1], 0.0))
    small = np.sqrt(np.maximum(ev[:, 0], 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(big > 0, small / np.where(big > 0, big, 1.0), 0.0)


def _normalizer(pts, w) -> np.ndarray:
    """Hartley normalisation ``(F, 3, 3)``: weighted centroid to 0, mean distance √2."""
    wf = w.astype(float)
    n = np.maximum(wf.sum(-1), 1.0)
    p = np.where(w[..., None], pts, 0.0)
    c = p.sum(1) / n[:, None]
    dist = np.linalg.norm(np.where(w[..., None], pts - c[:, None, :], 0.0), axis=-1)
    md = (dist * wf).sum(-1) / n
    s = np.sqrt(2.0) / np.where(md > 0, md, 1.0)
    T = np.zeros(pts.shape[:1] + (3, 3))
    T[:, 0, 0] = T[:, 1, 1] = s
    T[:, 0, 2] = -s * c[:, 0]
    T[:, 1, 2] = -s * c[:, 1]
    T[:, 2, 2] = 1.0
    return T


def _apply_h(T, pts) -> np.ndarray:
    return pts * T[:, None, [0, 1], [0, 1]] + T[:, None, [0, 1], 2]


def homography_dlt(src, dst, w) -> np.ndarray:
    """Normalised DLT homographies ``(F, 3, 3)`` with ``dst ~ H src`` for the points
    where ``w`` (F, n) is true.  ``src``/``dst`` ``(F, n, 2)``."""
    Ts, Td = _normalizer(src, w), _normalizer(dst, w)
    s, d = _apply_h(Ts, src), _apply_h(Td, dst)
    F, n = w.shape
    s = np.where(w[..., None], s, 0.0)
    d = np.where(w[..., None], d, 0.0)
    one = w.astype(float)
    zero = np.zeros((F, n))
    X, Y, u, v = s[..., 0], s[..., 1], d[..., 0], d[..., 1]
    r1 = np.stack([X, Y, one, zero, zero, zero, -u * X, -u * Y, -u * one], -1)
    r2 = np.stack([zero, zero, zero, X, Y, one, -v * X, -v * Y, -v * one], -1)
    A = np.concatenate([r1, r2], axis=1)  # (F, 2n, 9); masked rows are zero
    AtA = np.einsum("fki,fkj->fij", A, A)
    _, V = np.linalg.eigh(AtA)
    Hn = V[:, :, 0].reshape(F, 3, 3)
    return np.linalg.inv(Td) @ Hn @ Ts


def linear_pose(target_xy, xy, w) -> tuple[np.ndarray, np.ndarray]:
    """Seed 001 eq. 15–18: pose from the homography between ``(X, Y, 1)`` and ideal
    normalised image points.  ``target_xy`` (n, 2) mm, ``xy`` (F, n, 2), ``w`` (F, n)
    mask.  Returns ``R`` (F, 3, 3), ``t`` (F, 3) with ``t3 > 0``."""
    if len(xy) > CHUNK:
        parts = [linear_pose(target_xy, xy[i:i + CHUNK], w[i:i + CHUNK])
                 for i in range(0, len(xy), CHUNK)]
        return np.concatenate([a for a, _ in parts]), np.concatenate([b for _, b in parts])
    F = xy.shape[0]
    src = np.broadcast_to(target_xy, (F,) + target_xy.shape)
    H = homography_dlt(src, xy, w)
    H = H * np.where(H[:, 2, 2] < 0, -1.0, 1.0)[:, None, None]  # target in front: t3 > 0
    U, S, Vt = np.linalg.svd(H[:, :, :2], full_matrices=False)
    N = U @ Vt  # nearest orthonormal pair [n1 n2] (eq. 17)
    tau = S.mean(-1)
    R = np.empty((F, 3, 3))
    R[:, :, :2] = N
    R[:, :, 2] = np.cross(N[:, :, 0], N[:, :, 1])
    t = H[:, :, 2] / tau[:, None]
    return R, t


def flip_candidate(R, t) -> np.ndarray:
    """The other pose of the planar ambiguity: the plane normal reflected about the
    line of sight ``v = t/|t|``: ``R' = (I − 2 v vᵀ) R diag(1, 1, −1)``."""
    v = t / np.linalg.norm(t, axis=-1, keepdims=True)
    M = np.eye(3) - 2.0 * v[..., :, None] * v[..., None, :]
    return (M @ R) * np.array([1.0, 1.0, -1.0])


def _residuals(camera, P, p, obs, w, jacobian=True):
    """Pixel residuals ``(F, 2n)`` (zero where masked) and their Jacobian ``(F, 2n, 6)``
    with respect to ``p = (α, β, γ, t1, t2, t3)``.

    Written for a planar target (``Z = 0``) on ``(point, frame)`` planes, so that every
    operation runs along the frames: few operations for the live path's one or two
    frames a call, long inner loops for a replay's thousands.
    """
    F, n = w.shape
    X, Y = P[:, 0, None], P[:, 1, None]                       # (n, 1)
    R = np.ascontiguousarray(euler_to_matrix(p[:, :3]).transpose(1, 2, 0))   # (3, 3, F)
    Xc = R[:, None, 0] * X + R[:, None, 1] * Y + p[:, 3:].T[:, None]        # (3, n, F)
    wt = w.T
    z = Xc[2]
    iz = 1.0 / np.where(wt, z, 1.0)
    x, y = Xc[0] * iz, Xc[1] * iz
    K = camera.K
    fx, s, fy, cx, cy = (float(K[0, 0]), float(K[0, 1]), float(K[1, 1]), float(K[0, 2]),
                         float(K[1, 2]))
    terms = distort_planes(x, y, camera.dist, jacobian=jacobian)
    xd, yd = terms[:2]
    r = np.empty((F, n, 2))
    r[..., 0] = (fx * xd + s * yd + cx).T - obs[..., 0]
    r[..., 1] = (fy * yd + cy).T - obs[..., 1]
    r[~w] = 0.0
    r = r.reshape(F, -1)
    if not jacobian:
        return r, None
    J00, J01, J11 = terms[2:]
    iz = iz * wt                               # masked points: zero rows
    G = np.empty((2, 6, n, F))                 # d pixel / d (θ1..3, t1..3), as planes
    B = G[:, 3:]
    B[0, 0] = (fx * J00 + s * J01) * iz
    B[0, 1] = (fx * J01 + s * J11) * iz
    B[1, 0] = (fy * J01) * iz
    B[1, 1] = (fy * J11) * iz
    B[:, 2] = -(B[:, 0] * x + B[:, 1] * y)
    # d Xc / dθ_j = dR/dθ_j (X, Y, 0).  With R = (Rx(α) Ry(β) Rz(γ))ᵀ (eq. 11):
    # dR/dα = −R[e₁]×, dR/dβ = −R[Rx(α) e₂]×, dR/dγ = −[e₃]× R = −R[Rᵀe₃]×, i.e.
    # dR/dθ_j = −R[a_j]× with a = e₁, (0, cos α, sin α), R's third row; the first column
    # of −R[a]× is a₂R₃ − a₃R₂, its second a₃R₁ − a₁R₃ (Rₖ: R's columns)
    a = np.zeros((3, 3, F))
    a[0, 0] = 1.0
    a[1, 1], a[1, 2] = np.cos(p[:, 0]), np.sin(p[:, 0])
    a[2] = R[2]
    D0 = a[:, 1, None] * R[None, :, 2] - a[:, 2, None] * R[None, :, 1]     # (j, i, F)
    D1 = a[:, 2, None] * R[None, :, 0] - a[:, 0, None] * R[None, :, 2]
    dX = D0[:, :, None] * X + D1[:, :, None] * Y                           # (j, i, n, F)
    A = G[:, :3]
    np.multiply(B[:, None, 0], dX[None, :, 0], out=A)
    A += B[:, None, 1] * dX[None, :, 1]
    A += B[:, None, 2] * dX[None, :, 2]
    J = G.transpose(3, 2, 0, 1).reshape(F, 2 * n, 6)
    return r, J


#: frames per block in the vectorised solvers (keeps the working set in cache)
CHUNK = 4096


#: LM iteration cap and relative cost-gain tolerance of :func:`refine_lm` (and of both
#: candidates' refinement in :func:`solve_planar_pose`)
MAX_ITER, TOL = 50, 1e-12


def refine_lm(camera, P, p0, obs, w, max_iter: int = MAX_ITER, tol: float = TOL):
    """Levenberg–Marquardt (eq. 19–24) from ``p0`` (F, 6) for all frames at once
    (in blocks of :data:`CHUNK` frames).

    Returns ``p`` (F, 6), ``sse`` (F,) px², ``JtJ`` (F, 6, 6) at the solution and the
    iteration count per frame."""
    if len(p0) > CHUNK:
        parts = [_refine_lm(camera, P, p0[i:i + CHUNK], obs[i:i + CHUNK], w[i:i + CHUNK],
                            max_iter, tol)[:4] for i in range(0, len(p0), CHUNK)]
        return tuple(np.concatenate(x) for x in zip(*parts))
    return _refine_lm(camera, P, p0, obs, w, max_iter, tol)[:4]


#: a mirror candidate whose attitude comes this close to its frame's converged first
#: candidate is in the same minimum: it is not refined further (:func:`_refine_both`)
MERGE_RAD = np.radians(0.5)


def _refine_lm(camera, P, p0, obs, w, max_iter, tol, mirror_of=None):
    """:func:`refine_lm` on one block.  ``mirror_of`` (F,) int: for a mirror candidate
    the row of its frame's first candidate, else −1; a mirror candidate still being
    refined once that row has converged stops when its attitude is within
    :data:`MERGE_RAD` of it and its position within 1e-3 of the distance (the same
    minimum: refining it on would only find the first candidate again).  Returns
    :func:`refine_lm`'s four arrays and ``merged`` (F,) bool, the mirror candidates
    stopped so."""
    p = p0.copy()
    F = len(p)
    merged = np.zeros(F, bool)
    r, J = _residuals(camera, P, p, obs, w)
    sse = np.einsum("fk,fk->f", r, r)
    JtJ = np.matmul(np.swapaxes(J, 1, 2), J)
    g = np.matmul(np.swapaxes(J, 1, 2), r[..., None])[..., 0]
    lam = np.full(F, 1e-3)
    iters = np.zeros(F, int)
    active = np.isfinite(sse) & np.all(np.isfinite(p), -1)
    eye = np.eye(6)
    R_done = np.full((F, 3, 3), np.nan) if mirror_of is not None else None
    for _ in range(max_iter):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        A = JtJ[idx]
        D = np.diagonal(A, axis1=1, axis2=2)
        Aug = A + lam[idx, None, None] * (D[:, :, None] * eye)
        try:
            step = -np.linalg.solve(Aug, g[idx][..., None])[..., 0]
        except np.linalg.LinAlgError:
            step = -np.einsum("fij,fj->fi", np.linalg.pinv(Aug), g[idx])
        pn = p[idx] + step
        rn, Jn = _residuals(camera, P, pn, obs[idx], w[idx])
        ssen = np.einsum("fk,fk->f", rn, rn)
        better = ssen <= sse[idx]
        bi = idx[better]
        iters[idx] += 1
        gain = sse[idx] - ssen
        p[bi] = pn[better]
        old = sse[bi]
        sse[bi] = ssen[better]
        Jb = Jn[better]
        JtJ[bi] = np.matmul(np.swapaxes(Jb, 1, 2), Jb)
        g[bi] = np.matmul(np.swapaxes(Jb, 1, 2), rn[better][..., None])[..., 0]
        lam[bi] = np.maximum(lam[bi] / 10.0, 1e-12)
        lam[idx[~better]] *= 10.0
        small_step = np.max(np.abs(step) / (np.abs(p[idx]) + 1e-6), -1) < 1e-12
        conv = np.zeros(idx.size, bool)
        conv[better] = gain[better] <= tol * old + 1e-28
        # a rejected step that changes the cost only by rounding: at the minimum already
        rej = ~better & np.isfinite(ssen)
        conv[rej] = -gain[rej] <= 1e-9 * sse[idx[rej]] + 1e-24
        conv |= small_step | (lam[idx] > 1e10) | (~np.isfinite(ssen) & ~better)
        active[idx[conv]] = False
        if mirror_of is not None:
            done = idx[conv]
            done = done[mirror_of[done] < 0]
            if done.size:                  # a first candidate's attitude, once it converged
                R_done[done] = euler_to_matrix(p[done, :3])
            m = idx[~conv]
            m = m[(mirror_of[m] >= 0)]
            m = m[~active[mirror_of[m]]]
            # the position test first (cheap), the attitude of those within it
            m = m[np.linalg.norm(p[m, 3:] - p[mirror_of[m], 3:], axis=-1) <
                  1e-3 * np.linalg.norm(p[mirror_of[m], 3:], axis=-1)]
            if m.size:
                near = angle_between(euler_to_matrix(p[m, :3]), R_done[mirror_of[m]]) < MERGE_RAD
                active[m[near]] = False
                merged[m[near]] = True
    return p, sse, JtJ, iters, merged


def _in_front(R, t, P, w) -> np.ndarray:
    """True where every used target point has positive depth in the camera frame."""
    depth = np.einsum("fj,nj->fn", R[:, 2, :], P) + t[:, None, 2]
    return ~np.any(w & ~(depth > 0), -1)


def _refine_both(camera, P, obs, w, cands):
    """Refine both candidates (the linear pose and its mirror) of every frame, in blocks
    of :data:`CHUNK` candidates; returns the per-candidate arrays and ``merged`` (F,): the
    mirror fell into the first candidate's minimum (it is then that minimum again, not
    a second solution; its ``p``/``sse`` are where it stopped)."""
    F = obs.shape[0]
    out = []
    for i in range(0, F, CHUNK // 2):
        n = min(CHUNK // 2, F - i)
        p0 = np.concatenate([c[i:i + n] for c in cands])  # (2n, 6)
        o, ww = obs[i:i + n], w[i:i + n]
        mirror_of = np.r_[np.full(n, -1), np.arange(n)]
        p, sse, JtJ, it, mg = _refine_lm(camera, P, p0, np.concatenate([o, o]),
                                         np.concatenate([ww, ww]), MAX_ITER, TOL, mirror_of)
        out.append((p[:n], p[n:], sse[:n], sse[n:], JtJ[:n], JtJ[n:], it[:n], it[n:], mg[n:]))
    return tuple(np.concatenate(x) for x in zip(*out))


def solve_planar_pose(camera: PinholeCamera, target: PlanarTarget, uv, *,
                      sigma_px: float = 0.03, ambiguity_chi2: float = 9.0,
                      min_flip_deg: float = 1.0, method: str = "lm",
                      track: bool = False) -> PoseResult:
    """Pose of ``F`` frames of a planar target.

    ``uv`` ``(F, n, 2)``: observed pixels of the target points in ``target.names``
    order, NaN where a point was not seen.  ``sigma_px``: centroid noise (1σ, px) for
    the covariance and the ambiguity test.  ``method``: ``"lm"`` (linear start then
    Levenberg–Marquardt) or ``"linear"`` (eq. 15–18 only).  ``track``: the frames are
    a time sequence; an ambiguous frame then keeps the candidate nearer the attitude of
    the frame before it.
    """
    uv = np.asarray(uv, float)
    P = np.asarray(target.points, float)
    F, n = uv.shape[:2]
    if method not in ("lm", "linear"):
        raise ValueError(f"method must be 'lm' or 'linear', got {method!r}")
    if np.any(P[:, 2] != 0):
        raise ValueError("a planar target needs Z = 0 for every point")
    w = np.all(np.isfinite(uv), -1)
    xy = undistort_pixels(camera, np.where(w[..., None], uv, 0.0))
    w &= np.all(np.isfinite(xy), -1)
    npts = w.sum(-1)
    status = np.full(F, OK)
    status[npts < 4] = TOO_FEW
    tgt = np.broadcast_to(P[:, :2], (F, n, 2))
    flat = (_spread_ratio(xy, w) < COLLINEAR_RATIO) | (_spread_ratio(tgt, w) < COLLINEAR_RATIO)
    status[(status == OK) & flat] = COLLINEAR
    good = np.flatnonzero(status == OK)

    nan3 = np.full((F, 3), np.nan)
    nan33 = np.full((F, 3, 3), np.nan)
    R_out, t_out = nan33.copy(), nan3.copy()
    Ra, ta = nan33.copy(), nan3.copy()
    Rl, tl = nan33.copy(), nan3.copy()
    rms, rms_alt, rms_lin = np.full(F, np.nan), np.full(F, np.nan), np.full(F, np.nan)
    cov = np.full((F, 6, 6), np.nan)
    amb = np.zeros(F, bool)
    iters = np.zeros(F, int)
    if good.size:
        g_obs, g_w = uv[good], w[good]
        g_obs = np.where(g_w[..., None], g_obs, 0.0)
        R0, t0 = linear_pose(P[:, :2], xy[good], g_w)
        Rl[good], tl[good] = R0, t0
        m = np.maximum(2 * npts[good], 1)
        p_lin = np.concatenate([matrix_to_euler(R0), t0], -1)
        r_lin, _ = _residuals(camera, P, p_lin, g_obs, g_w, jacobian=False)
        rms_lin[good] = np.sqrt(np.einsum("fk,fk->f", r_lin, r_lin) / m)
        if method == "linear":
            Rs, ts, sse_s = R0, t0, rms_lin[good] ** 2 * m
            JtJ_s = None
            it_s = np.zeros(good.size, int)
            amb_g = np.zeros(good.size, bool)
            Ro, to, sse_o = np.full_like(R0, np.nan), np.full_like(t0, np.nan), np.full(good.size, np.nan)
        else:
            p_flip = np.concatenate([matrix_to_euler(flip_candidate(R0, t0)), t0], -1)
            pa, pb, sa, sb, Ja, Jb, ia, ib, merged = _refine_both(camera, P, g_obs, g_w,
                                                                  [p_lin, p_flip])
            Ra_, Rb_ = euler_to_matrix(pa[:, :3]), euler_to_matrix(pb[:, :3])
            # a candidate that puts a used point behind the camera is no solution
            front_a = _in_front(Ra_, pa[:, 3:], P, g_w)
            front_b = _in_front(Rb_, pb[:, 3:], P, g_w)
            any_front = front_a | front_b
            sa = np.where(np.isfinite(sa) & (front_a | ~any_front), sa, np.inf)
            sb = np.where(np.isfinite(sb) & (front_b | ~any_front), sb, np.inf)
            first = (sa <= sb) | (merged & np.isfinite(sa))
            # a merged mirror is the first candidate's minimum again: the alternative is it
            pb = np.where(merged[:, None], pa, pb)
            sb = np.where(merged, sa, sb)
            Rb_ = np.where(merged[:, None, None], Ra_, Rb_)
            sel = first[:, None]
            Rs = np.where(sel[..., None], Ra_, Rb_)
            ts = np.where(sel, pa[:, 3:], pb[:, 3:])
            Ro = np.where(sel[..., None], Rb_, Ra_)
            to = np.where(sel, pb[:, 3:], pa[:, 3:])
            sse_s, sse_o = np.where(first, sa, sb), np.where(first, sb, sa)
            JtJ_s = np.where(sel[..., None], Ja, Jb)
            it_s = np.where(first, ia, ib)
            distinct = angle_between(Rs, Ro) > np.radians(min_flip_deg)
            amb_g = distinct & ((sse_o - sse_s) < ambiguity_chi2 * sigma_px ** 2)
            # while tracking: an ambiguous frame keeps the candidate continuous with the
            # frame before it (sequential, but only over the few ambiguous frames)
            for k in np.flatnonzero(amb_g) if track else ():
                if k == 0 or good[k - 1] != good[k] - 1 or not np.isfinite(Rs[k - 1, 0, 0]):
                    continue
                if angle_between(Rs[k - 1], Ro[k]) < angle_between(Rs[k - 1], Rs[k]):
                    Rs[k], Ro[k] = Ro[k].copy(), Rs[k].copy()
                    ts[k], to[k] = to[k].copy(), ts[k].copy()
                    sse_s[k], sse_o[k] = sse_o[k], sse_s[k]
                    JtJ_s[k] = np.where(first[k], Jb[k], Ja[k])
        # cheirality: every used point in front of the camera
        behind = ~_in_front(Rs, ts, P, g_w) | ~np.isfinite(sse_s)
        st = np.where(behind, np.where(np.isfinite(sse_s), BEHIND, NO_CONVERGENCE), OK)
        status[good] = st
        keep = st == OK
        gi = good[keep]
        R_out[gi], t_out[gi] = Rs[keep], ts[keep]
        Ra[gi], ta[gi] = Ro[keep], to[keep]
        rms[gi] = np.sqrt(sse_s[keep] / m[keep])
        rms_alt[gi] = np.sqrt(sse_o[keep] / m[keep])
        amb[gi] = amb_g[keep]
        iters[gi] = it_s[keep]
        if JtJ_s is not None:
            with np.errstate(all="ignore"):
                try:
                    C = np.linalg.inv(JtJ_s[keep])
                except np.linalg.LinAlgError:
                    C = np.linalg.pinv(JtJ_s[keep])
            cov[gi] = sigma_px ** 2 * C
    bad = status != OK
    Rl[bad], tl[bad], rms_lin[bad] = np.nan, np.nan, np.nan
    euler = matrix_to_euler(R_out)
    return PoseResult(R_out, t_out, euler, rms, cov, status, amb, Ra, ta, rms_alt, Rl, tl,
                      matrix_to_euler(Rl), rms_lin, npts, iters)
