"""The vectorised line-board parser (``FrameParser``) against the frame-by-frame one it
replaced (``ScalarFrameParser``, kept as the reference): on random streams of every frame
kind with every fault the protocol knows — CRC errors, broken headers, frames cut short,
garbage (with forged sync words), lengths beyond the limit, payloads inconsistent with their
header, bad frame types — and random split points, both give the same frames (every field,
every payload value) and the same loss counters; and the split points of the byte stream
do not change what the vectorised parser finds."""

from __future__ import annotations

import struct
import time
import types
from unittest import mock

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from devices import protocol_linecam as P


def _frame(kind: str, k: int, rng: np.random.Generator) -> bytes:
    cam = int(rng.integers(0, 3))
    if kind == "raw":
        px = int(rng.choice([0, 1, 7, 64, 2048]))
        return P.encode_raw(cam, k, 10 * k, rng.integers(0, 4096, px).astype(np.uint16),
                            P.strobe_flags(int(rng.integers(-1, 8)) if rng.random() < .8 else None,
                                           bool(rng.random() < .1)))
    if kind == "peaks":
        n = int(rng.choice([0, 1, 1, 1, 2, 3]))
        pk = np.column_stack([rng.uniform(0, 2047, n), rng.uniform(0, 4095, n),
                              rng.uniform(0, 20, n)])
        return P.encode_peaks(cam, k, 7 * k + 2**40, pk, P.strobe_flags(k % 4))
    if kind == "ack":
        return P.encode_ack(cam, k, int(rng.integers(1, 8)), int(rng.integers(0, 4)),
                            int(rng.integers(0, 2**32)))
    return P.encode_command(cam, k, int(rng.integers(1, 8)), int(rng.integers(0, 2**32)))


def _reheader(b: bytearray) -> None:
    """Recompute both CRCs after editing header fields (a well-formed lie)."""
    struct.pack_into("<H", b, 24, P.crc16(bytes(b[4:24])))
    b[-4:] = struct.pack("<I", P.crc32(bytes(b[4:-4])))


def _spoil(fr: bytes, fault: str, rng: np.random.Generator) -> bytes:
    b = bytearray(fr)
    if fault == "crc" and len(b) > P.OVERHEAD:
        b[P.HEADER_SIZE + int(rng.integers(0, len(b) - P.OVERHEAD))] ^= 0xFF
    elif fault == "crc":
        b[-1] ^= 0x01
    elif fault == "header":
        b[int(rng.integers(4, 26))] ^= 1 << int(rng.integers(0, 8))
    elif fault == "truncate":
        b = b[: int(rng.integers(1, len(b)))]
    elif fault == "oversize":
        struct.pack_into("<H", b, 22, P.MAX_PAYLOAD + 1 + int(rng.integers(0, 1000)))
        struct.pack_into("<H", b, 24, P.crc16(bytes(b[4:24])))
    elif fault == "n_items":                          # CRCs right, payload inconsistent
        struct.pack_into("<H", b, 20, (struct.unpack_from("<H", b, 20)[0] + 1) & 0xFFFF)
        _reheader(b)
    elif fault == "type":
        b[4] = int(rng.choice([0x00, 0x03, 0x7F]))
        _reheader(b)
    elif fault == "mode":
        if b[4] == P.T_DATA:
            b[6] = 0x05
            _reheader(b)
    return bytes(b)


def _garbage(rng: np.random.Generator) -> bytes:
    g = bytearray(rng.integers(0, 256, int(rng.integers(1, 60)), dtype=np.uint8).tobytes())
    if rng.random() < 0.5:                            # a forged sync word, maybe a header
        at = int(rng.integers(0, len(g) + 1))
        g[at:at] = P.SYNC + (bytes(rng.integers(0, 256, 22, dtype=np.uint8))
                             if rng.random() < 0.5 else b"")
    return bytes(g)


FAULTS = ["crc", "header", "truncate", "oversize", "n_items", "type", "mode"]


def _stream(seed: int, n: int, fault_rate: float) -> bytes:
    rng = np.random.default_rng(seed)
    parts = []
    for k in range(n):
        fr = _frame(str(rng.choice(["raw", "raw", "peaks", "peaks", "ack", "command"])), k, rng)
        if rng.random() < fault_rate:
            fr = _spoil(fr, str(rng.choice(FAULTS)), rng)
        if rng.random() < fault_rate / 2:
            parts.append(_garbage(rng))
        parts.append(fr)
    return b"".join(parts)


def _run(parser, stream: bytes, cuts) -> list:
    out, pos = [], 0
    for c in cuts:
        out += parser.feed(stream[pos:pos + c])
        pos += c
    out += parser.feed(stream[pos:])
    return out


def _same(a: list, b: list) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x[:6] == y[:6]
        assert type(x.counter) is int and type(x.t_us) is int
        if isinstance(x.payload, tuple):
            assert x.payload == y.payload
        else:
            assert x.payload.dtype == y.payload.dtype and x.payload.shape == y.payload.shape
            np.testing.assert_array_equal(x.payload, y.payload)


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 40), st.sampled_from([0.0, 0.1, 0.4, 1.0]),
       st.lists(st.integers(1, 9000), max_size=15))
def test_vectorised_parser_equals_the_frame_by_frame_one(seed, n, fault_rate, cuts):
    stream = _stream(seed, n, fault_rate)
    ref, new = P.ScalarFrameParser(), P.FrameParser()
    _same(_run(new, stream, cuts), _run(ref, stream, cuts))
    assert +new.stats == +ref.stats
    assert new.pending() == ref.pending() and bytes(new.buf) == bytes(ref.buf)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 30),
       st.lists(st.integers(1, 6000), max_size=20))
def test_split_points_do_not_change_the_frames(seed, n, cuts):
    """Intact frames and garbage between them (no frame cut short, which a split can hide:
    a truncated frame is only recognised once the bytes after it are in): whatever the
    split points, the same frames and the same counts as the stream in one piece."""
    rng = np.random.default_rng(seed)
    parts = []
    for k in range(n):
        if rng.random() < 0.2:
            g = bytearray(rng.integers(0, 256, int(rng.integers(1, 40)), dtype=np.uint8).tobytes())
            parts.append(bytes(x if x != 0xA5 else 0 for x in g))
        fr = _frame(str(rng.choice(["raw", "peaks", "ack"])), k, rng)
        parts.append(_spoil(fr, "crc", rng) if rng.random() < 0.1 else fr)
    stream = b"".join(parts)
    whole, split = P.FrameParser(), P.FrameParser()
    _same(_run(split, stream, cuts), whole.feed(stream))
    assert +split.stats == +whole.stats
    assert split.stats["frames"] + split.stats["crc_error"] == n


def test_raw_lines_of_a_batch_share_one_array_and_are_not_views_of_the_buffer():
    lines = np.arange(3 * 2048).reshape(3, 2048) % 4096
    stream = b"".join(P.encode_raw(0, k, k, lines[k]) for k in range(3))
    p = P.FrameParser()
    b = p.feed_batch(stream)
    assert len(b) == 3 and list(b.counter) == [0, 1, 2]
    for k in range(3):
        np.testing.assert_array_equal(b.payloads[k], lines[k])
        assert b.payloads[k].dtype == np.uint16 and b.payloads[k].flags.c_contiguous
    p.feed(b"\x00" * 10)                    # the parser's buffer moves on: the lines stay
    np.testing.assert_array_equal(b.payloads[2], lines[2])


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 60), st.sampled_from(["raw", "peaks"]),
       st.lists(st.integers(1, 20000), max_size=10), st.booleans())
def test_board_batch_path_gives_the_frames_of_the_message_path(seed, n, mode, cuts, sync):
    """The driver's batch path (data frames of its board, consecutive counters) makes the
    frames, counters and clock map its message-by-message path makes."""
    from devices import linecam_board as LB
    from devices.linecam_board import LineBoard
    rng = np.random.default_rng(seed)
    k0 = int(rng.integers(0, 2**32 - n))
    stream = b"".join((P.encode_raw(2, k0 + k, 500 * k + 10**9, rng.integers(0, 4096, 64),
                                    P.strobe_flags(k % 4 if k % 5 else None, k % 7 == 0))
                       if mode == "raw" else
                       P.encode_peaks(2, k0 + k, 100 * k, rng.uniform(0, 2000, (k % 3, 3)),
                                      P.strobe_flags(k % 4)))
                      for k in range(n))
    fast = LineBoard("b", port_factory=lambda: None, camera_id=2, clock_sync=sync)
    slow = LineBoard("b", port_factory=lambda: None, camera_id=2, clock_sync=sync)
    slow._stream_frames = lambda b, cam, now: slow._messages(b.messages(), cam, now)
    now = [1.7e9]
    clock = types.SimpleNamespace(time=lambda: now[0], monotonic=time.monotonic)
    got, want, pos = [], [], 0
    with mock.patch.object(LB, "time", clock):
        for c in list(cuts) + [len(stream)]:
            chunk = stream[pos:pos + c]
            pos += c
            now[0] += 0.013 + 20.0 * (c % 2)         # now and then past the clock window
            got += fast._consume(chunk)
            want += slow._consume(chunk)
    assert len(got) == len(want) == n
    for f, g in zip(got, want):
        assert f[:5] == g[:5] and f.meta == g.meta
        np.testing.assert_array_equal(f.data, g.data)
        assert f.data.dtype == g.data.dtype and f.data.shape == g.data.shape
    assert fast.stats == slow.stats and fast._last_counter == slow._last_counter
    assert (fast.clock._cur, fast.clock._prev, fast.clock._start) == \
        (slow.clock._cur, slow.clock._prev, slow.clock._start)
