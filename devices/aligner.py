"""Alignment of frames from several devices into sets of one instant.

Devices on one trigger (the line boards, the two wall cameras) share frame counters:
frames with equal counters form one :class:`AlignedSet`, emitted when all are there or,
incomplete, once every sync device has delivered a later counter or the set is
``window_s`` older (device time) than the newest frame.  Devices in ``nearest`` (tilt
sensor, area camera, turntable) are attached by device time: the latest frame no further
than ``nearest_tol_s`` from the set's time.  The engine's dispatch thread runs one
:class:`Aligner` (:mod:`devices.engine`).
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field
from typing import Iterable, Mapping

from devices.base import Frame


@dataclass(frozen=True, slots=True)
class AlignedSet:
    """Frames of one instant: ``frames`` (sync devices, by name), ``nearest`` (by name,
    with ``dt`` their device-time offsets in s), ``complete`` when every sync device
    is present."""

    counter: int
    t: float
    frames: Mapping[str, Frame]
    nearest: Mapping[str, Frame] = field(default_factory=dict)
    dt: Mapping[str, float] = field(default_factory=dict)
    complete: bool = True


class Aligner:
    """Groups frames of synchronous devices by counter and attaches the nearest others."""

    def __init__(self, sync: Iterable[str], nearest: Iterable[str] = (), window_s: float = 1.0,
                 nearest_tol_s: float = 0.1, history: int = 64):
        self.sync = tuple(sync)
        self.nearest = tuple(nearest)
        self.window_s = window_s
        self.tol = nearest_tol_s
        self._pending: dict[int, dict[str, Frame]] = {}
        self._recent = {n: collections.deque(maxlen=history) for n in self.nearest}
        self._newest = None
        self._latest: dict[str, int] = {}
        self._emitted: dict[str, int] = {}           # newest counter emitted, per device
        self._ordered = True                         # pending slots made in counter order
        self._max_key = -1
        #: sync devices the operator disconnected: sets do not wait for them
        self.absent: set[str] = set()
        self.stats: collections.Counter[str] = collections.Counter()

    def set_absent(self, name: str, absent: bool = True) -> None:
        """A sync device disconnected on purpose (``absent``) or back: while absent,
        a set is emitted (incomplete) as soon as every other sync device is in it."""
        if name in self.sync:
            (self.absent.add if absent else self.absent.discard)(name)

    def feed(self, frames: Iterable[Frame]) -> list[AlignedSet]:
        out: list[AlignedSet] = []
        n_sync = len(self.sync)
        if self.absent:
            n_sync = max(1, n_sync - len(self.absent))
        for f in frames:
            if f.device in self._recent:
                self._recent[f.device].append(f)
                continue
            if f.device not in self.sync:
                continue
            slot = self._pending.get(f.counter)
            if slot is None:
                if f.counter <= self._emitted.get(f.device, -1):
                    self.stats["late_frames"] += 1       # its set was already emitted
                    continue
                slot = self._pending[f.counter] = {}
                if f.counter < self._max_key:       # a slot older than one pending
                    self._ordered = False
                else:
                    self._max_key = f.counter
            slot[f.device] = f
            self._latest[f.device] = f.counter
            if self._newest is None or f.t_device > self._newest:
                self._newest = f.t_device
            if len(slot) >= n_sync:
                del self._pending[f.counter]
                out.append(self._make(f.counter, slot, True))
        return out

    def expire(self) -> list[AlignedSet]:
        """Emit, incomplete, the sets that can no longer complete: every sync device has
        moved past them (a device's frames come in counter order), or they are
        ``window_s`` older (device time) than the newest frame (a device went silent)."""
        if not self._pending:
            self._ordered, self._max_key = True, -1
            return []
        if self._newest is None:
            return []
        limit = self._newest - self.window_s
        passed = min((self._latest.get(n, -1) for n in self.sync if n not in self.absent),
                     default=-1)
        if self._ordered:
            # slots were created in counter order: the ones to expire are a prefix (the
            # usual case, no scan of every pending slot per dispatch)
            old = []
            for k, slot in self._pending.items():
                if k < passed or next(iter(slot.values())).t_device <= limit:
                    old.append(k)
                else:
                    break
        else:
            old, last, ordered = [], -1, True
            for k, slot in self._pending.items():
                if k < passed or next(iter(slot.values())).t_device <= limit:
                    old.append(k)
                if k < last:
                    ordered = False
                last = max(last, k)
            old.sort()
            if ordered:                     # in order again: the prefix scan from now on
                self._ordered, self._max_key = True, last
        return [self._make(c, self._pending.pop(c), False) for c in old]

    def flush(self) -> list[AlignedSet]:
        return [self._make(c, self._pending.pop(c), True) for c in sorted(self._pending)]

    def _make(self, counter: int, slot: dict, complete: bool) -> AlignedSet:
        complete = complete and len(slot) == len(self.sync)
        for name in self.sync:                       # a later frame of this counter is late
            if counter > self._emitted.get(name, -1):
                self._emitted[name] = counter
        self.stats["complete_sets" if complete else "incomplete_sets"] += 1
        t = sum(f.t_device for f in slot.values()) / len(slot)
        near, dts = {}, {}
        tol = self.tol
        for name, dq in self._recent.items():
            n = len(dq)
            # a device's frames come in time order: bisect for the first frame at or
            # after t; the nearest is it or the one before (a tie goes to the later).
            # O(log history) per set: the sets can lag the nearest devices' newest
            # frames by a whole history when the dispatcher is behind.
            if not n or dq[0].t_device - t > tol or t - dq[-1].t_device > tol:
                continue
            lo, hi = 0, n
            while lo < hi:
                mid = (lo + hi) // 2
                if dq[mid].t_device < t:
                    lo = mid + 1
                else:
                    hi = mid
            best = None
            if lo < n:
                best = (dq[lo], dq[lo].t_device - t)
            if lo > 0:
                g = dq[lo - 1]
                d = g.t_device - t
                if best is None or -d < best[1]:
                    best = (g, d)
            if best is not None and abs(best[1]) <= tol:
                near[name], dts[name] = best
        return AlignedSet(counter, t, dict(slot), near, dts, complete)
