"""Driver of a dual-axis tilt sensor (inclinometer) on a serial port.

``protocol = "bin68"``: polls with the 0x68 read-XY request at ``poll_hz`` and
waits up to ``reply_timeout_s`` for the ``84`` reply; ``protocol = "ascii"``:
sends ``R`` + CR LF at ``poll_hz``, or with ``poll_hz = 0`` just reads the lines
a free-running sensor sends.  Samples are :class:`~devices.base.Frame` objects
of kind ``"tilt"``: ``data = [x, y]`` in radians, after the zero offsets;
``counter`` is the poll number (a poll without answer leaves a gap: the sample
is lost and counted as a ``timeouts``).  After ``fault_after`` timeouts in a row
the state is ``fault`` (sensor not answering); it returns to ``streaming`` with
the next answer.  A port that vanishes raises :class:`~devices.base.DeviceError`
(the engine retries ``open``).

Zeroing (:meth:`TiltSensor.zero`, callable from any thread, carried out by the
reading thread before its next poll): ``zero_mode = "device"`` sends the 0x68
relative-zero command and checks the ``85`` reply; ``"software"`` takes the
next reading as the zero.  ASCII sensors are zeroed in software.
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

import numpy as np

from devices import tilt_protocol as T
from devices.base import Frame, State
from devices.params import Param
from devices.transport import SerialDevice, close_port, read_available, write_all

DEG = math.pi / 180.0


class TiltSensor(SerialDevice):
    KIND = "tilt"
    PARAMS = (
        Param("url", "", "/dev/ttyUSB0", str),
        Param("baudrate", "Bd", 9600, int, 300, 4_000_000),
        Param("protocol", "", "bin68", str, choices=("bin68", "ascii")),
        Param("address", "", 0, int, 0, 255),
        Param("poll_hz", "Hz", 20.0, float, 0, 200, doc="0: free-running ASCII sensor"),
        Param("reply_timeout_s", "s", 0.2, float, 0.005, 10),
        Param("fault_after", "polls", 3, int, 1, 1000),
        Param("bcd_bytes", "bytes", 0, int, choices=(0, 3, 4), doc="0: from the reply length"),
        Param("zero_mode", "", "device", str, choices=("device", "software")),
    )

    def __init__(self, name: str, port_factory: Callable[..., Any] | None = None, **params: Any):
        super().__init__(name, port_factory, **params)
        self.bin = T.BinParser()
        self.ascii = T.AsciiParser()
        self.offset = np.zeros(2)          # rad, subtracted from every reading (software zero)
        self._poll = 0                     # number of the next poll
        self._waiting: tuple[int, float] | None = None   # (poll number, monotonic sent)
        self._next_poll = 0.0
        self._misses = 0
        self._zero_req: str | None = None
        self._zero_wait: float | None = None
        self._soft_zero_pending = False
        self.last_raw: np.ndarray | None = None

    # ------------------------------------------------------------------ lifecycle
    def _open(self) -> None:
        self.port = self._port_factory()
        self.bin.buf.clear()
        self.ascii.buf.clear()
        self._waiting = None
        self._next_poll = time.monotonic()
        self._misses = 0

    def _close(self) -> None:
        if self._waiting is not None:          # the poll in flight when the port went
            self.stats["interrupted"] += 1
            self._waiting = None
        port, self.port = self.port, None
        if port is not None:
            close_port(port)

    def zero(self, mode: str | None = None) -> None:
        """Ask for zeroing at the next poll (``device`` or ``software``; default the parameter)."""
        mode = mode or self.params["zero_mode"]
        if mode not in ("device", "software"):
            raise ValueError(f"zero mode {mode!r}: 'device' or 'software'")
        if self.params["protocol"] == "ascii":
            mode = "software"
        self._zero_req = mode

    def clear_zero(self) -> None:
        self.offset = np.zeros(2)

    # ------------------------------------------------------------------ reading
    def _polled(self) -> bool:
        return self.params["poll_hz"] > 0

    def _query(self) -> bytes:
        if self.params["protocol"] == "bin68":
            return T.read_xy_request(self.params["address"])
        return T.ASCII_QUERY

    def _read(self, timeout: float) -> list[Frame]:
        now = time.monotonic()
        end = now + timeout
        out: list[Frame] = []
        polled = self._polled()
        if polled and self.params["protocol"] == "bin68" and self._zero_req == "device" \
                and self._waiting is None and self._zero_wait is None:
            self._zero_req = None
            write_all(self.port, T.zero_request(self.params["address"], relative=True))
            self._zero_wait = now
            self.stats["zero_requests"] += 1
        elif self._zero_req == "software":
            self._zero_req = None
            self._soft_zero_pending = True
        while True:
            now = time.monotonic()
            if polled and self._waiting is None and self._zero_wait is None and now >= self._next_poll:
                write_all(self.port, self._query())
                self._waiting = (self._poll, now)
                self._poll += 1
                self._next_poll = max(self._next_poll + 1.0 / self.params["poll_hz"], now)
                self.stats["polls"] += 1
            deadline = end
            if self._waiting is not None:
                deadline = min(deadline, self._waiting[1] + self.params["reply_timeout_s"])
            elif self._zero_wait is not None:
                deadline = min(deadline, self._zero_wait + self.params["reply_timeout_s"])
            elif polled:
                deadline = min(deadline, self._next_poll)
            data = read_available(self.port, max(0.0, deadline - now))
            if data:
                out += self._consume(data)
            now = time.monotonic()
            if self._waiting is not None and now - self._waiting[1] > self.params["reply_timeout_s"]:
                self._missed()
            if self._zero_wait is not None and now - self._zero_wait > self.params["reply_timeout_s"]:
                self._zero_wait = None
                self.stats["zero_failed"] += 1
                self.emit("error", "no answer to the zero command")
            if now >= end or out:
                return out

    def _missed(self) -> None:
        poll, _ = self._waiting
        self._waiting = None
        self.stats["timeouts"] += 1
        self._misses += 1
        self.emit("drop", f"no answer to poll {poll} within {self.params['reply_timeout_s']} s",
                  missing=1, counter=poll)
        if self._misses >= self.params["fault_after"] and self.state == State.STREAMING:
            self._set_state(State.FAULT, f"{self._misses} polls without answer")

    def _answered(self) -> None:
        self._misses = 0
        if self.state == State.FAULT:
            self._set_state(State.STREAMING, "answers again")

    def _sample(self, x_deg: float, y_deg: float, counter: int, temp: float | None) -> Frame:
        raw = np.array([x_deg, y_deg]) * DEG
        self.last_raw = raw
        if self._soft_zero_pending:
            self.offset = raw.copy()
            self._soft_zero_pending = False
            self.stats["zeroed"] += 1
            self.emit("info", f"zeroed in software at x={x_deg:+.4f}, y={y_deg:+.4f} deg")
        now = time.time()
        self.stats["frames"] += 1
        return Frame(self.name, counter, now, now, "tilt", raw - self.offset,
                     {"raw_deg": (x_deg, y_deg), "temperature_c": temp})

    def _consume(self, data: bytes) -> list[Frame]:
        out = []
        if self.params["protocol"] == "bin68":
            for addr, cmd, payload in self.bin.feed(data):
                if addr != self.params["address"]:
                    self.stats["wrong_address"] += 1
                elif cmd == T.REPLY | T.CMD_READ_XY and self._waiting is not None:
                    try:
                        x, y, temp = T.split_angles(payload, self.params["bcd_bytes"])
                    except ValueError as exc:
                        self.stats["bad_reply"] += 1
                        self.emit("warning", f"bad reply: {exc}")
                        continue
                    out.append(self._sample(x, y, self._waiting[0], temp))
                    self._waiting = None
                    self._answered()
                elif cmd == T.REPLY | T.CMD_SET_ZERO and self._zero_wait is not None:
                    self._zero_wait = None
                    if payload[:1] == b"\x00":
                        self.stats["zeroed"] += 1
                        self.emit("info", "zeroed on the device (relative zero)")
                    else:
                        self.stats["zero_failed"] += 1
                        self.emit("error", "the sensor refused the zero command")
                else:
                    self.stats["unexpected_replies"] += 1
        else:
            for x, y in self.ascii.feed(data):
                if self._polled():
                    if self._waiting is None:
                        self.stats["unexpected_replies"] += 1
                        continue
                    counter = self._waiting[0]
                    self._waiting = None
                else:
                    counter = self._poll
                    self._poll += 1
                out.append(self._sample(x, y, counter, None))
                self._answered()
        return out

    def _frame_parser(self):
        return self.bin if self.params["protocol"] == "bin68" else self.ascii


