"""Array inputs (issue 10): HDF5 datasets that are groups or links, empty frames, huge or
broken image headers; one InputError, nothing from the libraries on stderr."""

from __future__ import annotations

import struct
import zlib

import h5py
import numpy as np
import pytest

from core.io.arrays import check_frames, load_signals, read_image
from core.io.errors import InputError


def h5_with(tmp_path, kind, name="signals", fname="s.h5"):
    p = tmp_path / fname
    with h5py.File(p, "w") as f:
        if kind == "group":
            f.create_group(name)
        elif kind == "dangling":
            f[name] = h5py.SoftLink("/nowhere")
        elif kind == "external":
            other = tmp_path / "other.h5"
            with h5py.File(other, "w") as g:
                g["data"] = np.zeros((2, 16))
            f[name] = h5py.ExternalLink(str(other), "/data")
        elif kind == "soft":
            f["real"] = np.ones((2, 16), np.uint16)
            f[name] = h5py.SoftLink("/real")
    return p


@pytest.mark.parametrize("kind,what", [("group", "group, not a dataset"),
                                       ("dangling", "does not exist"),
                                       ("external", "external link")])
def test_signals_that_are_not_a_dataset_in_the_file_are_bad_input(tmp_path, capfd, kind, what):
    p = h5_with(tmp_path, kind)
    with pytest.raises(InputError, match=what) as e:
        load_signals(p)
    assert e.value.file == str(p)
    assert capfd.readouterr().err == ""


def test_a_soft_link_inside_the_file_is_followed(tmp_path):
    a = load_signals(h5_with(tmp_path, "soft"))
    assert a.shape == (2, 16) and a.dtype == np.uint16


@pytest.mark.parametrize("shape", [(3, 0, 0), (0, 8, 8), (3, 8, 0), (3, 2, 8), (8, 8)])
def test_empty_or_tiny_frames_are_bad_input(shape):
    with pytest.raises(InputError, match="shape"):
        check_frames(shape, np.uint8, "x.h5")


def _png(w, h, body=b""):
    def chunk(kind, data):
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0))
            + body)


def test_a_png_header_claiming_60000_squared_pixels_is_bad_input(tmp_path, capfd):
    p = tmp_path / "huge.png"
    p.write_bytes(_png(60000, 60000, b"\x00\x00\x00\x00IEND\xaeB`\x82"))
    with pytest.raises(InputError, match="60000×60000") as e:
        read_image(p)
    assert e.value.file == str(p)
    assert capfd.readouterr().err == ""


@pytest.mark.parametrize("data", [_png(64, 64), _png(64, 64)[:20], b"\x89PNG\r\n\x1a\n",
                                  b"II*\x00" + b"\x00" * 12, b"not an image"])
def test_broken_images_give_one_error_and_no_library_message(tmp_path, capfd, data):
    p = tmp_path / "broken.png"
    p.write_bytes(data)
    with pytest.raises(InputError, match="not a readable image"):
        read_image(p)
    assert capfd.readouterr().err == ""


def test_a_good_png_reads(tmp_path):
    import cv2
    img = (np.arange(48 * 32) % 251).astype(np.uint8).reshape(32, 48)
    p = tmp_path / "ok.png"
    cv2.imwrite(str(p), img)
    np.testing.assert_array_equal(read_image(p), img)
    rgb = np.dstack([img, img, img])
    cv2.imwrite(str(tmp_path / "rgb.png"), rgb)
    np.testing.assert_array_equal(read_image(tmp_path / "rgb.png"), img)
