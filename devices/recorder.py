"""The recorder subscriber: engine frames into a session file (core.session.SessionRecorder).

Groups written (section ``streams``; ``t`` is device time in s, ``host_time`` the
host's, ``frame`` the device counter):

* ``line_<name>``: ``signal`` (pixels, DN) per raw line, ``strobe`` (LED phase, -1 unknown);
* ``peaks_<name>``: strongest peak per frame, ``u`` px (NaN when none), ``amplitude``,
  ``width`` px, ``n_peaks``, ``strobe``;
* ``tilt_<name>``: ``pitch``, ``roll`` in rad (the sensor's X and Y, after zeroing);
* ``image_<name>``: ``image`` (uint8, every ``image_every``-th frame only).

Thinned streams (``line_every``, ``image_every`` > 1) keep the frames whose counter is a
multiple of K and carry the group attribute ``record_every`` = K, so ``posemeter
report`` shows them as thinned with the real losses only.

The dispatch thread only builds the column arrays and puts them on a queue
bounded in bytes (``max_bytes``, 512 MB); a writer thread of the sink hands them to the recorder (whose appends and
flushes may block on the disk).  So a slow disk never stalls delivery to the
other subscribers; when the queue is full, the batch is dropped and counted
(``stats["dropped_rows"]``), never silently.  ``append`` queues any other series
(results, reference) the same way; ``close()`` writes what is queued.
"""

from __future__ import annotations

import queue
import threading
from collections import Counter
from typing import Any

import numpy as np

from core.session.recorder import background_priority
from devices.base import Frame, strongest_peaks

_UNITS = {"width": "px", "n_peaks": "1", "strobe": "1", "image": "DN"}


class SessionSink:
    def __init__(self, recorder: Any, image_every: int = 1, line_every: int = 1,
                 max_bytes: int = 1 << 29):
        self.rec = recorder
        self.image_every = max(1, int(image_every))
        self.line_every = max(1, int(line_every))
        self.rows: dict[str, int] = {}
        self.stats: Counter[str] = Counter()
        self._q: queue.Queue = queue.Queue()
        self.max_bytes = int(max_bytes)
        self._bytes = 0                     # queued, not yet handed to the recorder
        self._lock = threading.Lock()
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._write_loop, name="session-sink",
                                        daemon=True)
        self._thread.start()

    def append(self, section: str, group: str, cols: dict, units: dict | None = None,
               every: int | None = None) -> None:
        n = len(next(iter(cols.values())))
        size = sum(np.asarray(v).nbytes for v in cols.values())
        with self._lock:
            if self._bytes + size > self.max_bytes:
                self.stats["dropped_rows"] += n
                return
            self._bytes += size
        self._q.put((section, group, cols, units, size, every))
        self.stats["queued_rows"] += n

    def _write_loop(self) -> None:
        background_priority()                 # the live path first; this one has a queue
        while True:
            item = self._q.get()
            if item is None:
                return
            section, group, cols, units, size, every = item
            with self._lock:
                self._bytes -= size
            try:
                if every is not None and every > 1:
                    self.rec.append(section, group, cols, units=units, record_every=every)
                else:
                    self.rec.append(section, group, cols, units=units)
                key = f"{section}/{group}"
                self.rows[key] = self.rows.get(key, 0) + len(next(iter(cols.values())))
            except Exception as exc:  # the file is broken: keep draining, report at close
                self.error = exc
                self.stats["failed_rows"] += len(next(iter(cols.values())))

    def close(self) -> None:
        self._q.put(None)
        self._thread.join()

    def __call__(self, frames: list[Frame]) -> None:
        kind = frames[0].kind
        name = frames[0].device
        every = None
        if kind == "line":
            # thinned by counter (every K-th device frame), so that the recorded counters
            # step by exactly K and a report tells thinning from loss
            fs = [f for f in frames if f.counter % self.line_every == 0] \
                if self.line_every > 1 else frames
            if not fs:
                return
            every = self.line_every
            cols = {"t": [f.t_device for f in fs], "host_time": [f.t_host for f in fs],
                    "frame": np.array([f.counter for f in fs], np.int64),
                    "strobe": np.array([-1 if f.meta.get("strobe") is None else f.meta["strobe"]
                                        for f in fs], np.int16),
                    "signal": np.stack([f.data for f in fs])}
            group = f"line_{name}"
        elif kind == "peaks":
            best, npk = strongest_peaks([f.data for f in frames])
            npk = npk.astype(np.int32)
            cols = {"t": [f.t_device for f in frames], "host_time": [f.t_host for f in frames],
                    "frame": np.array([f.counter for f in frames], np.int64),
                    "u": best[:, 0], "amplitude": best[:, 1], "width": best[:, 2],
                    "n_peaks": npk,
                    "strobe": np.array([-1 if f.meta.get("strobe") is None else f.meta["strobe"]
                                        for f in frames], np.int16)}
            group = f"peaks_{name}"
        elif kind == "tilt":
            d = np.array([f.data for f in frames])
            cols = {"t": [f.t_device for f in frames], "frame": np.array(
                [f.counter for f in frames], np.int64), "pitch": d[:, 0], "roll": d[:, 1]}
            group = f"tilt_{name}"
        elif kind == "image":
            fs = [f for f in frames if f.counter % self.image_every == 0]
            if not fs:
                return
            cols = {"t": [f.t_device for f in fs], "frame": np.array([f.counter for f in fs],
                                                                     np.int64),
                    "image": np.stack([f.data for f in fs])}
            group = f"image_{name}"
            every = self.image_every
        else:
            return
        self.append("streams", group, cols, _UNITS, every)
