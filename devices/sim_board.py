"""Simulated line-CCD board: speaks the board protocol on a loopback TCP socket.

:class:`FakeLineBoard` listens on ``127.0.0.1`` (port chosen by the OS unless
given), accepts one host connection at a time, answers commands with acks and,
after ``start``, streams frames paced by its line-rate clock: frame ``k`` is
exposed at ``epoch + k / line_rate``, so boards sharing an epoch and a rate share
counters, as boards on one trigger line do.  Like a real board it has a FIFO:
when the host (or the simulator's own process) falls more than ``fifo_frames``
(default: one second of frames, at least 1024) behind, the oldest frames are
lost and the counter shows the gap.

Faults on request (:meth:`inject`): ``crc`` (a payload byte flipped after the
CRC), ``header`` (a header byte flipped), ``truncate`` (only the first half of a
frame sent), ``gap`` (n frames lost on the board), ``garbage`` (n random bytes
between frames), ``stall`` (nothing sent for n seconds, the clock runs on),
``disconnect`` (connection closed, port gone for n seconds, then back on the
same port).  ``stats`` counts what was sent and what was spoiled, so a test can
check the driver's counts exactly.
"""

from __future__ import annotations

import select
import socket
import time

import numpy as np

from devices import protocol_linecam as P
from devices.scene import LineRenderer, SimpleScene
from devices.twin import Twin


class FakeLineBoard(Twin):
    FAULTS = ("crc", "header", "truncate", "gap", "garbage", "stall", "disconnect")

    def __init__(self, camera_id: int = 0, camera: str = "1L", scene=None, *,
                 line_rate_hz: float = 2000.0, exposure_us: float = 100.0, mode: str = "raw",
                 threshold: int = 200, epoch: float | None = None, seed: int = 0,
                 host: str = "127.0.0.1", port: int = 0, tick_s: float = 0.002,
                 fifo_frames: int | None = None, pixels: int = 2048, peak_amplitude: float = 3000.0,
                 block_s: float = 0.05):
        super().__init__()
        self.camera_id = camera_id
        self.camera = camera
        self.thread_name = f"fake-board-{camera}"
        self.epoch = time.time() if epoch is None else float(epoch)
        self.scene = scene if scene is not None else SimpleScene(t0=self.epoch)
        self.line_rate = float(line_rate_hz)
        self.exposure_us = int(exposure_us)
        self.mode = P.MODES[mode]
        self.threshold = int(threshold)
        self.host, self.port = host, port
        self.tick = tick_s
        # a board's FIFO holds ~1 s of frames (at least 1024) unless told otherwise
        self.fifo = fifo_frames if fifo_frames is not None else max(1024, int(line_rate_hz))
        self.pixels = pixels
        self.amplitude = peak_amplitude
        self.renderer = LineRenderer(pixels, seed=seed + 17 * camera_id)
        self.rng = np.random.default_rng(seed + 1000 + camera_id)
        self.commands: list[tuple[int, int]] = []   # (opcode, argument) as received
        self._listener: socket.socket | None = None
        self._conn: socket.socket | None = None
        self._down_until = 0.0
        self._stalled_until = 0.0
        self._streaming = False
        self._next_k = 0
        #: frames rendered and encoded ahead (see :meth:`_prepared`), this long at a time
        self.block_s = block_s
        self._block = None

    # ------------------------------------------------------------------ control
    @property
    def url(self) -> str:
        return f"socket://{self.host}:{self.port}"

    def _open_transport(self) -> None:
        self._listen()

    def _close_transport(self) -> None:
        self._drop_connection()
        if self._listener is not None:
            self._listener.close()
            self._listener = None

    def connected(self) -> bool:
        return self._conn is not None

    def wait_sent(self, n: int, timeout: float = 10.0) -> bool:
        """Wait until at least ``n`` frames were sent intact."""
        end = time.monotonic() + timeout
        while self.stats["sent"] < n:
            if time.monotonic() > end:
                return False
            time.sleep(0.002)
        return True

    # ------------------------------------------------------------------ internals
    def _listen(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((self.host, self.port))
        s.listen(1)
        self.port = s.getsockname()[1]
        self._listener = s

    def _drop_connection(self) -> None:
        if self._conn is not None:
            try:
                self._conn.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            self._conn.close()
            self._conn = None
        self._streaming = False

    def _serve(self) -> None:
        parser = P.FrameParser()
        while not self._stop.is_set():
            now = time.time()
            if self._listener is None:                       # unplugged
                if now >= self._down_until:
                    self._listen()
                else:
                    time.sleep(0.01)
                continue
            if self._conn is None:
                r, _, _ = select.select([self._listener], [], [], 0.05)
                if r:
                    self._conn, _ = self._listener.accept()
                    self._conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    parser = P.FrameParser()
                    self.stats["connections"] += 1
                continue
            wait = self.tick if self._streaming else 0.05
            try:
                r, _, _ = select.select([self._conn], [], [], wait)
                if r:
                    data = self._conn.recv(65536)
                    if not data:
                        self._drop_connection()
                        continue
                    for msg in parser.feed(data):
                        self._handle(msg)
                if self._streaming:
                    self._emit_due()
            except OSError:
                self.stats["send_errors"] += 1
                self._drop_connection()

    def _ack(self, msg: P.Message, status: int, value: int) -> None:
        self._conn.sendall(P.encode_ack(self.camera_id, msg.counter, msg.mode, status, value))

    def _handle(self, msg: P.Message) -> None:
        if msg.ftype != P.T_COMMAND:
            self.stats["unexpected_frames"] += 1
            return
        op, _, arg = msg.payload
        self.commands.append((op, arg))
        if msg.camera != self.camera_id:
            self._ack(msg, P.ST_BAD_ARG, 0)
            return
        status, value = P.ST_OK, arg
        if op == P.OP_SET_EXPOSURE:
            if 1 <= arg <= 100000:
                self.exposure_us = arg
            else:
                status = P.ST_BAD_ARG
            value = self.exposure_us
        elif op == P.OP_SET_LINE_RATE:
            if 1000 <= arg <= 100_000_000:                  # 1 Hz .. 100 kHz in mHz
                if self.line_rate != arg / 1000.0:
                    # re-base the clock so counters stay continuous at the new rate
                    now = time.time()
                    k = (now - self.epoch) * self.line_rate
                    self.line_rate = arg / 1000.0
                    self.epoch = now - k / self.line_rate
            else:
                status = P.ST_BAD_ARG
            value = int(round(self.line_rate * 1000))
        elif op == P.OP_SET_MODE:
            if arg in (P.MODE_RAW, P.MODE_PEAKS):
                self.mode = arg
            else:
                status = P.ST_BAD_ARG
            value = self.mode
        elif op == P.OP_SET_THRESHOLD:
            self.threshold = min(arg, 65535)
            value = self.threshold
        elif op == P.OP_START:
            if not self._streaming:
                k = int(np.floor((time.time() - self.epoch) * self.line_rate)) + 1
                if self.stats["sent"] or self.stats["spoiled"]:
                    self.stats["skipped"] += max(0, k - self._next_k)
                self._next_k = k
            self._streaming = True
            value = self._next_k & 0xFFFFFFFF                 # the first frame to come
        elif op == P.OP_STOP:
            self._streaming = False
        elif op == P.OP_IDENTIFY:
            value = self.pixels
        else:
            status, value = P.ST_UNKNOWN, 0
        self._ack(msg, status, value)

    def _emit_due(self) -> None:
        now = time.time()
        if now < self._stalled_until:
            return
        k_due = int(np.floor((now - self.epoch) * self.line_rate))
        if k_due < self._next_k:
            return
        if k_due - self._next_k >= self.fifo:              # FIFO overflow: oldest frames lost
            lost = k_due - self._next_k + 1 - self.fifo
            self.stats["skipped"] += lost
            self.stats["fifo_overflow"] += lost
            self._next_k += lost
        n_due = k_due - self._next_k + 1
        # map queued faults onto the frames of this batch; what does not fit waits
        faults = self._take_faults()
        spoil: dict[int, str] = {}
        garbage: dict[int, int] = {}
        skip: set[int] = set()
        pos = 0
        for idx, (kind, n) in enumerate(faults):
            if kind in ("stall", "disconnect"):
                if pos:                                      # after the frames before it
                    self._requeue(faults[idx:])
                    break
                if kind == "stall":
                    self.stats["stalls"] += 1
                    self._stalled_until = now + n
                    self._requeue(faults[idx + 1:])
                    return
                self._requeue(faults[idx + 1:])
                self._unplug(n)
                return
            need = int(n) if kind == "gap" else (0 if kind == "garbage" else 1)
            if pos + need > n_due or (kind == "garbage" and pos >= n_due):
                self._requeue(faults[idx:])
                break
            if kind == "gap":
                skip.update(range(pos, pos + need))
            elif kind == "garbage":
                garbage[pos] = garbage.get(pos, 0) + int(n)
            else:
                spoil[pos] = kind
            pos += need
        data, off = self._prepared(self._next_k, k_due)
        if not spoil and not skip and not garbage:           # the usual case: one call
            chunk = data[off[0]:off[-1]]
            self._next_k = k_due + 1
            self._conn.sendall(chunk)
            self.stats["sent"] += n_due
            self.stats["bytes"] += len(chunk)
            return
        out = bytearray()
        sent = 0
        for i in range(n_due):
            if i in garbage:
                out += self._garbage(garbage[i])
            if i in skip:
                self.stats["skipped"] += 1
                continue
            fr = data[off[i]:off[i + 1]]
            kind = spoil.get(i)
            if kind is None:
                out += fr
                sent += 1
                continue
            self.stats["spoiled"] += 1
            self.stats[kind] += 1
            b = bytearray(fr)
            if kind == "crc":
                b[P.HEADER_SIZE + 3] ^= 0xFF
            elif kind == "header":
                b[9] ^= 0xFF
            else:
                b = b[: len(b) // 2]
            out += b
        self._next_k = k_due + 1
        self._conn.sendall(out)
        self.stats["sent"] += sent
        self.stats["bytes"] += len(out)

    def _prepared(self, ka: int, kb: int) -> tuple[memoryview, list[int]]:
        """Bytes holding the encoded frames ``ka``..``kb`` and those frames' offsets in them
        (``kb - ka + 2``: frame ``ka + i`` is ``data[off[i]:off[i + 1]]``).

        Frames are rendered and encoded ahead, ``block_s`` of them at a time (the scene is
        a function of time, frame ``k`` is exposed at ``epoch + k / line_rate``): one
        scene evaluation, one render and one encode per block instead of per 2 ms tick,
        whose fixed numpy costs made the twins' process the heaviest on the machine.  A
        new rate, exposure, mode or threshold starts a new block at the next frame."""
        key = (self.mode, self.exposure_us, self.threshold, self.line_rate, self.epoch)
        blk = self._block
        if blk is None or blk[0] != key or ka < blk[1] or kb >= blk[2]:
            n = max(kb - ka + 1, int(self.line_rate * self.block_s), 1)
            ks = np.arange(ka, ka + n)
            t = self.epoch + ks / self.line_rate
            u, bright, led = self.scene.line_spots(self.camera, t, ks)
            amp = bright * self.amplitude * (self.exposure_us / 100.0)
            t_us = np.round(t * 1e6).astype(np.int64)
            strobe = np.where(led >= 0, P.FLAG_STROBE_VALID | ((led & 7) << 4), 0)  # -1: dark
            if self.mode == P.MODE_RAW:
                lines, sat = self.renderer.render(u, amp, ks)
                data = P.encode_raw_many(self.camera_id, ks, t_us, lines,
                                         strobe | np.where(sat, P.FLAG_SATURATED, 0))
                size = np.full(n, P.OVERHEAD + 2 * lines.shape[1])
            else:
                pk, has = self.renderer.peaks(u, amp, self.threshold)
                data = P.encode_peaks_many(self.camera_id, ks, t_us, pk, has, strobe)
                size = P.OVERHEAD + P._PEAK.itemsize * has.astype(np.int64)
            off = np.zeros(n + 1, np.int64)
            np.cumsum(size, out=off[1:])
            blk = self._block = (key, ka, ka + n, memoryview(data), off.tolist())
        _, k0, _, data, off = blk
        return data, off[ka - k0:kb - k0 + 2]

    def _requeue(self, faults: list) -> None:
        if faults:
            with self._lock:
                self._faults.extendleft(reversed(faults))

    def _garbage(self, n: int) -> bytes:
        g = bytearray(self.rng.integers(0, 256, n, dtype=np.uint8).tobytes())
        for i in range(len(g)):
            if g[i] == P.SYNC[0]:
                g[i] = 0x00                                  # never forge a sync word
        self.stats["garbage_bytes"] += n
        return bytes(g)

    def _unplug(self, seconds: float) -> None:
        """The board goes away: connection closed, port closed, back after ``seconds``."""
        self.stats["unplugged"] += 1
        self._drop_connection()
        if self._listener is not None:
            self._listener.close()
            self._listener = None
        self._down_until = time.time() + seconds
