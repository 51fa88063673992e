"""The line-CCD board protocol: framing, CRCs, commands and a resynchronising parser.

Every message, in both directions, is one frame (all integers little-endian)::

    offset size  field
    0      4     sync word A5 5A C3 3C
    4      1     type      01 data, 02 ack, 10 command
    5      1     camera id (0-255)
    6      1     mode      data: 00 raw line (uint16 pixels), 01 peaks; command: opcode
    7      1     flags     data: bit0 saturated, bit1 strobe phase valid, bits4-6 strobe phase
    8      4     counter   data: frame counter (wraps at 2^32); command/ack: sequence number
    12     8     t_device  data: board clock at exposure start, microseconds; else 0
    20     2     n_items   raw: pixels; peaks: number of peaks; command/ack: 1
    22     2     length    payload length in bytes (at most MAX_PAYLOAD)
    24     2     hcrc      CRC-16/CCITT-FALSE of bytes 4..23 (header check)
    26     len   payload
    26+len 4     crc       CRC-32 (zlib/IEEE) of bytes 4..26+len-1

Payloads: raw = n_items × uint16; peaks = n_items × (uint32 position Q16.16 px,
uint16 amplitude counts, uint16 width Q8.8 px); command = (uint8 opcode, uint8 0,
uint16 0, uint32 argument); ack = (uint8 opcode, uint8 status, uint16 0, uint32
value applied).  See ``docs/devices.md``.

The header check lets the parser trust ``length`` before the whole frame is in;
a frame whose body fails the CRC but inside which another valid header starts
was cut short (``truncated``); one that is whole but fails the CRC is a
``crc_error``; a sync word followed by a bad header is a ``bad_header``; bytes
outside any frame are ``garbage_bytes``.  After any of them the parser resumes
at the next sync word.
"""

from __future__ import annotations

import binascii
import struct
import zlib
from collections import Counter
from typing import NamedTuple

import numpy as np

SYNC = b"\xa5\x5a\xc3\x3c"
HEADER = struct.Struct("<4sBBBBIQHHH")
HEADER_SIZE = HEADER.size          # 26
TRAILER_SIZE = 4
MAX_PAYLOAD = 8192                 # 4096 pixels of uint16
OVERHEAD = HEADER_SIZE + TRAILER_SIZE

T_DATA, T_ACK, T_COMMAND = 0x01, 0x02, 0x10
MODE_RAW, MODE_PEAKS = 0x00, 0x01
MODES = {"raw": MODE_RAW, "peaks": MODE_PEAKS}

# command opcodes (argument units in the comment)
OP_SET_EXPOSURE = 0x01   # microseconds
OP_SET_LINE_RATE = 0x02  # millihertz
OP_SET_MODE = 0x03       # MODE_RAW / MODE_PEAKS
OP_SET_THRESHOLD = 0x04  # counts above background for peak detection
OP_START = 0x05          # argument 0; ack value = counter of the next frame
OP_STOP = 0x06           # argument 0
OP_IDENTIFY = 0x07       # argument 0; ack value = pixels per line
OPCODES = {OP_SET_EXPOSURE: "set_exposure", OP_SET_LINE_RATE: "set_line_rate",
           OP_SET_MODE: "set_mode", OP_SET_THRESHOLD: "set_threshold", OP_START: "start",
           OP_STOP: "stop", OP_IDENTIFY: "identify"}

ST_OK, ST_BAD_ARG, ST_UNKNOWN, ST_BUSY = 0, 1, 2, 3
STATUS = {ST_OK: "ok", ST_BAD_ARG: "bad argument", ST_UNKNOWN: "unknown opcode", ST_BUSY: "busy"}

FLAG_SATURATED = 0x01
FLAG_STROBE_VALID = 0x02

_CMD = struct.Struct("<BBHI")
_PEAK = np.dtype([("pos", "<u4"), ("amp", "<u2"), ("width", "<u2")])
_CRC32 = struct.Struct("<I")


def crc16(data: bytes | memoryview) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF); ``crc16(b"123456789") == 0x29B1``."""
    return binascii.crc_hqx(data, 0xFFFF)


def crc32(data: bytes | memoryview) -> int:
    """CRC-32/IEEE as zlib computes it; ``crc32(b"123456789") == 0xCBF43926``."""
    return zlib.crc32(data) & 0xFFFFFFFF


def encode(ftype: int, camera: int, mode: int, flags: int, counter: int, t_us: int,
           n_items: int, payload: bytes) -> bytes:
    """One complete frame."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    head = HEADER.pack(SYNC, ftype, camera, mode, flags, counter & 0xFFFFFFFF,
                       t_us & 0xFFFFFFFFFFFFFFFF, n_items, len(payload), 0)
    hcrc = crc16(head[4:24])
    head = head[:24] + struct.pack("<H", hcrc)
    body = head + payload
    return body + _CRC32.pack(crc32(memoryview(body)[4:]))


def encode_command(camera: int, seq: int, opcode: int, arg: int = 0) -> bytes:
    return encode(T_COMMAND, camera, opcode, 0, seq, 0, 1, _CMD.pack(opcode, 0, 0, arg))


def encode_ack(camera: int, seq: int, opcode: int, status: int, value: int) -> bytes:
    return encode(T_ACK, camera, opcode, 0, seq, 0, 1, _CMD.pack(opcode, status, 0, value))


def encode_raw(camera: int, counter: int, t_us: int, line: np.ndarray, flags: int = 0) -> bytes:
    line = np.ascontiguousarray(line, dtype="<u2")
    return encode(T_DATA, camera, MODE_RAW, flags, counter, t_us, line.size, line.tobytes())


def encode_peaks(camera: int, counter: int, t_us: int, peaks: np.ndarray, flags: int = 0) -> bytes:
    """``peaks``: (n, 3) position px, amplitude counts, width px."""
    peaks = np.asarray(peaks, dtype=float).reshape(-1, 3)
    rec = np.empty(len(peaks), _PEAK)
    rec["pos"] = np.clip(np.round(peaks[:, 0] * 65536.0), 0, 2**32 - 1)
    rec["amp"] = np.clip(np.round(peaks[:, 1]), 0, 65535)
    rec["width"] = np.clip(np.round(peaks[:, 2] * 256.0), 0, 65535)
    return encode(T_DATA, camera, MODE_PEAKS, flags, counter, t_us, len(rec), rec.tobytes())


def strobe_flags(phase: int | None, saturated: bool = False) -> int:
    f = FLAG_SATURATED if saturated else 0
    if phase is not None:
        f |= FLAG_STROBE_VALID | ((phase & 0x7) << 4)
    return f


class Message(NamedTuple):
    """A decoded frame.  ``payload`` is the decoded content: uint16 array (raw),
    float (n, 3) array (peaks), or ``(opcode, status_or_0, value_or_arg)``.
    (A named tuple: the parser makes tens of thousands per second.)"""

    ftype: int
    camera: int
    mode: int
    flags: int
    counter: int
    t_us: int
    payload: object

    @property
    def strobe_phase(self) -> int | None:
        return (self.flags >> 4) & 0x7 if self.flags & FLAG_STROBE_VALID else None


NO_PEAKS = np.empty((0, 3))
NO_PEAKS.flags.writeable = False
_ONE_PEAK = struct.Struct("<IHH")


def _decode_payload(ftype: int, mode: int, n: int, data: bytes) -> object:
    if ftype == T_DATA:
        if mode == MODE_RAW:
            if len(data) != 2 * n:
                raise ValueError("raw payload length does not match n_items")
            return np.frombuffer(data, dtype="<u2").astype(np.uint16)
        if mode == MODE_PEAKS:
            if len(data) != _PEAK.itemsize * n:
                raise ValueError("peak payload length does not match n_items")
            if n == 0:
                return NO_PEAKS
            if n == 1:                                   # the usual case, without numpy ops
                pos, amp, width = _ONE_PEAK.unpack(data)
                return np.array([[pos / 65536.0, float(amp), width / 256.0]])
            rec = np.frombuffer(data, dtype=_PEAK)
            out = np.empty((n, 3))
            out[:, 0] = rec["pos"] / 65536.0
            out[:, 1] = rec["amp"]
            out[:, 2] = rec["width"] / 256.0
            return out
        raise ValueError(f"unknown data mode {mode}")
    if ftype in (T_ACK, T_COMMAND):
        if len(data) != _CMD.size:
            raise ValueError("command payload must be 8 bytes")
        op, status, _, value = _CMD.unpack(data)
        return (op, status, value)
    raise ValueError(f"unknown frame type {ftype}")


class Batch:
    """The good frames of one :meth:`FrameParser.feed_batch` as columns (lists, in stream
    order): ``ftype``, ``camera``, ``mode``, ``flags``, ``counter``, ``t_us`` and
    ``payloads`` (decoded as in :class:`Message`; the raw lines of a batch are rows of one
    array)."""

    __slots__ = ("ftype", "camera", "mode", "flags", "counter", "t_us", "payloads")

    def __init__(self, ftype, camera, mode, flags, counter, t_us, payloads):
        self.ftype, self.camera, self.mode, self.flags = ftype, camera, mode, flags
        self.counter, self.t_us, self.payloads = counter, t_us, payloads

    def __len__(self) -> int:
        return len(self.payloads)

    def messages(self) -> list[Message]:
        return list(map(Message, self.ftype, self.camera, self.mode, self.flags,
                        self.counter, self.t_us, self.payloads))


_EMPTY = Batch((), (), (), (), (), (), [])


def _rows(buf: bytearray, starts: list[int], width: int) -> np.ndarray:
    """(k, width) bytes of ``buf`` at offsets ``starts``, copied: one strided copy when the
    offsets are evenly spaced (frames of one size back to back, the usual case), else one
    fancy-index gather."""
    k = len(starts)
    s0 = starts[0]
    d = starts[1] - s0 if k > 1 else width
    if starts[-1] - s0 == d * (k - 1) and all(b - a == d for a, b in zip(starts, starts[1:])):
        return np.ndarray((k, width), np.uint8, buf, s0, (d, 1)).copy()
    arr = np.frombuffer(buf, np.uint8)
    return arr[np.asarray(starts)[:, None] + np.arange(width)]


class FrameParser:
    """Stream parser: ``feed(bytes) -> [Message]`` (or :meth:`feed_batch` → :class:`Batch`),
    with loss counters in ``stats``.

    ``stats`` keys: ``frames`` (good), ``garbage_bytes``, ``bad_header``,
    ``crc_error``, ``truncated``, ``bad_payload`` (CRC right, content inconsistent).

    Whole received buffers at a time (the boards send 8 000–40 000 frames/s): a walk over
    the frames decides frame by frame exactly as the frame-by-frame parser
    (:class:`ScalarFrameParser`) did — the same frames and counts, whatever the split points
    of the stream (tests/test_devices_parser.py) — checking a header and one CRC-32 per
    frame in C calls, and the payloads of all the good frames are decoded afterwards per
    kind in one numpy call each (raw lines: one copy into one array; one-peak frames: one
    gather), instead of a copy, a ``frombuffer`` and an ``astype`` per frame.  The
    header-check and payload-consistency tests run in the walk on plain integers.  An
    incomplete tail waits in ``buf`` for the next read.
    """

    def __init__(self) -> None:
        self.buf = bytearray()
        self.stats: Counter[str] = Counter()

    def _header_at(self, i: int) -> tuple | None:
        """The unpacked header at ``i`` if it is complete and its check is right."""
        buf = self.buf
        if len(buf) - i < HEADER_SIZE:
            return None
        h = HEADER.unpack_from(buf, i)
        if crc16(memoryview(buf)[i + 4:i + 24]) != h[9] or h[8] > MAX_PAYLOAD:
            return None
        return h

    def _next_valid_header(self, start: int, end: int) -> int:
        buf = self.buf
        j = buf.find(SYNC, start, end)
        while j >= 0:
            if self._header_at(j) is not None:
                return j
            j = buf.find(SYNC, j + 1, end)
        return -1

    def feed(self, data: bytes) -> list[Message]:
        return self.feed_batch(data).messages()

    def feed_batch(self, data: bytes) -> Batch:
        buf = self.buf
        buf += data
        stats = self.stats
        pos = 0
        n = len(buf)
        mv = memoryview(buf)
        unpack_header, crc_hqx, zcrc = HEADER.unpack_from, binascii.crc_hqx, zlib.crc32
        crc_at = _CRC32.unpack_from
        find = buf.find
        heads: list[tuple] = []               # the good frames' headers ...
        starts: list[int] = []                # ... and payload offsets
        garbage = 0
        while True:
            i = find(SYNC, pos)
            if i < 0:
                keep = max(pos, n - 3)        # a sync word may be split across reads
                garbage += keep - pos
                pos = keep
                break
            if i > pos:
                garbage += i - pos
                pos = i
            if n - i < HEADER_SIZE:
                break                                   # wait for the rest of the header
            h = unpack_header(buf, i)
            plen = h[8]
            if crc_hqx(mv[i + 4:i + 24], 0xFFFF) != h[9] or plen > MAX_PAYLOAD:
                stats["bad_header"] += 1
                pos = i + 1
                continue
            end = i + HEADER_SIZE + plen + TRAILER_SIZE
            if end > n:
                j = self._next_valid_header(i + 4, n)
                if j >= 0:                              # the next frame began early
                    stats["truncated"] += 1
                    pos = j
                    continue
                break                                   # wait for the rest of the frame
            if zcrc(mv[i + 4:end - 4]) != crc_at(buf, end - 4)[0]:
                # a sync word inside the frame means it was cut short and the next
                # frame began there (12-bit pixel data cannot contain A5 5A C3 3C)
                j = find(SYNC, i + 4, end)
                if j >= 0:
                    stats["truncated"] += 1
                    pos = j
                else:
                    stats["crc_error"] += 1
                    pos = end
                continue
            ft, mode, nit = h[1], h[3], h[7]
            if ft == T_DATA:
                ok = (plen == 2 * nit) if mode == MODE_RAW else \
                    (plen == 8 * nit) if mode == MODE_PEAKS else False
            else:
                ok = ft in (T_ACK, T_COMMAND) and plen == 8
            if ok:
                heads.append(h)
                starts.append(i + HEADER_SIZE)
            else:
                stats["bad_payload"] += 1
            pos = end
        stats["garbage_bytes"] += garbage
        stats["frames"] += len(heads)
        if heads:
            _, ft, cam, mode, flags, counter, t_us, nit, _, _ = zip(*heads)
            out = Batch(ft, cam, mode, flags, counter, t_us, _payloads(buf, heads, starts))
        else:
            out = _EMPTY
        mv.release()
        if pos:
            del buf[:pos]
        return out

    def pending(self) -> int:
        """Bytes held waiting for the rest of a frame."""
        return len(self.buf)


def _payloads(buf: bytearray, heads: list[tuple], starts: list[int]) -> list:
    """The decoded payloads of good frames (headers ``heads``, payload offsets ``starts``):
    raw lines of one length as rows of one array, one-peak frames from one gather, the
    rest frame by frame."""
    g = len(heads)
    h0 = heads[0]
    if h0[1] == T_DATA and h0[3] == MODE_RAW and all(
            h[1] == T_DATA and h[3] == MODE_RAW and h[7] == h0[7] for h in heads):
        if g == 1:
            return [np.frombuffer(buf, "<u2", h0[7], starts[0]).copy()]
        return list(_rows(buf, starts, 2 * h0[7]).view("<u2"))     # a raw-mode batch
    out: list = [None] * g
    raw: dict[int, list[int]] = {}
    one: list[int] = []
    for j, h in enumerate(heads):
        if h[1] != T_DATA:
            op, status, _, value = _CMD.unpack_from(buf, starts[j])
            out[j] = (op, status, value)
        elif h[3] == MODE_RAW:
            raw.setdefault(h[7], []).append(j)
        elif h[7] == 0:
            out[j] = NO_PEAKS
        elif h[7] == 1:
            one.append(j)
        else:
            rec = np.frombuffer(buf, _PEAK, h[7], starts[j])
            p = np.empty((h[7], 3))
            p[:, 0] = rec["pos"] / 65536.0
            p[:, 1] = rec["amp"]
            p[:, 2] = rec["width"] / 256.0
            out[j] = p
            del rec
    for width, idx in raw.items():
        for j, row in zip(idx, _rows(buf, [starts[j] for j in idx], 2 * width).view("<u2")):
            out[j] = row
    if 0 < len(one) <= 8:                    # a few frames: without numpy's overheads
        for j in one:
            pos, amp, width = _ONE_PEAK.unpack_from(buf, starts[j])
            out[j] = np.array([[pos / 65536.0, float(amp), width / 256.0]])
    elif one:
        rec = _rows(buf, [starts[j] for j in one], _PEAK.itemsize).view(_PEAK)[:, 0]
        p = np.empty((len(one), 1, 3))
        p[:, 0, 0] = rec["pos"] / 65536.0
        p[:, 0, 1] = rec["amp"]
        p[:, 0, 2] = rec["width"] / 256.0
        for j, row in zip(one, p):
            out[j] = row
    return out


VectorFrameParser = FrameParser


class ScalarFrameParser:
    """The frame-by-frame parser (one ``find``, header unpack, two CRC calls and a payload
    decode per frame, in Python) that :class:`FrameParser` replaced: kept as the reference
    the vectorised parser is tested against (tests/test_devices_parser.py) and as the
    "before" of ``benchmarks/bench_devices.py``.  Same ``feed``/``stats``/``pending``."""

    def __init__(self) -> None:
        self.buf = bytearray()
        self.stats: Counter[str] = Counter()

    def _header_at(self, i: int) -> tuple | None:
        """The unpacked header at ``i`` if it is complete and its check is right."""
        buf = self.buf
        if len(buf) - i < HEADER_SIZE:
            return None
        h = HEADER.unpack_from(buf, i)
        if crc16(memoryview(buf)[i + 4:i + 24]) != h[9] or h[8] > MAX_PAYLOAD:
            return None
        return h

    def _next_valid_header(self, start: int, end: int) -> int:
        """Index of the first sync word in ``[start, end)`` followed by a valid header, or -1."""
        buf = self.buf
        j = buf.find(SYNC, start, end)
        while j >= 0:
            if self._header_at(j) is not None:
                return j
            j = buf.find(SYNC, j + 1, end)
        return -1

    def feed(self, data: bytes) -> list[Message]:
        buf = self.buf
        buf += data
        out: list[Message] = []
        stats = self.stats
        pos = 0
        n = len(buf)
        mv = memoryview(buf)
        unpack_header, crc_hqx, zcrc = HEADER.unpack_from, binascii.crc_hqx, zlib.crc32
        good = 0
        while True:
            i = buf.find(SYNC, pos)
            if i < 0:
                keep = max(pos, n - 3)   # a sync word may be split across reads
                stats["garbage_bytes"] += keep - pos
                pos = keep
                break
            if i > pos:
                stats["garbage_bytes"] += i - pos
                pos = i
            if n - i < HEADER_SIZE:
                break                                   # wait for the rest of the header
            h = unpack_header(buf, i)
            if crc_hqx(mv[i + 4:i + 24], 0xFFFF) != h[9] or h[8] > MAX_PAYLOAD:
                stats["bad_header"] += 1
                pos = i + 1
                continue
            plen = h[8]
            total = HEADER_SIZE + plen + TRAILER_SIZE
            if n - i < total:
                j = self._next_valid_header(i + 4, n)
                if j >= 0:                              # the next frame began early
                    stats["truncated"] += 1
                    pos = j
                    continue
                break                                   # wait for the rest of the frame
            end = i + total
            (crc,) = _CRC32.unpack_from(buf, end - 4)
            if zcrc(mv[i + 4:end - 4]) != crc:
                # a sync word inside the frame means it was cut short and the next
                # frame began there (12-bit pixel data cannot contain A5 5A C3 3C)
                j = buf.find(SYNC, i + 4, end)
                if j >= 0:
                    stats["truncated"] += 1
                    pos = j
                else:
                    stats["crc_error"] += 1
                    pos = end
                continue
            try:
                payload = _decode_payload(h[1], h[3], h[7], bytes(buf[i + HEADER_SIZE:end - 4]))
            except ValueError:
                stats["bad_payload"] += 1
                pos = end
                continue
            out.append(Message(h[1], h[2], h[3], h[4], h[5], h[6], payload))
            good += 1
            pos = end
        mv.release()
        stats["frames"] += good
        if pos:
            del buf[:pos]
        return out

    def pending(self) -> int:
        """Bytes held waiting for the rest of a frame."""
        return len(self.buf)


_HEAD24 = np.dtype([("sync", "S4"), ("type", "u1"), ("cam", "u1"), ("mode", "u1"),
                    ("flags", "u1"), ("counter", "<u4"), ("t", "<u8"), ("n", "<u2"),
                    ("len", "<u2")])


def _encode_many(ftype: int, camera: int, mode: int, flags, counters, t_us, n_items,
                 payload: np.ndarray, plen) -> bytes:
    """Many frames at once (a simulated board's transmit batch) in one buffer: headers and
    payloads (``payload`` (n, L) bytes, the first ``plen[i]`` of row i used) placed by
    numpy, only the two CRCs computed frame by frame (on views of the buffer)."""
    n = len(counters)
    plen = np.broadcast_to(np.asarray(plen, np.int64), (n,))
    size = OVERHEAD + plen
    off = np.zeros(n + 1, np.int64)
    np.cumsum(size, out=off[1:])
    out = np.empty(int(off[-1]), np.uint8)
    h = np.zeros(n, _HEAD24)
    h["sync"] = SYNC
    h["type"], h["cam"], h["mode"] = ftype, camera, mode
    h["flags"] = flags
    h["counter"] = np.asarray(counters, np.int64) & 0xFFFFFFFF
    h["t"] = t_us
    h["n"] = n_items
    h["len"] = plen
    start = off[:-1]
    out[start[:, None] + np.arange(24)] = h.view(np.uint8).reshape(n, 24)
    width = payload.shape[1] if payload.ndim == 2 else 0
    if width:
        if np.all(plen == width):                       # every frame the same size
            body = out.reshape(n, -1)[:, HEADER_SIZE:HEADER_SIZE + width]
            body[...] = payload
        else:
            use = np.arange(width) < plen[:, None]
            idx = start[:, None] + HEADER_SIZE + np.arange(width)
            out[idx[use]] = payload[use]
    mv = memoryview(out)
    crc_hqx, zcrc = binascii.crc_hqx, zlib.crc32
    sl = start.tolist()
    hc = np.array([crc_hqx(mv[i + 4:i + 24], 0xFFFF) for i in sl], "<u2")
    out[start[:, None] + np.arange(24, 26)] = hc.view(np.uint8).reshape(n, 2)
    ends = (off[1:] - TRAILER_SIZE).tolist()
    cc = np.array([zcrc(mv[i + 4:e]) for i, e in zip(sl, ends)], "<u4")
    out[off[1:, None] - TRAILER_SIZE + np.arange(4)] = cc.view(np.uint8).reshape(n, 4)
    mv.release()
    return out.tobytes()


def encode_raw_many(camera: int, counters, t_us, lines: np.ndarray, flags) -> bytes:
    """Raw frames for every row of ``lines`` (n, pixels); equal to joining :func:`encode_raw`."""
    lines = np.ascontiguousarray(lines, dtype="<u2")
    n, px = lines.shape
    return _encode_many(T_DATA, camera, MODE_RAW, flags, counters, t_us, px,
                        lines.view(np.uint8).reshape(n, 2 * px), 2 * px)


def encode_peaks_many(camera: int, counters, t_us, peaks: np.ndarray, has: np.ndarray,
                      flags) -> bytes:
    """At most one peak per frame: ``peaks`` (n, 3), ``has`` (n,) bool; equal to joining
    :func:`encode_peaks` of the rows (or of an empty list where ``has`` is false)."""
    peaks = np.asarray(peaks, float).reshape(-1, 3)
    rec = np.empty(len(peaks), _PEAK)
    rec["pos"] = np.clip(np.round(peaks[:, 0] * 65536.0), 0, 2**32 - 1)
    rec["amp"] = np.clip(np.round(peaks[:, 1]), 0, 65535)
    rec["width"] = np.clip(np.round(peaks[:, 2] * 256.0), 0, 65535)
    has = np.asarray(has, bool)
    return _encode_many(T_DATA, camera, MODE_PEAKS, flags, counters, t_us,
                        has.astype(np.uint16), rec.view(np.uint8).reshape(len(rec), -1),
                        _PEAK.itemsize * has)
