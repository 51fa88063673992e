"""Tsai's two-step camera calibration, coplanar form (Tsai 1987; seed 000 §2.2).

Camera model (pixels, square pixels, image centre ``c`` known)::

    x_cam = R · (X, Y, 0) + T                     (R, T: plane → camera)
    ideal = c + f · (x_cam[0], x_cam[1]) / x_cam[2]
    ideal = c + d (1 + k1 |d|²),  d = real − c     (seed 000 eq. 3; Tsai's κ1)

Step 1 — radial alignment constraint (RAC): real offsets are parallel to ideal ones,
so ``Xd / Yd = (r1 X + r2 Y + Tx) / (r4 X + r5 Y + Ty)``: a linear system in
``(r1, r2, Tx, r4, r5) / Ty``, from which ``|Ty|``, its sign and ``R`` follow.
Step 2 — ``f`` and ``Tz`` linearly (with ``k1 = 0``), then ``f, Tz, k1`` by nonlinear
least squares (Tsai's step 2).  Finally all parameters are refined together on the
real-image reprojection error (the maximum-likelihood criterion for pixel noise).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from core.geometry.distortion import distort, undistort
from core.geometry.rotation import nearest_rotation, rotvec_to_matrix
from core.io.errors import InputError


@dataclass(frozen=True)
class TsaiCamera:
    """A calibrated camera relative to a plane (Z = 0).

    ``R``, ``T`` map plane mm to camera mm; ``f`` px; ``k1`` px⁻²; ``center`` px.
    """

    R: np.ndarray
    T: np.ndarray
    f: float
    k1: float
    center: tuple[float, float]

    @property
    def homography(self) -> np.ndarray:
        """Plane mm → ideal px: ``K [r1 r2 T]`` normalised to ``H[2,2] = 1``."""
        K = np.array([[self.f, 0, self.center[0]], [0, self.f, self.center[1]], [0, 0, 1.0]])
        H = K @ np.column_stack([self.R[:, 0], self.R[:, 1], self.T])
        return H / H[2, 2]

    def project(self, xy) -> np.ndarray:
        """Plane points ``(..., 2)`` mm → real image pixels."""
        xy = np.asarray(xy, float)
        pc = xy[..., 0:1] * self.R[:, 0] + xy[..., 1:2] * self.R[:, 1] + self.T
        ideal = np.asarray(self.center) + self.f * pc[..., :2] / pc[..., 2:3]
        return distort(ideal, self.k1, self.center)

    def as_dict(self) -> dict:
        return {"R": self.R.tolist(), "T": self.T.tolist(), "f_px": self.f, "k1": self.k1,
                "center": list(self.center)}

    @classmethod
    def from_dict(cls, d: dict) -> "TsaiCamera":
        return cls(np.asarray(d["R"], float), np.asarray(d["T"], float), float(d["f_px"]),
                   float(d["k1"]), tuple(float(x) for x in d["center"]))


@dataclass(frozen=True)
class TsaiResult:
    """The stages of the calibration and the final model with its residuals (px)."""

    camera: TsaiCamera          # final (fully refined)
    stage1: TsaiCamera          # RAC + linear f, Tz (k1 = 0)
    stage2: TsaiCamera          # Tsai's nonlinear f, Tz, k1
    residuals: np.ndarray = field(repr=False)   # (n, 2) real-image residuals of `camera`
    rms: float = 0.0

    def as_dict(self) -> dict:
        return {**self.camera.as_dict(), "stage1": self.stage1.as_dict(),
                "stage2": self.stage2.as_dict(), "rms_px": self.rms,
                "max_px": float(np.max(np.hypot(*self.residuals.T))) if len(self.residuals) else 0.0}


def _rac(xd, yd, X, Y):
    """Tsai step 1 on offsets (xd, yd) from the centre: R (3×3) and Tx, Ty."""
    A = np.column_stack([yd * X, yd * Y, yd, -xd * X, -xd * Y])
    a, *_ = np.linalg.lstsq(A, xd, rcond=None)
    a1, a2, a3, a4, a5 = a   # r1/Ty, r2/Ty, Tx/Ty, r4/Ty, r5/Ty
    sr = a1 * a1 + a2 * a2 + a4 * a4 + a5 * a5
    det = a1 * a5 - a4 * a2
    if abs(det) > 1e-12 * sr:
        ty2 = (sr - np.sqrt(max(sr * sr - 4 * det * det, 0.0))) / (2 * det * det)
    else:  # a row or column of the 2×2 block vanishes (Tsai's special case)
        ty2 = 1.0 / max(a1 * a1 + a2 * a2, a4 * a4 + a5 * a5)
    ty = np.sqrt(ty2)
    # sign of Ty: the point farthest from the centre must land on the same side
    k = int(np.argmax(xd * xd + yd * yd))
    x = a1 * ty * X[k] + a2 * ty * Y[k] + a3 * ty
    y = a4 * ty * X[k] + a5 * ty * Y[k] + ty
    if np.sign(x) != np.sign(xd[k]) or np.sign(y) != np.sign(yd[k]):
        ty = -ty
    r1, r2, tx, r4, r5 = a1 * ty, a2 * ty, a3 * ty, a4 * ty, a5 * ty
    r3 = np.sqrt(max(1.0 - r1 * r1 - r2 * r2, 0.0))
    r6 = np.sqrt(max(1.0 - r4 * r4 - r5 * r5, 0.0))
    if r1 * r4 + r2 * r5 > 0:   # rows 1 and 2 must be orthogonal
        r6 = -r6
    row1, row2 = np.array([r1, r2, r3]), np.array([r4, r5, r6])
    R = np.vstack([row1, row2, np.cross(row1, row2)])
    # r3, r6 come from square roots and are inexact when small: make R a rotation
    return nearest_rotation(R), tx, ty


def _project_ideal(params, X, Y, center, R0):
    R = rotvec_to_matrix(params[:3]) @ R0
    T = params[3:6]
    f = params[6]
    pc = np.outer(X, R[:, 0]) + np.outer(Y, R[:, 1]) + T
    return np.asarray(center) + f * pc[:, :2] / pc[:, 2:3]


def calibrate(uv, xy, center, refine: bool = True, min_tilt_deg: float = 0.5) -> TsaiResult:
    """Coplanar Tsai calibration from real image points ``uv`` (n, 2) px and plane points
    ``xy`` (n, 2) mm, with the image (and distortion) centre ``center`` known.

    Needs ≥ 5 points not all on a line (the constructed flexible target gives hundreds),
    and the plane tilted at least ``min_tilt_deg`` from the image plane.
    """
    uv, xy = np.asarray(uv, float), np.asarray(xy, float)
    if len(uv) < 5:
        raise InputError(f"{len(uv)} points; Tsai's coplanar calibration needs at least 5")
    c = np.asarray(center, float)
    xd, yd = uv[:, 0] - c[0], uv[:, 1] - c[1]
    X, Y = xy[:, 0], xy[:, 1]
    R, tx, ty = _rac(xd, yd, X, Y)

    def linear_f_tz(R):
        yi = R[1, 0] * X + R[1, 1] * Y + ty
        wi = R[2, 0] * X + R[2, 1] * Y
        A = np.column_stack([yi, -yd])
        b = wi * yd
        # use x as well (square pixels): xi f − xd Tz = wi xd
        xi = R[0, 0] * X + R[0, 1] * Y + tx
        A = np.vstack([A, np.column_stack([xi, -xd])])
        b = np.concatenate([b, wi * xd])
        (f, tz), *_ = np.linalg.lstsq(A, b, rcond=None)
        return f, tz

    # A plane (nearly) parallel to the image leaves f and Tz inseparable: the known
    # degeneracy of coplanar Tsai (Tsai recommends a tilt of tens of degrees).
    tilt = float(np.degrees(np.arcsin(min(np.hypot(R[2, 0], R[2, 1]), 1.0))))
    if tilt < min_tilt_deg:
        raise InputError(f"the wall plane is within {tilt:.2g}° of parallel to the image plane: "
                         "Tsai's f and Tz cannot be separated; tilt the camera by a few degrees "
                         "or map with another model (--method homography|joint)")
    f, tz = linear_f_tz(R)
    if f < 0:   # wrong choice of r3 sign (Tsai): flip r3, r6, r7, r8
        R = R * np.array([[1, 1, -1], [1, 1, -1], [-1, -1, 1]])
        f, tz = linear_f_tz(R)
    if f <= 0 or tz <= 0:
        raise InputError("Tsai calibration failed: no solution puts the plane in front of the "
                         "camera; check the point correspondences")
    T = np.array([tx, ty, tz])
    stage1 = TsaiCamera(R, T, float(f), 0.0, (float(c[0]), float(c[1])))

    # Tsai step 2 (nonlinear): f, Tz, k1 on  d (1 + k1 |d|²) = f · (x, y)/(w + Tz)
    r2d = xd * xd + yd * yd
    s = float(np.max(r2d)) or 1.0
    xi = R[0, 0] * X + R[0, 1] * Y + tx
    yi = R[1, 0] * X + R[1, 1] * Y + ty
    wi = R[2, 0] * X + R[2, 1] * Y

    def fun2(p):
        f_, tz_, kap = p
        g = 1.0 + kap / s * r2d
        return np.concatenate([xd * g - f_ * xi / (wi + tz_), yd * g - f_ * yi / (wi + tz_)])

    sol = least_squares(fun2, [f, tz, 0.0], method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    f2, tz2, kap2 = sol.x
    stage2 = TsaiCamera(R, np.array([tx, ty, tz2]), float(f2), float(kap2 / s), stage1.center)

    cam = stage2
    if refine:
        # all parameters on the real-image residual (ML for pixel noise)
        # rotation as a small correction of the step-1 R (no singularity nearby)
        p0 = np.concatenate([np.zeros(3), cam.T, [cam.f, kap2]])

        # optimise the correction to p0 (termination tests are relative to |x|: a
        # correction starting at 0 is not stopped early by the large T entries)
        def fun3(dp):
            p = p0 + dp
            ideal = _project_ideal(p, X, Y, c, R)
            return (distort(ideal, p[7] / s, c) - uv).ravel()

        sol3 = least_squares(fun3, np.zeros_like(p0), method="lm", xtol=1e-15, ftol=1e-15,
                             gtol=1e-15, x_scale="jac")
        p = p0 + sol3.x
        cam = TsaiCamera(rotvec_to_matrix(p[:3]) @ R, p[3:6].copy(), float(p[6]), float(p[7] / s),
                         stage1.center)
    res = uv - cam.project(xy)
    return TsaiResult(cam, stage1, stage2, res, float(np.sqrt(np.mean(np.sum(res**2, 1)))))


def image_to_plane(camera: TsaiCamera, uv) -> np.ndarray:
    """Real pixels → plane mm through a Tsai camera (undistort, then inverse homography)."""
    from core.geometry.homography import apply
    ideal = undistort(uv, camera.k1, camera.center)
    return apply(np.linalg.inv(camera.homography), ideal)
