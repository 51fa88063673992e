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
import time
from collections import Counter
from typing import Any

import numpy as np

from core.session.recorder import background_priority
from devices.base import Frame, strongest_peaks

_UNITS = {"width": "px", "n_peaks": "1", "strobe": "1", "image": "DN"}
#: seconds the writer thread lets batches gather before it hands them on, merged per
#: group: each append to a RecorderProcess is pickled into a socket (≈ 50 µs of CPU
#: whatever its size), and 4 boards deliver 1000 batches a second (issue 13)
GATHER_S = 0.02


def _merged(items: list) -> list:
    """The queued appends ``(section, group, cols, units, size, every)`` as fewer ones:
    the batches of one group (in their order) joined into one where they have the same
    columns of the same row shapes and kinds; others stay as they are (the recorder then
    refuses the odd one with its own message)."""
    out: list = []
    open_: dict = {}                  # group → index in out of its mergeable append
    for section, group, cols, units, _size, every in items:
        cols = {k: np.asarray(v) for k, v in cols.items()}
        key = (section, group, every)
        sound = bool(cols) and all(a.ndim >= 1 for a in cols.values()) and \
            len({len(a) for a in cols.values()}) == 1
        j = open_.get(key)
        if j is not None and sound:
            prev = out[j][2]
            if set(prev) == set(cols) and all(
                    prev[k][-1].shape[1:] == cols[k].shape[1:]
                    and (prev[k][-1].dtype.kind == "U") == (cols[k].dtype.kind == "U")
                    for k in cols):
                for k in cols:
                    prev[k].append(cols[k])
                continue
        if sound:
            open_[key] = len(out)
        else:
            open_.pop(key, None)          # the odd one alone, and nothing joins it
        out.append((section, group, {k: [a] for k, a in cols.items()}, units, every))
    return [(s, g, {k: a[0] if len(a) == 1 else np.concatenate(a) for k, a in c.items()}, u, e)
            for s, g, c, u, e in out]


class SessionSink:
    def __init__(self, recorder: Any, image_every: int = 1, line_every: int = 1,
                 max_bytes: int = 1 << 29, gather_s: float = GATHER_S):
        self.rec = recorder
        self.gather_s = float(gather_s)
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
            items = [self._q.get()]
            if items[0] is not None and self.gather_s > 0:
                time.sleep(self.gather_s)     # let batches gather: one append per group
            while True:
                try:
                    items.append(self._q.get_nowait())
                except queue.Empty:
                    break
            stop = any(it is None for it in items)
            items = [it for it in items if it is not None]
            with self._lock:
                self._bytes -= sum(it[4] for it in items)
            for section, group, cols, units, every in _merged(items):
                n = len(next(iter(cols.values())))
                try:
                    if every is not None and every > 1:
                        self.rec.append(section, group, cols, units=units, record_every=every)
                    else:
                        self.rec.append(section, group, cols, units=units)
                    key = f"{section}/{group}"
                    self.rows[key] = self.rows.get(key, 0) + n
                except Exception as exc:  # the file is broken: keep draining, report at close
                    self.error = exc
                    self.stats["failed_rows"] += n
            if stop:
                return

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
