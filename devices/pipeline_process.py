"""A camera-frames pipeline in a process of its own: :class:`PipelineProcess` (issue 13).

Why: the near pipeline is the worker's heaviest (5–7 ms of CPU for a frame with the
LEDs lit: the pose solver's ~13 Levenberg–Marquardt iterations of small numpy
operations).  In the acquisition's interpreter it shares one GIL with a dozen threads
(device readers, the dispatcher, the far pipeline, the recording's sink) that each take
it hundreds of times a second: its results then wait for the GIL as well as for the CPU.
Fed at 60 fps beside seven such threads, its frame → result time was 9 / 78 ms (median
/ p99) on a thread of their interpreter and 7 / 25 ms in a process of its own, for about
the same CPU (``python benchmarks/run.py near_live``).  In the worker without a window,
recording the default rig for 60 s, the latency p99 of all results (device time → the
result leaving the worker) was 133–436 ms in four runs before and 51–57 ms in three after
(``docs/benchmarks.md``, "sixth pass").

Frames: each image is copied into a shared-memory ring (:class:`devices.shmring.ShmRing`,
slot ``k % slots`` for the ``k``-th image sent; 0.9 MB, ~0.1 ms) and the socket carries
only the frames' small fields.  The child joins whatever arrived while it was busy into
one call (the pipeline is vectorised over frames, its fixed cost per call is then
shared), checks that each slot still holds its frame before and after the call — a
child more than ``slots`` frames behind would read newer pixels — and sends the results
back.  Frames overwritten so are counted (``dropped_items``) with their results
dropped: only real losses are losses.  A reader thread here hands the results to
``on_result`` and the pipeline's health to ``on_health``, as the pipeline's own
callbacks would have been called.

The pipeline is named, not pickled: ``factory`` ``"module:Class"`` and its arguments
(picklable: calibration records are frozen dataclasses of arrays); the object must have
``process(frames) -> dict | None``, ``health()`` and a ``stats`` Counter.

Start-up: a child's interpreter and imports cost ≈ 0.3 s of CPU.  Paid at Start, on a
2-core machine, it took the CPU from the window just when the first results came (its
first paints then waited: a GUI-thread stall at Start).  :func:`prespawn` starts a spare
child ahead, which imports the factory's module and waits; ``PipelineProcess(...,
spare=True)`` takes it, and its :meth:`~PipelineProcess.close` starts the next one — at
Stop, when nothing is live.

Messages (pickles on a socket pair, :func:`core.io.child.spawn_with_socket`): parent →
child ``("preload", factory)`` (a spare: import now), ``("init", factory, args, kwargs)``,
``("ring", name, slots, shape, dtype)``,
``("frames", [(k, device, counter, t_host, t_device, kind, meta), ...])``,
``("close", abandon)``; child → parent ``("ready",)``, ``("attached", name)`` (the
parent then removes the names of the rings before it), ``("result", result, stats,
health)``, ``("closed", stats)``, ``("error", type, text)``.  If the parent dies the
child sees its socket end and exits; if the child dies, :attr:`PipelineProcess.fault`
says so and the frames sent after are counted as dropped.
"""

from __future__ import annotations

import importlib
import sys
import threading
from collections import Counter
from typing import Any, Callable

import numpy as np

from devices.base import Frame

#: image slots of the ring: a child this many frames behind loses frames (1 s at 64 fps)
RING_SLOTS = 64
#: seconds to wait for the child's interpreter to import the pipeline
START_TIMEOUT_S = 60.0


def _resolve(factory: str):
    mod, _, name = factory.partition(":")
    return getattr(importlib.import_module(mod), name)


def _spawn(nice: int):
    from core.io.child import spawn_with_socket
    return spawn_with_socket(
        lambda fd: ([sys.executable, "-m", "devices.pipeline_process", str(fd)], {}), nice)


_spare_lock = threading.Lock()
_spares: dict[tuple[str, int], tuple] = {}     # (factory, nice) → (popen, conn)


def prespawn(factory: str, nice: int = 0) -> None:
    """Have a spare child started for the next ``PipelineProcess(factory, ..., nice=nice,
    spare=True)``: it imports ``factory``'s module now and waits for its ``init``.  A
    spare whose parent ends ends too (its socket does)."""
    key = (factory, int(nice))
    with _spare_lock:
        sp = _spares.get(key)
        if sp is not None and sp[0].poll() is None:
            return
    popen, conn = _spawn(nice)
    try:
        conn.send(("preload", factory))
    except (OSError, ValueError):
        _discard((popen, conn))
        return
    with _spare_lock:
        old, _spares[key] = _spares.get(key), (popen, conn)
    if old is not None:
        _discard(old)


def discard_spares() -> None:
    """End the spare children, if any."""
    with _spare_lock:
        old = list(_spares.values())
        _spares.clear()
    for sp in old:
        _discard(sp)


def _take_spare(factory: str, nice: int):
    with _spare_lock:
        sp = _spares.pop((factory, int(nice)), None)
    if sp is not None and sp[0].poll() is None:
        return sp
    if sp is not None:
        _discard(sp)
    return None


def _discard(sp) -> None:
    popen, conn = sp
    conn.close()                       # a waiting child ends when its socket does
    try:
        popen.wait(5.0)
    except Exception:
        popen.kill()
        popen.wait()


class PipelineProcess:
    """``factory(*args, **kwargs)`` run in a child process on the image frames given to
    this object (a ``frames`` subscriber of the engine, called on the dispatch thread).

    ``on_result(result)`` and ``on_health(health)`` are called on this object's reader
    thread, ``on_fault(message)`` once if the child ends unasked (no results after
    that).  ``name``, ``stats`` (``batches``, ``merged``, ``dropped_batches``,
    ``dropped_items`` as :class:`devices.engine.QueuedSubscriber` counts them, plus the
    pipeline's own counters under ``pipeline.``), :attr:`abandon` and :meth:`close` are
    what the acquisition's own queues have.

    ``spare``: take the child :func:`prespawn` started for this factory (else start one),
    and start the next spare when this one is closed."""

    def __init__(self, factory: str, args: tuple = (), kwargs: dict | None = None, *,
                 name: str, on_result: Callable[[dict], None] | None = None,
                 on_health: Callable[[Any], None] | None = None,
                 on_fault: Callable[[str], None] | None = None, slots: int = RING_SLOTS,
                 nice: int = 0, spare: bool = False):
        self.name = name
        self.factory, self.nice = factory, int(nice)
        self.spare = bool(spare)
        self.on_result, self.on_health, self.on_fault = on_result, on_health, on_fault
        self._closing = False
        self.slots = int(slots)
        self.stats: Counter[str] = Counter()
        self.abandon = False
        self.fault: str | None = None
        self.last_error: str | None = None
        self._ring = None
        self._k = 0
        self._lock = threading.Lock()          # the socket's sends (dispatch thread, close)
        self._retired: list = []              # rings replaced, until the child has a newer one
        self._ring_seq: dict[str, int] = {}   # ring name → order of creation
        self._done = threading.Event()
        taken = _take_spare(factory, nice) if spare else None
        self.from_spare = taken is not None
        self.popen, self.conn = taken or _spawn(nice)
        try:
            self.conn.send(("init", factory, tuple(args), dict(kwargs or {})))
            if not self.conn.poll(START_TIMEOUT_S):
                raise RuntimeError(f"the {name} process did not start within "
                                   f"{START_TIMEOUT_S:.0f} s")
            msg = self.conn.recv()
            if msg[0] != "ready":
                raise RuntimeError(f"the {name} process could not start its pipeline: "
                                   f"{msg[1]}: {msg[2]}")
        except BaseException:
            self._end_child()
            raise
        self._reader = threading.Thread(target=self._read_loop, name=f"recv-{name}",
                                        daemon=True)
        self._reader.start()

    # ------------------------------------------------------------------ parent side
    def __call__(self, frames: list) -> None:
        imgs = [f for f in frames if f.kind == "image"]
        if not imgs:
            return
        if self.abandon:                 # closing: the rest is not wanted (as _Abandonable)
            return
        if self.fault is not None:
            self.stats["dropped_batches"] += 1
            self.stats["dropped_items"] += len(imgs)
            return
        items = []
        for f in imgs:
            data = np.asarray(f.data)
            ring = self._ring
            if ring is None or data.shape != ring.shape or data.dtype != ring.dtype:
                ring = self._new_ring(data.shape, data.dtype)
            k = self._k
            self._k += 1
            ring.slot(k)[...] = data
            ring.commit(k)
            items.append((k, f.device, f.counter, f.t_host, f.t_device, f.kind, dict(f.meta)))
        try:
            with self._lock:
                self.conn.send(("frames", items))
        except (OSError, ValueError):
            self._died()
            self.stats["dropped_batches"] += 1
            self.stats["dropped_items"] += len(items)

    def _new_ring(self, shape, dtype):
        from devices.shmring import ShmRing
        old = self._ring
        ring = ShmRing(self.slots, tuple(shape), dtype)
        with self._lock:
            self._ring_seq[ring.name] = len(self._ring_seq)
            self.conn.send(("ring", ring.name, self.slots, tuple(shape), np.dtype(dtype).str))
            if old is not None:       # its name goes once the child has a newer one
                self._retired.append(old)
        self._ring = ring
        return ring

    def _read_loop(self) -> None:
        while True:
            try:
                msg = self.conn.recv()
            except (EOFError, OSError):
                if not self._done.is_set():
                    self._died()
                self._done.set()
                return
            op = msg[0]
            if op == "result":
                _, res, stats, health = msg
                self._take_stats(stats)
                try:
                    if res is not None and self.on_result is not None:
                        self.on_result(res)
                    if health is not None and self.on_health is not None:
                        self.on_health(health)
                except Exception as exc:          # a callback's error: counted, as a queue does
                    self.stats["callback_errors"] += 1
                    self.last_error = f"{type(exc).__name__}: {exc}"
            elif op == "attached":     # the child maps this ring: the older names can go
                with self._lock:
                    k = self._ring_seq.get(msg[1], -1)
                    old = [r for r in self._retired if self._ring_seq[r.name] < k]
                    self._retired = [r for r in self._retired if r not in old]
                for r in old:
                    r.close()
            elif op == "closed":
                self._take_stats(msg[1])
                self._done.set()
                return
            elif op == "error":               # counted by the child (its "errors")
                self.last_error = f"{msg[1]}: {msg[2]}"

    def _take_stats(self, stats: dict) -> None:
        for k, v in stats.items():
            self.stats[k] = v

    def _died(self) -> None:
        if self.fault is None:
            code = self.popen.poll()
            self.fault = (f"the {self.name.replace('_', ' ')} process ended"
                          + (f" (exit code {code})" if code is not None else ""))
            if self.on_fault is not None and not self._closing:
                try:
                    self.on_fault(self.fault)
                except Exception as exc:
                    self.last_error = f"{type(exc).__name__}: {exc}"

    def close(self, timeout: float) -> bool:
        """Finish the frames sent (all of them, or none with :attr:`abandon`), at most
        ``timeout`` s; True when the child finished in time.  The ring is released."""
        ok = False
        self._closing = True
        try:
            with self._lock:
                self.conn.send(("close", bool(self.abandon)))
            ok = self._done.wait(timeout) and self.fault is None
        except (OSError, ValueError):
            self._died()
        self._end_child(2.0 if ok else 0.0)
        for r in self._retired + ([self._ring] if self._ring is not None else []):
            r.close()
        self._retired, self._ring = [], None
        if self.spare:
            try:
                prespawn(self.factory, self.nice)     # the next Start's, now that it ended
            except OSError:
                pass
        return ok

    def _end_child(self, wait_s: float = 0.0) -> None:
        """The child ends (it does after ``closed``; killed when not within ``wait_s``),
        then its socket: the reader thread sees the end first, so nothing blocks on it."""
        try:
            self.popen.wait(wait_s)
        except Exception:
            self.popen.kill()
            self.popen.wait()
        reader = getattr(self, "_reader", None)
        if reader is not None:
            reader.join(2.0)
        try:
            self.conn.close()
        except OSError:
            pass


# --------------------------------------------------------------------------- child side
def _frames(ring, items) -> tuple[list, list]:
    """The :class:`Frame` objects of ``items`` whose slot still holds them (views of the
    ring, not copies), and the ring indices ``k`` of those."""
    out, ks = [], []
    for k, device, counter, t_host, t_device, kind, meta in items:
        if ring is not None and ring.valid(k):
            out.append(Frame(device, counter, t_host, t_device, kind, ring.images[k % ring.slots],
                             meta))
            ks.append(k)
    return out, ks


def serve(conn) -> int:
    """The child's loop: build the pipeline, then process the frames as they come, each
    call on all that arrived meanwhile, until ``close`` or the parent's end."""
    from devices.shmring import ShmRing

    try:
        msg = conn.recv()
        if msg[0] == "preload":            # a spare: the import now, the pipeline later
            try:
                _resolve(msg[1])
            except Exception:              # said again, with its reason, at init
                pass
            msg = conn.recv()
        _, factory, args, kwargs = msg
        pipe = _resolve(factory)(*args, **kwargs)
    except (EOFError, OSError):
        return 0
    except BaseException as exc:
        conn.send(("failed", type(exc).__name__, str(exc)))
        return 1
    conn.send(("ready",))
    ring = next_ring = None
    stats: Counter[str] = Counter()

    def counters() -> dict:
        return {**stats, **{f"pipeline.{k}": v for k, v in pipe.stats.items()}}

    closing = abandon = False
    while not closing:
        pending: list = []
        calls = 0
        try:
            while True:                 # everything that came while the last call ran
                msg = conn.recv()
                if msg[0] == "frames":
                    pending.extend(msg[1])
                    calls += 1
                elif msg[0] == "ring":  # a new image size: the frames before it first
                    try:
                        next_ring = ShmRing.attach(msg[1], msg[2], tuple(msg[3]),
                                                   np.dtype(msg[4]))
                        conn.send(("attached", msg[1]))
                    except OSError as exc:   # its frames are then lost, and counted
                        next_ring = None
                        stats["errors"] += 1
                        conn.send(("error", type(exc).__name__, f"ring {msg[1]}: {exc}"))
                    if pending:
                        break
                    ring, next_ring = next_ring, None
                elif msg[0] == "close":
                    closing, abandon = True, bool(msg[1])
                    break
                if not conn.poll(0):
                    break
        except (EOFError, OSError):
            return 0
        if pending and not abandon:
            _process(pipe, ring, pending, calls, stats, conn, counters)
        if next_ring is not None:
            ring, next_ring = next_ring, None
    conn.send(("closed", counters()))
    return 0


def _process(pipe, ring, pending, calls, stats, conn, counters) -> None:
    """One pipeline call on the frames ``pending`` (``calls`` messages of them); the
    result, the counters and the pipeline's health go back to the parent."""
    frames, ks = _frames(ring, pending)
    lost = len(pending) - len(frames)
    res = None
    if frames:
        try:
            res = pipe.process(frames)
        except Exception as exc:
            stats["errors"] += 1
            conn.send(("error", type(exc).__name__, str(exc)))
        # a frame whose slot was written over during the call: its pixels changed under it
        gone = {f.counter for f, k in zip(frames, ks) if not ring.valid(k)}
        if gone:
            lost += len(gone)
            if res is not None:
                keep = ~np.isin(np.asarray(res["frame"]), list(gone))
                res = {c: np.asarray(v)[keep] for c, v in res.items()} if keep.any() else None
    stats["batches"] += calls
    stats["merged"] += calls - 1
    if lost:
        stats["dropped_batches"] += 1
        stats["dropped_items"] += lost
    conn.send(("result", res, counters(), pipe.health()))


def main(argv: list[str] | None = None) -> int:
    from core.io.child import child_main
    return child_main(serve, "python -m devices.pipeline_process FD  (started by "
                      "PipelineProcess)", argv)


if __name__ == "__main__":
    sys.exit(main())
