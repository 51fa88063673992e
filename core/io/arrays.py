"""Numeric array inputs: line-CCD signals (``.npy`` or HDF5 dataset ``signals``) and
area-camera image files (PNG/TIFF), checked before any computation sees them."""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np

from core.io.errors import InputError
from core.io.h5 import h5_dataset, open_h5, read_dataset
from core.io.quiet import captured_stderr

SIGNALS_NEED = "a dataset 'signals' of shape (frames, pixels)"
#: an image file claiming more pixels than this is refused before decoding (no area
#: camera has 256 Mpx; OpenCV's own limit is 2^30 and it reports it on stderr)
MAX_IMAGE_PIXELS = 1 << 28


def load_signals(path: str | os.PathLike) -> np.ndarray:
    """Line-CCD signals ``(frames, pixels ≥ 3)`` of any integer or float type, finite."""
    path = str(path)
    p = Path(path)
    if not p.is_file():
        raise InputError("file not found; a .npy file or an HDF5 file with "
                         f"{SIGNALS_NEED} is needed", path)
    with open(p, "rb") as fh:
        magic = fh.read(8)
    if magic.startswith(b"\x93NUMPY"):
        try:
            a = np.load(p, allow_pickle=False)
        except (ValueError, OSError, EOFError) as exc:
            raise InputError(f"not a readable .npy array ({' '.join(str(exc).split())})",
                             path) from None
    elif magic == b"\x89HDF\r\n\x1a\n":
        with open_h5(p, SIGNALS_NEED) as f:
            a = read_dataset(h5_dataset(f, "signals", path, SIGNALS_NEED), path)
    else:
        raise InputError("neither a .npy nor an HDF5 file; give signals as (frames, pixels) "
                         f"in a .npy file or as {SIGNALS_NEED} in an HDF5 file", path)
    a = np.asarray(a)
    if a.dtype.kind not in "iuf":
        raise InputError(f"signals have dtype {a.dtype}; an integer or float array is needed", path)
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 3:
        raise InputError(f"signals have shape {list(a.shape)}; (frames ≥ 1, pixels ≥ 3) is "
                         "needed", path)
    if a.dtype.kind == "f":
        bad = ~np.all(np.isfinite(a), axis=1)
        if bad.any():
            raise InputError(f"frame {int(np.argmax(bad))} holds NaN or infinite values; finite "
                             "samples are needed", path)
    return a


def check_frames(shape, dtype, path: str, name: str = "images") -> None:
    """Area-camera frames ``(frames ≥ 1, H ≥ 3, W ≥ 3)`` of numbers."""
    if len(shape) != 3 or np.dtype(dtype).kind not in "uif":
        raise InputError(f"dataset {name!r} has shape {list(shape)} and type {dtype}; "
                         "numbers of shape (frames, H, W) are needed", path)
    if shape[0] < 1 or shape[1] < 3 or shape[2] < 3:
        raise InputError(f"dataset {name!r} has shape {list(shape)}; at least one frame of "
                         "at least 3×3 pixels is needed", path)


def _png_size(head: bytes) -> tuple[int, int] | None:
    if head[:8] == b"\x89PNG\r\n\x1a\n" and len(head) >= 24 and head[12:16] == b"IHDR":
        return struct.unpack(">II", head[16:24])
    return None


def read_image(path: str | os.PathLike) -> np.ndarray:
    """One PNG/TIFF image as a 2-D grey array (colour converted), or InputError; the
    decoder's own messages never reach stderr."""
    import cv2
    spath = str(path)
    p = Path(spath)
    if not p.is_file():
        raise InputError("file not found; a PNG or TIFF image is needed", spath)
    with open(p, "rb") as fh:
        head = fh.read(32)
    size = _png_size(head)
    if size is not None and size[0] * size[1] > MAX_IMAGE_PIXELS:
        raise InputError(f"the PNG header claims {size[0]}×{size[1]} pixels; an image of at "
                         f"most {MAX_IMAGE_PIXELS} pixels is needed", spath)
    with captured_stderr() as said:
        try:
            img = cv2.imread(spath, cv2.IMREAD_UNCHANGED)
        except cv2.error as exc:
            img, err = None, " ".join(str(exc).split())
        else:
            err = ""
    if img is None:
        why = err or said.first_line()
        raise InputError("not a readable image" + (f" ({why})" if why else "")
                         + "; a PNG or TIFF file is needed", spath)
    if img.ndim == 3:
        img = (cv2.cvtColor(np.ascontiguousarray(img[..., :3]), cv2.COLOR_BGR2GRAY)
               if img.shape[2] >= 3 else img[..., 0])
    if img.ndim != 2 or img.shape[0] < 3 or img.shape[1] < 3:
        raise InputError(f"image of shape {list(img.shape)}; a 2-D image of at least 3×3 "
                         "pixels is needed", spath)
    if img.dtype.kind == "f" and not np.all(np.isfinite(img)):
        raise InputError("the image holds NaN or infinite values", spath)
    return img
