"""System A live: aligned wall-camera frame pairs → spots → wall → world → attitude.

:class:`BeamsPipeline` is an ``aligned`` subscriber of the engine (the two wall
cameras share a trigger, so their frames share counters and form one
:class:`~devices.engine.AlignedSet`).  Per set it finds the laser spots in each
camera's image, keeping each spot's id (1–4) by continuity from the rig's
``spot_start``, then maps the batch of spot pixels through each wall's calibration
and ``plane_to_world`` into the world and solves the attitude from the two beam
lines — the ``measure beams`` chain of the core, vectorised over the batch.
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

from core.geometry.rotation import matrix_to_euler
from core.session.pipeline_beams import spots_world
from core.system_a import beams as beams_mod


class WindowTracker:
    """Spots of one camera followed frame by frame: an intensity-weighted centroid in a
    window around the position predicted from the last two (background: the window's
    median; pixels above ``frac`` of the peak count).  A spot not found (peak below
    ``min_peak`` DN) keeps its last position and is searched there again.

    Stands in until ``core.system_a.spots`` provides the tracker of ``detect spots``.
    """

    def __init__(self, start: Mapping[int, tuple[float, float]], half: int = 16,
                 min_peak: float = 40.0, frac: float = 0.3):
        self.ids = tuple(sorted(start))
        self.pos = {k: np.asarray(start[k], float) for k in self.ids}
        self.vel = {k: np.zeros(2) for k in self.ids}
        self.half, self.min_peak, self.frac = half, min_peak, frac

    def update(self, img: np.ndarray) -> dict[int, np.ndarray | None]:
        H, W = img.shape
        h = self.half
        out: dict[int, np.ndarray | None] = {}
        for k in self.ids:
            pu, pv = self.pos[k] + self.vel[k]
            x0, y0 = max(0, int(pu) - h), max(0, int(pv) - h)
            x1, y1 = min(W, int(pu) + h + 1), min(H, int(pv) + h + 1)
            if x1 - x0 < 3 or y1 - y0 < 3:
                out[k] = None
                continue
            win = img[y0:y1, x0:x1].astype(np.float32)
            win -= np.median(win)
            peak = float(win.max())
            if peak < self.min_peak:
                out[k] = None
                continue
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
        self.calibrations = calibrations
        self.body = beams_mod.check_body_beams(rig["beams"])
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
        P = spots_world(u, v, self.calibrations, self.rig)
        bad = beams_mod.degenerate_samples(P)
        ang = np.full((len(sets), 3), np.nan)
        if np.any(~bad):
            ang[~bad] = matrix_to_euler(beams_mod.attitude(P[~bad], self.body, self.method))
        self.stats["not_solved"] += int(bad.sum())
        self.stats["solved"] += int((~bad).sum())
        return {"t": np.array([s.t for s in sets]),
                "frame": np.array([s.counter for s in sets], np.int64),
                "u": u, "v": v, "pitch": ang[:, 0], "yaw": ang[:, 1], "roll": ang[:, 2],
                "valid": (~bad).astype(np.uint8)}

    def __call__(self, sets: list) -> None:
        r = self.process(sets)
        if r is not None and self.on_result is not None:
            self.on_result(r)
