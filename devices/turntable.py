"""Driver of a three-axis turntable controller on a serial line (System A's reference).

The protocol is :mod:`devices.turntable_protocol` (ASCII, ``$…*HH``).  Two modes:

* ``mode = "stream"``: on ``open`` the driver sends ``$STRM,<rate_hz>``; the
  controller then sends ``$ANG`` replies by itself.  No reply for
  ``reply_timeout_s`` is a ``timeouts`` (and the stream command is sent again, so a
  controller that restarted streams again).
* ``mode = "poll"``: on ``open`` ``$STRM,0`` (stop a stream left running), then one
  ``$POLL`` every ``1/rate_hz`` s, each waiting up to ``reply_timeout_s`` for its
  reply; a poll without answer is a ``timeouts``.  ``polls = frames + timeouts +
  interrupted`` holds exactly (``interrupted``: a poll in flight when the port went).

Samples are :class:`~devices.base.Frame` objects of kind ``"attitude"``: ``data =
[pitch, yaw, roll]`` in radians (table → body, the SYSTEM.md convention);
``counter`` the controller's reply number (a gap is counted in ``missing``);
``t_device`` the controller's time stamp, mapped onto the host clock
(``clock_sync``, :class:`~devices.linecam_board.ClockMap`) or as sent
(``meta["t_controller"]`` keeps it).  After ``fault_after`` timeouts in a row the
state is ``fault``; it returns to ``streaming`` with the next reply.  Garbage,
checksum errors and malformed lines are counted by the parser (``garbage_bytes``,
``checksum_error``, ``bad_lines``), refusals (``$ERR``) as ``refused``.  A port that
vanishes raises :class:`~devices.base.DeviceError` (the engine retries ``open``).
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable, Mapping

import numpy as np

from devices import turntable_protocol as P
from devices.base import Frame, State, counter_gap
from devices.linecam_board import ClockMap
from devices.params import Param
from devices.transport import SerialDevice, close_port, read_available, write_all

DEG = math.pi / 180.0


class Turntable(SerialDevice):
    KIND = "turntable"
    PARAMS = (
        Param("url", "", "/dev/ttyUSB1", str, doc="any pyserial URL"),
        Param("baudrate", "Bd", 115200, int, 300, 4_000_000),
        Param("mode", "", "stream", str, choices=("stream", "poll")),
        Param("rate_hz", "Hz", 200, int, 1, P.MAX_RATE_HZ,
              doc="streaming rate, or polling rate in poll mode"),
        Param("reply_timeout_s", "s", 0.2, float, 0.005, 10),
        Param("fault_after", "timeouts", 3, int, 1, 1000),
        Param("clock_sync", "", True, bool,
              doc="map the controller clock onto the host clock"),
    )

    def __init__(self, name: str, port_factory: Callable[..., Any] | None = None, **params: Any):
        super().__init__(name, port_factory, **params)
        self.parser = P.Parser()
        self.clock = ClockMap()
        self._last: int | None = None
        self._waiting: float | None = None    # poll mode: monotonic time the poll was sent
        self._next_poll = 0.0
        self._last_reply = 0.0                # stream mode: monotonic time of the last reply
        self._ack_wait: tuple[str, float] | None = None
        self._misses = 0

    # ------------------------------------------------------------------ lifecycle
    def _stream_rate(self) -> int:
        return self.params["rate_hz"] if self.params["mode"] == "stream" else 0

    def _send_stream(self) -> None:
        rate = self._stream_rate()
        write_all(self.port, P.stream_request(rate))
        self._ack_wait = (str(rate), time.monotonic())
        self.stats["commands"] += 1

    def _open(self) -> None:
        self.port = self._port_factory()
        self.parser.buf.clear()
        self._waiting = None
        self._misses = 0
        now = time.monotonic()
        self._next_poll = now
        self._last_reply = now
        self._send_stream()

    def _close(self) -> None:
        if self._waiting is not None:
            self.stats["interrupted"] += 1
            self._waiting = None
        port, self.port = self.port, None
        if port is not None:
            if self.params["mode"] == "stream":
                try:                      # leave the controller quiet
                    write_all(port, P.stream_request(0))
                except Exception:
                    pass
            close_port(port)

    def _apply(self, changes: Mapping[str, Any]) -> None:
        if self.port is not None and ({"mode", "rate_hz"} & set(changes)):
            if "mode" in changes and self._waiting is not None:
                self._waiting = None
                self.stats["interrupted"] += 1
            self._send_stream()

    # ------------------------------------------------------------------ reading
    def _read(self, timeout: float) -> list[Frame]:
        end = time.monotonic() + timeout
        out: list[Frame] = []
        poll = self.params["mode"] == "poll"
        tmo = self.params["reply_timeout_s"]
        while True:
            now = time.monotonic()
            if poll and self._waiting is None and now >= self._next_poll:
                write_all(self.port, P.poll_request())
                self._waiting = now
                self._next_poll = max(self._next_poll + 1.0 / self.params["rate_hz"], now)
                self.stats["polls"] += 1
            deadline = end
            if poll:
                deadline = min(deadline, self._waiting + tmo if self._waiting is not None
                               else self._next_poll)
            else:
                deadline = min(deadline, self._last_reply + tmo)
            if self._ack_wait is not None:
                deadline = min(deadline, self._ack_wait[1] + tmo)
            data = read_available(self.port, max(0.0, deadline - now))
            if data:
                out += self._consume(data, time.time())
            now = time.monotonic()
            if self._ack_wait is not None and now - self._ack_wait[1] > tmo:
                self._ack_wait = None
                self.stats["ack_timeouts"] += 1
                self.emit("error", f"no acknowledgement of the stream command within {tmo} s")
            if poll and self._waiting is not None and now - self._waiting > tmo:
                self._waiting = None
                self._missed(f"no answer to a poll within {tmo} s")
            if not poll and now - self._last_reply > tmo:
                self._last_reply = now
                self._missed(f"no reply for {tmo} s while streaming")
                self._send_stream()           # re-arm: a restarted controller streams again
            if now >= end or out:
                return out

    def _missed(self, why: str) -> None:
        self.stats["timeouts"] += 1
        self._misses += 1
        self.emit("drop", why, missing=1)
        if self._misses >= self.params["fault_after"] and self.state == State.STREAMING:
            self._set_state(State.FAULT, f"{self._misses} timeouts in a row")

    def _consume(self, data: bytes, t_host: float) -> list[Frame]:
        out = []
        for m in self.parser.feed(data):
            if m.kind == "ANG":
                try:
                    a = P.angles(m)
                except ValueError as exc:
                    self.stats["bad_reply"] += 1
                    self.emit("warning", f"bad angle reply: {exc}")
                    continue
                if self.params["mode"] == "poll":
                    if self._waiting is None:
                        self.stats["unexpected_replies"] += 1
                        continue
                    self._waiting = None
                out.append(self._sample(a, t_host))
            elif m.kind == "ACK":
                if self._ack_wait is not None and m.fields[:1] == ("STRM",):
                    self._ack_wait = None
                    self.stats["acks"] += 1
                else:
                    self.stats["unexpected_replies"] += 1
            elif m.kind == "ERR":
                self.stats["refused"] += 1
                self.emit("error", f"the controller refused a command: {','.join(m.fields)}")
            else:
                self.stats["unexpected_replies"] += 1
        return out

    def _sample(self, a: P.Angles, t_host: float) -> Frame:
        gap = counter_gap(self._last, a.counter)
        if gap > 0:
            self.stats["missing"] += gap
            self.emit("drop", f"{gap} repl(ies) missing before {a.counter}", missing=gap,
                      counter=a.counter)
        elif gap < 0 and self._last is not None:
            self.clock.reset()                 # the controller restarted: its clock too
            self.stats["restarts"] += 1
        self._last = a.counter
        self._last_reply = time.monotonic()
        self._misses = 0
        if self.state == State.FAULT:
            self._set_state(State.STREAMING, "replies again")
        t_dev = self.clock.map(a.t_s, t_host) if self.params["clock_sync"] else a.t_s
        self.stats["frames"] += 1
        return Frame(self.name, a.counter, t_host, t_dev, "attitude", np.array(a.deg) * DEG,
                     {"t_controller": a.t_s, "deg": a.deg})
