"""HDF5 chunks compressed by the recorder itself: shuffle + deflate, fast and standard.

The recorder's wide integer rows (raw lines, images) are written as HDF5 chunks with
the two filters every HDF5 reader has, **shuffle** then **deflate** (h5py's
``compression="gzip", shuffle=True``), but the chunks are made here and written with
``write_direct_chunk``:

* **byte planes chosen, not compressed blindly.**  Shuffling splits a chunk of
  ``n`` elements of ``s`` bytes into ``s`` planes of ``n`` bytes (the HDF5 shuffle
  filter's layout).  On a 12-bit line CCD the high byte plane is almost constant
  (deflate shrinks it 250×) and the low plane is sensor noise (deflate saves a
  quarter of it for most of the cost).  Each plane is deflated (level 1, run-length
  strategy) only when a sample of it shrinks at least by half (:data:`WORTH`); else it
  goes into the stream as stored deflate blocks, a copy.  Measured on the simulated
  rig's raw lines (``docs/benchmarks.md``): 1.1 ms per MB and a ratio of 2.0, where
  h5py's LZF + shuffle took 6.9 ms per MB for 1.97 and gzip level 1 13 ms for 2.6.
* **the GIL released.**  ``zlib`` releases the GIL while it deflates, h5py's filters do
  not: the recorder's compression no longer stops the acquiring threads.

The planes' deflate segments are joined into one zlib stream (RFC 1950/1951): each
segment but the last ends with a sync flush (byte-aligned, not final), the last one is
final, and the trailer is the Adler-32 of the whole shuffled chunk.  Any inflate
(HDF5's deflate filter, ``zlib.decompress``) reads it as one stream; its Adler-32 is
the chunk's checksum, so a damaged chunk is reported, not read as wrong numbers.
"""

from __future__ import annotations

import sys
import zlib

import numpy as np

#: a plane is deflated when deflating a sample of it gives at most this fraction of its
#: size; otherwise it is stored (cheaper than deflating noise for a quarter)
WORTH = 0.5
#: bytes of each plane (from its middle) deflated to decide
SAMPLE_BYTES = 16384
#: the zlib stream header: deflate, 32 KiB window, fastest level (RFC 1950 §2.2)
_HEADER = b"\x78\x01"


def shuffled_planes(chunk: np.ndarray) -> list[np.ndarray]:
    """The byte planes of ``chunk`` in HDF5 shuffle order: plane ``j`` holds byte ``j``
    (in memory order) of every element, C order."""
    a = np.ascontiguousarray(chunk)
    s = a.dtype.itemsize
    b = a.reshape(-1).view(np.uint8)
    if s == 1:
        return [b]
    if s == 2:            # 12-bit lines: two shifts beat two strided copies (2× faster)
        v = a.reshape(-1).view(np.uint16)
        lo, hi = v.astype(np.uint8), (v >> 8).astype(np.uint8)
        return [lo, hi] if sys.byteorder == "little" else [hi, lo]
    b = b.reshape(-1, s)
    return [np.ascontiguousarray(b[:, j]) for j in range(s)]


def _worth_deflating(plane: np.ndarray) -> bool:
    n = plane.size
    if n <= SAMPLE_BYTES:
        sample = plane
    else:
        m = (n - SAMPLE_BYTES) // 2
        sample = plane[m:m + SAMPLE_BYTES]
    co = zlib.compressobj(1, zlib.DEFLATED, -15, 8, zlib.Z_RLE)
    out = len(co.compress(sample)) + len(co.flush())
    return out <= WORTH * sample.size


def deflate_shuffled(chunk: np.ndarray) -> bytes:
    """``chunk`` (a whole HDF5 chunk, any integer or float dtype, native byte order) as
    the bytes HDF5's shuffle + deflate filters would store, made by :func:`shuffled_planes`
    and one deflate segment per plane (deflated or stored, see the module docstring).
    ``inflate`` + unshuffle gives ``chunk`` back exactly."""
    planes = shuffled_planes(chunk)
    parts = [_HEADER]
    adler = 1
    for k, p in enumerate(planes):
        if _worth_deflating(p):
            co = zlib.compressobj(1, zlib.DEFLATED, -15, 8, zlib.Z_RLE)
        else:
            co = zlib.compressobj(0, zlib.DEFLATED, -15)
        last = k == len(planes) - 1
        parts.append(co.compress(p))
        parts.append(co.flush(zlib.Z_FINISH if last else zlib.Z_SYNC_FLUSH))
        adler = zlib.adler32(p, adler)
    parts.append(adler.to_bytes(4, "big"))
    return b"".join(parts)


def inflate_shuffled(data: bytes, dtype, shape) -> np.ndarray:
    """The inverse of :func:`deflate_shuffled` (for tests and checks): the chunk of
    ``dtype`` and ``shape``."""
    dt = np.dtype(dtype)
    raw = np.frombuffer(zlib.decompress(data), np.uint8)
    n = int(np.prod(shape, dtype=np.int64))
    if raw.size != n * dt.itemsize:
        raise ValueError(f"chunk inflates to {raw.size} bytes, {n} × {dt.itemsize} expected")
    return np.ascontiguousarray(raw.reshape(dt.itemsize, n).T).view(dt).reshape(shape)
