"""System A live: aligned wall-camera frame pairs → spots → wall → world → attitude.

:class:`BeamsPipeline` is an ``aligned`` subscriber of the engine (the two wall
cameras share a trigger, so their frames share counters and form one
:class:`~devices.aligner.AlignedSet`).  Per set it finds the laser spots in each
camera's image, keeping each spot's id (1–4) by continuity from the rig's
``spot_start``, then maps the batch of spot pixels through each wall's calibration
and ``plane_to_world`` into the world and solves the attitude from the two beam
lines — the ``measure beams`` chain of the core,
:func:`core.system_a.chain.measure_attitude`, vectorised over the batch.
Results go to ``on_result`` as columns: ``t`` (s, the trigger time), ``frame``
(counter), ``u``, ``v`` ``(n, 4)`` px (NaN: spot not found), ``pitch``, ``yaw``,
``roll`` (rad, world → body; NaN when unsolvable), ``valid``.

``stats``: ``sets``, ``incomplete`` (a camera's frame missing), ``spot_lost`` (a
spot not found in a frame), ``overwritten`` (the frame's shared-memory slot was
reused before the detector was done: the pipeline fell ``slots`` frames behind),
``not_solved``.
"""

from __future__ import annotations

from collections import Counter
from typing import Callable, Mapping

import numpy as np

from core.system_a.chain import measure_attitude, rig_from_dict


class WindowTracker:
    """Spots of one camera followed frame by frame: an intensity-weighted centroid in a
    window around the position predicted from the last two (background: the window's
    median; pixels above ``frac`` of the peak count).  A spot not found (peak below
    ``min_peak`` DN) keeps its last position and is searched again there in a window
    that doubles every frame, up to a third of the distance to the camera's other spot
    (so the ids cannot swap).

    Stands in until ``core.system_a.spots`` provides the tracker of ``detect spots``.
    """

    def __init__(self, start: Mapping[int, tuple[float, float]], half: int = 16,
                 min_peak: float = 40.0, frac: float = 0.3):
        self.ids = tuple(sorted(start))
        self.pos = {k: np.asarray(start[k], float) for k in self.ids}
        self.vel = {k: np.zeros(2) for k in self.ids}
        self.half, self.min_peak, self.frac = half, min_peak, frac
        self.misses = {k: 0 for k in self.ids}
        # a lost spot is searched in a window doubling per frame, never reaching its neighbour
        pts = np.array([self.pos[k] for k in self.ids])
        sep = min((np.linalg.norm(a - b) for i, a in enumerate(pts) for b in pts[i + 1:]),
                  default=1e9)
        self.half_max = int(max(half, min(512, sep / 3)))

    def update(self, img: np.ndarray) -> dict[int, np.ndarray | None]:
        H, W = img.shape
        out: dict[int, np.ndarray | None] = {}
        for k in self.ids:
            h = int(min(self.half * 2 ** self.misses[k], self.half_max))
            pu, pv = self.pos[k] + self.vel[k]
            x0, y0 = max(0, int(pu) - h), max(0, int(pv) - h)
            x1, y1 = min(W, int(pu) + h + 1), min(H, int(pv) + h + 1)
            win = img[y0:y1, x0:x1].astype(np.float32)
            peak = float(win.max() - np.median(win)) if win.size >= 9 else 0.0
            if peak < self.min_peak:
                out[k] = None
                self.misses[k] += 1
                self.vel[k] = np.zeros(2)
                continue
            if self.misses[k]:             # found again in a wide window: centre on its peak
                iy, ix = np.unravel_index(int(np.argmax(win)), win.shape)
                x0, y0 = max(0, x0 + ix - self.half), max(0, y0 + iy - self.half)
                x1, y1 = min(W, x0 + 2 * self.half + 1), min(H, y0 + 2 * self.half + 1)
                win = img[y0:y1, x0:x1].astype(np.float32)
                self.misses[k] = 0
            win -= np.median(win)
            peak = float(win.max())
            w = win - self.frac * peak
            np.maximum(w, 0, out=w)
            s = float(w.sum())
            uv = np.array([x0 + float(w.sum(axis=0) @ np.arange(w.shape[1])) / s,
                           y0 + float(w.sum(axis=1) @ np.arange(w.shape[0])) / s])
            self.vel[k] = uv - self.pos[k]
            self.pos[k] = uv
            out[k] = uv
        return out


class BeamsPipeline:
    def __init__(self, rig: Mapping, calibrations: Mapping[str, Mapping],
                 on_result: Callable[[dict], None] | None = None, method: str = "optimal"):
        self.rig = rig
        self.chain_rig = rig_from_dict(rig, calibrations)    # mappings built once
        self.method = method
        self.on_result = on_result
        start = rig["spot_start"]
        self.cameras: dict[str, list[int]] = {}
        for k in range(1, 5):
            self.cameras.setdefault(rig["spots"][str(k)], []).append(k)
        self.trackers = {cam: WindowTracker({k: start[str(k)] for k in ids})
                         for cam, ids in self.cameras.items()}
        self.stats: Counter[str] = Counter()

    def detect(self, sets: list) -> tuple[np.ndarray, np.ndarray]:
        """Spot pixels ``u``, ``v`` ``(n, 4)`` of the sets (NaN where not found)."""
        u = np.full((len(sets), 4), np.nan)
        v = np.full((len(sets), 4), np.nan)
        for i, s in enumerate(sets):
            for cam, tracker in self.trackers.items():
                f = s.frames.get(cam)
                if f is None:
                    continue
                found = tracker.update(f.data)
                ring = f.meta.get("ring")
                if ring is not None and not ring.valid(f.counter):
                    self.stats["overwritten"] += 1
                    continue
                for k, uv in found.items():
                    if uv is None:
                        self.stats["spot_lost"] += 1
                    else:
                        u[i, k - 1], v[i, k - 1] = uv
        return u, v

    def process(self, sets: list) -> dict | None:
        if not sets:
            return None
        self.stats["sets"] += len(sets)
        self.stats["incomplete"] += sum(not s.complete for s in sets)
        u, v = self.detect(sets)
        m = measure_attitude(self.chain_rig, np.stack([u, v], axis=-1), self.method)
        ang = m.attitude.euler
        self.stats["not_solved"] += m.n_left_out
        self.stats["solved"] += int(m.valid.sum())
        return {"t": np.array([s.t for s in sets]),
                "frame": np.array([s.counter for s in sets], np.int64),
                "u": u, "v": v, "pitch": ang[:, 0], "yaw": ang[:, 1], "roll": ang[:, 2],
                "valid": m.valid.astype(np.uint8)}

    def __call__(self, sets: list) -> None:
        r = self.process(sets)
        if r is not None and self.on_result is not None:
            self.on_result(r)
