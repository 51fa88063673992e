"""Wall-camera image files (``IMAGES.h5`` of ``posemeter detect spots``, INTERFACES.md).

One HDF5 file per wall camera: dataset ``images`` (N, H, W) of any integer or float
type (8-, 12- or 16-bit data in integer types), dataset ``t`` (N,) in seconds (the
shared trigger time), and the file attribute ``camera`` naming the camera in the rig.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.io.errors import InputError

#: frames of different cameras belong together when their times differ by at most this (s)
PAIR_TOLERANCE_S = 1e-6


def write_wall_images(path, images, t, camera: str, compression: str | None = "lzf") -> None:
    """Write one camera's frames atomically (temporary file, then rename).  ``images``:
    an (N, H, W) array, or an iterable of N equal 2-D frames (written as they come)."""
    import h5py

    path = Path(path)
    t = np.asarray(t, float)
    it = iter(images)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["camera"] = camera
            ds = None
            n = 0
            for frame in it:
                frame = np.asarray(frame)
                if ds is None:
                    ds = f.create_dataset("images", (len(t),) + frame.shape, frame.dtype,
                                          compression=compression, chunks=(1,) + frame.shape)
                if n >= len(t):
                    raise ValueError("more frames than times")
                ds[n] = frame
                n += 1
            if n != len(t) or ds is None:
                raise ValueError(f"{n} frames for {len(t)} times")
            ts = f.create_dataset("t", data=t)
            ts.attrs["units"] = "s"
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


@dataclass
class WallImages:
    """An open ``IMAGES.h5``: ``camera`` name, ``t`` (N,) s, ``images`` the h5py dataset
    (read frame by frame; iterate with :meth:`frames`)."""

    path: str
    camera: str
    t: np.ndarray
    images: object
    _file: object

    def __len__(self) -> int:
        return len(self.t)

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.images.shape[1:])

    def frames(self, block: int = 32):
        """Frames in order, read in blocks; NaN/∞ in float data is bad input."""
        for i in range(0, len(self), block):
            arr = self.images[i:i + block]
            if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
                raise InputError("dataset 'images' holds NaN or infinite values", self.path)
            yield from arr

    def close(self) -> None:
        self._file.close()


def open_wall_images(path) -> WallImages:
    """Open and check one ``IMAGES.h5``; bad files raise :class:`InputError` naming
    the file and what is needed."""
    import h5py

    path = str(path)
    if not Path(path).exists():
        raise InputError("file not found; an HDF5 file with datasets 'images' and 't' is needed",
                         path)
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise InputError(f"not a readable HDF5 file ({exc})", path) from None
    try:
        cam = f.attrs.get("camera")
        if isinstance(cam, bytes):
            cam = cam.decode("utf-8", "replace")
        if not isinstance(cam, str) or not cam:
            raise InputError("no file attribute 'camera' (a string naming the camera in the "
                             "rig's 'cameras')", path)
        if "images" not in f or not isinstance(f["images"], h5py.Dataset):
            raise InputError("no dataset 'images'; a dataset 'images' (frames, H, W) is needed",
                             path)
        ds = f["images"]
        if ds.ndim != 3 or ds.dtype.kind not in "uif" or min(ds.shape) < 1:
            raise InputError(f"dataset 'images' has shape {list(ds.shape)} and type {ds.dtype}; "
                             "numbers of shape (frames, H, W) are needed", path)
        if ds.shape[1] < 8 or ds.shape[2] < 8:
            raise InputError(f"images of {ds.shape[2]}x{ds.shape[1]} px are too small for spots",
                             path)
        if "t" not in f or not isinstance(f["t"], h5py.Dataset):
            raise InputError("no dataset 't'; the frame times (frames,) in seconds are needed",
                             path)
        t = np.asarray(f["t"][()], float).reshape(-1) if f["t"].dtype.kind in "uif" else None
        if t is None or f["t"].ndim != 1:
            raise InputError("dataset 't' must be numbers of shape (frames,)", path)
        if len(t) != ds.shape[0]:
            raise InputError(f"dataset 't' has {len(t)} times for {ds.shape[0]} frames; one "
                             "time per frame is needed", path)
        if not np.all(np.isfinite(t)):
            raise InputError("dataset 't' holds NaN or infinite times", path)
        if np.any(np.diff(t) <= 0):
            k = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
            raise InputError(f"frame times must increase; frame {k} (t = {t[k]:.9g} s) does not",
                             path)
    except InputError:
        f.close()
        raise
    return WallImages(path, cam, t, ds, f)


def check_paired(files: list[WallImages]) -> None:
    """Every file must have the same frame times (within :data:`PAIR_TOLERANCE_S`)."""
    ref = files[0]
    for w in files[1:]:
        if len(w) != len(ref):
            raise InputError(f"{len(w)} frames, but {ref.path} has {len(ref)}; the wall cameras "
                             "are triggered together, so every file needs the same frame times",
                             w.path)
        d = np.abs(w.t - ref.t)
        if np.any(d > PAIR_TOLERANCE_S):
            k = int(np.flatnonzero(d > PAIR_TOLERANCE_S)[0])
            raise InputError(f"frame {k} is at t = {w.t[k]:.9g} s but {ref.path} frame {k} is at "
                             f"t = {ref.t[k]:.9g} s; frames are paired by equal t (within 1 us)",
                             w.path)
