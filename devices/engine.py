"""The acquisition engine: one thread per device, bounded rings, alignment, subscribers.

Threads
    * one **device thread** per device: ``open`` (retried with back-off while it
      fails), then ``read(read_timeout)`` in a loop; frames go into that device's
      :class:`Ring`; a :class:`~devices.base.DeviceError` closes the device, is
      reported, and the thread goes back to retrying ``open``.  Other devices
      are not affected.
    * one **dispatch thread**: drains every ring, aligns, and calls the
      subscribers.  Subscribers therefore run on one thread that is never a
      device thread (nor the GUI thread: the GUI adapts with queued signals).

Drop accounting (never silent), per device
    ``received`` (frames out of ``read``) = ``delivered`` + ``ring_dropped`` +
    frames still in the ring; ``ring_dropped`` counts the oldest frames
    overwritten when the dispatcher (a slow subscriber) fell ``capacity`` frames
    behind; the device's own counters (``missing`` from frame-counter gaps,
    ``crc_error``, ``truncated``, ``timeouts`` ...) say what was lost before the
    host had it.  Events are queued the same way (``events_dropped``).

Alignment
    Devices named in ``sync`` (the line boards on one trigger) share frame
    counters: frames with equal counters form one :class:`~devices.aligner.AlignedSet`
    (:class:`~devices.aligner.Aligner`), emitted when
    all are there or, incomplete, once every sync device has delivered a later
    counter or the set is ``align_window_s`` older than the newest frame
    (``incomplete_sets``).  Devices in ``nearest`` (tilt sensor, area camera) are
    attached by device time: the latest frame no further than ``nearest_tol_s``
    from the set's time.

Operator control (:meth:`Engine.control`, any thread)
    ``disconnect`` closes one device on purpose and keeps it closed (the others keep
    acquiring; sets it is missing from are emitted at once, incomplete), ``connect``
    opens it again, ``restart`` closes and reopens it at once (no back-off wait).  The
    requests are carried out by the device's own thread (a device is opened, read and
    closed by one thread).  :meth:`Engine.link` says what the operator should see:
    ``connected``, ``connecting``, ``reconnecting`` (the connection was lost or cannot
    be made; retried), ``faulted`` (connected, not delivering) or ``disconnected`` (by
    the operator, or the engine stopped); ``last_error`` keeps why.

``stop()`` ends every device thread and the dispatcher within ``stop_timeout``
(default 1 s; ``shutdown_s``): reads time out every ``read_timeout`` and long waits
inside drivers check ``Device.cancelled``.  Subscribers registered with
``own_thread=True`` (the measurement pipelines) run on their own thread behind a
bounded queue (full: the batch is dropped and counted); ``stop()`` then lets them
finish their backlog (``subscribers_drain_s``).
"""

from __future__ import annotations

import collections
import threading
import time
from typing import Any, Callable, Iterable, Mapping

from devices.aligner import Aligner
from devices.base import Device, DeviceError, Event, State


class Ring:
    """Bounded FIFO of frames: when full, the oldest frames are dropped and counted."""

    def __init__(self, capacity: int):
        if capacity < 1:
            raise ValueError("ring capacity must be at least 1")
        self.capacity = capacity
        self._q: collections.deque = collections.deque()
        self._lock = threading.Lock()
        self.received = 0
        self.dropped = 0
        self.high_water = 0

    def put_many(self, frames: list) -> int:
        """Append; returns how many old frames were dropped to make room."""
        with self._lock:
            q = self._q
            q.extend(frames)
            self.received += len(frames)
            over = len(q) - self.capacity
            if over > 0:
                for _ in range(over):
                    q.popleft()
                self.dropped += over
            self.high_water = max(self.high_water, len(q))
            return max(over, 0)

    def drain(self) -> list:
        with self._lock:
            out = list(self._q)
            self._q.clear()
            return out

    def __len__(self) -> int:
        return len(self._q)


class QueuedSubscriber:
    """Runs a slow subscriber (a measurement pipeline) on a thread of its own, fed by a
    bounded queue, so it never delays delivery to the others.  A batch that finds the
    queue full is dropped and counted (``dropped_batches``, ``dropped_items``).

    ``coalesce``: the batches waiting when the thread comes round are joined into one
    call (lists concatenated, in order), so a subscriber that fell behind catches up with
    fewer, larger vectorised calls instead of dropping (``merged`` counts the joins).

    ``min_period_s`` (with ``coalesce``): at most one call per period, the batches that
    came meanwhile joined — for a subscriber whose fixed cost per call is large next to
    its cost per item (the far pipeline: ~1 ms a call, ~15 µs a set)."""

    def __init__(self, fn: Callable, name: str, max_batches: int = 1024,
                 coalesce: bool = False, min_period_s: float = 0.0):
        self.fn, self.name = fn, name
        self.min_period_s = float(min_period_s) if coalesce else 0.0
        self._closed = threading.Event()
        self._q: collections.deque = collections.deque()
        self._cv = threading.Condition()
        self.max_batches = max_batches
        self.coalesce = coalesce
        self.stats: collections.Counter[str] = collections.Counter()
        self._closing = False
        self._thread = threading.Thread(target=self._loop, name=f"sub-{name}", daemon=True)
        self._thread.start()

    def __call__(self, batch) -> None:
        with self._cv:
            if len(self._q) >= self.max_batches:
                self.stats["dropped_batches"] += 1
                self.stats["dropped_items"] += len(batch)
                return
            self._q.append(batch)
            self._cv.notify()

    def _loop(self) -> None:
        while True:
            with self._cv:
                while not self._q and not self._closing:
                    self._cv.wait()
                if not self._q:
                    return
                if self.coalesce and len(self._q) > 1:
                    parts = list(self._q)
                    self._q.clear()
                    batch = [x for b in parts for x in b]
                    n = len(parts)
                else:
                    batch, n = self._q.popleft(), 1
            t = time.monotonic()
            try:
                self.fn(batch)
                self.stats["batches"] += n
                if n > 1:
                    self.stats["merged"] += n - 1
            except Exception as exc:
                self.stats["errors"] += 1
                self.last_error = exc
            if self.min_period_s:
                rest = self.min_period_s - (time.monotonic() - t)
                if rest > 0:
                    self._closed.wait(rest)

    def close(self, timeout: float) -> bool:
        """Finish the queued batches (at most ``timeout`` s); True when all were done."""
        with self._cv:
            self._closing = True
            self._cv.notify()
        self._closed.set()
        self._thread.join(timeout)
        return not self._thread.is_alive()


class Engine:
    """Run ``devices`` on their own threads; deliver frames, aligned sets and events.

    ``subscribe(fn, "frames")``: ``fn(list[Frame])`` per batch (one device per call);
    ``"aligned"``: ``fn(list[AlignedSet])``; ``"events"``: ``fn(Event)``.
    All run on the dispatch thread.  A subscriber that raises is counted
    (``subscriber_errors``) and reported, and keeps being called.
    """

    def __init__(self, devices: Iterable[Device], *, buffer_frames: int | Mapping[str, int] = 4096,
                 sync: Iterable[str] = (), nearest: Iterable[str] = (), align_window_s: float = 1.0,
                 nearest_tol_s: float = 0.1, read_timeout: float = 0.05,
                 retry_min_s: float = 0.1, retry_max_s: float = 2.0, stop_timeout: float = 1.0,
                 max_events: int = 10000, on_stop: Iterable[Callable[[], Any]] = (),
                 disabled: Iterable[str] = (), dispatch_period_s: float = 0.01):
        self.devices = {d.name: d for d in devices}
        #: the dispatcher delivers at most once per this period (s): batches of ~10 ms
        self.dispatch_period_s = float(dispatch_period_s)
        #: devices the operator wants connected (``control``); the others stay closed
        self.enabled = {n: n not in set(disabled) for n in self.devices}
        self._requests: dict[str, str] = {}
        self._ctl_lock = threading.Lock()
        self._ctl_wake = {n: threading.Event() for n in self.devices}
        self._lost = {n: False for n in self.devices}     # connection lost / cannot connect
        self.last_error: dict[str, str] = {}
        cap = buffer_frames if isinstance(buffer_frames, Mapping) else {}
        self.rings = {n: Ring(int(cap.get(n, 4096) if cap else buffer_frames))
                      for n in self.devices}
        sync = [s for s in sync if s in self.devices]
        self.aligner = Aligner(sync, [n for n in nearest if n in self.devices], align_window_s,
                               nearest_tol_s) if len(sync) >= 1 else None
        if self.aligner is not None:
            for n, on in self.enabled.items():
                if not on:
                    self.aligner.set_absent(n)
        self.read_timeout = read_timeout
        self.retry = (retry_min_s, retry_max_s)
        self.stop_timeout = stop_timeout
        self._subs: dict[str, list[Callable]] = {"frames": [], "aligned": [], "events": []}
        self._queued: list[QueuedSubscriber] = []
        self._events: collections.deque = collections.deque(maxlen=max_events)
        self._events_lock = threading.Lock()
        self._wake = threading.Event()
        self._stopping = threading.Event()
        self._devices_done = threading.Event()
        self._threads: list[threading.Thread] = []
        self._dispatcher: threading.Thread | None = None
        self.counts: dict[str, collections.Counter] = {n: collections.Counter() for n in self.devices}
        self.engine_stats: collections.Counter[str] = collections.Counter()
        self.started_at: float | None = None
        self.stopped_at: float | None = None
        self.shutdown_s: float | None = None
        self._on_stop = list(on_stop)
        for d in self.devices.values():
            d.add_listener(self._queue_event)

    # ------------------------------------------------------------------ API
    def subscribe(self, fn: Callable, kind: str = "frames", own_thread: bool = False,
                  max_batches: int = 1024, coalesce: bool = False,
                  min_period_s: float = 0.0) -> Callable:
        """Add a subscriber; ``own_thread`` runs it on a :class:`QueuedSubscriber` (for
        slow work such as the measurement pipelines).  Returns what was registered."""
        if kind not in self._subs:
            raise ValueError(f"subscription kind must be one of {sorted(self._subs)}")
        if own_thread:
            fn = QueuedSubscriber(fn, getattr(fn, "__name__", type(fn).__name__), max_batches,
                                  coalesce, min_period_s)
            self._queued.append(fn)
        self._subs[kind].append(fn)
        return fn

    def start(self) -> "Engine":
        self.started_at = time.time()
        for d in self.devices.values():
            d.cancelled = self._stopping
            t = threading.Thread(target=self._device_loop, args=(d,), name=f"dev-{d.name}",
                                 daemon=True)
            t.start()
            self._threads.append(t)
        self._dispatcher = threading.Thread(target=self._dispatch_loop, name="dispatch",
                                            daemon=True)
        self._dispatcher.start()
        return self

    def stop(self) -> float:
        """Stop all threads, deliver what is left; returns the seconds it took."""
        t0 = time.monotonic()
        self.stopped_at = time.time()
        self._stopping.set()
        self._wake.set()
        for ev in self._ctl_wake.values():
            ev.set()
        deadline = t0 + self.stop_timeout
        for t in self._threads:
            t.join(max(0.0, deadline - time.monotonic()))
        self.engine_stats["threads_not_stopped"] = sum(t.is_alive() for t in self._threads)
        self._devices_done.set()             # the dispatcher now delivers what is left
        if self._dispatcher is not None:
            self._dispatcher.join(max(0.05, deadline - time.monotonic()))
            if self._dispatcher.is_alive():
                self.engine_stats["threads_not_stopped"] += 1
        self.shutdown_s = time.monotonic() - t0
        t1 = time.monotonic()
        for q in self._queued:                 # pipelines finish their backlog
            if not q.close(max(self.stop_timeout, 10.0)):
                self.engine_stats["subscribers_not_finished"] += 1
        self.engine_stats["subscribers_drain_s"] = round(time.monotonic() - t1, 4)
        for fn in self._on_stop:
            try:
                fn()
            except Exception as exc:  # pragma: no cover - reported, not raised
                self.engine_stats["on_stop_errors"] += 1
                self._queue_event(Event("engine", "error", f"on_stop: {exc}", time.time()))
        return self.shutdown_s

    def run_for(self, seconds: float) -> float:
        """Start, acquire for ``seconds`` (or until stopped), stop; returns the stop time."""
        self.start()
        try:
            self._stopping.wait(seconds)
        except BaseException:           # Ctrl-C: stop cleanly, then let it through
            self.stop()
            raise
        return self.stop()

    def __enter__(self) -> "Engine":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def stats(self) -> dict[str, dict[str, Any]]:
        """Per device: the driver's counters, the ring's and the engine's; plus ``engine``."""
        out: dict[str, dict[str, Any]] = {}
        for n, d in self.devices.items():
            r = self.rings[n]
            c = dict(d.counters())
            c.update(self.counts[n])
            c.update(received=r.received, ring_dropped=r.dropped, in_ring=len(r),
                     ring_high_water=r.high_water, state=d.state.value,
                     link=self.link(n), enabled=self.enabled[n])
            if n in self.last_error:
                c["last_error"] = self.last_error[n]
            if "url" in d.params:
                c["port"] = str(d.params["url"])
            out[n] = c
        eng = dict(self.engine_stats)
        if self.aligner is not None:
            eng.update(self.aligner.stats)
        eng["shutdown_s"] = self.shutdown_s
        if self.started_at is not None:
            eng["elapsed_s"] = round((self.stopped_at or time.time()) - self.started_at, 3)
        for q in self._queued:
            for k, v in q.stats.items():
                eng[f"subscriber.{q.name}.{k}"] = v
        out["engine"] = eng
        return out

    # ------------------------------------------------------------------ operator control
    CONTROLS = ("connect", "disconnect", "restart")

    def control(self, name: str, action: str) -> None:
        """``connect`` / ``disconnect`` / ``restart`` device ``name`` (see the module
        docstring); returns at once, the device's thread carries it out within about
        ``read_timeout``."""
        if name not in self.devices:
            raise ValueError(f"no device {name!r}; devices: {', '.join(self.devices)}")
        if action not in self.CONTROLS:
            raise ValueError(f"device action {action!r}: one of {', '.join(self.CONTROLS)}")
        with self._ctl_lock:
            self.enabled[name] = action != "disconnect"
            self._requests[name] = action
        if self.aligner is not None and hasattr(self.aligner, "set_absent"):
            self.aligner.set_absent(name, action == "disconnect")
        self._ctl_wake[name].set()

    def link(self, name: str) -> str:
        """What the operator sees of device ``name`` (module docstring)."""
        d = self.devices[name]
        if not self.enabled[name]:
            return "disconnected"
        running = self.started_at is not None and not self._stopping.is_set()
        if d.state == State.STREAMING:
            return "connected"
        if d.state == State.FAULT:
            return "faulted"
        if not running:
            return "disconnected"
        return "reconnecting" if self._lost[name] else "connecting"

    def _wait(self, d: Device, seconds: float) -> None:
        """Sleep ``seconds`` unless the engine stops or the operator asks for something."""
        ev = self._ctl_wake[d.name]
        ev.wait(seconds)
        ev.clear()

    def _take_request(self, d: Device) -> bool:
        """Carry out the operator's request for ``d`` (device thread); True when the
        loop should go round again (the device is to stay closed)."""
        with self._ctl_lock:
            req = self._requests.pop(d.name, None)
            enabled = self.enabled[d.name]
        counts = self.counts[d.name]
        if req is not None:
            counts[f"operator_{req}"] += 1
            if req in ("disconnect", "restart") and d.state not in (State.DISCONNECTED,
                                                                     State.CLOSED):
                d.close()                    # on purpose: not a loss
            if req == "restart" or req == "connect":
                self._lost[d.name] = False
            d.emit("info", {"disconnect": "disconnected by the operator",
                            "connect": "connect requested by the operator",
                            "restart": "restart requested by the operator"}[req])
        if not enabled:
            if d.state not in (State.DISCONNECTED, State.CLOSED):
                d.close()
            self._wait(d, 0.5)
            return True
        return False

    # ------------------------------------------------------------------ threads
    def _queue_event(self, ev: Event) -> None:
        with self._events_lock:
            if len(self._events) == self._events.maxlen:
                self.engine_stats["events_dropped"] += 1
            self._events.append(ev)
        self._wake.set()

    def _device_loop(self, d: Device) -> None:
        backoff = self.retry[0]
        ring = self.rings[d.name]
        counts = self.counts[d.name]
        stopping = self._stopping
        name = d.name
        while not stopping.is_set():
            if self._requests or not self.enabled[name]:
                req = self._requests.get(name)
                if self._take_request(d):
                    continue
                if req in ("connect", "restart"):
                    backoff = self.retry[0]       # the operator asked: try at once
            if d.state in (State.DISCONNECTED, State.CLOSED):
                try:
                    d.open()
                    backoff = self.retry[0]
                    counts["connects"] += 1
                    if self._lost[name]:
                        counts["reconnects"] += 1
                        d.emit("info", "connected again")
                    self._lost[name] = False
                    self.last_error.pop(name, None)
                except DeviceError as exc:
                    counts["open_failures"] += 1
                    self._lost[name] = True
                    self.last_error[name] = f"cannot connect: {exc}"
                    d.emit("error", f"cannot connect: {exc}; retry in {backoff:.1f} s")
                    self._wait(d, backoff)
                    backoff = min(backoff * 2, self.retry[1])
                    continue
                except Exception as exc:  # a driver bug: report and retry, never die silently
                    counts["driver_errors"] += 1
                    self._lost[name] = True
                    self.last_error[name] = f"open failed: {exc!r}"
                    d.emit("error", f"open failed: {exc!r}")
                    self._wait(d, backoff)
                    continue
            try:
                frames = d.read(self.read_timeout)
            except DeviceError as exc:
                counts["connection_lost"] += 1
                self._lost[name] = True
                self.last_error[name] = f"connection lost: {exc}"
                d.emit("error", f"connection lost: {exc}")
                self._wait(d, self.retry[0])      # a flapping port must not spin the CPU
                continue
            except Exception as exc:
                counts["driver_errors"] += 1
                self._lost[name] = True
                self.last_error[name] = f"read failed: {exc!r}"
                d.emit("error", f"read failed: {exc!r}")
                d._safe_close()
                d._set_state(State.DISCONNECTED, "driver error")
                self._wait(d, backoff)
                continue
            if frames:
                dropped = ring.put_many(frames)
                if dropped:
                    d.emit("drop", f"ring full: {dropped} oldest frame(s) dropped",
                           ring_dropped=dropped)
                self._wake.set()
        d.close()

    def _dispatch_loop(self) -> None:
        period = self.dispatch_period_s
        while not self._stopping.is_set():
            self._wake.wait(0.02)
            self._wake.clear()
            t = time.monotonic()
            self._dispatch_once()
            # at most one pass per period: woken by every device read (hundreds per
            # second), the dispatcher and the pipelines behind it would work on a handful
            # of frames per call, paying their fixed costs every time
            rest = period - (time.monotonic() - t)
            if rest > 0:
                self._stopping.wait(rest)
        self._devices_done.wait(self.stop_timeout)
        self._dispatch_once(final=True)

    def _call(self, fn: Callable, arg: Any) -> None:
        try:
            fn(arg)
        except Exception as exc:
            self.engine_stats["subscriber_errors"] += 1
            with self._events_lock:
                self._events.append(Event("engine", "error",
                                          f"subscriber {getattr(fn, '__name__', fn)!r}: {exc!r}",
                                          time.time()))

    def _dispatch_once(self, final: bool = False) -> None:
        with self._events_lock:
            events = list(self._events)
            self._events.clear()
        for ev in events:
            for fn in self._subs["events"]:
                self._call(fn, ev)
        batches = []
        for n, ring in self.rings.items():
            frames = ring.drain()
            if frames:
                self.counts[n]["delivered"] += len(frames)
                batches.append(frames)
        for frames in batches:
            for fn in self._subs["frames"]:
                self._call(fn, frames)
        if self.aligner is not None:
            sets = []
            for frames in batches:
                sets += self.aligner.feed(frames)
            sets += self.aligner.expire()       # after every device's batch of this pass
            if final:
                sets += self.aligner.flush()
            if sets:
                sets.sort(key=lambda s: s.counter)
                for fn in self._subs["aligned"]:
                    self._call(fn, sets)
