"""Three-axis turntable controller: an ASCII line protocol with a checksum.

Every message, in both directions, is one line::

    $<BODY>*HH<CR><LF>

``HH`` is the XOR of every byte of ``BODY`` (between ``$`` and ``*``), as two
upper-case hexadecimal digits (the NMEA 0183 check).  Fields are separated by
commas.

Host → controller:

* ``$POLL*HH`` — one angle reply (``$ANG``) with the latest encoder sample.
* ``$STRM,<rate>*HH`` — stream angle replies at ``rate`` Hz (integer, 1–1000);
  ``$STRM,0`` stops streaming.  Acknowledged with ``$ACK,STRM,<rate>`` (the rate
  applied) before the first streamed reply.

Controller → host:

* ``$ANG,<counter>,<t>,<pitch>,<yaw>,<roll>*HH`` — ``counter`` the reply number
  (decimal, wraps at 2³²; a gap is a lost reply), ``t`` the controller's clock at
  the encoder latch (s, 6 decimals), the three axis angles in degrees with 5
  decimals (1e-5°), signed: ``%+.5f``.  The angles are the Euler angles
  ``(pitch, yaw, roll)`` of the table → body rotation in the SYSTEM.md convention
  (outer axis pitch about x, middle yaw about y, inner roll about z).
* ``$ACK,<command>,<value>*HH`` — a command was applied.
* ``$ERR,<code>,<text>*HH`` — a command was refused: ``1`` bad checksum,
  ``2`` unknown command, ``3`` bad argument.

Example (poll, then its reply)::

    $POLL*1F
    $ANG,17,12.345678,+1.23456,-10.00000,+0.00001*70
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

MAX_LINE = 160
MAX_RATE_HZ = 1000
ERR_CHECKSUM, ERR_UNKNOWN, ERR_ARGUMENT = 1, 2, 3


def checksum(body: bytes) -> int:
    """XOR of the bytes of ``body`` (between ``$`` and ``*``)."""
    c = 0
    for b in body:
        c ^= b
    return c


def encode(body: str) -> bytes:
    """``$BODY*HH`` CR LF for ``body`` (ASCII, without ``$`` and ``*``)."""
    b = body.encode("ascii")
    return b"$" + b + b"*" + f"{checksum(b):02X}".encode() + b"\r\n"


def poll_request() -> bytes:
    return encode("POLL")


def stream_request(rate_hz: int) -> bytes:
    return encode(f"STRM,{int(rate_hz)}")


def angle_reply(counter: int, t_s: float, pitch_deg: float, yaw_deg: float,
                roll_deg: float) -> bytes:
    return encode(f"ANG,{counter % (1 << 32)},{t_s:.6f},{pitch_deg:+.5f},{yaw_deg:+.5f},"
                  f"{roll_deg:+.5f}")


def ack_reply(command: str, value: int) -> bytes:
    return encode(f"ACK,{command},{value}")


def error_reply(code: int, text: str) -> bytes:
    return encode(f"ERR,{code},{text}")


@dataclass(frozen=True, slots=True)
class Message:
    """One checked line: ``kind`` (``ANG``, ``ACK``, ``ERR``, ``POLL``, ``STRM``) and
    its fields as strings."""

    kind: str
    fields: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class Angles:
    """An ``ANG`` reply: reply number, controller time (s), pitch, yaw, roll (deg)."""

    counter: int
    t_s: float
    deg: tuple[float, float, float]


def angles(m: Message) -> Angles:
    """The numbers of an ``ANG`` message; ``ValueError`` when a field is malformed."""
    if m.kind != "ANG" or len(m.fields) != 5:
        raise ValueError(f"an ANG reply has 5 fields, got {m.kind} with {len(m.fields)}")
    c = int(m.fields[0])
    if not 0 <= c < (1 << 32):
        raise ValueError(f"counter {c} out of range")
    t = float(m.fields[1])
    a = tuple(float(x) for x in m.fields[2:])
    if not all(abs(x) <= 360.0 for x in a) or t != t:
        raise ValueError(f"angles {m.fields[2:]} out of range")
    return Angles(c, t, a)   # type: ignore[arg-type]


class Parser:
    """Line parser: ``feed(bytes) -> [Message]``.

    ``stats``: ``frames`` (good lines), ``checksum_error`` (a complete line whose
    check fails), ``bad_lines`` (no ``$``…``*HH`` form), ``garbage_bytes`` (bytes of
    lines that were not messages, of a line start not on ``$``, of an over-long run).
    """

    def __init__(self) -> None:
        self.buf = bytearray()
        self.stats: Counter[str] = Counter()

    def feed(self, data: bytes) -> list[Message]:
        self.buf += data
        out: list[Message] = []
        *lines, rest = self.buf.split(b"\n")
        for raw in lines:
            m = self._line(raw)
            if m is not None:
                out.append(m)
        if len(rest) > MAX_LINE:
            self.stats["garbage_bytes"] += len(rest)
            rest = b""
        self.buf = bytearray(rest)
        return out

    def _line(self, raw: bytes) -> Message | None:
        line = raw.rstrip(b"\r")
        if not line:
            return None
        i = line.rfind(b"$")           # anything before the last '$' is not a message
        if i < 0:
            self.stats["garbage_bytes"] += len(raw) + 1
            self.stats["bad_lines"] += 1
            return None
        self.stats["garbage_bytes"] += i
        line = line[i:]
        whole = len(raw) + 1 - i          # the line's bytes from '$' with its CR LF
        star = line.rfind(b"*")
        if star < 1 or len(line) != star + 3:
            self.stats["bad_lines"] += 1
            self.stats["garbage_bytes"] += whole
            return None
        body = line[1:star]
        try:
            want = int(line[star + 1:], 16)
            text = body.decode("ascii")
        except (ValueError, UnicodeDecodeError):
            self.stats["bad_lines"] += 1
            self.stats["garbage_bytes"] += whole
            return None
        if checksum(body) != want:
            self.stats["checksum_error"] += 1
            return None
        kind, *fields = text.split(",")
        self.stats["frames"] += 1
        return Message(kind, tuple(fields))
