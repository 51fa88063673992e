"""System A live: aligned wall-camera frame pairs → spots → wall → world → attitude.

:class:`BeamsPipeline` is an ``aligned`` subscriber of the engine (the two wall
cameras share a trigger, so their frames share counters and form one
:class:`~devices.aligner.AlignedSet`).  Per set it finds the laser spots in each
camera's image with the tracker of ``posemeter detect spots``
(:class:`core.system_a.spots.SpotTracker`, one per camera: a window around the
predicted position, a full-frame search only after a loss, the wall learned as the
frames come, the feature marks never taken for spots), keeping each spot's id (1–4)
by continuity from the rig's ``spot_start``, then maps the batch of spot pixels
through each wall's calibration and ``plane_to_world`` into the world and solves the
attitude from the two beam lines — the ``measure beams`` chain of the core,
:func:`core.system_a.chain.measure_attitude`, vectorised over the batch.
Results go to ``on_result`` as columns: ``t`` (s, the trigger time), ``frame``
(counter), ``u``, ``v`` ``(n, 4)`` px (NaN: spot not found), ``pitch``, ``yaw``,
``roll`` (rad, world → body; NaN when unsolvable), ``valid``.

``stats``: ``sets``, ``incomplete`` (a camera's frame missing), ``spot_lost`` (a
spot not found in a frame), ``full_search`` (camera frames that needed one),
``overwritten`` (the frame's shared-memory slot was reused before the detector was
done: the pipeline fell ``slots`` frames behind), ``not_solved``.
"""

from __future__ import annotations

from collections import Counter
from typing import Callable, Mapping

import numpy as np

from core.system_a.chain import measure_attitude, rig_from_dict, solve_attitude, spots_to_world
from core.system_a.spots import SpotTracker

#: beam-line angle error (rad) above which a set's spot ids are checked (the measured
#: angle matches the body beams' to ~1e-4 rad; a wall's two spots exchanged: degrees)
ID_CHECK_RAD = 0.01


def _image_shape(record) -> tuple[int, int] | None:
    """(H, W) of a calibration record's ``image_size`` [W, H], or None."""
    try:
        w, h = (int(x) for x in record["image_size"])
    except (TypeError, KeyError, ValueError):
        return None
    return (h, w) if w > 0 and h > 0 else None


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
        # the image size of the calibration, when it says: the trackers' walls are built
        # now, not in the first frames (tens of ms a camera, issue 13)
        self.trackers = {cam: SpotTracker({k: start[str(k)] for k in ids},
                                          shape=_image_shape(calibrations.get(cam)))
                         for cam, ids in self.cameras.items()}
        self._last: dict[str, int] = {}          # counter of each camera's last measured frame
        self._searched: list[tuple[int, str]] = []    # (set, camera) found by a full search
        self._last_R: np.ndarray | None = None          # the last attitude solved
        b = np.asarray(self.chain_rig.body_beams, float)
        b = b / np.linalg.norm(b, axis=1, keepdims=True)
        self._beam_angle = float(np.arccos(np.clip(b[0] @ b[1], -1, 1)))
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
                ring = f.meta.get("ring")
                if ring is not None and not ring.valid(f.counter):
                    self.stats["overwritten"] += 1      # too late: the slot holds a newer frame
                    continue
                last = self._last.get(cam)
                keep = None if ring is None else (lambda ring=ring, c=f.counter: ring.valid(c))
                det = tracker.update(f.data, 1 if last is None else f.counter - last, keep)
                if det is None:
                    self.stats["overwritten"] += 1      # reused while it was being measured:
                    continue                            # the tracker took nothing from it
                self._last[cam] = f.counter
                self.stats["full_search"] += det.full_search
                if det.full_search and len(det.ids) == 2 and det.found.all():
                    self._searched.append((i, cam))
                for k, uv in zip(det.ids, det.uv):
                    if not np.all(np.isfinite(uv)):
                        self.stats["spot_lost"] += 1
                    else:
                        u[i, k - 1], v[i, k - 1] = uv
        return u, v

    def process(self, sets: list) -> dict | None:
        if not sets:
            return None
        self.stats["sets"] += len(sets)
        self.stats["incomplete"] += sum(not s.complete for s in sets)
        self._searched = []
        u, v = self.detect(sets)
        # the measure-beams chain (measure_attitude) in its two halves: the world spots
        # are also what the id check needs
        P = spots_to_world(self.chain_rig, np.stack([u, v], axis=-1))
        self._check_ids(u, v, self._searched, P)
        m = solve_attitude(P, self.chain_rig.body_beams, self.method)
        if m.valid.any():
            self._last_R = m.R[np.flatnonzero(m.valid)[-1]]
        ang = m.attitude.euler
        self.stats["not_solved"] += m.n_left_out
        self.stats["solved"] += int(m.valid.sum())
        return {"t": np.array([s.t for s in sets]),
                "frame": np.array([s.counter for s in sets], np.int64),
                "u": u, "v": v, "pitch": ang[:, 0], "yaw": ang[:, 1], "roll": ang[:, 2],
                "valid": m.valid.astype(np.uint8)}

    def _angle_error(self, u, v, P=None) -> np.ndarray:
        """|angle between the two measured beam lines − the body beams' angle| (rad) per
        row; NaN where a spot is missing.  The beams are rigid on the body, so a right
        assignment of spots to ids gives ~0 and an exchanged pair on one wall does not.
        ``P``: the world spots of ``u``, ``v`` when already computed."""
        if P is None:
            P = spots_to_world(self.chain_rig, np.stack([u, v], axis=-1))
        l1, l2 = P[:, 2] - P[:, 0], P[:, 3] - P[:, 1]
        with np.errstate(invalid="ignore"):
            c = np.einsum("ij,ij->i", l1, l2) / (np.linalg.norm(l1, axis=1) *
                                                 np.linalg.norm(l2, axis=1))
        return np.abs(np.arccos(np.clip(c, -1, 1)) - self._beam_angle)

    def _check_ids(self, u, v, searched, P) -> None:
        """Keep the spots' ids consistent with the rigid beams.  Where a camera found its
        spots again by a full-frame search (ids from the nearest last positions) or the
        two measured beam lines are not at the body beams' angle (more than
        ``ID_CHECK_RAD``), try the exchanged pair on each wall; if an exchange fits
        clearly better, apply it from that set on and in the tracker (counted as
        ``ids_exchanged``).  Exchanging either wall's pair restores the lines' angle (the
        other gives beam lines 1 and 2 exchanged): the attitude nearest the last one
        decides, else the wall that was searched; otherwise nothing is changed.  ``P``:
        the world spots of ``u``, ``v``, exchanged with them."""
        err = self._angle_error(u, v, P)
        rows = sorted({i for i, _ in searched} |
                      set(np.flatnonzero(np.nan_to_num(err) > ID_CHECK_RAD).tolist()))
        pairs = [(cam, [k - 1 for k in ids]) for cam, ids in self.cameras.items()
                 if len(ids) == 2]
        for i in rows:
            combos = [()] + [(j,) for j in range(len(pairs))] + \
                ([tuple(range(len(pairs)))] if len(pairs) == 2 else [])
            cu = np.repeat(u[i:i + 1], len(combos), 0)
            cv = np.repeat(v[i:i + 1], len(combos), 0)
            for c, combo in enumerate(combos):
                for j in combo:
                    a, b = pairs[j][1]
                    cu[c, [a, b]], cv[c, [a, b]] = cu[c, [b, a]], cv[c, [b, a]]
            e = self._angle_error(cu, cv)
            fits = [c for c in range(1, len(combos)) if e[c] < ID_CHECK_RAD and
                    e[c] < 0.5 * np.nan_to_num(e[0], nan=np.inf)]
            if len(fits) > 1:
                # exchanging the pair on either wall gives the same two lines, once with
                # beam lines 1 and 2 exchanged (an attitude turned by ~180°): the one
                # nearest the last attitude is right; without one, the wall searched
                if self._last_R is not None:
                    R = measure_attitude(self.chain_rig, np.stack([cu, cv], -1)[fits],
                                         self.method).R
                    d = np.einsum("nij,ij->n", R, self._last_R)      # trace(R R_lastᵀ)
                    fits = [fits[int(np.nanargmax(d))]] if np.isfinite(d).any() else []
                else:
                    cams = {c for j, c in searched if j == i}
                    fits = [c for c in fits if {pairs[j][0] for j in combos[c]} <= cams]
            if len(fits) != 1:
                continue
            best = fits[0]
            for j in combos[best]:
                cam, (a, b) = pairs[j]
                u[i:, [a, b]], v[i:, [a, b]] = u[i:, [b, a]], v[i:, [b, a]]
                P[i:, [a, b]] = P[i:, [b, a]]
                self.trackers[cam].exchange(*self.cameras[cam])
                self.stats["ids_exchanged"] += 1

    def __call__(self, sets: list) -> None:
        r = self.process(sets)
        if r is not None and self.on_result is not None:
            self.on_result(r)
