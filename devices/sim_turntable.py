"""Simulated three-axis turntable controller on a pseudo-terminal (``os.openpty``).

Speaks :mod:`devices.turntable_protocol`: answers ``$POLL`` with one ``$ANG``
reply, ``$STRM,<rate>`` with ``$ACK`` and then a reply every ``1/rate`` s on its
own clock (sample ``k`` latched at ``epoch + k/rate``); anything else gets
``$ERR``.  The angles are the sweep's table angles (``sweep.table(t)``, rad; by
default :class:`devices.scene_beams.Sweep`, the attitude sweep the wall-camera
twins render) plus read-out noise (``noise_arcsec``), rounded to 1e-5° by the
protocol.  The controller clock is the host clock (``clock_offset_s = 0``: a
controller synchronised by PTP, as the simulated line boards are) or runs
``clock_offset_s`` behind it.

The driver opens the slave side like any serial port; with ``link_dir`` its path
is a symbolic link there (as ``/dev/serial/by-id`` links are), so the port can
vanish and come back under the same name.  Faults (:meth:`inject`): ``silent``
(no reply for n s), ``garbage`` (n random bytes before the next reply),
``checksum`` (the next n angle replies with a wrong check), ``unplug`` (port gone
for n s: pty closed, link removed; then a new pty behind the same link).
``stats`` counts what was sent and spoiled, so tests compare the driver's counts
with the truth exactly.
"""

from __future__ import annotations

import os
import time

import numpy as np

from devices import turntable_protocol as P
from devices.pty_twin import PtyTwin

DEG = np.pi / 180.0


class FakeTurntable(PtyTwin):
    thread_name = "fake-turntable"

    def __init__(self, sweep=None, *, noise_arcsec: float = 0.0, clock_offset_s: float = 0.0,
                 link_dir: str | os.PathLike | None = None, epoch: float | None = None,
                 seed: int = 0, name: str = "ttyTURN0"):
        if sweep is None:
            from devices.scene_beams import Sweep
            sweep = Sweep()
        super().__init__(link_dir, name)
        self.sweep = sweep
        self.noise = noise_arcsec
        self.clock_offset_s = clock_offset_s
        self.epoch = time.time() if epoch is None else epoch
        self.rng = np.random.default_rng(seed + 91)
        self.counter = 0
        self.rate = 0

    def angles_deg(self, t: float) -> np.ndarray:
        """The controller's read-out at host time ``t`` (deg): sweep + read-out noise."""
        a = np.asarray(self.sweep.table(np.asarray(t)), float) / DEG
        if self.noise > 0:
            a = a + self.rng.normal(0.0, self.noise / 3600.0, 3)
        return a

    # ------------------------------------------------------------------ serving
    def _reply(self, t: float) -> bytes:
        a = self.angles_deg(t)
        rep = P.angle_reply(self.counter, t - self.clock_offset_s, *a)
        self.counter += 1
        self.stats["angle_replies"] += 1
        return rep

    def _answer(self, m: P.Message, now: float) -> bytes:
        if m.kind == "POLL" and not m.fields:
            return self._reply(now)
        if m.kind == "STRM" and len(m.fields) == 1:
            try:
                rate = int(m.fields[0])
            except ValueError:
                rate = -1
            if not 0 <= rate <= P.MAX_RATE_HZ:
                self.stats["bad_requests"] += 1
                return P.error_reply(P.ERR_ARGUMENT, "rate 0-1000 Hz")
            self.rate = rate
            self._k_next = int(np.floor((now - self.epoch) * rate)) + 1 if rate else 0
            return P.ack_reply("STRM", rate)
        self.stats["bad_requests"] += 1
        return P.error_reply(P.ERR_UNKNOWN, "unknown command")

    def _serve(self) -> None:
        self._parser = P.Parser()
        self._k_next = 0
        while not self._stop.is_set():
            if not self._port_ready():
                continue
            wait = 0.02
            if self.rate:
                wait = max(0.0, min(wait, self.epoch + self._k_next / self.rate - time.time()))
            data = self._receive(wait)
            replies: list[bytes] = []
            if data:
                parser = self._parser
                for m in parser.feed(data):
                    replies.append(self._answer(m, time.time()))
                if parser.stats["checksum_error"]:
                    self.stats["bad_requests"] += parser.stats["checksum_error"]
                    parser.stats["checksum_error"] = 0
                    replies.append(P.error_reply(P.ERR_CHECKSUM, "bad checksum"))
            if self.rate:
                now = time.time()
                k_now = int(np.floor((now - self.epoch) * self.rate))
                # every latched sample is sent, late ones too (a controller's output FIFO
                # holds one second): a loaded host delays the replies, never thins them
                first = max(self._k_next, k_now - self.rate + 1)
                for k in range(first, k_now + 1):
                    replies.append(self._reply(self.epoch + k / self.rate))
                self._k_next = max(self._k_next, k_now + 1)
            for rep in replies:
                if self._silent():
                    if rep.startswith(b"$ANG"):
                        self.stats["ignored_angle_replies"] += 1
                    continue
                if self.bad_checksum and rep.startswith(b"$ANG"):
                    self.bad_checksum -= 1
                    c = int(rep[-4:-2], 16) ^ 0x01
                    rep = rep[:-4] + f"{c:02X}".encode() + b"\r\n"
                    self.stats["bad_checksum_sent"] += 1
                else:
                    self.stats["sent"] += 1
                if self.garbage:
                    g = self.rng.integers(0x20, 0x7F, self.garbage, dtype=np.uint8)
                    g[g == ord("$")] = ord("#")       # line noise: a line of its own, so
                    rep = g.tobytes() + b"\r\n" + rep  # the reply after it stays intact
                    self.stats["garbage_bytes"] += self.garbage + 2
                    self.garbage = 0
                self._send(rep)

    def _on_plug(self) -> None:
        self._parser = P.Parser()

    def _on_unplug(self) -> None:
        self.rate = 0                 # a power cycle: streaming stops
