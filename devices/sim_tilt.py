"""Simulated dual-axis inclinometer on a pseudo-terminal (``os.openpty``).

The driver opens the slave side like any serial port (its path is ``path``: a
symbolic link in ``link_dir`` when given, as ``/dev/serial/by-id`` links are, so
that the port can vanish and come back under the same name).  The fake answers
0x68 read-XY and set-zero requests or ASCII queries, or, in ASCII
free-running mode (``stream_hz > 0``), sends lines by itself.  Angles are the
scene's pitch and roll plus noise (``noise_deg``) minus the zero, quantised by
the protocol.

Faults (:meth:`inject`): ``silent`` (no answer for n seconds), ``garbage`` (n
random bytes before the next answer), ``checksum`` (next binary reply with a
wrong checksum and no 0x68 after its head byte), ``unplug`` (port gone for n seconds: the pty is closed, the link
removed; then a new pty behind the same link).
"""

from __future__ import annotations

import os
import time

import numpy as np

from devices import tilt_protocol as T
from devices.pty_twin import PtyTwin
from devices.scene import SimpleScene

DEG = np.pi / 180.0


class FakeInclinometer(PtyTwin):
    thread_name = "fake-tilt"

    def __init__(self, protocol: str = "bin68", address: int = 0, scene=None, *,
                 bcd_bytes: int = 3, temperature: bool = True, noise_deg: float = 0.002,
                 stream_hz: float = 0.0, link_dir: str | os.PathLike | None = None,
                 seed: int = 0):
        if protocol not in ("bin68", "ascii"):
            raise ValueError("protocol: 'bin68' or 'ascii'")
        super().__init__(link_dir, f"ttyTILT{address}")
        self.protocol = protocol
        self.address = address
        self.scene = scene if scene is not None else SimpleScene()
        self.bcd_bytes = bcd_bytes
        self.temperature = temperature
        self.noise = noise_deg
        self.stream_hz = stream_hz
        self.rng = np.random.default_rng(seed + 77)
        self.zero_deg = np.zeros(2)

    def angles_deg(self, t: float) -> np.ndarray:
        """What the sensor reads at time ``t`` (s since the epoch), in degrees."""
        a = self.scene.tilt(np.asarray(t)) / DEG
        return a + self.rng.normal(0.0, self.noise, 2) - self.zero_deg

    # ------------------------------------------------------------------ serving
    def _serve(self) -> None:
        self._binp = T.BinParser()
        self._buf = bytearray()
        next_line = time.monotonic()
        while not self._stop.is_set():
            if not self._port_ready():
                continue
            wait = 0.02
            if self.stream_hz > 0:
                wait = max(0.0, min(wait, next_line - time.monotonic()))
            data = self._receive(wait)
            replies: list[bytes] = []
            if data:
                if self.protocol == "bin68":
                    for addr, cmd, payload in self._binp.feed(data):
                        if addr != self.address:
                            continue
                        replies.append(self._answer_bin(cmd, payload, time.time()))
                else:
                    self._buf += data
                    while b"\n" in self._buf:
                        line, _, rest = bytes(self._buf).partition(b"\n")
                        self._buf = bytearray(rest)
                        if line.strip() == T.ASCII_QUERY.strip():
                            a = self.angles_deg(time.time())
                            replies.append(T.format_ascii(a[0], a[1]))
                        else:
                            self.stats["bad_requests"] += 1
            if self.stream_hz > 0 and time.monotonic() >= next_line:
                next_line += 1.0 / self.stream_hz
                a = self.angles_deg(time.time())
                replies.append(T.format_ascii(a[0], a[1]))
            for rep in replies:
                if not rep or self._silent():
                    continue
                spoiled = None
                if self.bad_checksum and self.protocol == "bin68" and rep[3] == 0x84:
                    spoiled = rep[:-1] + bytes([(rep[-1] + 1) & 0xFF])
                    # only if no byte after its head is a head byte: the parser then counts
                    # exactly those bytes as garbage (a payload byte 0x68 would be taken for
                    # a frame start), so the fault's effect is known; else the next reply
                    if T.HEAD in spoiled[1:]:
                        spoiled = None
                if spoiled is not None:
                    self.bad_checksum -= 1
                    rep = spoiled
                    self.stats["bad_checksum_sent"] += 1
                else:
                    self.stats["answered"] += 1
                if self.garbage:
                    g = self.rng.integers(0, 256, self.garbage, dtype=np.uint8)
                    g[(g == T.HEAD) | (g == 0x0A)] = 0x00   # spoils exactly one message
                    rep = g.tobytes() + rep
                    self.stats["garbage_bytes"] += self.garbage
                    self.garbage = 0
                self._send(rep)

    def _on_plug(self) -> None:
        self._binp = T.BinParser()
        self._buf = bytearray()

    def _answer_bin(self, cmd: int, payload: bytes, now: float) -> bytes:
        if cmd == T.CMD_READ_XY:
            a = self.angles_deg(now)
            data = T.encode_bcd(a[0], self.bcd_bytes) + T.encode_bcd(a[1], self.bcd_bytes)
            if self.temperature:
                data += T.encode_bcd(23.5, self.bcd_bytes)
            return T.encode(self.address, T.REPLY | T.CMD_READ_XY, data)
        if cmd == T.CMD_SET_ZERO:
            if payload[:1] == bytes([T.ZERO_RELATIVE]):
                self.zero_deg = self.zero_deg + self.angles_deg(now)
                ok = True
            elif payload[:1] == bytes([T.ZERO_ABSOLUTE]):
                self.zero_deg = np.zeros(2)
                ok = True
            else:
                ok = False
            self.stats["zeroed"] += ok
            return T.encode(self.address, T.REPLY | T.CMD_SET_ZERO, b"\x00" if ok else b"\xff")
        self.stats["bad_requests"] += 1
        return b""
