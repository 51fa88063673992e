"""Wall images for the nine-point wizard: a simulated camera view and click refinement.

:func:`simulated_wall_image` renders what a wall camera of the System A simulator
(``core.system_a.sim``) would show of the marked feature points: bright Gaussian dots
on a dark, slightly noisy wall, at the true (distorted) pixel positions, plus the
smaller marks of the extra straight lines (plumb line, string) for collinear sets.

:func:`refine_click` turns an operator's click into a sub-pixel feature position: the
core's mark fit (:func:`core.system_a.gaussfit.fit_mark`: a rotated elliptical Gaussian
on a tilted-plane background, neighbouring marks, plumb-line dots and lines left out by
their residuals).  :func:`refine_centroid`, the intensity-weighted centroid it replaced,
stays for comparison (``tools/wallclick_accuracy.py --method centroid``: 0.5 px RMS on
the textured, lamp-lit wall against the fit's few hundredths).
"""

from __future__ import annotations

import numpy as np


def render_dots(size, uv, sigma_px: float = 2.0, peak: float = 220.0, background: float = 18.0,
                noise: float = 2.0, seed: int = 0) -> np.ndarray:
    """``(H, W)`` uint8 image with Gaussian dots (σ ``sigma_px``) at ``uv`` ``(n, 2)`` px.
    ``peak`` may be one value or one per dot."""
    W, H = int(size[0]), int(size[1])
    rng = np.random.default_rng(seed)
    img = background + noise * rng.standard_normal((H, W))
    uv = np.asarray(uv, float).reshape(-1, 2)
    peaks = np.broadcast_to(np.asarray(peak, float), (len(uv),))
    r = int(np.ceil(5 * sigma_px))
    for (u, v), a in zip(uv, peaks):
        x0, x1 = max(0, int(u) - r), min(W, int(u) + r + 2)
        y0, y1 = max(0, int(v) - r), min(H, int(v) + r + 2)
        if x0 >= x1 or y0 >= y1:
            continue
        yy, xx = np.mgrid[y0:y1, x0:x1]
        img[y0:y1, x0:x1] += a * np.exp(-0.5 * ((xx - u) ** 2 + (yy - v) ** 2) / sigma_px ** 2)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def simulated_wall_image(wall, sigma_px: float = 2.0, seed: int = 0) -> np.ndarray:
    """The camera view of ``wall`` (a :class:`core.system_a.sim.WallData`): its nine
    features (bright) and the points of its extra lines (dimmer)."""
    cam = wall.camera
    uv = [cam.project(wall.feature_xy_true)]
    peaks = [np.full(len(wall.feature_xy_true), 220.0)]
    for _label, _luv, lxy in wall.collinear_sets:
        uv.append(cam.project(lxy))
        peaks.append(np.full(len(lxy), 110.0))
    return render_dots(cam.image_size, np.concatenate(uv), sigma_px, np.concatenate(peaks),
                       seed=seed)


def refine_click(img, u: float, v: float, half: int = 6) -> tuple[float, float]:
    """Sub-pixel position of the mark near ``(u, v)`` px: the brightest blob within
    ``half`` px of the click, fitted (:func:`core.system_a.gaussfit.fit_mark`).  When
    the fit fails (no mark: blank wall, a flat image) the centroid's answer
    (:func:`refine_centroid`) is returned, which is the click itself where the window
    holds no signal; the wizard's mark test then refuses it."""
    from core.system_a.gaussfit import fit_mark
    f = fit_mark(np.asarray(img), u, v, search=half)
    if f.ok and abs(f.u - u) <= half + 1.5 and abs(f.v - v) <= half + 1.5:
        return f.u, f.v
    return refine_centroid(img, u, v, half=half)


def refine_centroid(img, u: float, v: float, half: int = 6,
                    iterations: int = 4) -> tuple[float, float]:
    """Sub-pixel position of the dot near ``(u, v)`` px: intensity-weighted centroid in a
    ``(2·half+1)²`` window, background (window median) removed; the window follows the
    centroid for ``iterations`` passes.  Returns the click unchanged when the window
    holds no signal above the background."""
    a = np.asarray(img, float)
    H, W = a.shape[:2]
    cu, cv = float(u), float(v)
    for _ in range(iterations):
        iu, iv = int(round(cu)), int(round(cv))
        x0, x1 = max(0, iu - half), min(W, iu + half + 1)
        y0, y1 = max(0, iv - half), min(H, iv + half + 1)
        if x0 >= x1 or y0 >= y1:
            break
        win = a[y0:y1, x0:x1]
        w = np.clip(win - np.median(win), 0, None)
        s = w.sum()
        if s <= 0:
            break
        yy, xx = np.mgrid[y0:y1, x0:x1]
        nu, nv = float((w * xx).sum() / s), float((w * yy).sum() / s)
        done = abs(nu - cu) < 1e-3 and abs(nv - cv) < 1e-3
        cu, cv = nu, nv
        if done:
            break
    return cu, cv
