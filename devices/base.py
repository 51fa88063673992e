"""The one device interface every driver and simulated twin implements.

A :class:`Device` is opened, read and closed by exactly one thread (the
acquisition engine's thread for that device).  ``read(timeout)`` returns the
:class:`Frame` objects that arrived, possibly none; a lost connection raises
:class:`DeviceError`, which the engine turns into an event and a retry.  Every
other problem (a corrupt frame, a timeout, a sensor that stops answering) is
*counted* in ``stats`` and reported as an :class:`Event` to the listeners, never
thrown into the caller.  ``configure()`` may be called from any thread.

Timestamps: ``t_host`` is ``time.time()`` (s, wall clock) when the host had the
frame decoded; ``t_device`` is the device's own clock in seconds (the line boards'
microsecond counter, the camera backend's timestamp, or ``t_host`` when the
device has none).
"""

from __future__ import annotations

import enum
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Callable, Mapping, NamedTuple

import numpy as np

from devices.params import Param, Params


class State(str, enum.Enum):
    DISCONNECTED = "disconnected"
    CONNECTING = "connecting"
    STREAMING = "streaming"
    FAULT = "fault"          # connected, but the device does not deliver (e.g. stopped answering)
    CLOSED = "closed"


class DeviceError(Exception):
    """The transport failed (port vanished, connection refused or reset)."""


class Frame(NamedTuple):
    """One timestamped sample of one device (immutable; a named tuple, as the boards
    deliver tens of thousands per second).

    ``kind``: ``"line"`` (``data`` uint16 array of pixels), ``"peaks"`` (``data``
    float64 array (n, 3): position px, amplitude counts, width px), ``"tilt"``
    (``data`` float64 [x, y] in radians), ``"image"`` (``data`` uint8 (H, W)).
    ``counter`` is the device's frame counter (monotonic, gaps = lost frames).
    """

    device: str
    counter: int
    t_host: float
    t_device: float
    kind: str
    data: Any
    meta: Mapping[str, Any] = MappingProxyType({})


@dataclass(frozen=True, slots=True)
class Event:
    """Something a listener should know: ``kind`` is ``state``, ``error``,
    ``warning``, ``drop`` or ``info``."""

    device: str
    kind: str
    message: str
    t: float
    data: Mapping[str, Any] = field(default_factory=dict)


class Device:
    """Base class: parameters, state, counters and event listeners.

    Subclasses set ``PARAMS`` and ``KIND`` and implement ``_open``, ``_close``,
    ``_read(timeout)`` and optionally ``_apply(changes)`` (push changed parameters
    to an open device).
    """

    PARAMS: tuple[Param, ...] = ()
    KIND = "device"

    def __init__(self, name: str, **params: Any):
        self.name = name
        self.params = Params(self.PARAMS, params, where=name)
        self.state = State.DISCONNECTED
        self.stats: Counter[str] = Counter()
        self._listeners: list[Callable[[Event], None]] = []
        self._lock = threading.RLock()
        #: set by the engine when it stops: long waits inside a driver give up
        self.cancelled = threading.Event()

    # ---------------------------------------------------------------- events
    def add_listener(self, callback: Callable[[Event], None]) -> None:
        self._listeners.append(callback)

    def emit(self, kind: str, message: str, **data: Any) -> None:
        ev = Event(self.name, kind, message, time.time(), data)
        for cb in list(self._listeners):
            try:
                cb(ev)
            except Exception:  # a broken listener must not stop the device
                self.stats["listener_errors"] += 1

    def _set_state(self, state: State, why: str = "") -> None:
        if state != self.state:
            old, self.state = self.state, state
            self.emit("state", f"{old.value} -> {state.value}" + (f": {why}" if why else ""),
                      old=old.value, new=state.value)

    # ---------------------------------------------------------------- lifecycle
    def open(self) -> None:
        """Connect and start streaming; raises :class:`DeviceError` when it cannot."""
        self._set_state(State.CONNECTING)
        try:
            self._open()
        except DeviceError as exc:
            self._safe_close()
            self._set_state(State.DISCONNECTED, str(exc))
            raise
        except OSError as exc:
            self._safe_close()
            self._set_state(State.DISCONNECTED, str(exc))
            raise DeviceError(str(exc)) from exc
        self.stats["opens"] += 1
        self._set_state(State.STREAMING)

    def read(self, timeout: float) -> list[Frame]:
        """Frames that arrived within ``timeout`` s (maybe none)."""
        try:
            return self._read(timeout)
        except DeviceError as exc:
            self.stats["disconnects"] += 1
            self._safe_close()
            self._set_state(State.DISCONNECTED, str(exc))
            raise
        except OSError as exc:
            self.stats["disconnects"] += 1
            self._safe_close()
            self._set_state(State.DISCONNECTED, str(exc))
            raise DeviceError(str(exc)) from exc

    def close(self) -> None:
        self._safe_close()
        self._set_state(State.CLOSED)

    def _safe_close(self) -> None:
        try:
            self._close()
        except Exception:  # closing a dead port may fail; it is closed all the same
            pass

    def configure(self, **changes: Any) -> dict[str, Any]:
        """Validate and apply parameter changes (to the open device too)."""
        with self._lock:
            checked = self.params.update(changes)
            if self.state == State.STREAMING:
                self._apply(checked)
        return checked

    def counters(self) -> dict[str, int]:
        return dict(self.stats)

    # ---------------------------------------------------------------- to implement
    def _open(self) -> None:
        raise NotImplementedError

    def _close(self) -> None:
        raise NotImplementedError

    def _read(self, timeout: float) -> list[Frame]:
        raise NotImplementedError

    def _apply(self, changes: Mapping[str, Any]) -> None:
        pass


def counter_gap(last: int | None, counter: int, modulo: int = 1 << 32) -> int:
    """Frames missing between ``last`` and ``counter`` (0 when consecutive or first).

    Counters wrap at ``modulo``; a jump backwards of more than half the range is a
    restart of the device and is not counted as lost frames (returns -1).
    """
    if last is None:
        return 0
    d = (counter - last) % modulo
    if d == 0 or d > modulo // 2:
        return -1
    return d - 1


def strongest_peaks(datas) -> tuple[np.ndarray, np.ndarray]:
    """The strongest peak (highest amplitude; the first of equals) of each peak-mode
    frame's ``data`` (n_i, 3): ``best`` (n, 3) (NaN for a frame without peaks) and the
    peak counts (n,).  One vectorised pass per batch — boards in peak mode send 10 000
    frames/s each, so no numpy call per frame on this path."""
    n = len(datas)
    lens = np.fromiter((len(d) for d in datas), np.int64, n)
    best = np.full((n, 3), np.nan)
    nz = lens > 0
    if not nz.any():
        return best, lens
    rows = np.concatenate([d for d in datas if len(d)]).reshape(-1, 3)
    if np.all(lens[nz] == 1):
        best[nz] = rows
        return best, lens
    frame = np.repeat(np.flatnonzero(nz), lens[nz])
    order = np.lexsort((-rows[:, 1], frame))             # per frame, strongest first
    f = frame[order]
    first = np.ones(len(f), bool)
    first[1:] = f[1:] != f[:-1]
    best[f[first]] = rows[order[first]]
    return best, lens
