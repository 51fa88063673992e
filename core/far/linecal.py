"""Extrinsic calibration of line cameras from surveyed points (seed 001 §3.2).

Steps, for each camera with ``N ≥ 7`` non-coplanar points ``P`` (mm, survey frame)
and their normalised coordinates ``x_n``:

1. :func:`linear_extrinsics` — the homogeneous system of eq. (6) in
   ``k = (r11 r12 r13 r31 r32 r33 t1 t3)`` on *normalised* data (centroid to 0,
   mean distance √3; PITFALLS), SVD, the nearest orthonormal pair ``[r1; r3]``
   (eq. 7–9), ``μ = (s1+s2)/2``, ``r2 = r3 × r1``, the normalisation undone
   (``t1 = t1' − r1·c``, ``t3 = t3' − r3·c``) and the sign fixed so that the points
   lie in front (``r3·P + t3 > 0``).  Exact data give the exact extrinsics.
2. Refinement, one of

   * ``"plane"`` — eq. (10): sum of squared point-to-viewing-plane distances (mm),
     the paper's object-space criterion;
   * ``"image"`` — sum of squared pixel residuals ``u − û(P)``: maximum likelihood
     when the surveyed points are exact and the pixels noisy;
   * ``"joint"`` — all cameras and all points together: pixel residuals with
     ``σ_px`` and the surveyed coordinates as observations with the total
     station's ``a mm + b ppm`` (bundle adjustment; maximum likelihood when both
     are noisy).

   The rotation is refined as a small rotation vector ``w`` on the linear solution,
   ``R = exp([w]×) R0`` (no gimbal lock in any survey frame); together with
   ``t1, t3`` that is the paper's five parameters ``(α, β, γ, t1, t3)``.
   ``t2`` is unobservable and not estimated.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from core.far.linecam import LineCamera, LineIntrinsics, LineRig, locate
from core.geometry.rotation import rotvec_to_matrix
from core.io.errors import InputError
from core.stats import PositionStats, position_stats, relative_error

REFINEMENTS = ("linear", "plane", "image", "joint")
#: default refinement: best on the check points of the simulated rig (docs/far_segment.md)
DEFAULT_REFINEMENT = "plane"
MIN_POINTS = 7


def normalise_points(P) -> tuple[np.ndarray, np.ndarray, float]:
    """Hartley normalisation: returns ``(s (P − c), c, s)`` with mean distance √3."""
    P = np.asarray(P, float)
    c = P.mean(axis=0)
    d = np.linalg.norm(P - c, axis=1).mean()
    s = np.sqrt(3.0) / d if d > 0 else 1.0
    return (P - c) * s, c, s


def check_geometry(P, name: str = "", file: str = "") -> None:
    """Bad input unless there are ≥ 7 points and they are not (nearly) coplanar."""
    P = np.asarray(P, float)
    label = f"camera {name}: " if name else ""
    if len(P) < MIN_POINTS:
        raise InputError(f"{label}{len(P)} calibration points; at least {MIN_POINTS} "
                         "non-coplanar surveyed points with observations are needed", file)
    Pn, _, _ = normalise_points(P)
    sv = np.linalg.svd(Pn, compute_uv=False)
    if sv[2] < 1e-6 * sv[0]:
        raise InputError(f"{label}the {len(P)} calibration points are coplanar or collinear "
                         f"(singular values {sv[0]:.3g}, {sv[1]:.3g}, {sv[2]:.3g}); points "
                         "spread in all three dimensions are needed", file)


def linear_extrinsics(P, x_n, name: str = "", file: str = "") -> tuple[np.ndarray, float, float]:
    """Eq. (6)–(9) on normalised data: ``(R, t1, t3)`` world → camera (mm).

    ``P``: ``(N, 3)`` surveyed points, ``x_n``: ``(N,)`` normalised coordinates.
    """
    P = np.asarray(P, float)
    x = np.asarray(x_n, float)
    check_geometry(P, name, file)
    Pn, c, s = normalise_points(P)
    # eq. (6) with P = Pn/s + c, multiplied by s: unknowns (r1, r3, s t1', s t3'),
    # t1' = t1 + r1·c, t3' = t3 + r3·c
    A = np.column_stack([Pn, -x[:, None] * Pn, np.ones_like(x), -x])
    _, sv, Vt = np.linalg.svd(A, full_matrices=False)
    if sv[-2] < 1e-9 * sv[0]:
        raise InputError(f"camera {name}: eq. (6) has no unique solution (null space of "
                         "dimension > 1); more points spread over the field are needed", file)
    k = Vt[-1]
    M = k[:6].reshape(2, 3)                                  # eq. (7)
    U, S, Vt2 = np.linalg.svd(M.T)                           # Mᵀ = U S Vᵀ
    C = np.hstack([Vt2.T, np.zeros((2, 1))]) @ U.T           # eq. (9): [r1; r3]
    mu = 0.5 * (S[0] + S[1])
    r1, r3 = C
    t1p, t3p = k[6] / (mu * s), k[7] / (mu * s)
    # C is the orthonormal (polar) factor of M, so it carries M's sign and k7, k8
    # stay consistent with it; kept as a guard against a sign-flipped SVD
    if np.sum(C * M) < 0:
        r1, r3 = -r1, -r3
    t1, t3 = t1p - r1 @ c, t3p - r3 @ c
    # cheirality: points in front of the camera
    depth = P @ r3 + t3
    if np.median(depth) < 0:
        r1, r3, t1, t3, depth = -r1, -r3, -t1, -t3, -depth
    if np.any(depth <= 0):
        raise InputError(f"camera {name}: {int(np.sum(depth <= 0))} of {len(P)} calibration "
                         "points would lie behind the camera; check the camera labels of the "
                         "observations", file)
    R = np.vstack([r1, np.cross(r3, r1), r3])
    return R, float(t1), float(t3)


# --------------------------------------------------------------------------- refinement


def _apply(R0, p):
    return rotvec_to_matrix(p[:3]) @ R0, p[3], p[4]


def _plane_residuals(R, t1, t3, P, x):
    n = x[:, None] * R[2] - R[0]
    return (np.einsum("ij,ij->i", n, P) + x * t3 - t1) / np.linalg.norm(n, axis=1)


def _image_residuals(cam: LineIntrinsics, R, t1, t3, P, u):
    xh = (P @ R[0] + t1) / (P @ R[2] + t3)
    return u - cam.pixel(xh)


def refine_camera(intr: LineIntrinsics, R0, t1, t3, P, u, criterion: str) -> LineCamera:
    """Refine ``(rotation, t1, t3)`` of one camera on ``"plane"`` (eq. 10) or ``"image"``."""
    P = np.asarray(P, float)
    u = np.asarray(u, float)
    x = intr.normalise(u)
    if criterion == "plane":
        def fun(p):
            return _plane_residuals(*_apply(R0, p), P, x)
    elif criterion == "image":
        def fun(p):
            return _image_residuals(intr, *_apply(R0, p), P, u)
    else:
        raise ValueError(criterion)
    sol = least_squares(fun, np.array([0, 0, 0, t1, t3], float), method="lm",
                        x_scale=np.array([1e-3, 1e-3, 1e-3, 10.0, 10.0]))
    R, a, b = _apply(R0, sol.x)
    return intr.with_extrinsics(R, a, b)


def estimate_noise(cams: Sequence[LineCamera], S, U) -> tuple[float, float]:
    """Pixel and survey noise (σ_px, σ_survey mm) from the viewing-plane residuals.

    A point-to-plane distance (eq. 10) collects the survey error ``σ_s`` and the
    image error turned into mm at the point, ``depth · σ_px / (du/dx_n)``; fitting
    ``d² = σ_s² + (depth/g)² σ_px²`` over all observations separates the two.
    """
    S = np.asarray(S, float)
    U = np.asarray(U, float)
    rows, lhs = [], []
    for c, cam in enumerate(cams):
        m = np.isfinite(U[:, c])
        x = cam.normalise(U[m, c])
        d = _plane_residuals(cam.R, cam.t1, cam.t3, S[m], x)
        q = cam.depth(S[m]) / cam.px_per_xn(x)
        rows.append(np.column_stack([np.ones(m.sum()), q * q]))
        lhs.append(d * d)
    A, b = np.vstack(rows), np.concatenate(lhs)
    (a2, p2), *_ = np.linalg.lstsq(A, b, rcond=None)
    n, k = len(b), 5 * len(cams)
    scale = n / max(n - k, 1)                        # degrees of freedom used by the fit
    return float(np.sqrt(max(p2 * scale, 1e-4))), float(np.sqrt(max(a2 * scale, 1e-4)))


def refine_joint(cams: Sequence[LineCamera], S, U, sigma_px: float = 0.1,
                 survey_sigma: tuple[float, float] = (2.0, 2.0)) -> tuple[list[LineCamera], np.ndarray]:
    """Bundle adjustment of all cameras and points (maximum likelihood for both noises).

    ``S`` ``(N, 3)`` surveyed points, ``U`` ``(N, C)`` pixels (NaN = not seen),
    ``sigma_px`` the pixel noise, ``survey_sigma = (a mm, b ppm)`` the total station's
    accuracy (distance from the survey origin).  Returns the refined cameras and the
    adjusted points.
    """
    S = np.asarray(S, float)
    U = np.asarray(U, float)
    N, C = U.shape
    seen = np.isfinite(U)
    ci, cc = np.nonzero(seen)                                # observation → point, camera
    sig_s = survey_sigma[0] + survey_sigma[1] * 1e-6 * np.linalg.norm(S, axis=1)
    R0 = np.array([c.R for c in cams])
    intr = list(cams)

    def unpack(p):
        cp = p[:5 * C].reshape(C, 5)
        Pt = S + p[5 * C:].reshape(N, 3)
        return cp, Pt

    def fun(p):
        cp, Pt = unpack(p)
        R = rotvec_to_matrix(cp[:, :3]) @ R0                 # (C, 3, 3)
        Pc = Pt[ci]
        num = np.einsum("oj,oj->o", R[cc, 0], Pc) + cp[cc, 3]
        den = np.einsum("oj,oj->o", R[cc, 2], Pc) + cp[cc, 4]
        uh = np.empty(len(ci))
        for c in range(C):
            m = cc == c
            uh[m] = intr[c].pixel(num[m] / den[m])
        r_px = (U[ci, cc] - uh) / sigma_px
        r_s = (p[5 * C:].reshape(N, 3) / sig_s[:, None]).ravel()
        return np.concatenate([r_px, r_s])

    nres = len(ci) + 3 * N
    sp = lil_matrix((nres, 5 * C + 3 * N), dtype=int)
    o = np.arange(len(ci))
    for j in range(5):
        sp[o, 5 * cc + j] = 1
    for j in range(3):
        sp[o, 5 * C + 3 * ci + j] = 1
    k = np.arange(3 * N)
    sp[len(ci) + k, 5 * C + k] = 1
    p0 = np.zeros(5 * C + 3 * N)
    p0[:5 * C].reshape(C, 5)[:, 3] = [c.t1 for c in cams]
    p0[:5 * C].reshape(C, 5)[:, 4] = [c.t3 for c in cams]
    scale = np.concatenate([np.tile([1e-3, 1e-3, 1e-3, 10.0, 10.0], C), np.ones(3 * N)])
    sol = least_squares(fun, p0, jac_sparsity=sp, method="trf", x_scale=scale,
                        tr_solver="lsmr", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=50)
    cp, Pt = unpack(sol.x)
    out = []
    for c in range(C):
        R, a, b = _apply(R0[c], cp[c])
        out.append(cams[c].intrinsics.with_extrinsics(R, a, b))
    return out, Pt


def extrinsics_covariance(cams: Sequence[LineCamera], S, U, sigma_px: float,
                          survey_sigma: tuple[float, float] = (2.0, 2.0),
                          method: str = "plane") -> np.ndarray:
    """Linearised covariance (5C, 5C) of the cameras' extrinsics as calibrated from the
    surveyed ``S`` (N, 3) and pixels ``U`` (N, C): per camera ``(δθ (3) rad, a small
    rotation left-multiplied onto R, t1, t3 mm)``, camera after camera.

    Each camera's estimate is the least-squares fit of its residuals (point-to-plane
    distances, eq. 10, for ``method`` ``"plane"``/``"linear"``; image residuals for
    ``"image"``/``"joint"``): ``δp_c = −J_c⁺ (B_c δS + b_c δu)``, with the pixel noise
    ``sigma_px`` independent per observation and the survey error ``a + b·|S|`` (mm, ppm)
    shared by every camera that sees the point — which correlates the cameras."""
    S = np.asarray(S, float)
    U = np.asarray(U, float)
    N, C = U.shape
    sig_s = survey_sigma[0] + survey_sigma[1] * 1e-6 * np.linalg.norm(S, axis=1)
    image = method in ("image", "joint")
    parts = []
    for c, cam in enumerate(cams):
        m = np.flatnonzero(np.isfinite(U[:, c]))

        def res(p, P, u, cam=cam):
            R, a, b = _apply(cam.R, p)
            if image:
                return cam.intrinsics.with_extrinsics(R, a, b).project(P) - u
            return _plane_residuals(R, a, b, P, cam.normalise(u))

        p0 = np.array([0.0, 0.0, 0.0, cam.t1, cam.t3])
        P, u = S[m], U[m, c]
        J = np.empty((len(m), 5))
        for j, h in enumerate((1e-6, 1e-6, 1e-6, 1e-3, 1e-3)):
            e = np.zeros(5)
            e[j] = h
            J[:, j] = (res(p0 + e, P, u) - res(p0 - e, P, u)) / (2 * h)
        B = np.empty((len(m), 3))
        for j in range(3):
            e = np.zeros(3)
            e[j] = 1e-3
            B[:, j] = (res(p0, P + e, u) - res(p0, P - e, u)) / 2e-3
        b = (res(p0, P, u + 1e-4) - res(p0, P, u - 1e-4)) / 2e-4
        parts.append((m, np.linalg.pinv(J), B, b))
    cov = np.zeros((5 * C, 5 * C))
    for c, (mc, Ac, Bc, bc) in enumerate(parts):
        cov[5 * c:5 * c + 5, 5 * c:5 * c + 5] += sigma_px ** 2 * (Ac * bc ** 2) @ Ac.T
        for d, (md, Ad, Bd, _) in enumerate(parts):
            common, ic, id_ = np.intersect1d(mc, md, return_indices=True)
            w = sig_s[common] ** 2 * np.einsum("ij,ij->i", Bc[ic], Bd[id_])
            cov[5 * c:5 * c + 5, 5 * d:5 * d + 5] += (Ac[:, ic] * w) @ Ad[:, id_].T
    return cov


# --------------------------------------------------------------------------- whole rig


@dataclass(frozen=True, eq=False)
class RigCalibration:
    """Result of :func:`calibrate_rig`.

    ``rig`` the calibrated cameras; ``method`` the refinement used; ``stats`` the
    paper's Table 1 over the calibration points reconstructed with the rig
    (:func:`core.far.linecam.locate`) against their surveyed coordinates; ``located``
    ``(N, 3)`` those reconstructions (NaN where refused); ``ids`` the points;
    ``per_camera`` RMS image and plane residuals and the point count per camera.
    """

    rig: LineRig
    method: str
    ids: np.ndarray
    surveyed: np.ndarray
    located: np.ndarray
    stats: PositionStats | None
    per_camera: dict = field(default_factory=dict)
    #: (5C, 5C) covariance of the extrinsics (:func:`extrinsics_covariance`) or None
    cov: np.ndarray | None = None

    def as_dict(self) -> dict:
        d = self.rig.as_dict()
        d["refinement"] = self.method
        d["calibration_points"] = int(len(self.ids))
        if self.stats is not None:
            s = self.stats
            d["table1"] = {"rmse_x_mm": s.rmse[0], "rmse_y_mm": s.rmse[1], "rmse_z_mm": s.rmse[2],
                           "relative_error_max_percent": 100 * s.delta_max,
                           "relative_error_mean_percent": 100 * s.delta_mean,
                           "points_reconstructed": s.n}
        d["residuals"] = self.per_camera
        if self.cov is not None:
            d["extrinsics_cov"] = {"cameras": list(self.rig.names),
                                   "parameters": "per camera: small rotation theta_x, theta_y, "
                                                 "theta_z (rad, left-multiplied onto R), t1, t3 "
                                                 "(mm)",
                                   "matrix": self.cov.tolist()}
        return d


def calibrate_rig(intrinsics: Mapping[str, LineIntrinsics] | Sequence[LineIntrinsics],
                  ids, S, U, method: str = DEFAULT_REFINEMENT, sigma_px: float | None = None,
                  survey_sigma: tuple[float, float] = (2.0, 2.0), file: str = "",
                  progress=None) -> RigCalibration:
    """Calibrate every camera of ``intrinsics`` (columns of ``U``) from surveyed ``S``.

    ``sigma_px`` (joint only): pixel noise; None estimates it (:func:`estimate_noise`).
    ``progress(done, total, what)``, if given, is called before each stage (each camera,
    the bundle, the reconstruction, the covariance); an exception it raises stops the
    calibration there (the GUI's Cancel).

    ``ids`` ``(N,)`` point ids, ``S`` ``(N, 3)`` surveyed mm, ``U`` ``(N, C)`` pixels
    (NaN where a camera has no observation of that point).
    """
    if method not in REFINEMENTS:
        raise ValueError(f"method must be one of {REFINEMENTS}, got {method!r}")
    intr = list(intrinsics.values()) if isinstance(intrinsics, Mapping) else list(intrinsics)
    S = np.asarray(S, float)
    U = np.asarray(U, float)
    total = len(intr) + (1 if method == "joint" else 0) + 2

    def step(k: int, what: str) -> None:
        if progress is not None:
            progress(k, total, what)

    cams = []
    for c, ci in enumerate(intr):
        step(c, f"camera {ci.name}")
        m = np.isfinite(U[:, c])
        R, t1, t3 = linear_extrinsics(S[m], ci.normalise(U[m, c]), ci.name, file)
        if method in ("plane", "image"):
            cams.append(refine_camera(ci, R, t1, t3, S[m], U[m, c], method))
        else:
            cams.append(ci.with_extrinsics(R, t1, t3))
    noise = None
    if method == "joint":
        # start the bundle from eq. (10), which also gives the noise levels
        step(len(intr), "bundle adjustment (all cameras and points)")
        cams = [refine_camera(ci, cam.R, cam.t1, cam.t3, S[np.isfinite(U[:, c])],
                              U[np.isfinite(U[:, c]), c], "plane")
                for c, (ci, cam) in enumerate(zip(intr, cams))]
        noise = estimate_noise(cams, S, U)
        cams, _ = refine_joint(cams, S, U, sigma_px or noise[0], survey_sigma)
    rig = LineRig(tuple(cams))
    per = {}
    for c, cam in enumerate(cams):
        m = np.isfinite(U[:, c])
        ri = _image_residuals(cam, cam.R, cam.t1, cam.t3, S[m], U[m, c])
        rp = _plane_residuals(cam.R, cam.t1, cam.t3, S[m], cam.normalise(U[m, c]))
        per[cam.name] = {"points": int(m.sum()), "rms_image_px": float(np.sqrt(np.mean(ri ** 2))),
                         "rms_plane_mm": float(np.sqrt(np.mean(rp ** 2)))}
    step(total - 2, "reconstruction of the calibration points (Table 1)")
    loc = locate(rig, U)
    stats = position_stats(loc.points[loc.ok], S[loc.ok]) if loc.ok.any() else None
    if noise is None:
        noise = estimate_noise(cams, S, U)
    per["noise_estimate"] = {"sigma_px": noise[0], "sigma_survey_mm": noise[1],
                             "sigma_px_used": sigma_px or noise[0]}
    step(total - 1, "covariance of the extrinsics")
    cov = extrinsics_covariance(cams, S, U, sigma_px or noise[0], survey_sigma, method)
    step(total, "done")
    return RigCalibration(rig, method, np.asarray(ids), S, loc.points, stats, per, cov)


def format_table1(stats: PositionStats, title: str = "Table 1: calibration points") -> str:
    """Seed 001 Table 1 as fixed-width text."""
    x, y, z = stats.rmse
    return "\n".join([
        title,
        f"{'RMSE X/mm':>10} {'RMSE Y/mm':>10} {'RMSE Z/mm':>10} {'δ max/%':>9} {'δ mean/%':>9} {'n':>5}",
        f"{x:10.2f} {y:10.2f} {z:10.2f} {100 * stats.delta_max:9.3f} {100 * stats.delta_mean:9.3f} "
        f"{stats.n:5d}"])


def format_table2(ids, measured, truth, title: str = "Table 2: verification points") -> str:
    """Seed 001 Table 2 as fixed-width text: true, reconstructed, error, δ per point."""
    m, t = np.asarray(measured, float), np.asarray(truth, float)
    d = relative_error(m, t)
    lines = [title,
             f"{'point':>8} {'X':>9} {'Y':>9} {'Z':>9} | {'X̂':>9} {'Ŷ':>9} {'Ẑ':>9} | "
             f"{'ΔX':>7} {'ΔY':>7} {'ΔZ':>7} | {'δ/%':>6}"]
    for i, pid in enumerate(ids):
        e = m[i] - t[i]
        lines.append(f"{str(pid):>8} {t[i, 0]:9.1f} {t[i, 1]:9.1f} {t[i, 2]:9.1f} | "
                     f"{m[i, 0]:9.1f} {m[i, 1]:9.1f} {m[i, 2]:9.1f} | "
                     f"{e[0]:7.1f} {e[1]:7.1f} {e[2]:7.1f} | {100 * d[i]:6.2f}")
    return "\n".join(lines)
