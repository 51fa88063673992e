"""The fixed image of a reception wall, learned from the frames while the spots move.

The wall and its camera do not move, so everything in a frame except the laser
spots — texture, uneven light, the feature marks, the plumb line — is the same in
every frame up to noise (and a global level change, e.g. lamp flicker or a new
exposure).  :class:`StaticWall` averages each pixel over the frames in which no spot
is near it and offers, per window, the **flat-field corrected spot signal**

    z = (I − s·B) / F,      F = B / smooth(B)

with ``B`` the learned wall, ``smooth(B)`` its lighting (a wide blur) and ``F`` the
wall's relative reflectance (texture and marks), ``s`` the window's level relative to
the learned wall (least squares over the window's border).  A laser spot is reflected
by the same texture as the lamps' light, ``I = s·B + F·G``, so ``z`` is the spot's
irradiance ``G`` alone: the texture and the marks are gone, not only the smooth light.

Learning: the first ``n_learn`` frames are accumulated whole except squares of
±``radius`` around the spots; the pixels a spot covered in most of them (the boxes
around them) are accumulated in later frames, pixel by pixel, whenever no spot is
near, until they too have ``n_learn`` samples.  A window is corrected only when
every pixel of it has at least ``n_min`` samples; otherwise the caller fits the raw
window.  Cost: one full-frame addition per frame while learning, then only the
boxes.
"""

from __future__ import annotations

import cv2
import numpy as np


class StaticWall:
    """Learned wall image of one camera (frames of shape ``shape`` = (H, W))."""

    def __init__(self, shape, n_learn: int = 16, n_min: int = 6, smooth_px: float = 12.0):
        H, W = shape
        self.shape = (H, W)
        # every full-frame array is made and written here, once: the first write of a
        # fresh array pays its page faults (≈ 20 ms per 5 MB array at 1280×1024), and
        # paid in the first frames of a live run they made the tracker fall 0.4 s behind
        # at 100 fps (issue 13).  A tracker given the image size builds its wall before
        # the first frame.
        self.sum = np.empty((H, W), np.float32)
        self.count = np.empty((H, W), np.uint16)
        self._B = np.empty((H, W), np.float32)
        self._F = np.empty((H, W), np.float32)
        self._light = np.empty((H, W), np.float32)
        self._ok = np.empty((H, W), bool)
        self._bad = np.empty((H, W), bool)
        self._okf = np.empty((H, W), np.float32)
        self._cnt1 = np.empty((H, W), np.uint16)
        for a in (self.sum, self.count, self._B, self._F, self._light, self._ok, self._bad,
                  self._okf, self._cnt1):
            a.fill(0)
        self.n_learn, self.n_min, self.smooth_px = n_learn, n_min, smooth_px
        self.frames = 0
        self.boxes: list[tuple[int, int, int, int]] = []     # (v0, v1, u0, u1) still learning
        self._squares: list[tuple[int, int, int, int]] = []  # (v0, v1, u0, u1) left out so far
        self._dirty = True
        self._model_frames = 0               # whole frames in the model (0: no model yet)

    # ------------------------------------------------------------------ learning
    def learn(self, img, spots_uv, radius: float) -> None:
        """Add frame ``img`` except ±``radius`` px around ``spots_uv`` (k, 2) (a NaN row,
        a spot whose position is unknown, keeps the frame out)."""
        uv = np.asarray(spots_uv, float).reshape(-1, 2)
        if np.any(~np.isfinite(uv)):
            return
        H, W = self.shape
        r = int(np.ceil(radius))
        if self.frames < self.n_learn:
            self.sum += img
            self.count += 1
            for u, v in uv:
                u0, u1 = max(int(u) - r, 0), min(int(u) + r + 1, W)
                v0, v1 = max(int(v) - r, 0), min(int(v) + r + 1, H)
                if u0 < u1 and v0 < v1:
                    self.sum[v0:v1, u0:u1] -= img[v0:v1, u0:u1]
                    self.count[v0:v1, u0:u1] -= 1
                    self._squares.append((v0, v1, u0, u1))
            self.frames += 1
            # the model is a full-frame pass (≈ 10–16 ms at 1280×1024): made again when its
            # frames have grown by half, and at the last whole frame — not at every frame
            # (frames n_min … n_learn cost 12–18 ms each instead of 2: the tracker's start-up
            # backlog at 100 fps, issue 13); meanwhile a window is corrected with the model of
            # at least 2/3 of the frames
            if self.frames >= 1.5 * self._model_frames or self.frames == self.n_learn:
                self._dirty = True
            if self.frames == self.n_learn:
                self._find_boxes()
            return
        keep = []
        for box in self.boxes:
            v0, v1, u0, u1 = box
            vv = np.arange(v0, v1)[:, None]
            uu = np.arange(u0, u1)[None, :]
            clear = np.ones((v1 - v0, u1 - u0), bool)
            for u, v in uv:
                clear &= (np.abs(uu - u) > r) | (np.abs(vv - v) > r)
            cnt = self.count[v0:v1, u0:u1]
            add = clear & (cnt < self.n_learn)
            if add.any():
                self.sum[v0:v1, u0:u1][add] += img[v0:v1, u0:u1][add]
                cnt[add] += 1
                self._refresh(box)
            if cnt.min() < self.n_learn:
                keep.append(box)
        self.boxes = keep

    def _find_boxes(self) -> None:
        """Bounding boxes of the pixels with fewer than ``n_learn`` samples: of the
        8-connected groups of the squares left out (those pixels are exactly the squares'
        union, as every whole frame counted).  Equal to the boxes of
        ``cv2.connectedComponentsWithStats`` on ``count < n_learn`` (a test checks it), at
        a few hundred squares instead of a pass over the frame."""
        self.boxes = squares_to_boxes(self._squares)
        self._squares = []

    # ------------------------------------------------------------------ use
    def _update(self) -> None:
        if not self._dirty:
            return
        H, W = self.shape
        ok, bad, B, F = self._ok, self._bad, self._B, self._F
        np.greater_equal(self.count, self.n_min, out=ok)
        np.logical_not(ok, out=bad)
        # B = sum / max(count, 1) where the wall is known, else 0
        np.divide(self.sum, np.maximum(self.count, 1, out=self._cnt1), out=B, dtype=np.float32)
        np.copyto(B, 0, where=bad)
        # lighting: normalised convolution of the valid pixels (holes do not darken it),
        # on an 8× reduced image (the light is smooth)
        small = (max(W // 8, 1), max(H // 8, 1))
        sig = self.smooth_px / 8
        np.copyto(self._okf, ok)
        num = cv2.GaussianBlur(cv2.resize(B, small, interpolation=cv2.INTER_AREA), (0, 0), sig)
        den = cv2.GaussianBlur(cv2.resize(self._okf, small, interpolation=cv2.INTER_AREA),
                               (0, 0), sig)
        cv2.resize(num / np.maximum(den, 1e-3), (W, H), dst=self._light,
                   interpolation=cv2.INTER_LINEAR)
        np.maximum(self._light, 1e-6, out=self._light)
        np.divide(B, self._light, out=F, dtype=np.float32)
        np.copyto(F, 1, where=bad)
        self._model_frames = self.frames
        self._dirty = False

    def _refresh(self, box) -> None:
        """Update the model inside ``box`` only (the light is smooth: kept)."""
        if self._dirty or not self._model_frames:
            return
        v0, v1, u0, u1 = box
        cnt = self.count[v0:v1, u0:u1]
        ok = cnt >= self.n_min
        B = np.where(ok, self.sum[v0:v1, u0:u1] / np.maximum(cnt, 1), 0)
        self._B[v0:v1, u0:u1] = B
        self._F[v0:v1, u0:u1] = np.where(ok, B / self._light[v0:v1, u0:u1], 1)
        self._ok[v0:v1, u0:u1] = ok

    @property
    def learning(self) -> bool:
        """True while :meth:`learn` still takes pixels in (the first ``n_learn`` frames,
        then the boxes that spots covered until they hold ``n_learn`` samples)."""
        return self.frames < self.n_learn or bool(self.boxes)

    def pixels_to_learn(self, img) -> np.ndarray:
        """A copy of what :meth:`learn` reads of ``img``: the whole frame while the first
        ``n_learn`` come, then only the boxes still learning (the rest left 0, pages never
        touched) — for a reader that must check the frame was not overwritten before
        learning from it."""
        if self.frames < self.n_learn:
            return np.array(img, copy=True)
        out = np.zeros_like(img)
        for v0, v1, u0, u1 in self.boxes:
            out[v0:v1, u0:u1] = img[v0:v1, u0:u1]
        return out

    @property
    def ready(self) -> bool:
        return self.frames >= self.n_min

    def correct(self, z, u0: int, v0: int):
        """Flat-field corrected window for window ``z`` (h, w) whose top-left pixel is
        ``(u0, v0)`` (may reach outside the image: those pixels are ignored), or None
        when the wall is not known under the whole in-image window."""
        if not self.ready:
            return None
        self._update()
        H, W = self.shape
        h, w = z.shape
        a0, a1, b0, b1 = max(u0, 0), min(u0 + w, W), max(v0, 0), min(v0 + h, H)
        if a0 >= a1 or b0 >= b1 or not self._ok[b0:b1, a0:a1].all():
            return None
        B = np.zeros_like(z)
        F = np.ones_like(z)
        B[b0 - v0:b1 - v0, a0 - u0:a1 - u0] = self._B[b0:b1, a0:a1]
        F[b0 - v0:b1 - v0, a0 - u0:a1 - u0] = self._F[b0:b1, a0:a1]
        ring = np.zeros(z.shape, bool)
        ring[:2], ring[-2:], ring[:, :2], ring[:, -2:] = True, True, True, True
        ring[:b0 - v0], ring[b1 - v0:], ring[:, :a0 - u0], ring[:, a1 - u0:] = (False,) * 4
        bb = B[ring]
        s = float(bb @ z[ring] / (bb @ bb)) if bb.size and bb @ bb > 0 else 1.0
        return (z - s * B) / F


def squares_to_boxes(squares) -> list[tuple[int, int, int, int]]:
    """Bounding boxes ``(v0, v1, u0, u1)`` (ends exclusive) of the 8-connected groups of
    the union of the rectangles ``squares`` (same form): two rectangles touch, edge or
    corner, when each starts at most one pixel past the other's end on both axes."""
    sq = np.asarray(squares, np.int64).reshape(-1, 4)
    n = len(sq)
    parent = list(range(n))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    if n:
        v0, v1, u0, u1 = sq.T
        touch = (v0[:, None] <= v1[None, :]) & (v0[None, :] <= v1[:, None]) & \
            (u0[:, None] <= u1[None, :]) & (u0[None, :] <= u1[:, None])
        for i, j in zip(*np.nonzero(np.triu(touch, 1))):
            a, b = root(int(i)), root(int(j))
            if a != b:
                parent[b] = a
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(root(i), []).append(i)
    return [(int(sq[g, 0].min()), int(sq[g, 1].max()), int(sq[g, 2].min()), int(sq[g, 3].max()))
            for g in groups.values()]
