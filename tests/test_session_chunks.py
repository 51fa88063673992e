"""Chunks made by core.session.chunks: exactly what HDF5's shuffle + deflate filters read."""

from __future__ import annotations

import zlib

import h5py
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from core.session import SessionRecorder, read_session
from core.session.chunks import deflate_shuffled, inflate_shuffled, shuffled_planes

DTYPES = st.sampled_from([np.uint8, np.uint16, np.int16, np.uint32, np.int64, np.float32,
                          np.float64, ">u2"])


@settings(max_examples=60, deadline=None)
@given(hnp.arrays(DTYPES, hnp.array_shapes(min_dims=1, max_dims=3, max_side=40)))
def test_round_trip_is_exact_for_any_dtype_and_shape(a):
    out = inflate_shuffled(deflate_shuffled(a), a.dtype, a.shape)
    assert out.dtype == a.dtype and out.shape == a.shape
    assert out.tobytes() == a.tobytes()          # bit for bit (NaN payloads included)


def test_stream_is_one_zlib_stream_of_the_hdf5_shuffle_layout():
    rng = np.random.default_rng(1)
    a = rng.normal(150, 3, (256, 2048)).astype(np.uint16)
    raw = zlib.decompress(deflate_shuffled(a))   # any inflate reads it, Adler-32 checked
    b = a.reshape(-1).view(np.uint8).reshape(-1, 2)
    assert raw == b[:, 0].tobytes() + b[:, 1].tobytes()
    assert [p.tobytes() for p in shuffled_planes(a)] == [b[:, 0].tobytes(), b[:, 1].tobytes()]


def test_noise_plane_stored_and_constant_plane_deflated():
    # a line CCD's dark level with noise over the whole low byte: the high byte is
    # constant, the low byte is noise
    rng = np.random.default_rng(2)
    a = rng.integers(256, 512, (256, 2048)).astype(np.uint16)
    n = a.size
    size = len(deflate_shuffled(a))
    assert n < size < 1.05 * n                   # low plane stored (n bytes), high ≈ nothing
    noise = rng.integers(0, 65536, a.shape).astype(np.uint16)
    assert len(deflate_shuffled(noise)) < 1.01 * noise.nbytes   # never much larger


def test_damaged_stream_is_refused():
    a = np.arange(256 * 2048, dtype=np.uint16).reshape(256, 2048) % 1000
    data = bytearray(deflate_shuffled(a))
    data[len(data) // 2] ^= 0x40
    try:
        out = inflate_shuffled(bytes(data), a.dtype, a.shape)
    except (zlib.error, ValueError):
        return
    raise AssertionError(f"a damaged chunk was read ({np.sum(out != a)} values differ)")


def test_recorder_chunks_read_back_by_hdf5_with_a_partial_last_chunk(tmp_path):
    p = tmp_path / "s.h5"
    rng = np.random.default_rng(3)
    lines = rng.normal(150, 3, (1000, 2048)).astype(np.uint16)   # chunks of 256 rows
    rec = SessionRecorder(p, "toy", flush_interval=None)
    for k in range(0, 1000, 37):
        rec.append("streams", "line_a", {"t": np.arange(k, min(k + 37, 1000)) * 1e-3,
                                         "signal": lines[k:k + 37]}, units={"signal": "DN"})
        if k % 5 == 0:
            rec.flush()
    rec.close()
    with h5py.File(p, "r") as f:
        ds = f["entry/streams/line_a/signal"]
        assert ds.compression == "gzip" and ds.shuffle and ds.chunks == (256, 2048)
        np.testing.assert_array_equal(ds[()], lines)       # HDF5's own filters read them
        assert ds.id.get_num_chunks() == 4                 # 3 whole + the padded edge one
    s = read_session(p)
    np.testing.assert_array_equal(s.streams["line_a"]["signal"], lines)


def test_a_wider_integer_append_is_converted_by_hdf5(tmp_path):
    # a later append of int32 rows into a uint16 dataset is not cast blindly: HDF5's
    # conversion and filters write it
    p = tmp_path / "w.h5"
    rec = SessionRecorder(p, "toy", flush_interval=None, chunk_bytes=256 * 2 * 4)
    a = np.arange(4 * 256, dtype=np.uint16).reshape(4, 256)
    rec.append("streams", "x", {"t": np.arange(4.0), "signal": a}, units={"signal": "DN"})
    rec.append("streams", "x", {"t": np.arange(4.0, 8.0), "signal": a.astype(np.int32)},
               units={"signal": "DN"})
    rec.close()
    with h5py.File(p, "r") as f:
        np.testing.assert_array_equal(f["entry/streams/x/signal"][()], np.vstack([a, a]))
