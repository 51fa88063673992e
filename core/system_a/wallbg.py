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

Learning: the first ``n_learn`` frames are accumulated whole except discs around the
spots; pixels that a spot covered in all of them (tiles of ``TILE`` px) are filled in
later frames once no spot is near.  A window is corrected only when every pixel of it
has at least ``n_min`` samples; otherwise the caller fits the raw window.
"""

from __future__ import annotations

import cv2
import numpy as np

TILE = 32


class StaticWall:
    """Learned wall image of one camera (frames of shape ``shape`` = (H, W))."""

    def __init__(self, shape, n_learn: int = 16, n_min: int = 6, smooth_px: float = 12.0):
        H, W = shape
        self.shape = (H, W)
        self.sum = np.zeros((H, W), np.float32)
        self.count = np.zeros((H, W), np.uint16)
        self.n_learn, self.n_min, self.smooth_px = n_learn, n_min, smooth_px
        self.frames = 0
        self._holes: set[tuple[int, int]] | None = None
        self._B = None
        self._F = None
        self._dirty = True

    # ------------------------------------------------------------------ learning
    def learn(self, img, spots_uv, radius: float) -> None:
        """Add frame ``img`` except discs of ``radius`` px around ``spots_uv`` (k, 2)
        (NaN rows: a spot whose position is unknown — then the frame is not used)."""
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
            self.frames += 1
            self._dirty = True
            if self.frames == self.n_learn:
                self._find_holes()
            return
        if not self._holes:
            return
        done = []
        for ty, tx in self._holes:
            v0, u0 = ty * TILE, tx * TILE
            v1, u1 = min(v0 + TILE, H), min(u0 + TILE, W)
            # clear of every spot: the spot's disc does not touch the tile
            du = np.maximum(np.maximum(u0 - uv[:, 0], uv[:, 0] - (u1 - 1)), 0)
            dv = np.maximum(np.maximum(v0 - uv[:, 1], uv[:, 1] - (v1 - 1)), 0)
            if np.all(np.hypot(du, dv) > r):
                self.sum[v0:v1, u0:u1] += img[v0:v1, u0:u1]
                self.count[v0:v1, u0:u1] += 1
                if self.count[v0:v1, u0:u1].min() >= self.n_learn:
                    done.append((ty, tx))
        if done:
            self._dirty = True     # the model is recomputed only when a tile is complete
            self._holes.difference_update(done)

    def _find_holes(self) -> None:
        """Tiles with a pixel that has fewer than ``n_learn`` samples."""
        H, W = self.shape
        low = np.zeros((-(-H // TILE) * TILE, -(-W // TILE) * TILE), bool)
        low[:H, :W] = self.count < self.n_learn
        t = low.reshape(low.shape[0] // TILE, TILE, low.shape[1] // TILE, TILE).any(axis=(1, 3))
        self._holes = set(map(tuple, np.argwhere(t).tolist()))

    # ------------------------------------------------------------------ use
    def _update(self) -> None:
        if not self._dirty:
            return
        ok = self.count >= self.n_min
        B = np.where(ok, self.sum / np.maximum(self.count, 1), 0).astype(np.float32)
        # lighting: normalised convolution of the valid pixels (holes do not darken it),
        # on an 8× reduced image (the light is smooth)
        H, W = self.shape
        small = (max(W // 8, 1), max(H // 8, 1))
        sig = self.smooth_px / 8
        num = cv2.GaussianBlur(cv2.resize(B, small, interpolation=cv2.INTER_AREA), (0, 0), sig)
        den = cv2.GaussianBlur(cv2.resize(ok.astype(np.float32), small,
                                          interpolation=cv2.INTER_AREA), (0, 0), sig)
        light = cv2.resize(num / np.maximum(den, 1e-3), (W, H), interpolation=cv2.INTER_LINEAR)
        self._B = B
        self._F = np.where(ok, B / np.maximum(light, 1e-6), 1).astype(np.float32)
        self._ok = ok
        self._dirty = False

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
