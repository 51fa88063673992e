"""Laser spots in wall-camera images, identified by beam through continuity.

Pixels ``(u, v)`` as SYSTEM.md (u right, v down, origin at the centre of the top-left
pixel); grey levels as stored (any integer or float type).

:class:`SpotTracker` follows the spots of one wall camera frame by frame:

1. **prediction** — each spot's position in this frame from its last two (constant
   velocity);
2. **window search** — the brightest spot-scale response (Gaussian blur, σ 1.5 px, minus
   the window's median) in a small window around the prediction; only a spot that is
   lost (not found in its window, or never found yet) triggers a **full-frame search**
   (blur, minus a coarse background, local maxima above ``k_sigma`` × noise), and lost
   spots take the candidates nearest to their last positions;
3. **sub-pixel centre** — Levenberg–Marquardt of a rotated elliptical Gaussian on a
   tilted-plane background (:mod:`core.system_a.gaussfit`), batched over the spots,
   started from the previous frame's shape; saturated pixels (a plateau at the
   window's maximum) and the pixels of known feature marks get weight 0;
4. **what is a spot** — a fit is accepted when its minor 1σ is at least
   ``min_sigma_px`` (the wall's feature marks are smaller), its major 1σ at most
   ``max_sigma_px``, its amplitude above ``k_sigma`` × noise and above
   ``min_relative_amplitude`` × the spot's running amplitude (marks are dimmer), and it
   lies within 3 px of the search maximum.  Candidates of a full-frame search that are
   rejected are remembered as **fixed marks**: a later search never takes a candidate
   within ``mark_radius_px`` of one unless it is clearly a spot, and fit windows leave
   a mark's pixels out.

Usage, live (one tracker per wall camera)::

    tr = SpotTracker({1: (u1, v1), 2: (u2, v2)})
    for frame in frames:
        det = tr.update(frame)       # det.uv (S, 2), NaN where a spot is not found

and in batch :func:`track_spots` (``posemeter detect spots``).

Length (over 400 lines): SpotTracker's steps (predict, window and full-frame search,
fit, acceptance, fixed marks) share its per-spot state; the Gaussian fit and the static
wall are in gaussfit.py and wallbg.py.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import permutations
from typing import Callable

import cv2
import numpy as np

from core.system_a.gaussfit import fit_batch, inverse_cov, shape_of
from core.system_a.gaussfit import window as _window
from core.system_a.wallbg import StaticWall


@dataclass(frozen=True)
class SpotParams:
    """Detection settings (px; amplitudes in grey levels or relative)."""

    search_px: int = 16              # half-size of the window around the prediction
    start_search_px: int = 48        # half-size around ``spot_start`` (contract: within 40 px)
    k_sigma: float = 8.0             # detection threshold in noise 1σ
    min_sigma_px: float = 1.5        # a spot's minor 1σ is at least this (marks: ~1 px)
    max_sigma_px: float = 15.0
    min_relative_amplitude: float = 0.3
    mark_radius_px: float = 3.0
    iterations: int = 4              # LM iterations while tracking
    start_iterations: int = 15       # LM iterations on a new detection
    saturation: float | None = None  # grey level at and above which pixels are saturated
                                     # (default: a plateau of ≥ 3 pixels at the window max)
    static_wall: bool = True         # learn the fixed wall and flat-field the windows
    max_candidates: int = 40         # strongest maxima fitted in a full-frame search
    max_step: int = 8                # frames skipped beyond which the prediction is not
                                     # trusted (the spots are searched in the whole frame)


@dataclass(frozen=True)
class SpotDetections:
    """One frame's result for the tracker's spots (in the order of ``ids``): centre
    ``uv`` (S, 2) px (NaN when not found), ``amplitude`` (S,) grey levels above the
    background (of the fitted Gaussian, so above full scale for a saturated spot),
    ``sigma`` (S, 2) major/minor 1σ px, ``angle`` (S,) rad of the major axis from +u
    towards +v, ``saturated`` (S,) pixels left out as saturated, ``rms`` (S,) fit
    residual, ``full_search`` whether this frame needed a full-frame search."""

    ids: tuple
    uv: np.ndarray
    amplitude: np.ndarray
    sigma: np.ndarray
    angle: np.ndarray
    saturated: np.ndarray
    rms: np.ndarray
    full_search: bool

    @property
    def found(self) -> np.ndarray:
        return np.all(np.isfinite(self.uv), axis=1)


@dataclass
class _State:
    uv: np.ndarray                       # last found position
    prev: np.ndarray | None = None       # the one before (for the velocity)
    gap: int = 1                         # frames from ``prev`` to ``uv``
    shape: np.ndarray = field(default_factory=lambda: np.array([2.5, 2.5, 0.0]))
    amplitude: float = np.nan
    lost: bool = True                    # not found in the last frame (or never)
    started: bool = False                # found at least once


def estimate_noise(img) -> float:
    """Grey-level noise 1σ of a frame: MAD of the difference of horizontal neighbours
    on a sparse grid (÷√2), robust to the wall's smooth light and the few spots."""
    s = np.asarray(img)[::4, ::2].astype(np.float32)
    d = s[:, 1::2][:, : s.shape[1] // 2] - s[:, 0::2][:, : s.shape[1] // 2]
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2)) + 1e-6


class SpotTracker:
    """Stateful spot detection for one camera (see the module docstring).

    ``start``: ``{spot id: (u, v)}`` approximate positions in the first frame (the
    rig's ``spot_start``).  ``noise``: grey-level noise 1σ (default: measured on the
    first frame).  ``wall``: a :class:`StaticWall` already learned (e.g. by a first pass
    over the same frames), else one is learned as the frames come; ``marks`` (M, 2) px
    and ``mark_response`` (M,): fixed marks already known (as :attr:`marks` of another
    tracker on the same camera, and their search responses).  ``shape``: the frames'
    (H, W) when known, to build the wall now rather than at the first frame (its
    full-frame arrays cost tens of ms to make: a live consumer pays that before Start).
    """

    def __init__(self, start: dict, params: SpotParams = SpotParams(), noise: float | None = None,
                 wall: StaticWall | None = None, marks=None, mark_response=None,
                 shape: tuple[int, int] | None = None):
        self.ids = tuple(start)
        self.params = params
        self.noise = noise
        self.states = [_State(np.asarray(start[i], float)) for i in self.ids]
        self.marks = np.zeros((0, 2)) if marks is None else np.asarray(marks, float).reshape(-1, 2)
        self._mark_resp = np.full(len(self.marks), np.inf) if mark_response is None else \
            np.asarray(mark_response, float).reshape(-1)     # unknown response: always skipped
        self.frames = 0
        self.full_searches = 0
        if wall is None and shape is not None and params.static_wall:
            wall = StaticWall(tuple(int(x) for x in shape))
        self.wall: StaticWall | None = wall
        self.corrected = 0                   # spot fits made on flat-fielded windows

    # ------------------------------------------------------------------ per frame
    def update(self, img, step: int = 1, keep: Callable[[], bool] | None = None
               ) -> SpotDetections | None:
        """Spots of the next frame; ``step``: frames since the previous one given (a live
        consumer that had to skip frames says how many passed: the prediction and its
        window grow with it; beyond ``max_step`` the spots are searched in the whole
        frame and take the candidates nearest their last positions).

        ``keep``: for a frame read in place from a buffer its producer may reuse (a
        shared-memory slot), called once the spots are measured and before anything is
        learned from the frame.  False (the buffer was overwritten meanwhile, so what was
        read may mix two frames) discards the frame: None is returned and the tracker is
        left exactly as it was — its spots, the learned wall and the marks never take in
        a torn frame."""
        img = np.asarray(img)
        step = max(int(step), 1)
        if img.ndim != 2:
            raise ValueError(f"a frame must be 2-D (H, W), got shape {img.shape}")
        if self.wall is not None and self.wall.shape != img.shape:
            if self.wall.frames:            # refused before anything is taken from it
                raise ValueError(f"a frame of shape {img.shape}; this tracker's wall was "
                                 f"learned from frames of {self.wall.shape}")
            self.wall = None                # built for a size the camera does not send
        undo = (self.noise, self.marks, self._mark_resp, self.full_searches, self.corrected)
        if self.noise is None:
            self.noise = estimate_noise(img)
        if self.wall is None and self.params.static_wall:
            self.wall = StaticWall(img.shape)
        P = self.params
        S = len(self.ids)
        res = np.full((S, 9), np.nan)
        rms = np.full(S, np.nan)
        nsat = np.zeros(S, int)
        found = np.zeros(S, bool)
        gap = step > P.max_step            # too long a gap to extrapolate over
        # 1–2: window search around the predictions of the spots being tracked
        todo = [s for s, st in enumerate(self.states)
                if gap or not st.lost or not st.started]
        coarse = {}
        for s in todo:
            st = self.states[s]
            if gap:
                if st.started:
                    continue                # searched in the whole frame below
                h = P.start_search_px
                c = self._search_window(img, st.uv, h)
            else:
                h = min(P.search_px * step, P.start_search_px) if st.started \
                    else P.start_search_px
                c = self._search_window(img, self._predict(st, step), h)
            if c is not None:
                coarse[s] = c
        if coarse:
            self._fit_and_accept(img, coarse, res, rms, nsat, found)
        full = False
        missing = [s for s in range(S) if not found[s]]
        if missing:
            full = True
            self.full_searches += 1
            self._full_search(img, missing, res, rms, nsat, found)
        learning = self.wall is not None and self.wall.learning
        if keep is not None:
            if learning:                    # what the wall learns is this frame, as checked
                img = self.wall.pixels_to_learn(img)
            if not keep():
                (self.noise, self.marks, self._mark_resp, self.full_searches,
                 self.corrected) = undo
                return None
        if gap:
            for st in self.states:
                st.lost, st.prev = True, None
        # update the states
        out_uv = np.full((S, 2), np.nan)
        for s, st in enumerate(self.states):
            if found[s]:
                uv = res[s, :2]
                st.prev = st.uv if (st.started and not st.lost) else None
                st.gap = step
                st.uv = uv.copy()
                st.shape = np.array(shape_of(res[s:s + 1])).ravel()
                a = res[s, 2]
                st.amplitude = a if not np.isfinite(st.amplitude) else 0.7 * st.amplitude + 0.3 * a
                st.lost, st.started = False, True
                out_uv[s] = uv
            else:
                st.lost = True
                st.prev = None
        self.frames += 1
        if learning:
            smax = max(float(st.shape[0]) for st in self.states)
            self.wall.learn(img, out_uv, 4.5 * smax + 4)
        smaj, smin, ang = shape_of(np.nan_to_num(res, nan=1.0))
        sig = np.where(found[:, None], np.c_[smaj, smin], np.nan)
        return SpotDetections(self.ids, out_uv, np.where(found, res[:, 2], np.nan), sig,
                              np.where(found, ang, np.nan), nsat, np.where(found, rms, np.nan), full)

    def exchange(self, a, b) -> None:
        """Exchange the identities of spots ``a`` and ``b`` (a caller that knows better,
        e.g. from the geometry of both walls, after a re-acquisition)."""
        i, j = self.ids.index(a), self.ids.index(b)
        self.states[i], self.states[j] = self.states[j], self.states[i]

    @staticmethod
    def _predict(st: _State, step: int = 1) -> np.ndarray:
        if st.prev is not None and not st.lost:
            return st.uv + (st.uv - st.prev) * (step / st.gap)
        return st.uv

    def _search_window(self, img, centre, h: int, again: bool = True):
        """Pixel of the strongest spot-scale response within ±h of ``centre``, or None.
        A maximum on the window's edge (the spot is further) is searched again around it."""
        H, W = img.shape
        cu, cv = int(round(centre[0])), int(round(centre[1]))
        u0, u1, v0, v1 = max(cu - h, 0), min(cu + h + 1, W), max(cv - h, 0), min(cv + h + 1, H)
        if u1 - u0 < 5 or v1 - v0 < 5:
            return None
        roi = img[v0:v1, u0:u1].astype(np.float32)
        sm = cv2.GaussianBlur(roi, (0, 0), 1.5)
        self._mask_marks(sm, u0, v0)
        k = int(np.argmax(sm))
        vv, uu = divmod(k, sm.shape[1])
        if sm[vv, uu] - np.median(sm) < self.params.k_sigma * self.noise * 0.5:
            return None
        edge = (uu == 0 and u0 > 0) or (vv == 0 and v0 > 0) or \
            (uu == sm.shape[1] - 1 and u1 < W) or (vv == sm.shape[0] - 1 and v1 < H)
        if edge and again:
            return self._search_window(img, (u0 + uu, v0 + vv), h, again=False)
        return (u0 + uu, v0 + vv)

    def _mask_marks(self, sm, u0: int, v0: int) -> None:
        """Lower the response on known fixed marks inside a window (in place)."""
        if not len(self.marks):
            return
        h, w = sm.shape
        r = int(np.ceil(self.params.mark_radius_px))
        inside = (self.marks[:, 0] >= u0 - r) & (self.marks[:, 0] < u0 + w + r) & \
            (self.marks[:, 1] >= v0 - r) & (self.marks[:, 1] < v0 + h + r)
        if not inside.any():
            return
        med = np.median(sm)
        for mu, mv in self.marks[inside]:
            a0, a1 = max(int(round(mu)) - u0 - r, 0), min(int(round(mu)) - u0 + r + 1, w)
            b0, b1 = max(int(round(mv)) - v0 - r, 0), min(int(round(mv)) - v0 + r + 1, h)
            if a0 < a1 and b0 < b1:
                blk = sm[b0:b1, a0:a1]
                np.minimum(blk, med, out=blk)

    # ------------------------------------------------------------------ sub-pixel
    def _fit(self, img, centres, shapes, iterations, refine: bool = True):
        """Batched fit around integer pixels ``centres`` [(u, v)] with start shapes
        [(σ1, σ2, θ)]: parameters (k, 9) in image pixels, rms, ok, saturated counts."""
        P = self.params
        smax = max(float(np.max([s[0] for s in shapes])), 1.5)
        h = int(np.clip(np.ceil(3.5 * smax), 7, 24))
        k = len(centres)
        Z = np.empty((k, 2 * h + 1, 2 * h + 1), np.float32)
        Wt = np.empty(Z.shape, np.float32)
        p0 = np.zeros((k, 9))
        nsat = np.zeros(k, int)
        for i, (cu, cv) in enumerate(centres):
            z, m = _window(img, cu, cv, h)
            w = m.astype(np.float32)
            zmax = z[m].max() if m.any() else 0.0
            sat_level = P.saturation if P.saturation is not None else \
                (zmax if np.count_nonzero(z == zmax) >= 3 else np.inf)
            sat = m & (z >= sat_level)
            w[sat] = 0
            nsat[i] = int(sat.sum())
            zc = self.wall.correct(z, cu - h, cv - h) if self.wall is not None else None
            if zc is None:
                self._zero_marks(w, cu - h, cv - h, (cu, cv))
            else:
                z = zc
                self.corrected += 1
            border = np.r_[z[0][m[0]], z[-1][m[-1]], z[:, 0][m[:, 0]], z[:, -1][m[:, -1]]]
            b0 = float(np.median(border)) if border.size else 0.0
            p0[i, :2] = 0.0
            p0[i, 2] = max(float(zmax) - b0, 1.0)
            p0[i, 3:6] = inverse_cov(*np.ravel(shapes[i])[:3])
            p0[i, 6] = b0
            Z[i], Wt[i] = z, w
        with np.errstate(all="ignore"):
            p, rms, ok = fit_batch(Z, Wt, p0, iterations)
        off = p[:, :2].copy()
        p[:, 0] += np.array([c[0] for c in centres])
        p[:, 1] += np.array([c[1] for c in centres])
        ok &= np.all(np.abs(off) <= 3, axis=1)
        # a centre more than 1 px from its window's: fit again in a window centred on it
        again = np.flatnonzero(ok & np.any(np.abs(off) > 1, axis=1)) if refine else []
        if len(again):
            sub = [tuple(np.round(p[i, :2]).astype(int)) for i in again]
            p2, r2, ok2, ns2 = self._fit(img, sub, [shape_of(p[i:i + 1]) for i in again],
                                         max(iterations, self.params.start_iterations),
                                         refine=False)
            p[again], rms[again], ok[again], nsat[again] = p2, r2, ok2, ns2
        return p, rms, ok, nsat

    def _zero_marks(self, w, u0: int, v0: int, centre) -> None:
        """Weight 0 for the pixels of known marks in a fit window (not the centre's)."""
        if not len(self.marks):
            return
        n = w.shape[0]
        r = int(np.ceil(self.params.mark_radius_px))
        d = self.marks - np.asarray(centre, float)
        near = (np.abs(d[:, 0]) < n / 2 + r) & (np.abs(d[:, 1]) < n / 2 + r) & \
            (np.hypot(d[:, 0], d[:, 1]) > 2 * r)
        for mu, mv in self.marks[near]:
            a0, a1 = max(int(round(mu)) - u0 - r, 0), min(int(round(mu)) - u0 + r + 1, n)
            b0, b1 = max(int(round(mv)) - v0 - r, 0), min(int(round(mv)) - v0 + r + 1, n)
            if a0 < a1 and b0 < b1:
                w[b0:b1, a0:a1] = 0

    def _add_marks(self, uv, resp) -> None:
        """Remember fixed marks at ``uv`` (k, 2) with their search responses (k,)."""
        if len(self.marks):
            d = np.min(np.hypot(uv[:, None, 0] - self.marks[None, :, 0],
                                uv[:, None, 1] - self.marks[None, :, 1]), axis=1)
            uv, resp = uv[d > self.params.mark_radius_px], resp[d > self.params.mark_radius_px]
        self.marks = np.r_[self.marks, uv]
        self._mark_resp = np.r_[self._mark_resp, resp]

    def _is_spot(self, p, ok, ref_amp) -> np.ndarray:
        P = self.params
        smaj, smin, _ = shape_of(np.where(ok[:, None], p, 1.0))
        good = ok & (smin >= P.min_sigma_px) & (smaj <= P.max_sigma_px) & \
            (p[:, 2] > P.k_sigma * self.noise)
        rel = np.where(np.isfinite(ref_amp), P.min_relative_amplitude * ref_amp, 0.0)
        return good & (p[:, 2] > rel)

    def _fit_and_accept(self, img, coarse, res, rms, nsat, found) -> None:
        P = self.params
        idx = list(coarse)
        sts = [self.states[s] for s in idx]
        iters = [P.iterations if (st.started and not st.lost) else P.start_iterations for st in sts]
        p, r, ok, ns = self._fit(img, [coarse[s] for s in idx], [st.shape for st in sts],
                                 max(iters))
        good = self._is_spot(p, ok, np.array([st.amplitude for st in sts]))
        for j, s in enumerate(idx):
            if good[j]:
                res[s], rms[s], nsat[s], found[s] = p[j], r[j], ns[j], True

    # ------------------------------------------------------------------ full frame
    def candidates(self, img):
        """Integer pixels (k, 2) of spot-scale local maxima of a whole frame and their
        responses (k,), strongest first, at most ``max_candidates`` (blur σ 1.5 px minus
        a coarse background, above ``k_sigma`` × noise)."""
        f = np.asarray(img, np.float32)
        H, W = f.shape
        sm = cv2.GaussianBlur(f, (0, 0), 1.5)
        small = cv2.resize(sm, (max(W // 16, 1), max(H // 16, 1)), interpolation=cv2.INTER_AREA)
        bg = cv2.resize(cv2.medianBlur(small, 5) if small.shape[0] >= 5 and small.shape[1] >= 5
                        else small, (W, H), interpolation=cv2.INTER_LINEAR)
        resp = sm - bg
        thr = self.params.k_sigma * self.noise
        peak = (resp > thr) & (resp >= cv2.dilate(resp, np.ones((7, 7), np.uint8)))
        vv, uu = np.nonzero(peak)
        order = np.argsort(-resp[vv, uu])[:self.params.max_candidates]
        return np.c_[uu[order], vv[order]], resp[vv[order], uu[order]]

    def _full_search(self, img, missing, res, rms, nsat, found) -> None:
        """Candidates of the whole frame, fitted in batches of 8, strongest first, until
        the missing spots have candidates; known marks (a candidate within
        ``mark_radius_px`` of one and not 1.5× brighter than it was) are skipped."""
        P = self.params
        cand, resp = self.candidates(img)
        keep = np.ones(len(cand), bool)
        taken = res[found, :2]
        if len(taken) and len(cand):
            d = np.min(np.hypot(cand[:, None, 0] - taken[None, :, 0],
                                cand[:, None, 1] - taken[None, :, 1]), axis=1)
            keep &= d > 10
        if len(self.marks) and len(cand):
            d = np.hypot(cand[:, None, 0] - self.marks[None, :, 0],
                         cand[:, None, 1] - self.marks[None, :, 1])
            near = d <= P.mark_radius_px + 1
            keep &= ~np.any(near & (resp[:, None] < 1.5 * self._mark_resp[None, :]), axis=1)
        cand, resp = cand[keep], resp[keep]
        amps = [self.states[s].amplitude for s in missing]
        ref = np.nanmin(amps) if np.any(np.isfinite(amps)) else np.nan
        ps, rs, nss, goods = [], [], [], []
        for b in range(0, len(cand), 8):
            cb = cand[b:b + 8]
            p, r, ok, ns = self._fit(img, [tuple(c) for c in cb],
                                     [np.array([2.5, 2.5, 0.0])] * len(cb), P.start_iterations)
            good = self._is_spot(p, ok, np.full(len(p), ref))
            # rejected compact candidates are fixed marks of the wall (remembered)
            rejected = ok & ~good & (p[:, 2] > P.k_sigma * self.noise)
            if rejected.any():
                self._add_marks(p[rejected, :2], resp[b:b + 8][rejected])
            ps.append(p), rs.append(r), nss.append(ns), goods.append(good)
            if sum(g.sum() for g in goods) >= len(missing):
                break
        if not ps:
            return
        p, r, ns, good = (np.concatenate(x) for x in (ps, rs, nss, goods))
        gi = np.flatnonzero(good)
        if not gi.size:
            return
        # lost spots take the nearest candidates to their last positions (the assignment
        # with the least total distance, among each spot's three nearest candidates)
        last = np.array([self.states[s].uv for s in missing])
        D = np.hypot(p[gi, None, 0] - last[None, :, 0], p[gi, None, 1] - last[None, :, 1])
        near = np.unique(np.argsort(D, axis=0)[:3].ravel())
        D = D[near]
        best, best_cost = None, np.inf
        m = len(missing)
        for perm in permutations(range(len(near)), min(m, len(near))):
            cost = sum(D[perm[j], j] for j in range(len(perm)))
            if cost < best_cost:
                best, best_cost = perm, cost
        for j, ci in enumerate(best):
            s, c = missing[j], gi[near[ci]]
            res[s], rms[s], nsat[s], found[s] = p[c], r[c], ns[c], True


def track_spots(frames, start: dict, params: SpotParams = SpotParams(),
                passes: int = 1) -> list[SpotDetections]:
    """Run a :class:`SpotTracker` over ``frames`` (batch use).  With ``passes=2`` a first
    pass learns the fixed wall and its marks over the whole sequence and the second
    measures every frame with them (``frames`` must then be re-iterable, or a callable
    returning a fresh iterable)."""
    src = frames if callable(frames) else (lambda: frames)
    wall, marks, resp = None, None, None
    for _ in range(passes):
        tr = SpotTracker(start, params, wall=wall, marks=marks, mark_response=resp)
        out = [tr.update(f) for f in src()]
        wall, marks, resp = tr.wall, tr.marks, tr._mark_resp
    return out
