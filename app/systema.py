"""System A in the application (no Qt): the live pipeline's adaptor and the statistics.

:class:`SystemALive` subscribes :class:`devices.pipeline_beams.BeamsPipeline` to the
application's engine when the rig is a System A rig (a ``beams`` section), keeps the
turntable's newest samples, and posts to the bridge (GUI thread):

``beams``
    one batch of results: ``t`` (k,) s, ``att`` (k, 3) pitch, yaw, roll rad (world →
    body), ``ref`` (k, 3) the turntable interpolated at ``t`` (NaN outside its samples).
``spots``
    (latest only) ``{camera: {"frame", "ids", "uv" (n, 2)}}`` of the newest pair, for
    the wall-camera panels.

When recording, the results, spots and turntable samples go into the session too
(the groups of ``posemeter acquire`` on a System A rig).

:class:`AttitudeErrors` holds the dashboard's series and computes, on demand, the
error per axis in arcminutes with the running mean / 1σ / max, raw or with the
estimated fixed turntable misalignment ``Q`` removed (``R_meas ≈ R_ref · Q``, the
chordal mean of :func:`core.stats.estimate_alignment`, as the report does).
"""

from __future__ import annotations

import threading
from typing import Callable

import numpy as np

from app.livedata import RingBuffer
from core.geometry.rotation import euler_to_matrix, matrix_to_euler
from core.stats import attitude_errors_arcmin, attitude_table, estimate_alignment, remove_alignment


class _History:
    """The turntable's newest samples: (t, pitch, yaw, roll) by linear interpolation."""

    def __init__(self, n: int = 2048):
        self.ring = RingBuffer(n, 4)
        self.lock = threading.Lock()

    def add(self, t, a) -> None:
        with self.lock:
            self.ring.extend(np.column_stack([t, a]))

    def at(self, t) -> np.ndarray:
        with self.lock:
            h = self.ring.snapshot()
        out = np.full((len(t), 3), np.nan)
        if len(h) < 2:
            return out
        h = h[np.argsort(h[:, 0])]
        inside = (t >= h[0, 0]) & (t <= h[-1, 0])
        for j in range(3):
            out[:, j] = np.where(inside, np.interp(t, h[:, 0], h[:, 1 + j]), np.nan)
        return out


class SystemALive:
    def __init__(self, acq, eng, post: Callable, append: Callable | None = None,
                 queue_batches: int = 25):
        from devices.engine import QueuedSubscriber
        from devices.pipeline_beams import BeamsPipeline

        self.post = post
        self.append = append or (lambda *a, **k: None)
        b = acq.cfg.raw["beams"]
        self.pipeline = BeamsPipeline(b, acq.rig.calibration_records(), self._on_result,
                                      b.get("method", "optimal"))
        self.cameras = dict(self.pipeline.cameras)
        self.tables = [d.name for d in acq.rig.devices if d.KIND == "turntable"]
        self.history = _History()
        self.queue = QueuedSubscriber(self.pipeline, "beams_pipeline", max_batches=queue_batches,
                                      coalesce=getattr(acq, "coalesce", False))
        eng.subscribe(self.queue, "aligned")
        eng.subscribe(self._on_frames)

    def close(self, timeout: float = 10.0) -> None:
        self.queue.close(timeout)

    def _on_frames(self, frames) -> None:
        if frames[0].kind != "attitude" or frames[0].device not in self.tables[:1]:
            return
        t = np.array([f.t_device for f in frames])
        a = np.array([f.data for f in frames], float)
        self.history.add(t, a)
        self.append("reference", "attitude", {"t": t, "pitch": a[:, 0], "yaw": a[:, 1],
                                              "roll": a[:, 2], "frame": np.array(
                                                  [f.counter for f in frames], np.int64)})

    def _on_result(self, r: dict) -> None:
        t = r["t"]
        att = np.column_stack([r["pitch"], r["yaw"], r["roll"]])
        self.append("streams", "spots", {"t": t, "frame": r["frame"], "u": r["u"], "v": r["v"]},
                    {"u": "px", "v": "px"})
        self.append("results", "attitude", {k: r[k] for k in ("t", "pitch", "yaw", "roll",
                                                              "valid", "frame")})
        self.post("beams", {"t": t, "att": att, "ref": self.history.at(t)})
        spots = {}
        for cam, ids in self.cameras.items():
            k = np.array(ids) - 1
            spots[cam] = {"frame": int(r["frame"][-1]), "ids": tuple(ids),
                          "uv": np.column_stack([r["u"][-1, k], r["v"][-1, k]])}
        self.post("spots", spots, latest=True)


class AttitudeErrors:
    """The dashboard's attitude series: rows (t, measured 3, turntable 3), rad."""

    def __init__(self, capacity: int = 20000):
        self.ring = RingBuffer(capacity, 7)

    def add(self, t, att, ref) -> None:
        self.ring.extend(np.column_stack([t, att, ref]))

    def clear(self) -> None:
        self.ring.clear()

    def __len__(self) -> int:
        return self.ring.n

    def series(self) -> np.ndarray:
        return self.ring.snapshot()

    def errors(self, remove_misalignment: bool, rows: np.ndarray | None = None):
        """``(t, errors (N, 3) arcmin, table {axis: AxisStats}, Q euler deg or None)`` over
        the rows where both the measurement and the turntable exist."""
        d = self.series() if rows is None else rows
        ok = np.all(np.isfinite(d[:, 1:]), axis=1)
        d = d[ok]
        if len(d) == 0:
            return np.zeros(0), np.zeros((0, 3)), attitude_table(np.zeros((0, 3))), None
        meas, ref = d[:, 1:4], d[:, 4:7]
        Q_deg = None
        if len(d) >= 3:
            Rm, Rr = euler_to_matrix(meas), euler_to_matrix(ref)
            Q = estimate_alignment(Rm, Rr)
            Q_deg = np.rad2deg(matrix_to_euler(Q))
            if remove_misalignment:
                meas = matrix_to_euler(remove_alignment(Rm, Q))
        e = attitude_errors_arcmin(meas, ref)
        return d[:, 0], e, attitude_table(e), Q_deg
