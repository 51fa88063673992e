"""Line-scan cameras behind a cylindrical lens: model, viewing planes, position solve.

Seed 001 §3.1.  A line camera measures one coordinate: with ``R`` (world → camera,
rows ``r1, r2, r3``) and ``t = (t1, t2, t3)``, a world point ``P`` (mm) images at
the normalised coordinate

    x_n = (r1·P + t1) / (r3·P + t3)                                    (eq. 1)

i.e. it lies on the *viewing plane*

    (x_n r3 − r1)·P + x_n t3 − t1 = 0                                  (eq. 2)

``t2`` never appears and is not part of the model.  Pixels ``u`` (0 = centre of the
first pixel) map to ``x_n`` through the intrinsics (``INTERFACES.md``)::

    x_d = (u − u0) / f,    x_n = x_d (1 + k1 x_d² + k2 x_d⁴)

Public API (used by the near segment's segmented tracker and the devices):

* :class:`LineIntrinsics` — ``f_px, u0, k1, k2, pixels``; ``normalise(u)``,
  ``pixel(x_n)``, ``px_per_xn(x_n)``.
* :class:`LineCamera` — intrinsics + ``R`` (3×3 world→camera), ``t1``, ``t3``;
  ``project(P)``, ``plane(u)``, ``depth(P)``; JSON record via ``as_dict``/``from_dict``.
* :class:`LineRig` — an ordered tuple of cameras with their parameters stacked for
  vectorised work; ``project(P) -> (N, C)`` pixels, ``index(name)``.
* :func:`locate` — 3-D points from an ``(N, C)`` array of pixel observations (NaN =
  not seen), vectorised over ``N``; returns a :class:`Located` with the points, the
  per-point status, residual, number of cameras and predicted uncertainty.

Length (over 400 lines): one model and its solve (seed 001 §3.1) — the camera, the rig,
their file records with the contract's checks, and the vectorised position solve.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from core.far.gsi import MAX_COORD_MM
from core.geometry.rotation import euler_to_matrix, matrix_to_euler
from core.io.errors import InputError

# --------------------------------------------------------------------------- intrinsics


def _distort(x_d, k1, k2):
    """``x_d → x_n`` (the contract's radial model, one coordinate)."""
    x2 = x_d * x_d
    return x_d * (1.0 + k1 * x2 + k2 * x2 * x2)


def _undistort(x_n, k1, k2, iterations: int = 8):
    """``x_n → x_d``: Newton on ``x_d (1 + k1 x_d² + k2 x_d⁴) = x_n`` (PITFALLS: no
    fixed-point iteration).  Converges in ≤ 5 steps for |k1|, |k2| < 0.3 over the field."""
    x_n = np.asarray(x_n, dtype=float)
    x = x_n.copy()
    for _ in range(iterations):
        x2 = x * x
        g = x * (1.0 + k1 * x2 + k2 * x2 * x2) - x_n
        dg = 1.0 + 3.0 * k1 * x2 + 5.0 * k2 * x2 * x2
        x = x - g / dg
    return x


@dataclass(frozen=True, eq=False)
class LineIntrinsics:
    """Intrinsics of one line camera (``INTRINSICS.json`` entry).

    ``f_px``: focal length in pixels; ``u0``: principal point (px, pixel centres
    numbered from 0); ``k1``, ``k2``: radial distortion of the normalised coordinate;
    ``pixels``: sensor length.
    """

    name: str
    f_px: float
    u0: float
    k1: float = 0.0
    k2: float = 0.0
    pixels: int = 2048

    def normalise(self, u) -> np.ndarray:
        """Pixels → normalised coordinate ``x_n = tan`` of the viewing angle."""
        x_d = (np.asarray(u, dtype=float) - self.u0) / self.f_px
        return _distort(x_d, self.k1, self.k2)

    def pixel(self, x_n) -> np.ndarray:
        """Normalised coordinate → pixels (inverse of :meth:`normalise`)."""
        return self.u0 + self.f_px * _undistort(x_n, self.k1, self.k2)

    def px_per_xn(self, x_n) -> np.ndarray:
        """``du/dx_n`` (px per unit normalised coordinate) at ``x_n``."""
        x_d = _undistort(x_n, self.k1, self.k2)
        x2 = x_d * x_d
        return self.f_px / (1.0 + 3.0 * self.k1 * x2 + 5.0 * self.k2 * x2 * x2)

    def with_extrinsics(self, R, t1: float, t3: float) -> "LineCamera":
        return LineCamera(self.name, self.f_px, self.u0, self.k1, self.k2, self.pixels,
                          np.array(R, dtype=float), float(t1), float(t3))

    def as_dict(self) -> dict[str, Any]:
        return {"f_px": self.f_px, "u0": self.u0, "k1": self.k1, "k2": self.k2,
                "pixels": int(self.pixels)}


def intrinsics_from_dict(name: str, d: Mapping[str, Any], file: str = "") -> LineIntrinsics:
    """Parse one ``cameras.<name>`` entry of ``INTRINSICS.json`` (or ``RIG.json``).

    Every key of the contract (``f_px``, ``u0``, ``k1``, ``k2``, ``pixels``) is
    required: a missing ``k1`` is a file that lost its distortion, not ``k1 = 0``.
    The principal point must lie within a sensor length of the sensor and the focal
    length between 1 px and 1000 sensor lengths (anything else is no line camera and
    makes the normalised coordinates overflow).
    """
    from core.io.fileio import json_get
    where = f"cameras.{name}"
    if not isinstance(d, Mapping):
        raise InputError(f"{where} must be a JSON object {{\"f_px\": ..., \"u0\": ..., "
                         f"\"k1\": ..., \"k2\": ..., \"pixels\": ...}}, got {type(d).__name__}",
                         file)
    f = json_get(d, "f_px", file, "number", where=where)
    if f <= 0:
        raise InputError(f"{where}.f_px is {f}; a positive focal length in pixels is needed", file)
    u0 = json_get(d, "u0", file, "number", where=where)
    k1 = json_get(d, "k1", file, "number", where=where)
    k2 = json_get(d, "k2", file, "number", where=where)
    pixels = json_get(d, "pixels", file, "number", where=where)
    if pixels < 2 or pixels != int(pixels) or pixels > 1e6:
        raise InputError(f"{where}.pixels is {pixels}; a whole number of pixels, 2 … 10⁶, is "
                         "needed", file)
    if not 1.0 <= f <= 1000.0 * pixels:
        raise InputError(f"{where}.f_px is {f}; a positive focal length in pixels, 1 … "
                         f"{1000 * int(pixels)}, is needed", file)
    if not -pixels <= u0 <= 2.0 * pixels:
        raise InputError(f"{where}.u0 is {u0}; the principal point in pixels, near the "
                         f"{int(pixels)}-pixel sensor ({-int(pixels)} … {2 * int(pixels)}), "
                         "is needed", file)
    if abs(k1) > 1 or abs(k2) > 1:
        raise InputError(f"{where}: |k1|, |k2| must be < 1 (got {k1}, {k2})", file)
    return LineIntrinsics(str(name), f, u0, k1, k2, int(pixels))


# --------------------------------------------------------------------------- one camera


@dataclass(frozen=True, eq=False)
class LineCamera(LineIntrinsics):
    """A calibrated line camera: intrinsics plus ``R`` (world → camera) and ``t1, t3`` (mm).

    The camera measures ``x_n = (r1·P + t1)/(r3·P + t3)``; ``r2``/``t2`` (along the
    cylinder axis) are unobservable; ``R`` is kept whole (``r2 = r3 × r1``).
    """

    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t1: float = 0.0
    t3: float = 0.0

    @property
    def intrinsics(self) -> LineIntrinsics:
        return LineIntrinsics(self.name, self.f_px, self.u0, self.k1, self.k2, self.pixels)

    def depth(self, P) -> np.ndarray:
        """``r3·P + t3`` (mm): positive for points in front of the camera."""
        return np.asarray(P, float) @ self.R[2] + self.t3

    def project_xn(self, P) -> np.ndarray:
        """``(..., 3)`` world points → normalised coordinate (eq. 1)."""
        P = np.asarray(P, float)
        return (P @ self.R[0] + self.t1) / (P @ self.R[2] + self.t3)

    def project(self, P) -> np.ndarray:
        """``(..., 3)`` world points → pixels ``u``."""
        return self.pixel(self.project_xn(P))

    def plane(self, u) -> tuple[np.ndarray, np.ndarray]:
        """Viewing plane(s) of pixel(s) ``u`` (eq. 2): ``n·P + d = 0``.

        Returns ``n`` of shape ``(..., 3)`` and ``d`` of shape ``(...)``; ``n`` is not
        normalised (``|n|`` ≈ 1 near the optical axis).
        """
        x = self.normalise(u)[..., None]
        n = x * self.R[2] - self.R[0]
        return n, x[..., 0] * self.t3 - self.t1

    def as_dict(self) -> dict[str, Any]:
        d = super().as_dict()
        d.update({"R": self.R.tolist(), "t1": self.t1, "t3": self.t3,
                  "pitch_yaw_roll_deg": np.rad2deg(matrix_to_euler(self.R)).tolist()})
        return d

    @classmethod
    def from_euler(cls, intr: LineIntrinsics, angles, t1: float, t3: float) -> "LineCamera":
        """Build from (pitch, yaw, roll) radians of seed 001 eq. (11)."""
        return intr.with_extrinsics(euler_to_matrix(angles), t1, t3)


def camera_from_dict(name: str, d: Mapping[str, Any], file: str = "") -> LineCamera:
    """Parse one ``cameras.<name>`` entry of ``RIG.json``."""
    from core.io.fileio import json_get
    intr = intrinsics_from_dict(name, d, file)
    where = f"cameras.{name}"
    R = json_get(d, "R", file, "array", shape=(3, 3), where=where)
    if np.max(np.abs(R)) > 1 + 1e-6 or np.max(np.abs(R @ R.T - np.eye(3))) > 1e-6 \
            or np.linalg.det(R) < 0:
        raise InputError(f"{where}.R is not a rotation matrix (RᵀR ≠ I or det < 0)", file)
    t1 = json_get(d, "t1", file, "number", where=where)
    t3 = json_get(d, "t3", file, "number", where=where)
    if not (abs(t1) <= MAX_COORD_MM and abs(t3) <= MAX_COORD_MM):
        raise InputError(f"{where}: t1 = {t1:g}, t3 = {t3:g} mm put the camera far outside any "
                         f"hall; |t| ≤ {MAX_COORD_MM:.0e} mm is needed", file)
    return intr.with_extrinsics(R, t1, t3)


# --------------------------------------------------------------------------- the rig


@dataclass(frozen=True, eq=False)
class LineRig:
    """An ordered set of calibrated line cameras (the far segment's ``RIG.json``).

    The stacked arrays (``R`` ``(C,3,3)``, ``t1``, ``t3``, ``f``, ``u0``, ``k1``,
    ``k2`` ``(C,)``) are built once for vectorised projection and solving.
    """

    cameras: tuple[LineCamera, ...]
    R: np.ndarray = field(init=False, repr=False)
    t1: np.ndarray = field(init=False, repr=False)
    t3: np.ndarray = field(init=False, repr=False)
    f: np.ndarray = field(init=False, repr=False)
    u0: np.ndarray = field(init=False, repr=False)
    k1: np.ndarray = field(init=False, repr=False)
    k2: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        cams = tuple(self.cameras)
        names = [c.name for c in cams]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate camera names {names}")
        object.__setattr__(self, "cameras", cams)
        for attr, val in (("R", np.array([c.R for c in cams], float).reshape(-1, 3, 3)),
                          ("t1", np.array([c.t1 for c in cams], float)),
                          ("t3", np.array([c.t3 for c in cams], float)),
                          ("f", np.array([c.f_px for c in cams], float)),
                          ("u0", np.array([c.u0 for c in cams], float)),
                          ("k1", np.array([c.k1 for c in cams], float)),
                          ("k2", np.array([c.k2 for c in cams], float))):
            object.__setattr__(self, attr, val)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.cameras)

    def __len__(self) -> int:
        return len(self.cameras)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(name) from None

    def camera(self, name: str) -> LineCamera:
        return self.cameras[self.index(name)]

    def normalise(self, U) -> np.ndarray:
        """``(..., C)`` pixels → normalised coordinates, camera by column."""
        x_d = (np.asarray(U, float) - self.u0) / self.f
        return _distort(x_d, self.k1, self.k2)

    def pixel(self, X) -> np.ndarray:
        return self.u0 + self.f * _undistort(X, self.k1, self.k2)

    def project(self, P) -> np.ndarray:
        """``(N, 3)`` world points → ``(N, C)`` pixels (NaN behind a camera)."""
        P = np.asarray(P, float)
        cam = np.einsum("cij,nj->nci", self.R[:, [0, 2]], P)
        num = cam[..., 0] + self.t1
        den = cam[..., 1] + self.t3
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.pixel(num / den)
        return np.where(den > 0, u, np.nan)

    def as_dict(self) -> dict[str, Any]:
        return {"kind": "line-camera-rig", "cameras": {c.name: c.as_dict() for c in self.cameras}}


def rig_from_dict(obj: Mapping[str, Any], file: str = "") -> LineRig:
    """Parse ``RIG.json`` (``"kind": "line-camera-rig"``)."""
    if not isinstance(obj, Mapping):
        raise InputError(f"a line-camera rig must be a JSON object, got {type(obj).__name__}; "
                         "the RIG.json of `posemeter calibrate linecams` is needed", file)
    if obj.get("kind") != "line-camera-rig":
        raise InputError(f"'kind' is {obj.get('kind')!r}; a \"line-camera-rig\" file from "
                         "`posemeter calibrate linecams` is needed", file)
    cams = obj.get("cameras")
    if not isinstance(cams, Mapping) or not cams:
        raise InputError("'cameras' must be a non-empty object of line cameras", file)
    return LineRig(tuple(camera_from_dict(str(k), v, file) for k, v in cams.items()))


# --------------------------------------------------------------------------- locate

#: status codes of :class:`Located`
OK, TOO_FEW, ILL_CONDITIONED, BEHIND = 0, 1, 2, 3
STATUS_TEXT = {OK: "ok", TOO_FEW: "seen by fewer than 3 cameras",
               ILL_CONDITIONED: "planes do not fix all three coordinates",
               BEHIND: "solution behind a camera"}

#: a point is refused when one pixel of error would move it by more than this
#: fraction of its range (the paper's rig: 1.3 % at 35 m; three cameras with a single
#: horizontal-angle camera: > 100 %)
MAX_REL_SIGMA_PER_PX = 0.10


@dataclass(frozen=True, eq=False)
class Located:
    """Result of :func:`locate` for ``N`` points.

    ``points`` ``(N, 3)`` world mm (NaN where ``status != OK``); ``status`` ``(N,)``
    codes ``OK/TOO_FEW/ILL_CONDITIONED/BEHIND``; ``n_cams`` cameras used;
    ``residual_px`` RMS image-space residual over the cameras used (0 with exactly 3);
    ``sigma_mm_per_px`` = √trace of the position covariance for 1 px of image noise
    (the conditioning: large means the planes meet badly).
    """

    points: np.ndarray
    status: np.ndarray
    n_cams: np.ndarray
    residual_px: np.ndarray
    sigma_mm_per_px: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        return self.status == OK


def _dot_over_cameras(x, y):
    """``Σ_c x[c] y[c]`` for ``(C, n)`` arrays (one pass, no temporary)."""
    return np.einsum("cn,cn->n", x, y)


def _solve_normal(w, nx, ny, nz, b):
    """Weighted least squares ``min Σ_c w (n·P − b)²`` per row, by cofactors.

    All inputs ``(C, N)`` (camera-major: the sums run over whole rows); returns ``P``
    ``(3, N)``, ``trace(M⁻¹)`` and ``det(M)``.
    """
    wx, wy, wz = w * nx, w * ny, w * nz
    dot = _dot_over_cameras
    a, bb, c = dot(wx, nx), dot(wx, ny), dot(wx, nz)
    d, e, f = dot(wy, ny), dot(wy, nz), dot(wz, nz)
    vx, vy, vz = dot(wx, b), dot(wy, b), dot(wz, b)
    A = d * f - e * e
    B = c * e - bb * f
    Cc = bb * e - c * d
    D = a * f - c * c
    E = bb * c - a * e
    F = a * d - bb * bb
    det = a * A + bb * B + c * Cc
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        P = np.stack([(A * vx + B * vy + Cc * vz) * inv, (B * vx + D * vy + E * vz) * inv,
                      (Cc * vx + E * vy + F * vz) * inv], axis=0)
        tr = (A + D + F) * inv
    return P, tr, det


#: rows per block inside :func:`locate` (keeps the temporaries in cache)
_BLOCK = 8192


def locate(rig: LineRig, U, method: str = "ml", iterations: int = 1,
           max_rel_sigma_per_px: float = MAX_REL_SIGMA_PER_PX) -> Located:
    """3-D points from line-camera pixels (seed 001 eq. 3–5 and better).

    ``U``: ``(N, C)`` pixel observations, column ``c`` for ``rig.cameras[c]``, NaN
    where a camera did not see the point.  ``method``:

    * ``"paper"`` — eq. (5): least squares on the stacked plane equations ``A x = b``.
    * ``"ml"`` (default) — start from eq. (5), then ``iterations`` Gauss–Newton
      steps on the image-space error in pixels, which weight each plane by its real
      sensitivity (pixels per mm of distance from the plane, ``(du/dx_n)/depth``):
      the maximum-likelihood solution for equal pixel noise.  From eq. (5) one step
      lands within 1e-4 mm of the optimum (0.1 px noise, 35 m), two within 1e-10 mm.

    Points seen by fewer than three cameras, whose planes do not fix all three
    coordinates (one pixel would move them by more than ``max_rel_sigma_per_px``
    of their range), or that land behind a camera, get NaN and a status code; they
    are never returned as numbers.  Work is done in blocks of rows, so memory stays
    small for any ``N``.
    """
    if method not in ("paper", "ml"):
        raise ValueError(f"method must be 'paper' or 'ml', got {method!r}")
    U = np.asarray(U, float)
    if U.ndim != 2 or U.shape[1] != len(rig):
        raise ValueError(f"U must be (N, {len(rig)}), got {U.shape}")
    N = len(U)
    ncam = np.isfinite(U).sum(axis=1)
    # only rows seen by three cameras or more are solved (the others are TOO_FEW
    # whatever their numbers): dark strobe slots and an LED out of view cost nothing
    use = np.flatnonzero(ncam >= 3)
    P, sigma, resid = np.full((N, 3), np.nan), np.full(N, np.nan), np.full(N, np.nan)
    det, rng_, behind = np.full(N, np.nan), np.full(N, np.nan), np.zeros(N, bool)
    with np.errstate(invalid="ignore", divide="ignore"):   # unseen rows of a block: NaN
        for s in range(0, len(use), _BLOCK):
            rows = use[s:s + _BLOCK]
            (P[rows], sigma[rows], resid[rows], det[rows], rng_[rows],
             behind[rows]) = _locate_block(rig, U[rows], method, iterations)
    status = np.full(N, OK, dtype=np.int8)
    with np.errstate(invalid="ignore"):
        bad_cond = ~(np.isfinite(sigma) & (det > 0) & (sigma <= max_rel_sigma_per_px * rng_))
    status[bad_cond] = ILL_CONDITIONED
    status[behind & (status == OK)] = BEHIND
    status[ncam < 3] = TOO_FEW
    bad = status != OK
    P[bad] = np.nan
    resid[bad] = np.nan
    sigma[bad] = np.nan
    return Located(P, status, ncam.astype(np.int16), resid, sigma)


def _locate_block(rig, U, method, iterations):
    """:func:`locate` on one block; arrays are camera-major ``(C, n)``."""
    Ut = np.ascontiguousarray(U.T)
    col = lambda a: a[:, None]  # noqa: E731  (C,) → (C, 1)
    seen = np.isfinite(Ut)
    w0 = seen.astype(float)
    u0, f, k1, k2, t1, t3 = map(col, (rig.u0, rig.f, rig.k1, rig.k2, rig.t1, rig.t3))
    x_d = (np.where(seen, Ut, u0) - u0) / f
    x2 = x_d * x_d
    X = x_d * (1.0 + x2 * (k1 + k2 * x2))                            # x_n
    g = w0 * f / (1.0 + x2 * (3.0 * k1 + 5.0 * k2 * x2))              # du/dx_n (0 unseen)
    r1x, r1y, r1z = map(col, rig.R[:, 0].T)
    r3x, r3y, r3z = map(col, rig.R[:, 2].T)
    nx, ny, nz = X * r3x - r1x, X * r3y - r1y, X * r3z - r1z         # eq. 2 normals
    b = t1 - X * t3                                                  # eq. 3: n·P = b

    R3 = np.ascontiguousarray(rig.R[:, 2])                          # (C, 3)

    def depth_of(P):
        return R3 @ P + t3

    P, tr, det = _solve_normal(w0, nx, ny, nz, b)                    # eq. (5)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if method == "ml":
            for _ in range(iterations):
                # Gauss–Newton on the pixel error e = g h / depth, h = n·P − b:
                # de/dP = (g/depth)(n − (h/depth) r3), i.e. every plane weighted by its
                # sensitivity q = g/depth (px per mm off the plane) and a curvature term
                dep = depth_of(P)
                q = g / dep
                h = P[0] * nx + P[1] * ny + P[2] * nz - b
                k = h / dep
                # Σ q² j jᵀ dP = −Σ q² j h: a weighted solve with right side −h
                dP, tr, det = _solve_normal(q * q, nx - k * r3x, ny - k * r3y, nz - k * r3z, -h)
                P = P + dP
        dep = depth_of(P)
        q = g / dep
        e = q * (P[0] * nx + P[1] * ny + P[2] * nz - b)               # px
        if method == "paper":
            _, tr, det = _solve_normal(q * q, nx, ny, nz, b)          # pixel-space covariance
        ncam = w0.sum(axis=0)
        resid = np.sqrt(_dot_over_cameras(e, e) / np.maximum(ncam, 1))
        rng_ = _dot_over_cameras(w0, dep) / np.maximum(ncam, 1)       # range ≈ depth
        behind = np.any(seen & ~(dep > 0), axis=0)
        sigma = np.sqrt(tr)                                          # NaN when singular
    return P.T, sigma, resid, det, rng_, behind


def observation_matrix(rig: LineRig, ids: Sequence[str], cameras: Sequence[str], u,
                       file: str = "", lines=None) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``id,camera,u`` → (unique ids in first-seen order, ``(N, C)`` pixel matrix).

    Unknown camera names and duplicate ``(id, camera)`` pairs are bad input.
    """
    ids = np.asarray(ids, dtype=str)
    cameras = np.asarray(cameras, dtype=str)
    u = np.asarray(u, float)
    names = np.asarray(rig.names)
    known = np.isin(cameras, names)
    if not known.all():
        k = int(np.flatnonzero(~known)[0])
        raise InputError(f"unknown camera {str(cameras[k])!r}; the rig has {', '.join(rig.names)}",
                         file, None if lines is None else int(lines[k]))
    order = np.argsort(names)
    col = order[np.searchsorted(names[order], cameras)]
    uniq, first, inv = np.unique(ids, return_index=True, return_inverse=True)
    flat = inv * len(rig) + col
    dup_sorted = np.sort(flat)
    dups = dup_sorted[1:][dup_sorted[1:] == dup_sorted[:-1]]
    if dups.size:
        k = int(np.flatnonzero(flat == dups[0])[1])
        raise InputError(f"point {str(ids[k])!r} is observed twice by camera {str(cameras[k])!r}; "
                         "one row per point and camera is needed", file,
                         None if lines is None else int(lines[k]))
    U = np.full((len(uniq), len(rig)), np.nan)
    U[inv, col] = u
    # back to first-seen order
    o = np.argsort(first, kind="stable")
    return uniq[o], U[o]
