"""The area camera: OpenCV's pinhole model with distortion ``(k1, k2, p1, p2, k3)``.

Frames and units
----------------
* Camera frame: ``x`` right, ``y`` down, ``z`` along the optical axis (mm).
* Normalised image coordinates ``(x, y) = (X/Z, Y/Z)`` (dimensionless), "ideal" when
  undistorted, "distorted" after the lens model.
* Pixels ``(u, v)``: OpenCV convention (origin at the centre of the top-left pixel),
  ``[u, v, 1]ᵀ = K [x_d, y_d, 1]ᵀ``.

Distortion (OpenCV), with ``r² = x² + y²``::

    x_d = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2 x²)
    y_d = y (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2 y²) + 2 p2 x y

Undistortion inverts this with Newton's method on the 2×2 Jacobian (``PITFALLS.md``:
``cv2.undistortPoints`` is a fixed-point iteration and is off by pixels for strong
distortion).  Everything broadcasts over leading axes ``(..., 2)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core.io.errors import InputError
from core.io.fileio import json_get, read_json


@dataclass(frozen=True)
class PinholeCamera:
    """Calibrated area camera.

    ``K``: 3×3 intrinsic matrix (px); ``dist``: ``[k1, k2, p1, p2, k3]``;
    ``image_size``: ``(W, H)`` in px.
    """

    K: np.ndarray
    dist: np.ndarray
    image_size: tuple[int, int]

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    def as_json(self) -> dict:
        """The contract's ``CAMERA.json`` object."""
        return {"kind": "pinhole", "K": np.asarray(self.K).tolist(),
                "dist": np.asarray(self.dist).tolist(), "image_size": list(self.image_size)}


def camera_from_fov(width: int, height: int, hfov_deg: float, dist=(0.0, 0.0, 0.0, 0.0, 0.0),
                    ) -> PinholeCamera:
    """Square-pixel camera with horizontal field of view ``hfov_deg`` and principal point at
    the image centre ``((W−1)/2, (H−1)/2)``."""
    f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    K = np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
    return PinholeCamera(K, np.asarray(dist, float), (int(width), int(height)))


def load_camera(path) -> PinholeCamera:
    """Read ``CAMERA.json`` (``{"kind": "pinhole", "K", "dist", "image_size"}``)."""
    spath = str(path)
    obj = read_json(path)
    kind = obj.get("kind")
    if kind != "pinhole":
        raise InputError(f"'kind' is {kind!r}; a pinhole area-camera file "
                         "(\"kind\": \"pinhole\") is needed", spath)
    K = json_get(obj, "K", spath, "array", shape=(3, 3))
    dist = json_get(obj, "dist", spath, "array")
    if dist.ndim != 1 or dist.size not in (4, 5):
        raise InputError("'dist' must be [k1, k2, p1, p2, k3] (or 4 values without k3)", spath)
    dist = np.concatenate([dist, np.zeros(5 - dist.size)])
    size = json_get(obj, "image_size", spath, "array", shape=(2,))
    if np.any(size <= 0) or np.any(size != np.round(size)):
        raise InputError("'image_size' must be two positive whole numbers [W, H]", spath)
    if K[0, 0] <= 0 or K[1, 1] <= 0 or K[1, 0] != 0 or np.any(K[2] != [0, 0, 1]):
        raise InputError("'K' must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0",
                         spath)
    return PinholeCamera(K, dist, (int(size[0]), int(size[1])))


# --------------------------------------------------------------------------- distortion
def distort_planes(x, y, dist, jacobian: bool = False) -> tuple:
    """The Brown–Conrady model on coordinate planes: ideal normalised ``x``, ``y`` (any
    equal shapes) → distorted ``xd``, ``yd``, and with ``jacobian`` also ``∂xd/∂x``,
    ``∂xd/∂y`` (= ``∂yd/∂x``) and ``∂yd/∂y``.  The one place of the model; the
    functions below and the pose solvers' residuals call it."""
    k1, k2, p1, p2, k3 = (float(v) for v in dist)
    xx, yy, xy = x * x, y * y, x * y
    r2 = xx + yy
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + (2.0 * p1) * xy + p2 * (r2 + 2.0 * xx)
    yd = y * radial + p1 * (r2 + 2.0 * yy) + (2.0 * p2) * xy
    if not jacobian:
        return xd, yd
    drad = k1 + r2 * (2.0 * k2 + (3.0 * k3) * r2)  # d radial / d r²
    j01 = 2.0 * xy * drad + (2.0 * p1) * x + (2.0 * p2) * y
    j00 = radial + 2.0 * xx * drad + (2.0 * p1) * y + (6.0 * p2) * x
    j11 = radial + 2.0 * yy * drad + (6.0 * p1) * y + (2.0 * p2) * x
    return xd, yd, j00, j01, j11


def distort(xy, dist) -> np.ndarray:
    """Ideal normalised ``(..., 2)`` → distorted normalised ``(..., 2)``."""
    return np.stack(distort_planes(xy[..., 0], xy[..., 1], dist), axis=-1)


def distort_jacobian(xy, dist) -> tuple[np.ndarray, np.ndarray]:
    """Distorted point and its Jacobian ``∂(x_d, y_d)/∂(x, y)``, shapes ``(..., 2)`` and
    ``(..., 2, 2)``."""
    xd, yd, j00, j01, j11 = distort_planes(xy[..., 0], xy[..., 1], dist, jacobian=True)
    J = np.empty(xd.shape + (2, 2))
    J[..., 0, 0] = j00
    J[..., 0, 1] = J[..., 1, 0] = j01
    J[..., 1, 1] = j11
    return np.stack([xd, yd], axis=-1), J


def undistort(xy_d, dist, iterations: int = 20, tol: float = 1e-15) -> np.ndarray:
    """Distorted normalised ``(..., 2)`` → ideal normalised, by Newton's method.

    Starts from the distorted point itself; each step solves the 2×2 system exactly.
    Converges quadratically wherever the distortion map is locally invertible (inside
    the image of every real lens); points where it is not are returned as NaN.
    """
    xy_d = np.asarray(xy_d, float)
    if not np.any(np.asarray(dist, float)):
        return xy_d.copy()
    x = xy_d.copy()
    for _ in range(iterations):
        f, J = distort_jacobian(x, dist)
        r = f - xy_d
        det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
        dx = (J[..., 1, 1] * r[..., 0] - J[..., 0, 1] * r[..., 1]) / det
        dy = (-J[..., 1, 0] * r[..., 0] + J[..., 0, 0] * r[..., 1]) / det
        x[..., 0] -= dx
        x[..., 1] -= dy
        if np.nanmax(np.abs(np.stack([dx, dy])), initial=0.0) < tol:
            break
    bad = np.abs(distort(x, dist) - xy_d).max(axis=-1) > 1e-9
    if np.any(bad):
        x[bad] = np.nan
    return x


# --------------------------------------------------------------------------- pixels
def pixels_to_distorted(camera: PinholeCamera, uv) -> np.ndarray:
    """Pixels ``(..., 2)`` → distorted normalised coordinates (``K⁻¹``)."""
    uv = np.asarray(uv, float)
    K = camera.K
    yd = (uv[..., 1] - K[1, 2]) / K[1, 1]
    xd = (uv[..., 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
    return np.stack([xd, yd], axis=-1)


def distorted_to_pixels(camera: PinholeCamera, xy_d) -> np.ndarray:
    """Distorted normalised ``(..., 2)`` → pixels (``K``)."""
    K = camera.K
    u = K[0, 0] * xy_d[..., 0] + K[0, 1] * xy_d[..., 1] + K[0, 2]
    v = K[1, 1] * xy_d[..., 1] + K[1, 2]
    return np.stack([u, v], axis=-1)


def undistort_pixels(camera: PinholeCamera, uv) -> np.ndarray:
    """Observed pixels ``(..., 2)`` → ideal normalised coordinates."""
    return undistort(pixels_to_distorted(camera, uv), camera.dist)


def normalized_to_pixels(camera: PinholeCamera, xy) -> np.ndarray:
    """Ideal normalised ``(..., 2)`` → observed (distorted) pixels."""
    return distorted_to_pixels(camera, distort(np.asarray(xy, float), camera.dist))


def project(camera: PinholeCamera, R, t, points) -> np.ndarray:
    """Project points into pixels.

    ``R`` ``(..., 3, 3)`` and ``t`` ``(..., 3)`` map the points' frame into the camera
    frame (``x_cam = R x + t``); ``points`` ``(n, 3)`` (or ``(..., n, 3)``).  Returns
    ``(..., n, 2)`` pixels.  Raises ``InputError`` if a point is not in front of the
    camera (``z ≤ 0``): its projection would be meaningless.
    """
    R = np.asarray(R, float)
    t = np.asarray(t, float)
    P = np.asarray(points, float)
    xc = np.einsum("...ij,...nj->...ni", R, P) + t[..., None, :]
    z = xc[..., 2]
    if np.any(~(z > 0)):
        raise InputError("a point is behind the camera (z ≤ 0 in the camera frame); "
                         "only points in front of the camera can be imaged")
    return normalized_to_pixels(camera, xc[..., :2] / z[..., None])
