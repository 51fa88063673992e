"""Driver of a line-CCD board (one per line camera) over any pyserial port or URL.

On ``open`` the driver sends, and waits for the ack of, ``stop``, ``set_mode``,
``set_exposure``, ``set_line_rate``, ``set_threshold`` and ``start``
(``devices.protocol_linecam`` has the bytes).  While streaming, ``read`` parses
whatever arrived, turns data frames into :class:`~devices.base.Frame` objects
(``kind`` ``"line"`` or ``"peaks"``), and counts every loss: the parser's
``garbage_bytes``, ``bad_header``, ``crc_error``, ``truncated``,
``bad_payload``; ``missing`` = frames absent from the counter sequence (for any
reason, including the ones just listed and frames the board itself lost), kept
across reconnects.  ``Frame.t_device`` is the board's exposure time stamp mapped
onto the host clock (:class:`ClockMap`; the raw board time is ``meta["t_board"]``),
so board frames can be aligned in time with the tilt sensor and the camera.  Parameter changes while streaming are sent at once and
their acks checked as they arrive; an ack that does not come within
``ack_timeout_s`` is counted (``ack_timeouts``) and reported.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Mapping

from devices import protocol_linecam as P
from devices.base import DeviceError, Frame, State, counter_gap
from devices.params import Param
from devices.transport import SerialDevice, close_port, read_available, write_all

_PARAM_OPS = {"mode": P.OP_SET_MODE, "exposure_us": P.OP_SET_EXPOSURE,
              "line_rate_hz": P.OP_SET_LINE_RATE, "threshold": P.OP_SET_THRESHOLD}


def command_argument(name: str, value: Any) -> int:
    """The uint32 argument that carries parameter ``name`` = ``value``."""
    if name == "mode":
        return P.MODES[value]
    if name == "exposure_us":
        return int(round(value))
    if name == "line_rate_hz":
        return int(round(value * 1000.0))
    return int(value)


#: per flags byte: the strobe phase (None: not valid), saturated, and per mode the kind
_STROBE = tuple((f >> 4) & 0x7 if f & P.FLAG_STROBE_VALID else None for f in range(256))
_SATURATED = tuple(bool(f & P.FLAG_SATURATED) for f in range(256))
_KIND = tuple("line" if m == P.MODE_RAW else "peaks" for m in range(256))


class ClockMap:
    """Maps a device clock onto the host clock (both in s) by one-way synchronisation.

    ``offset`` is the smallest ``t_host − t_device`` seen (the frame that reached the host
    fastest), over a sliding window of two ``window_s`` halves so that a slow drift of
    the device's oscillator is followed.  Mapped time = device time + offset: the exposure
    on the host clock, late by the transport's minimum latency (a constant, the same for
    every board on the same link type).
    """

    def __init__(self, window_s: float = 10.0):
        self.window_s = window_s
        self.reset()

    def reset(self) -> None:
        self._cur = self._prev = float("inf")
        self._start: float | None = None

    @property
    def offset(self) -> float:
        return min(self._cur, self._prev)

    def map(self, t_device: float, t_host: float) -> float:
        """Observe one frame and return its time on the host clock."""
        self.observe(t_device, t_host)
        return t_device + self.offset

    def observe(self, t_device: float, t_host: float) -> None:
        if self._start is None:
            self._start = t_host
        elif t_host - self._start > self.window_s:
            self._prev, self._cur, self._start = self._cur, float("inf"), t_host
        d = t_host - t_device
        if d < self._cur:
            self._cur = d


class LineBoard(SerialDevice):
    KIND = "linecam"
    #: shortest time between two reads of the port while streaming (s)
    READ_INTERVAL_S = 0.005
    PARAMS = (
        Param("url", "", "socket://127.0.0.1:5000", str,
              doc="pyserial port or URL: /dev/ttyUSB0, socket://host:port, loop://"),
        Param("baudrate", "Bd", 3_000_000, int, 300, 50_000_000),
        Param("camera_id", "", 0, int, 0, 255),
        Param("mode", "", "raw", str, choices=("raw", "peaks")),
        Param("exposure_us", "us", 100.0, float, 1, 100_000),
        Param("line_rate_hz", "Hz", 2000.0, float, 1, 100_000),
        Param("threshold", "counts", 200, int, 0, 65535, doc="peak detection threshold"),
        Param("ack_timeout_s", "s", 1.0, float, 0.01, 60),
        Param("stall_timeout_s", "s", 1.0, float, 0.01, 600,
              doc="no frame for this long while streaming: state fault"),
        Param("clock_sync", "", True, bool,
              doc="map the board's microsecond clock onto the host clock"),
    )

    def __init__(self, name: str, port_factory: Callable[..., Any] | None = None, **params: Any):
        super().__init__(name, port_factory, **params)
        self.parser = P.FrameParser()
        self._seq = 0
        self._pending: dict[int, tuple[int, int, float]] = {}   # seq -> (opcode, arg, t sent)
        self._held: list[Frame] = []          # data frames that arrived while waiting for acks
        self._last_counter: int | None = None
        self._last_frame_t = 0.0
        self._last_read = 0.0
        self.applied: dict[str, int] = {}     # what the board acknowledged, by opcode name
        self.pixels: int | None = None
        self.clock = ClockMap()

    # -------------------------------------------------------------- commands
    def _send(self, opcode: int, arg: int = 0) -> int:
        """Write one command (any thread: ``configure`` runs on the caller's)."""
        with self._lock:
            seq = self._seq
            self._seq = (self._seq + 1) & 0xFFFFFFFF
            self._pending[seq] = (opcode, arg, time.monotonic())
            self.stats["commands"] += 1
            try:
                write_all(self.port, P.encode_command(self.params["camera_id"], seq, opcode, arg))
            except DeviceError:
                self._pending.pop(seq, None)
                raise
        return seq

    def _command(self, opcode: int, arg: int = 0) -> int:
        """Send and wait for the ack; returns the value the board applied."""
        seq = self._send(opcode, arg)
        end = time.monotonic() + self.params["ack_timeout_s"]
        while seq in self._pending:
            left = end - time.monotonic()
            if self.cancelled.is_set():
                raise DeviceError("cancelled")
            if left <= 0:
                self._pending.pop(seq, None)
                self.stats["ack_timeouts"] += 1
                raise DeviceError(f"no ack for {P.OPCODES.get(opcode, opcode)} within "
                                  f"{self.params['ack_timeout_s']} s")
            self._held += self._consume(read_available(self.port, min(left, 0.05)))
        status, value = self._last_ack
        if status != P.ST_OK:
            raise DeviceError(f"board refused {P.OPCODES.get(opcode, opcode)}({arg}): "
                              f"{P.STATUS.get(status, status)}")
        return value

    def _open(self) -> None:
        self.port = self._port_factory()
        self.parser.buf.clear()
        self._pending.clear()
        self._held = []
        self._command(P.OP_STOP)
        self.pixels = self._command(P.OP_IDENTIFY)
        for name in ("mode", "exposure_us", "line_rate_hz", "threshold"):
            self._command(_PARAM_OPS[name], command_argument(name, self.params[name]))
        first = self._command(P.OP_START)    # ack value: counter of the first frame to come
        if self._last_counter is None:
            self._last_counter = (first - 1) & 0xFFFFFFFF
        self._last_frame_t = time.monotonic()

    def close(self) -> None:
        """Close on purpose (the acquisition stopped): the frames the board makes until the
        next START were never asked for, so the counter sequence starts afresh at the next
        connection (a lost connection keeps it: those frames are real losses)."""
        super().close()
        self._last_counter = None

    def _close(self) -> None:
        port, self.port = self.port, None
        if port is not None:
            try:
                if self.state == State.STREAMING:
                    write_all(port, P.encode_command(self.params["camera_id"], self._seq,
                                                     P.OP_STOP))
                    self._seq = (self._seq + 1) & 0xFFFFFFFF
            except DeviceError:
                pass
            close_port(port)

    def pause(self) -> None:
        """Ask the board to stop streaming (frames already sent still arrive)."""
        self._send(P.OP_STOP)

    def resume(self) -> None:
        self._send(P.OP_START)

    def _apply(self, changes: Mapping[str, Any]) -> None:
        for name, value in changes.items():
            if name in _PARAM_OPS:
                self._send(_PARAM_OPS[name], command_argument(name, value))
            elif name in ("url", "baudrate", "camera_id"):
                self.emit("warning", f"{name} changes take effect at the next connection")

    # -------------------------------------------------------------- data
    def _consume(self, data: bytes) -> list[Frame]:
        if not data:
            return []
        now = time.time()
        cam = self.params["camera_id"]
        b = self.parser.feed_batch(data)
        k = len(b)
        if not k:
            return []
        c = b.counter
        last = self._last_counter
        if (b.ftype.count(P.T_DATA) == k and b.camera.count(cam) == k
                and (last is None or c[0] == (last + 1) & 0xFFFFFFFF)
                and all(y - x == 1 for x, y in zip(c, c[1:]))):
            return self._stream_frames(b, cam, now)
        return self._messages(b.messages(), cam, now)

    def _stream_frames(self, b: P.Batch, cam: int, now: float) -> list[Frame]:
        """The usual batch: data frames of this board only, counters consecutive (no
        event, no clock reset) — the frames without a per-message branch."""
        t_board = [t * 1e-6 for t in b.t_us]
        if self.params["clock_sync"]:
            # the whole batch arrived at `now`: the frame exposed last gives the smallest
            # offset, as observing every frame would
            self.clock.observe(max(t_board), now)
            off = self.clock.offset
            t_dev = [t + off for t in t_board]
        else:
            t_dev = t_board
        name = self.name
        strobe, sat, kinds = _STROBE, _SATURATED, _KIND
        out = [Frame(name, c, now, td, kinds[md], p,
                     {"camera_id": cam, "strobe": strobe[fl], "saturated": sat[fl],
                      "t_board": tb})
               for c, td, md, fl, p, tb in zip(b.counter, t_dev, b.mode, b.flags, b.payloads,
                                               t_board)]
        self._last_counter = b.counter[-1]
        self.stats["frames"] += len(out)
        return out

    def _messages(self, msgs: list[P.Message], cam: int, now: float) -> list[Frame]:
        """Any batch (acks, other cameras' frames, counter gaps and restarts), message by
        message."""
        out = []
        sync = self.params["clock_sync"]
        if sync:   # the whole batch arrived at `now`: update the clock map first
            for m in msgs:
                if m.ftype == P.T_DATA and m.camera == cam:
                    self.clock.observe(m.t_us * 1e-6, now)
        for m in msgs:
            if m.camera != cam:
                self.stats["wrong_camera"] += 1
                continue
            if m.ftype == P.T_ACK:
                self._on_ack(m)
                continue
            if m.ftype != P.T_DATA:
                self.stats["unexpected_frames"] += 1
                continue
            gap = counter_gap(self._last_counter, m.counter)
            if gap < 0:
                self.clock.reset()               # the board restarted: its clock too
            if gap > 0:
                self.stats["missing"] += gap
                self.emit("drop", f"{gap} frame(s) missing before counter {m.counter}",
                          missing=gap, counter=m.counter)
            elif gap < 0:
                self.stats["counter_resets"] += 1
                self.emit("warning", f"frame counter went back to {m.counter}")
            self._last_counter = m.counter
            kind = "line" if m.mode == P.MODE_RAW else "peaks"
            t_board = m.t_us * 1e-6
            t_dev = t_board + self.clock.offset if sync else t_board
            out.append(Frame(self.name, m.counter, now, t_dev, kind, m.payload,
                             {"camera_id": m.camera, "strobe": m.strobe_phase,
                              "saturated": bool(m.flags & P.FLAG_SATURATED),
                              "t_board": t_board}))
        self.stats["frames"] += len(out)
        return out

    def _on_ack(self, m: P.Message) -> None:
        op, status, value = m.payload
        with self._lock:
            sent = self._pending.pop(m.counter, None)
        if sent is None:
            self.stats["unexpected_acks"] += 1
            return
        self._last_ack = (status, value)
        if status != P.ST_OK:
            self.stats["nak"] += 1
            self.emit("error", f"board refused {P.OPCODES.get(op, op)}({sent[1]}): "
                      f"{P.STATUS.get(status, status)}", opcode=op, status=status)
        else:
            self.applied[P.OPCODES.get(op, str(op))] = value

    def _read(self, timeout: float) -> list[Frame]:
        if self._held:
            out, self._held = self._held, []
            return out
        # at most one read per READ_INTERVAL_S: a board at 2 kHz whose bytes arrive in
        # small pieces would otherwise wake its thread (and the GIL) hundreds of times a
        # second for a few frames each; the frames wait in the OS buffer meanwhile
        rest = self._last_read + self.READ_INTERVAL_S - time.monotonic()
        if rest > 0:
            time.sleep(min(rest, timeout))
        self._last_read = time.monotonic()
        frames = self._consume(read_available(self.port, timeout))
        mono = time.monotonic()
        if frames:
            self._last_frame_t = mono
            if self.state == State.FAULT:
                self._set_state(State.STREAMING, "frames again")
        elif self.state == State.STREAMING and mono - self._last_frame_t > self.params["stall_timeout_s"]:
            self.stats["stalls"] += 1
            self._set_state(State.FAULT, f"no frame for {self.params['stall_timeout_s']} s")
        if self._pending:
            limit = self.params["ack_timeout_s"]
            with self._lock:
                late = [(s, v) for s, v in self._pending.items() if mono - v[2] > limit]
                for seq, _ in late:
                    del self._pending[seq]
            for _, (op, arg, _) in late:
                self.stats["ack_timeouts"] += 1
                self.emit("error", f"no ack for {P.OPCODES.get(op, op)}({arg}) within {limit} s")
        return frames
