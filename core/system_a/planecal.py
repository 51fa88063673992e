"""Wall-camera calibration from nine surveyed points (seed 000 §2) and image → plane mapping.

The chain (``calibrate_plane``):

1. ``k1`` from cross-ratio invariance over the collinear sets (:mod:`core.system_a.crossratio`);
2. undistort the features, ML homography plane → ideal image (:mod:`core.geometry.homography`);
3. flexible target: a uniform grid of virtual plane points over the whole field of
   view, mapped through ``H`` and back through the distortion model (§2.2, Fig. 5);
4. Tsai's coplanar two-step calibration on that target (:mod:`core.system_a.tsai`).

For comparison the record also holds a joint maximum-likelihood fit of ``k1`` and
``H`` on all observed points, and OpenCV's ``calibrateCamera`` on the flexible
target.  Each candidate is a :class:`PlaneMapping`; the one with the lowest RMS
error on the check points (when given) is used for mapping unless told otherwise.

Frames: plane (wall) coordinates ``(X, Y)`` in mm with the wall at Z = 0; image
pixels per SYSTEM.md.  ``H`` maps plane mm to *ideal* pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
from scipy.optimize import least_squares

from core.geometry import distortion, homography
from core.io.errors import InputError
from core.system_a import tsai
from core.system_a.crossratio import (
    CollinearSet,
    check_distinct_pixels,
    estimate_k1,
    validate_sets,
)

METHODS = ("tsai", "homography", "joint", "opencv")
#: used when no check points are given: the joint ML fit had the lowest worst-case
#: check error over 50 simulated rigs (docs/system_a.md, tools/system_a_accuracy.py)
DEFAULT_METHOD = "joint"
DEFAULT_GRID = 20


# --------------------------------------------------------------------------- mapping model
@dataclass(frozen=True)
class PlaneMapping:
    """Image ↔ wall-plane model: a distortion model plus a plane → ideal-pixel homography.

    ``model = "radial"``: seed 000 eq. (3) with ``k1`` (px⁻²) about ``center``;
    ``model = "brown"``: OpenCV radial ``(k1, k2)`` on normalised coordinates of ``K``
    (``brown``), and ideal pixels ``K · x_n``.
    """

    method: str
    H: np.ndarray
    k1: float
    center: tuple[float, float]
    model: str = "radial"
    K: np.ndarray | None = None
    brown: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self):
        object.__setattr__(self, "_Hinv", np.linalg.inv(self.H))

    def undistort(self, uv) -> np.ndarray:
        if self.model == "radial":
            return distortion.undistort(uv, self.k1, self.center)
        K = self.K
        xd = (np.asarray(uv, float) - K[:2, 2]) / np.array([K[0, 0], K[1, 1]])
        xn = distortion.brown_undistort_normalized(xd, *self.brown)
        return xn * np.array([K[0, 0], K[1, 1]]) + K[:2, 2]

    def distort(self, ideal) -> np.ndarray:
        if self.model == "radial":
            return distortion.distort(ideal, self.k1, self.center)
        K = self.K
        xn = (np.asarray(ideal, float) - K[:2, 2]) / np.array([K[0, 0], K[1, 1]])
        return distortion.brown_distort_normalized(xn, *self.brown) * np.array(
            [K[0, 0], K[1, 1]]) + K[:2, 2]

    def image_to_plane(self, uv) -> np.ndarray:
        """Real image pixels ``(..., 2)`` → plane mm ``(..., 2)``; vectorised."""
        return homography.apply(self._Hinv, self.undistort(uv))

    def plane_to_image(self, xy) -> np.ndarray:
        """Plane mm ``(..., 2)`` → real image pixels."""
        return self.distort(homography.apply(self.H, xy))

    def as_dict(self) -> dict:
        d = {"method": self.method, "model": self.model, "homography": self.H.tolist(),
             "k1": self.k1, "center": list(self.center)}
        if self.model == "brown":
            d["K"] = self.K.tolist()
            d["dist"] = [self.brown[0], self.brown[1], 0.0, 0.0, 0.0]
        return d

    @classmethod
    def from_dict(cls, d: Mapping, file: str | None = None) -> "PlaneMapping":
        from core.io.fileio import json_get
        model = d.get("model", "radial")
        H = json_get(d, "homography", file, "array", (3, 3), where="models")
        center = json_get(d, "center", file, "array", (2,), where="models")
        if model == "brown":
            K = json_get(d, "K", file, "array", (3, 3), where="models")
            dist = json_get(d, "dist", file, "array", where="models")
            return cls(str(d.get("method", "opencv")), H, 0.0, tuple(center), "brown", K,
                       (float(dist[0]), float(dist[1])))
        k1 = json_get(d, "k1", file, "number", where="models")
        return cls(str(d.get("method", "homography")), H, k1, tuple(center))


def plane_to_world(xy, R, t) -> np.ndarray:
    """Wall-plane points ``(..., 2)`` mm → world ``(..., 3)``: ``x = R (X, Y, 0) + t``."""
    xy = np.asarray(xy, float)
    R = np.asarray(R, float)
    return xy[..., 0:1] * R[:, 0] + xy[..., 1:2] * R[:, 1] + np.asarray(t, float)


# --------------------------------------------------------------------------- inputs
#: the fewest feature points :func:`calibrate_plane` accepts (the nine-point layout gives 9)
MIN_FEATURES = 6


def parse_lines(text) -> tuple[str, ...]:
    """A FEATURES.csv ``lines`` cell, ``"top;left"`` → ``("top", "left")``; a tuple or list
    of labels is returned as a tuple of strings."""
    if isinstance(text, (tuple, list)):
        return tuple(str(x).strip() for x in text if str(x).strip())
    return tuple(x.strip() for x in str(text or "").split(";") if x.strip())


@dataclass(frozen=True)
class Features:
    """Surveyed feature points as extracted: ids, real pixels, plane mm, line labels."""

    ids: np.ndarray
    uv: np.ndarray
    xy: np.ndarray
    lines: tuple[tuple[str, ...], ...] = ()

    def collinear_sets(self) -> list[CollinearSet]:
        """Sets of ≥ 4 points sharing a line label."""
        labels: dict[str, list[int]] = {}
        for i, ls in enumerate(self.lines):
            for lab in ls:
                labels.setdefault(lab, []).append(i)
        return [CollinearSet(lab, self.uv[idx], self.xy[idx])
                for lab, idx in sorted(labels.items()) if len(idx) >= 4]


def flexible_target(mapping: PlaneMapping, image_size, n: int = DEFAULT_GRID,
                    margin: float = 2.0):
    """The flexible calibration target (seed 000 §2.2, Fig. 5).

    A uniform ``n × n`` grid over the plane footprint of the whole image (found by
    mapping the image border to the plane), kept where its image falls inside the
    image (``margin`` px from the edge).  Returns ``(xy (m, 2) mm, ideal (m, 2) px,
    real (m, 2) px)``.
    """
    W, H = image_size
    t = np.linspace(0, 1, 64)
    border = np.concatenate([np.c_[t * (W - 1), 0 * t], np.c_[t * (W - 1), 0 * t + H - 1],
                             np.c_[0 * t, t * (H - 1)], np.c_[0 * t + W - 1, t * (H - 1)]])
    foot = mapping.image_to_plane(border)
    lo, hi = foot.min(0), foot.max(0)
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], n), np.linspace(lo[1], hi[1], n))
    xy = np.c_[gx.ravel(), gy.ravel()]
    ideal = homography.apply(mapping.H, xy)
    real = mapping.distort(ideal)
    inside = ((real[:, 0] >= margin) & (real[:, 0] <= W - 1 - margin)
              & (real[:, 1] >= margin) & (real[:, 1] <= H - 1 - margin))
    return xy[inside], ideal[inside], real[inside]


# --------------------------------------------------------------------------- estimators
def fit_joint(uv, xy, k1_0: float, H0, center) -> tuple[PlaneMapping, float, int]:
    """Joint ML fit of ``k1`` and ``H`` on observed points: min Σ |uv − distort(H xy)|²."""
    uv, xy = np.asarray(uv, float), np.asarray(xy, float)
    c = np.asarray(center, float)
    Tp = homography.normalizing_transform(xy)
    Ti = homography.normalizing_transform(uv)
    s = float(np.max(np.sum((uv - c) ** 2, 1))) or 1.0
    Hn0 = Ti @ H0 @ np.linalg.inv(Tp)
    Hn0 /= Hn0[2, 2]
    Tinv = np.linalg.inv(Ti)

    def model(p):
        Hn = np.append(p[:8], 1.0).reshape(3, 3)
        H = Tinv @ Hn @ Tp
        return H, p[8] / s

    def fun(p):
        H, k1 = model(p)
        return (distortion.distort(homography.apply(H, xy), k1, c) - uv).ravel()

    sol = least_squares(fun, np.append(Hn0.ravel()[:8], k1_0 * s), method="lm",
                        xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000)
    H, k1 = model(sol.x)
    return PlaneMapping("joint", H / H[2, 2], float(k1), (float(c[0]), float(c[1]))), \
        float(np.sqrt(np.mean(np.sum(fun(sol.x).reshape(-1, 2) ** 2, 1)))), int(sol.nfev)


def fit_opencv(uv, xy, image_size, f0: float, center):
    """OpenCV ``calibrateCamera`` on one planar view: f (square pixels), k1, k2; the
    principal point fixed at ``center``; tangential terms and k3 fixed at zero."""
    import cv2

    obj = np.c_[xy, np.zeros(len(xy))].astype(np.float32).reshape(-1, 1, 3)
    img = np.asarray(uv, np.float32).reshape(-1, 1, 2)
    K0 = np.array([[f0, 0, center[0]], [0, f0, center[1]], [0, 0, 1.0]])
    flags = (cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_PRINCIPAL_POINT
             | cv2.CALIB_FIX_ASPECT_RATIO | cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera([obj], [img], tuple(int(x) for x in image_size),
                                                     K0, np.zeros(5), flags=flags, criteria=crit)
    R, _ = cv2.Rodrigues(rvecs[0])
    t = np.asarray(tvecs[0], float).ravel()
    H = K @ np.column_stack([R[:, 0], R[:, 1], t])
    dist = np.asarray(dist, float).ravel()
    m = PlaneMapping("opencv", H / H[2, 2], 0.0, (float(center[0]), float(center[1])), "brown",
                     np.asarray(K, float), (float(dist[0]), float(dist[1])))
    info = {"K": np.asarray(K).tolist(), "dist": dist.tolist(), "R": R.tolist(), "t": t.tolist(),
            "rms_px": float(rms), "flags": ["USE_INTRINSIC_GUESS", "FIX_PRINCIPAL_POINT",
                                            "FIX_ASPECT_RATIO", "ZERO_TANGENT_DIST", "FIX_K3"]}
    return m, info


def point_errors(mapping: PlaneMapping, uv, xy) -> dict:
    """Reconstruction errors on the plane (mm): max, RMS, mean, n; and per point."""
    e = np.hypot(*(mapping.image_to_plane(uv) - np.asarray(xy, float)).T)
    return {"max_mm": float(e.max()), "rms_mm": float(np.sqrt(np.mean(e * e))),
            "mean_mm": float(e.mean()), "n": int(e.size), "errors_mm": e}


# --------------------------------------------------------------------------- the chain
@dataclass(frozen=True)
class PlaneCalibration:
    """Everything ``calibrate_plane`` found; ``record`` is the CAMERA.json content."""

    record: dict
    mappings: dict[str, PlaneMapping] = field(repr=False)

    @property
    def mapping(self) -> PlaneMapping:
        return self.mappings[self.record["mapping"]]


def calibrate_plane(features: Features, image_size: Sequence[int], *,
                    extra_sets: Sequence[CollinearSet] = (), grid: int = DEFAULT_GRID,
                    sigma: float | None = None, sigma_source: str | None = None,
                    check: tuple[np.ndarray, np.ndarray] | None = None,
                    center: Sequence[float] | None = None, cr_form: str = "line",
                    method: str = "auto", file: str | None = None) -> PlaneCalibration:
    """Calibrate a wall camera from ≥ 9 surveyed features (seed 000 §2).

    Parameters
    ----------
    features: surveyed points with their extracted pixels and line labels.
    image_size: ``(W, H)`` px.
    extra_sets: more collinear sets (the "collinear sets" wizard, ``--collinear``).
    grid: the flexible target is about ``grid × grid`` points.
    sigma: feature-extraction noise 1σ (px) if measured; else estimated from the
        homography residuals.
    check: ``(uv, xy)`` of verification points not used in calibration; they decide
        which model maps (``method="auto"``).
    center: distortion centre, default the image centre ``((W−1)/2, (H−1)/2)``.
    method: ``auto`` or one of :data:`METHODS` to force the mapping model.
    """
    W, Hh = (int(image_size[0]), int(image_size[1]))
    if W < 2 or Hh < 2:
        raise InputError(f"image size {W}×{Hh} px is too small; give --image-size W H", file)
    if method != "auto" and method not in METHODS:
        raise InputError(f"unknown method {method!r}; use auto or one of {', '.join(METHODS)}")
    if grid < 5:
        raise InputError(f"--grid {grid} is too coarse; the flexible target needs at least 5×5")
    c = (float((W - 1) / 2), float((Hh - 1) / 2)) if center is None else \
        (float(center[0]), float(center[1]))
    uv, xy = np.asarray(features.uv, float), np.asarray(features.xy, float)
    homography.check_points(xy, uv, file, "feature points")
    if len(uv) < MIN_FEATURES:
        raise InputError(f"{len(uv)} feature points; the calibration needs at least "
                         f"{MIN_FEATURES} (the nine-point layout gives 9)", file)
    outside = np.flatnonzero((uv[:, 0] < -0.5) | (uv[:, 0] > W - 0.5) | (uv[:, 1] < -0.5)
                             | (uv[:, 1] > Hh - 0.5))
    if outside.size:
        raise InputError(f"feature {features.ids[outside[0]]} at ({uv[outside[0], 0]:g}, "
                         f"{uv[outside[0], 1]:g}) px lies outside the {W}×{Hh} image; check "
                         "--image-size", file)
    check_distinct_pixels(uv, [str(i) for i in features.ids], "features", file)
    sets = features.collinear_sets() + list(extra_sets)
    try:
        validate_sets(sets)
    except InputError as exc:
        raise exc.located(file) from None

    # 1. k1 from cross ratios (eq. 1–3)
    cr = estimate_k1(sets, c, form=cr_form)
    r_max = math.hypot(W / 2, Hh / 2)
    distortion.check_invertible(cr.k1, r_max, file)
    # 2. ML homography on the undistorted features (eq. 4)
    ideal = distortion.undistort(uv, cr.k1, c)
    hfit = homography.fit_ml(xy, ideal, sigma=sigma)
    sig = sigma if sigma is not None else hfit.sigma_hat
    sig_src = sigma_source or ("given" if sigma is not None else "homography residuals")
    m_h = PlaneMapping("homography", hfit.H, cr.k1, c)
    # 3. flexible target
    t_xy, _, t_real = flexible_target(m_h, (W, Hh), grid)
    if len(t_xy) < 16:
        raise InputError("the flexible target has fewer than 16 points inside the image; the "
                         "features do not span the field of view", file)
    # 4. Tsai two-step on the target
    try:
        ts = tsai.calibrate(t_real, t_xy, c)
        m_t = PlaneMapping("tsai", ts.camera.homography, ts.camera.k1, c)
        tsai_info = ts.as_dict()
    except InputError as exc:   # degenerate view: the other models still map
        ts, m_t, tsai_info = None, None, {"error": exc.message}
    # comparison models
    all_uv, all_xy = [uv], [xy]
    for s in extra_sets:
        all_uv.append(np.asarray(s.uv, float))
        all_xy.append(np.asarray(s.xy, float))
    m_j, joint_rms, joint_nfev = fit_joint(np.concatenate(all_uv), np.concatenate(all_xy),
                                           cr.k1, hfit.H, c)
    mappings = {"tsai": m_t, "homography": m_h, "joint": m_j}
    if m_t is None:
        del mappings["tsai"]
    cv_info: dict = {}
    try:
        f0 = ts.camera.f if ts is not None else float(np.sqrt(abs(np.linalg.det(hfit.H[:2, :2]))))
        m_cv, cv_info = fit_opencv(t_real, t_xy, (W, Hh), f0, c)
        mappings["opencv"] = m_cv
    except Exception as exc:  # a comparison must not sink the calibration
        cv_info = {"error": f"{type(exc).__name__}: {exc}"}

    methods: dict[str, dict] = {}
    for name, m in mappings.items():
        rep = m.plane_to_image(xy) - uv
        entry = {"features_rms_px": float(np.sqrt(np.mean(np.sum(rep**2, 1)))),
                 "features_max_px": float(np.max(np.hypot(*rep.T))),
                 # per feature, observed − model (px), in the order of features.ids
                 "features_residuals_px": (-rep).tolist()}
        if check is not None:
            ce = point_errors(m, *check)
            entry["check"] = {k: v for k, v in ce.items() if k != "errors_mm"}
            entry["check"]["errors_mm"] = ce["errors_mm"].tolist()
        methods[name] = entry
    if method != "auto":
        if method not in mappings:
            raise InputError(f"method {method!r} is not available: {cv_info.get('error', '')}")
        chosen, reason = method, "chosen by the operator"
    elif check is not None:
        chosen = min(mappings, key=lambda k: methods[k]["check"]["rms_mm"])
        reason = f"lowest RMS error on {len(check[0])} check points"
    else:
        chosen = DEFAULT_METHOD
        reason = ("no check points given: the joint ML fit of k1 and H (most robust on "
                  "simulated rigs, docs/system_a.md)")
    record = {
        "kind": "plane-camera", "version": 1,
        "image_size": [W, Hh],
        "k1": cr.k1, "distortion_center": list(c),
        "homography": hfit.H.tolist(),
        "sigma_px": float(sig), "sigma_source": sig_src,
        "tsai": tsai_info,
        "crossratio": cr.as_dict(),
        "homography_fit": {k: v for k, v in hfit.as_dict().items() if k != "H"},
        "flexible_target": {"grid": grid, "n_points": int(len(t_xy)),
                            "plane_bounds_mm": [t_xy.min(0).tolist(), t_xy.max(0).tolist()]},
        "joint": {"k1": m_j.k1, "homography": m_j.H.tolist(), "rms_px": joint_rms,
                  "evaluations": joint_nfev},
        "opencv": cv_info,
        "features": {"n": int(len(uv)), "ids": [str(i) for i in features.ids],
                     "collinear_sets": [s.label for s in sets]},
        "methods": methods,
        "mapping": chosen, "mapping_reason": reason,
        "models": {k: m.as_dict() for k, m in mappings.items()},
    }
    return PlaneCalibration(record, mappings)


def load_mapping(record: Mapping, method: str | None = None, file: str | None = None) -> PlaneMapping:
    """The mapping model of a CAMERA.json record (``method`` overrides its ``mapping``).

    A minimal record with only ``k1``, ``distortion_center`` and ``homography`` maps
    through that homography.
    """
    from core.io.fileio import json_get
    if record.get("kind") != "plane-camera":
        raise InputError(f"not a plane-camera calibration (kind = {record.get('kind')!r}); "
                         "give a file written by 'posemeter calibrate plane'", file)
    models = record.get("models")
    name = method or record.get("mapping")
    if isinstance(models, Mapping) and name in models:
        return PlaneMapping.from_dict(models[name], file)
    if method and method != "homography":
        raise InputError(f"the calibration holds no {method!r} model (has: "
                         f"{', '.join(models) if isinstance(models, Mapping) else 'homography'})",
                         file)
    H = json_get(record, "homography", file, "array", (3, 3))
    k1 = json_get(record, "k1", file, "number")
    c = json_get(record, "distortion_center", file, "array", (2,))
    if abs(np.linalg.det(H)) < 1e-300:
        raise InputError("'homography' is singular", file)
    return PlaneMapping("homography", H, k1, (float(c[0]), float(c[1])))
