"""LED centres in area-camera images (seed 001 §5: "质心法", the centroid method).

Pipeline per frame (pixels ``(u, v)``, OpenCV convention, grey levels as stored):

1. background: the median of a sparse pixel grid (the LEDs cover a tiny fraction
   of a narrow-band-filtered image), noise from the grid's median absolute deviation;
2. threshold at ``background + max(k·noise, min_contrast)``; 8-connected components
   (OpenCV), labelled only inside windows around bright 8×8 cells (LED images are
   sparse: labelling the whole 720p frame would cost most of the time);
3. rejection of components whose area is outside ``[min_area, max_area]`` px or whose
   shape is not spot-like (elongation = ratio of the principal second moments above
   ``max_elongation``, or fill of the bounding box below ``min_fill``);
4. intensity-weighted centroid of ``I − background`` over the component's bounding box
   grown by ``margin`` px, so the spot's tails below the threshold count and the
   threshold does not bias the centre (``PITFALLS.md``).

Ring-LED identification: four blobs that form the ring, by geometry (a convex
quadrilateral whose corners are named by their direction from its centre, valid for
roll within ±45°) or, while tracking, by nearest neighbour to the previous frame's
LED positions.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import cv2
import numpy as np


@dataclass(frozen=True)
class BlobParams:
    """Detection settings (grey levels, px)."""

    k_sigma: float = 6.0          # threshold = background + max(k·noise, min_contrast)
    min_contrast: float = 20.0
    min_area: int = 2
    max_area: int = 5000
    max_elongation: float = 3.0   # sqrt(λ_max/λ_min) of the second moments
    min_fill: float = 0.3         # area / bounding-box area
    margin: int = 2               # centroid window growth beyond the bounding box


@dataclass(frozen=True)
class Blobs:
    """Blobs of a set of frames, one row per blob: ``frame``, ``u``, ``v`` (px),
    ``area`` (px above threshold), ``intensity`` (sum of ``I − background`` over the
    centroid window, grey levels·px)."""

    frame: np.ndarray
    u: np.ndarray
    v: np.ndarray
    area: np.ndarray
    intensity: np.ndarray

    def __len__(self) -> int:
        return len(self.frame)


def _background(img) -> tuple[float, float]:
    """Median and MAD noise (1.4826 × the median absolute deviation) of a sparse grid."""
    g = img[::7, ::7]
    if g.dtype.kind == "u" and g.dtype.itemsize <= 2 and g.size:
        # integer pixels: both medians from histograms (2-4× cheaper than sorting, and
        # the near pipeline's per-frame cost is paid 60 times a second), exactly the values
        # np.median gives
        h = np.bincount(g.ravel(), minlength=1)
        twice = _twice_median(h)                              # 2 × median
        d = np.abs(2 * g.ravel().astype(np.int32) - twice)    # 2 × |pixel − median|
        return twice / 2, 1.4826 * (_twice_median(np.bincount(d)) / 4)
    s = g.astype(np.float32)
    med = float(np.median(s))
    mad = float(np.median(np.abs(s - med)))
    return med, 1.4826 * mad


def _twice_median(hist) -> int:
    """2 × the median of the values a histogram ``hist`` (counts of 0, 1, …) counts."""
    c = np.cumsum(hist)
    n = int(c[-1])
    lo = int(np.searchsorted(c, (n - 1) // 2 + 1))       # the (n−1)//2-th value, 0-based
    hi = int(np.searchsorted(c, n // 2 + 1))             # the n//2-th
    return lo + hi


#: side of the cells in which the image is first searched (px)
CELL = 8
_CELL_KERNEL = np.ones((CELL, CELL), np.uint8)


def _candidate_windows(img, thr):
    """Bounding windows (y0, y1, x0, x1) around groups of bright cells.

    The image is max-pooled over ``CELL``×``CELL`` cells (a dilation sampled every
    ``CELL`` px, which covers every pixel), thresholded and labelled; each group of
    connected bright cells, grown by one cell, is a window holding whole blobs.  LED
    images are sparse, so labelling a few small windows is much cheaper than the frame.
    """
    H, W = img.shape
    ys, xs = _cell_centres(H), _cell_centres(W)
    pooled = cv2.dilate(img, _CELL_KERNEL)[np.ix_(ys, xs)]
    small = (pooled > thr).astype(np.uint8)
    n, _, stats, _ = cv2.connectedComponentsWithStats(small, connectivity=8)
    h2 = CELL // 2
    out = []
    for k in range(1, n):
        x, y, w, h = stats[k, :4]
        out.append((max(ys[max(y - 1, 0)] - h2, 0), min(ys[min(y + h, len(ys) - 1)] + h2, H),
                    max(xs[max(x - 1, 0)] - h2, 0), min(xs[min(x + w, len(xs) - 1)] + h2, W)))
    return out


def _elongation(mask) -> float:
    """sqrt(λ_max / λ_min) of the second moments of the pixels of ``mask`` (inf for a
    line or a point): the covariance from integer sums (exact), its eigenvalues in closed
    form — ``np.cov`` + ``eigvalsh`` cost ten times more, for every blob of every frame."""
    ys, xs = np.nonzero(mask)
    n = xs.size
    if n < 2:
        return np.inf
    sx, sy = int(xs.sum()), int(ys.sum())
    sxx = float(n * int(xs @ xs) - sx * sx)        # n² × the covariances × (n − 1) / n
    syy = float(n * int(ys @ ys) - sy * sy)
    sxy = float(n * int(xs @ ys) - sx * sy)
    half, d = (sxx + syy) / 2, np.hypot((sxx - syy) / 2, sxy)
    lo, hi = half - d, half + d
    return float(np.sqrt(hi / lo)) if lo > 0 else np.inf


def _cell_centres(n: int) -> np.ndarray:
    """Sample positions whose ``CELL``-wide dilation windows ``[c − CELL/2, c + CELL/2)``
    cover ``0 … n−1`` (the last one moved onto the border when ``n`` is not a multiple)."""
    c = np.arange(CELL // 2, n, CELL)
    if c.size == 0 or c[-1] + CELL // 2 < n:
        c = np.append(c, n - 1)
    return c


def detect_frame(img, params: BlobParams = BlobParams()) -> np.ndarray:
    """Blobs of one 2-D image: ``(k, 4)`` rows ``u, v, area, intensity``."""
    img = np.asarray(img)
    if img.ndim != 2:
        raise ValueError(f"an image must be 2-D (H, W), got shape {img.shape}")
    if img.dtype.kind == "f" or img.dtype.itemsize > 2:
        img = img.astype(np.float32)
    bg, noise = _background(img)
    thr = bg + max(params.k_sigma * max(noise, 0.5), params.min_contrast)
    H, W = img.shape
    m = params.margin
    out = []
    for wy0, wy1, wx0, wx1 in _candidate_windows(img, thr):
        roi = img[wy0:wy1, wx0:wx1]
        mask = (roi > thr).astype(np.uint8)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        for k in range(1, n):
            x, y, w, h, area = stats[k, :5]
            if area < params.min_area or area > params.max_area:
                continue
            if area < params.min_fill * w * h:
                continue
            if (x == 0 and wx0 > 0) or (y == 0 and wy0 > 0) or \
                    (x + w == roi.shape[1] and wx1 < W) or (y + h == roi.shape[0] and wy1 < H):
                continue  # cut by the window: it belongs to a neighbouring window
            u0, v0 = max(wx0 + x - m, 0), max(wy0 + y - m, 0)
            u1, v1 = min(wx0 + x + w + m, W), min(wy0 + y + h + m, H)
            win = img[v0:v1, u0:u1].astype(np.float64) - bg
            wsum = win.sum()
            if not wsum > 0:
                continue
            cu = float(win.sum(0) @ np.arange(u0, u1)) / wsum
            cv = float(win.sum(1) @ np.arange(v0, v1)) / wsum
            if area >= 5:
                # shape from the thresholded pixels' second moments
                if _elongation(labels[y:y + h, x:x + w] == k) > params.max_elongation:
                    continue
            out.append((cu, cv, float(area), float(wsum)))
    if len(out) > 1:  # windows may overlap: keep each blob once
        a = np.asarray(out)
        keep = np.ones(len(a), bool)
        for i in range(len(a)):
            if keep[i]:
                dup = np.hypot(a[i + 1:, 0] - a[i, 0], a[i + 1:, 1] - a[i, 1]) < 0.5
                keep[i + 1:][dup] = False
        out = [o for o, k in zip(out, keep) if k]
    return np.asarray(out, float).reshape(-1, 4)


def detect_blobs(images, params: BlobParams = BlobParams()) -> Blobs:
    """Blobs of every frame of ``images`` (F, H, W) (or a sequence of 2-D images)."""
    rows, frames = [], []
    for f, img in enumerate(images):
        b = detect_frame(img, params)
        rows.append(b)
        frames.append(np.full(len(b), f))
    r = np.concatenate(rows) if rows else np.zeros((0, 4))
    fr = np.concatenate(frames) if frames else np.zeros(0, int)
    return Blobs(fr.astype(int), r[:, 0], r[:, 1], r[:, 2], r[:, 3])


# --------------------------------------------------------------------------- identification
#: image directions (radians, atan2(dv, du)) of ring LEDs 1..4 from the ring centre at
#: zero attitude: +X → right, +Y → down (target frame of ``core.near.sim``)
RING_DIRECTIONS = np.radians([0.0, 90.0, 180.0, -90.0])


def _quad_score(p) -> float:
    """How unlike a projected ring a set of 4 points is (0 = a parallelogram whose
    diagonals bisect each other); ∞ if not a convex quadrilateral."""
    c = p.mean(0)
    ang = np.arctan2(p[:, 1] - c[1], p[:, 0] - c[0])
    q = p[np.argsort(ang)]
    e = np.roll(q, -1, 0) - q
    cross = e[:, 0] * np.roll(e, -1, 0)[:, 1] - e[:, 1] * np.roll(e, -1, 0)[:, 0]
    if not (np.all(cross > 0) or np.all(cross < 0)):
        return np.inf
    d1, d2 = q[2] - q[0], q[3] - q[1]
    size = 0.5 * (np.linalg.norm(d1) + np.linalg.norm(d2))
    mid = np.linalg.norm(0.5 * (q[0] + q[2]) - 0.5 * (q[1] + q[3]))
    return float(mid / size) if size > 0 else np.inf


def identify_ring(uv, previous=None, gate_px: float = 25.0,
                  directions=RING_DIRECTIONS) -> np.ndarray:
    """Pick and name the four ring LEDs among the blob centres ``uv`` (k, 2) px.

    With ``previous`` (4, 2) (last frame's LED positions, NaN where unknown), each LED
    takes the nearest blob within ``gate_px``; if that leaves any LED unmatched (or
    two LEDs on one blob) the geometric rule is used.  Geometry: among all 4-subsets
    the most ring-like convex quadrilateral (:func:`_quad_score`, ties to the
    brighter-first order of ``uv``); its corners are named by their direction from its
    centre against ``directions``.  Returns (4, 2), NaN rows for LEDs not found.
    """
    uv = np.asarray(uv, float).reshape(-1, 2)
    out = np.full((len(directions), 2), np.nan)
    if previous is not None and len(uv):
        prev = np.asarray(previous, float)
        d = np.linalg.norm(prev[:, None, :] - uv[None, :, :], axis=-1)
        j = np.argmin(np.where(np.isfinite(d), d, np.inf), axis=1)
        ok = np.isfinite(prev[:, 0]) & (d[np.arange(len(prev)), j] < gate_px)
        if ok.all() and len(set(j.tolist())) == len(j):
            return uv[j]
    if len(uv) < len(directions):
        return out
    best, best_s = None, np.inf
    for idx in combinations(range(min(len(uv), 10)), len(directions)):
        s = _quad_score(uv[list(idx)])
        if s < best_s - 1e-12:
            best, best_s = idx, s
    if best is None or best_s > 0.35:
        return out
    p = uv[list(best)]
    c = p.mean(0)
    ang = np.arctan2(p[:, 1] - c[1], p[:, 0] - c[0])
    # assign by circular distance to the nominal directions (one-to-one: the cyclic
    # order is fixed, so try the 4 rotations of the sorted order)
    order = np.argsort(ang)
    nominal_order = np.argsort(np.mod(directions, 2 * np.pi))
    best_rot, best_cost = 0, np.inf
    for r in range(len(directions)):
        cand = np.roll(order, r)
        diff = np.angle(np.exp(1j * (ang[cand] - np.mod(directions, 2 * np.pi)[nominal_order])))
        cost = float(np.sum(diff ** 2))
        if cost < best_cost:
            best_rot, best_cost = r, cost
    cand = np.roll(order, best_rot)
    out[nominal_order] = p[cand]
    return out
