"""The transform between the far segment's survey frame and the area camera's frame.

``calibrate linecams`` works in the total station's frame (the *survey* frame); the near
segment's P4P pose is in the area camera's frame.  The tracker's measuring frame is the
area camera's, so the far segment is mapped by ``survey_to_camera``::

    x_cam = R x_survey + t          (R 3×3, t mm)

stored as ``SURVEY_TO_CAMERA.json`` (``{"kind": "survey-to-camera", "R": 3×3, "t": [x, y,
z], "cov": 6×6, ...}``; ``cov`` is the covariance of ``(θx, θy, θz)`` rad — a small
rotation ``R ← exp([θ]×) R`` — and ``t`` mm) and as the session calibration record
``survey_to_camera``.  Two ways to obtain it:

* :func:`estimate_from_handover` — where both segments see the target (the hand-over
  band), the far segment's outer-LED positions (survey frame) and the same LEDs from
  the near pose (camera frame) are paired at the area-camera frames and related by a
  weighted absolute orientation (Umeyama start, Gauss–Newton on the Mahalanobis
  residual with each frame's 12×12 covariance — the near pose's covariance propagated to
  its four LEDs, plus the far LEDs' own), frames beyond the χ² 99.9 % quantile
  rejected iteratively, covariance ``(Σ Jᵀ W J)⁻¹`` scaled by χ²/dof when that exceeds 1,
  plus a systematic term for the far rig's calibration error, which is common to every
  frame and does not average out: its covariance (RIG.json ``extrinsics_cov``) carried
  through the estimate; without it, the excess scatter of the estimates on four range
  blocks of the band beyond their formal scatter.
* :func:`estimate_from_surveyed_target` — a flat target of surveyed points that the area
  camera sees: its planar P4P pose (camera ← target plane) composed with the plane's fit
  to the surveyed coordinates (target plane ← survey).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.far.linecam import LineCamera, LineRig
from core.geometry.absorient import absolute_orientation
from core.geometry.rotation import euler_to_matrix
from core.io.errors import InputError
from core.io.fileio import json_get, read_json

KIND = "survey-to-camera"


@dataclass(frozen=True)
class SurveyToCamera:
    """``x_cam = R x_survey + t``; ``cov`` (6, 6) of (θ rad, t mm) or None; ``info``:
    residual statistics of the estimate (JSON-able)."""

    R: np.ndarray
    t: np.ndarray
    cov: np.ndarray | None = None
    info: dict = field(default_factory=dict)

    def apply(self, P) -> np.ndarray:
        return np.asarray(P, float) @ self.R.T + self.t

    @property
    def pair(self):
        return self.R, self.t

    def sd(self) -> tuple[np.ndarray, np.ndarray]:
        """1σ of the rotation (deg, about x, y, z) and of the translation (mm)."""
        if self.cov is None:
            return np.full(3, np.nan), np.full(3, np.nan)
        d = np.sqrt(np.diag(self.cov))
        return np.degrees(d[:3]), d[3:]

    def as_json(self) -> dict:
        out = {"kind": KIND, "R": self.R.tolist(), "t": self.t.tolist(),
               "convention": "x_cam = R x_survey + t (mm)"}
        if self.cov is not None:
            sr, st = self.sd()
            out["cov"] = self.cov.tolist()
            out["cov_parameters"] = "small rotation theta_x, theta_y, theta_z (rad) "\
                                    "left-multiplied, then t_x, t_y, t_z (mm)"
            out["sd_rotation_deg"] = sr.tolist()
            out["sd_t_mm"] = st.tolist()
        out.update(self.info)
        return out


IDENTITY = SurveyToCamera(np.eye(3), np.zeros(3), None, {"source": "identity"})


def survey_to_camera_from_json(obj, file: str | None = None) -> SurveyToCamera:
    """Read a SURVEY_TO_CAMERA.json object (see the module docstring); ``R`` must be a
    rotation (orthonormal within 1e-6, det +1)."""
    f = None if file is None else str(file)
    kind = obj.get("kind") if isinstance(obj, dict) else None
    if kind != KIND:
        raise InputError(f'"kind" is {kind!r}; a survey-to-camera file needs "kind": "{KIND}"', f)
    R = json_get(obj, "R", f, "array", (3, 3))
    t = json_get(obj, "t", f, "array", (3,))
    if np.max(np.abs(R @ R.T - np.eye(3))) > 1e-6 or np.linalg.det(R) < 0:
        raise InputError('"R" is not a rotation matrix (orthonormal, determinant +1)', f)
    cov = json_get(obj, "cov", f, "array", (6, 6)) if "cov" in obj else None
    return SurveyToCamera(R, t, cov)


def load_survey_to_camera(path) -> SurveyToCamera:
    return survey_to_camera_from_json(read_json(path), str(path))


def rig_in_frame(rig: LineRig, R, t) -> LineRig:
    """The line rig re-expressed for points given in another frame ``x_new`` with
    ``x_old = R x_new + t`` (each camera's ``x_line = R_c x_old + t_c``): ``R_c R`` and
    ``t1 + r1·t``, ``t3 + r3·t`` (``t2`` is unobservable and not kept)."""
    R = np.asarray(R, float)
    t = np.asarray(t, float)
    cams = []
    for c in rig.cameras:
        cams.append(LineCamera(c.name, c.f_px, c.u0, c.k1, c.k2, c.pixels, R=c.R @ R,
                               t1=float(c.t1 + c.R[0] @ t), t3=float(c.t3 + c.R[2] @ t)))
    return LineRig(tuple(cams))


def rig_covariance_from_dict(obj, rig: LineRig, file: str | None = None) -> np.ndarray | None:
    """The ``extrinsics_cov`` of a RIG.json (``calibrate linecams``), reordered to
    ``rig``'s camera order; None when the file has none."""
    rec = obj.get("extrinsics_cov") if isinstance(obj, dict) else None
    if rec is None:
        return None
    names = rec.get("cameras") if isinstance(rec, dict) else None
    if not isinstance(names, list) or sorted(names) != sorted(rig.names):
        raise InputError("extrinsics_cov.cameras must name the rig's cameras", file)
    M = json_get(rec, "matrix", file, "array", (5 * len(names), 5 * len(names)),
                 where="extrinsics_cov")
    idx = np.concatenate([5 * names.index(n) + np.arange(5) for n in rig.names])
    return M[np.ix_(idx, idx)]


def rig_covariance_in_frame(cov, rig: LineRig, R, t) -> np.ndarray:
    """The extrinsics covariance of ``rig`` (camera order, per camera ``δθ, t1, t3``)
    carried to :func:`rig_in_frame` ``(rig, R, t)``: ``δθ`` is unchanged, ``t1' = t1 +
    r1·t`` moves with the rotation: ``δt1' = δt1 − ([R_c t]× δθ)₀`` (likewise ``t3``)."""
    C = len(rig.cameras)
    J = np.eye(5 * C)
    for c, cam in enumerate(rig.cameras):
        K = -_skew(cam.R @ np.asarray(t, float))
        J[5 * c + 3, 5 * c:5 * c + 3] = K[0]
        J[5 * c + 4, 5 * c:5 * c + 3] = K[2]
    return J @ cov @ J.T


def perturbed_rig(rig: LineRig, dp) -> LineRig:
    """``rig`` with its extrinsics moved by ``dp`` (5C,: per camera ``δθ, δt1, δt3``)."""
    dp = np.asarray(dp, float).reshape(-1, 5)
    cams = []
    for c, d in zip(rig.cameras, dp):
        cams.append(LineCamera(c.name, c.f_px, c.u0, c.k1, c.k2, c.pixels,
                               R=_rotvec_to_matrix(d[:3]) @ c.R, t1=c.t1 + d[3], t3=c.t3 + d[4]))
    return LineRig(tuple(cams))


def _skew(v):
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def _rotation_vector(R):
    from scipy.spatial.transform import Rotation
    return Rotation.from_matrix(R).as_rotvec()


def _rotvec_to_matrix(w):
    from scipy.spatial.transform import Rotation
    return Rotation.from_rotvec(w).as_matrix()


def led_points_and_cov(R, t, cov, points, h: float = 1e-6):
    """Camera-frame positions (F, n, 3) of target ``points`` (n, 3) under poses ``R, t``
    and their (F, 3n, 3n) covariance from the pose covariance ``cov`` (F, 6, 6) of
    (pitch, yaw, roll rad, t mm) (:class:`core.near.pnp.PoseResult`) by propagation."""
    from core.geometry.rotation import matrix_to_euler
    points = np.asarray(points, float)
    e = matrix_to_euler(R)
    C = np.einsum("fij,nj->fni", R, points) + t[:, None, :]
    F, n = C.shape[:2]
    J = np.zeros((F, 3 * n, 6))
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        Cp = np.einsum("fij,nj->fni", euler_to_matrix(e + d), points)
        Cm = np.einsum("fij,nj->fni", euler_to_matrix(e - d), points)
        J[:, :, k] = ((Cp - Cm) / (2 * h)).reshape(F, 3 * n)
    for k in range(3):
        J[:, k::3, 3 + k] = 1.0
    return C, np.einsum("fai,fij,fbj->fab", J, cov, J)


def fit_weighted(S, C, W, R0, t0, iterations: int = 10):
    """Gauss–Newton for ``C ≈ R S + t``: ``S``, ``C`` (F, m, 3) (zero where unused),
    ``W`` (F, 3m, 3m) weight (inverse covariance) of each frame's stacked residual.
    Returns ``(R, t, H, chi2_per_frame)`` with ``H = Σ Jᵀ W J`` at the solution."""
    R, t = np.asarray(R0, float), np.asarray(t0, float)
    F, m = S.shape[:2]
    for _ in range(iterations):
        RS = S @ R.T
        r = (RS + t - C).reshape(F, 3 * m)
        J = np.zeros((F, 3 * m, 6))
        J[:, :, :3] = (-_skew(RS)).reshape(F, 3 * m, 3)   # d(δθ × RS)/dδθ = −[RS]×
        for k in range(3):
            J[:, k::3, 3 + k] = 1.0
        JW = np.einsum("fai,fab->fib", J, W)
        H = np.einsum("fib,fbj->ij", JW, J)
        g = np.einsum("fib,fb->i", JW, r)
        dx = -np.linalg.solve(H, g)
        R = _rotvec_to_matrix(dx[:3]) @ R
        t = t + dx[3:] + 0.0
        # the translation increment is applied after rotating: t' = t + δt (the
        # parametrisation is C = exp([δθ]) R S + t + δt, linear in δt)
        if np.max(np.abs(dx)) < 1e-12:
            break
    RS = S @ R.T
    r = (RS + t - C).reshape(F, 3 * m)
    chi2 = np.einsum("fa,fab,fb->f", r, W, r)
    J = np.zeros((F, 3 * m, 6))
    J[:, :, :3] = (-_skew(RS)).reshape(F, 3 * m, 3)
    for k in range(3):
        J[:, k::3, 3 + k] = 1.0
    H = np.einsum("fai,fab,fbj->ij", J, W, J)
    return R, t, H, chi2


def estimate_from_handover(survey_pts, survey_var, near_R, near_t, near_cov, outer_points,
                           max_iter: int = 8, quantile: float = 0.999,
                           source: str = "hand-over", n_blocks: int = 4,
                           survey_jac=None, param_cov=None) -> SurveyToCamera:
    """``survey_to_camera`` from frames where both segments see the target.

    ``survey_pts`` (F, n, 3) the far segment's outer-LED positions at the area-camera
    frames' times (survey frame, mm; NaN where an LED is not measured) with covariances
    ``survey_var`` (F, n, 3, 3) mm²; ``near_R``, ``near_t``, ``near_cov`` the near
    pose of those frames (:class:`core.near.pnp.PoseResult` fields); ``outer_points``
    (n, 3) the outer LEDs in the target frame.  See the module docstring for the method.
    ``survey_jac`` (P, F, n, 3): derivative of ``survey_pts`` with respect to P parameters
    of the far segment's calibration whose covariance is ``param_cov`` (P, P) — their
    error is common to every frame, and is carried into the transform's covariance
    (the systematic term); without them the systematic term is estimated from range
    blocks of the band.
    Raises :class:`InputError` when fewer than 3 frames (12 pairs) remain usable."""
    from scipy.stats import chi2 as chi2_dist

    S = np.asarray(survey_pts, float)
    Vs = np.asarray(survey_var, float)
    ok = (np.all(np.isfinite(near_t), 1) & np.all(np.isfinite(near_cov.reshape(len(S), -1)), 1)
          & (np.sum(np.all(np.isfinite(S), -1), 1) >= 3))
    if ok.sum() < 3:
        raise InputError(f"only {int(ok.sum())} frames where both segments measure the target; "
                         "at least 3 are needed (a run through the hand-over band with both "
                         "rings lit)")
    S, Vs = S[ok], Vs[ok]
    C, Cc = led_points_and_cov(near_R[ok], near_t[ok], near_cov[ok], outer_points)
    F, n = S.shape[:2]
    used = np.all(np.isfinite(S), -1) & np.all(np.isfinite(Vs), (-2, -1))
    fit0 = absolute_orientation(np.where(used[..., None], S, np.nan).reshape(1, -1, 3),
                                np.where(used[..., None], C, np.nan).reshape(1, -1, 3))
    R, t = fit0.R[0], fit0.t[0]
    Sz = np.where(used[..., None], S, 0.0)
    Cz = np.where(used[..., None], C, 0.0)
    keep = np.ones(F, bool)
    big = 1e12
    for _ in range(max_iter):
        # residual covariance per frame: far LEDs rotated into the camera frame + near
        Vsr = np.where(used[..., None, None], Vs, big * np.eye(3))
        Cs = np.zeros((F, 3 * n, 3 * n))
        for i in range(n):
            Cs[:, 3 * i:3 * i + 3, 3 * i:3 * i + 3] = np.einsum(
                "ij,fjk,lk->fil", R, Vsr[:, i], R)
        Cov = Cs + np.where(np.repeat(used, 3, 1)[:, :, None] & np.repeat(used, 3, 1)[:, None, :],
                            Cc, 0.0)
        W = np.linalg.inv(Cov)
        R, t, H, chi2 = fit_weighted(Sz[keep], Cz[keep], W[keep], R, t)
        RS = Sz @ R.T
        r = np.where(used[..., None], RS + t - Cz, 0.0).reshape(F, 3 * n)
        chi2_all = np.einsum("fa,fab,fb->f", r, W, r)
        dof = 3 * used.sum(1)
        new_keep = chi2_all <= chi2_dist.ppf(quantile, np.maximum(dof, 1))
        if new_keep.sum() < 3:
            raise InputError("fewer than 3 frames are consistent between the two segments "
                             "(check the LED ids, the camera file and the line-camera rig)")
        if np.array_equal(new_keep, keep):
            break
        keep = new_keep
    dof_total = int(3 * used[keep].sum() - 6)
    chi2_dof = float(chi2_all[keep].sum() / max(dof_total, 1))
    formal = np.linalg.inv(H) * max(1.0, chi2_dof)
    excess = np.zeros(6)
    cov_cal = np.zeros((6, 6))
    rng = np.linalg.norm(np.asarray(near_t, float)[ok], axis=1)
    if survey_jac is not None and param_cov is not None:
        # δT = −H⁻¹ Σ_f J_fᵀ W_f (R δS_f) for a calibration error δS = Σ_j ∂S/∂p_j δp_j
        G = np.zeros((6, len(param_cov)))
        Jf = np.zeros((F, 3 * n, 6))
        Jf[:, :, :3] = (-_skew(Sz @ R.T)).reshape(F, 3 * n, 3)
        for k in range(3):
            Jf[:, k::3, 3 + k] = 1.0
        Hinv = np.linalg.inv(H)
        dS_all = np.asarray(survey_jac, float)[:, ok]
        for j in range(len(param_cov)):
            dS = np.where(used[..., None], dS_all[j], 0.0) @ R.T
            g = np.einsum("fai,fab,fb->i", Jf[keep], W[keep], dS.reshape(F, 3 * n)[keep])
            G[:, j] = -Hinv @ g
        cov_cal = G @ param_cov @ G.T
    else:
        # systematic disagreement of the segments (e.g. the far rig's calibration error,
        # which does not average out over frames): the excess scatter of the transform
        # estimated on range blocks of the band, beyond their own formal scatter
        kept = np.flatnonzero(keep)
        blocks = np.array_split(kept[np.argsort(rng[kept])], n_blocks)
        if min(len(b) for b in blocks) >= 12:
            est, var_k = [], []
            for blk in blocks:
                Rb, tb, Hb, _ = fit_weighted(Sz[blk], Cz[blk], W[blk], R, t)
                est.append(np.r_[_rotation_vector(Rb @ R.T), tb - t])
                var_k.append(np.diag(np.linalg.inv(Hb)))
            excess = np.maximum(0.0, np.var(np.asarray(est), 0, ddof=1) - np.mean(var_k, 0))
    cov = formal + np.diag(excess) + cov_cal
    res = np.linalg.norm(np.where(used[..., None], RS + t - Cz, np.nan), axis=-1)[keep]
    sd_sys = np.sqrt(excess + np.diag(cov_cal))
    info = {"source": source, "frames": int(F), "frames_used": int(keep.sum()),
            "frames_rejected": int(F - keep.sum()), "pairs_used": int(used[keep].sum()),
            "rms_mm": float(np.sqrt(np.nanmean(res ** 2))), "max_mm": float(np.nanmax(res)),
            "chi2_per_dof": chi2_dof,
            "sd_systematic_rotation_deg": np.degrees(sd_sys[:3]).tolist(),
            "sd_systematic_t_mm": sd_sys[3:].tolist(),
            "systematic_from": ("the far rig's calibration covariance" if param_cov is not None
                                else "range blocks of the band"),
            "range_mm": [float(np.min(rng[keep])), float(np.max(rng[keep]))]}
    return SurveyToCamera(R, t, cov, info)


def estimate_from_surveyed_target(camera, names, survey_xyz, uv, sigma_px: float = 0.03,
                                  flat_tol_mm: float = 2.0) -> SurveyToCamera:
    """``survey_to_camera`` from a flat target of surveyed points seen by the area camera.

    ``names`` (n,), ``survey_xyz`` (n, 3) survey-frame mm (n ≥ 4, coplanar within
    ``flat_tol_mm``), ``uv`` (F, n, 2) px observations in the same order (NaN: unseen).
    The plane frame (origin at the centroid, axes from the SVD of the points) gives a
    planar target; its P4P pose per frame is ``x_cam = R_p x_plane + t_p`` and with
    ``x_plane = A (x_survey − c)`` the transform is ``R = R_p A``, ``t = t_p − R c``,
    averaged over the frames (covariance from the P4P covariance, divided by F)."""
    from core.geometry.rotation import matrix_to_euler
    from core.near.pnp import PlanarTarget, solve_planar_pose

    X = np.asarray(survey_xyz, float)
    if len(X) < 4:
        raise InputError(f"{len(X)} surveyed points; a planar P4P needs at least 4")
    c = X.mean(0)
    _, sv, Vt = np.linalg.svd(X - c)
    A = Vt.copy()
    if np.linalg.det(A) < 0:
        A[2] *= -1
    plane = (X - c) @ A.T
    off = float(np.max(np.abs(plane[:, 2])))
    if off > flat_tol_mm:
        raise InputError(f"the surveyed target points are {off:.1f} mm off their common plane; "
                         f"a flat target (within {flat_tol_mm:g} mm) is needed")
    plane[:, 2] = 0.0
    tgt = PlanarTarget(tuple(str(n) for n in names), plane)
    res = solve_planar_pose(camera, tgt, uv, sigma_px=sigma_px, track=True)
    good = res.ok
    if not good.any():
        raise InputError("the surveyed target's pose could not be solved in any frame "
                         "(at least 4 points seen, not collinear, are needed)")
    Rs = res.R[good] @ A
    ts = res.t[good] - np.einsum("fij,j->fi", Rs, c)
    # mean rotation (chordal L2) and mean translation
    U, _, Vt2 = np.linalg.svd(Rs.sum(0))
    R = U @ np.diag([1, 1, np.linalg.det(U @ Vt2)]) @ Vt2
    t = ts.mean(0)
    # covariance: pose covariance of one frame (euler → small rotation in the camera
    # frame by finite differences), mean over frames / F
    e = matrix_to_euler(res.R[good])
    Jr = np.zeros((good.sum(), 3, 3))
    h = 1e-7
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        dR = euler_to_matrix(e + d) @ np.swapaxes(euler_to_matrix(e - d), 1, 2)
        Jr[:, :, k] = np.stack([dR[:, 2, 1], dR[:, 0, 2], dR[:, 1, 0]], -1) / (2 * h)
    cov = np.zeros((good.sum(), 6, 6))
    ce = res.cov[good]
    Jt = -_skew(np.einsum("fij,j->fi", Rs, c))      # t = t_p − R c: ∂t/∂θ = [R c]×
    J = np.zeros((good.sum(), 6, 6))
    J[:, :3, :3] = Jr
    J[:, 3:, :3] = -Jt @ Jr
    J[:, 3:, 3:] = np.eye(3)
    cov = np.einsum("fij,fjk,flk->fil", J, ce, J)
    n_f = int(good.sum())
    cov = cov.mean(0) / n_f
    spread = np.degrees(np.max([np.arccos(np.clip((np.trace(R.T @ r) - 1) / 2, -1, 1))
                                for r in Rs]))
    info = {"source": "surveyed target (P4P)", "frames_used": n_f,
            "points": len(X), "rms_px_median": float(np.median(res.rms_px[good])),
            "frame_spread_deg": float(spread), "plane_flatness_mm": off}
    return SurveyToCamera(R, t, cov, info)
