"""Files of the near segment: observations ``OBS.csv``, area-camera images, and the input
set ``simulate near`` writes (``INTERFACES.md``, "System B — near segment")."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from core.io.arrays import check_frames, read_image
from core.io.errors import InputError
from core.io.fileio import read_table, write_json, write_table
from core.io.h5 import h5_dataset, open_h5, read_dataset
from core.near.pnp import target_json  # noqa: F401  (TARGET.json; with "ids" for track)


def read_observations(path, target):
    """``OBS.csv`` (``frame,point,u,v[,t]``) → ``(frames (F,), uv (F, n, 2), times (F,)|None)``
    with NaN where a point was not observed."""
    tab = read_table(path, ["frame", "point", "u", "v"], numeric=["frame", "u", "v", "t"],
                     optional=["t"], integer=["frame"])
    index = target.index()
    names = tab["point"]
    uniq, inv_names = np.unique(names, return_inverse=True)
    idx = np.array([index.get(str(n), -1) for n in uniq], int)[inv_names]
    bad = np.flatnonzero(idx < 0)
    if bad.size:
        known = ", ".join(target.names)
        raise tab.error(f"point {str(names[bad[0]])!r} is not a point of the target; the target "
                        f"has {known}", int(bad[0]))
    fr = tab["frame"].astype(np.int64)
    neg = np.flatnonzero(fr < 0)
    if neg.size:
        raise tab.error("frame numbers start at 0; a negative frame is not allowed", int(neg[0]))
    frames, inv = np.unique(fr, return_inverse=True)
    key = inv * len(target.names) + idx
    order = np.argsort(key, kind="stable")
    dup = np.flatnonzero(np.diff(key[order]) == 0)
    if dup.size:
        row = int(order[dup[0] + 1])
        raise tab.error(f"point {str(names[row])!r} appears twice in frame {fr[row]}; one "
                        "observation per point and frame is needed", row)
    uv = np.full((len(frames), len(target.names), 2), np.nan)
    uv[inv, idx, 0] = tab["u"]
    uv[inv, idx, 1] = tab["v"]
    times = None
    if "t" in tab:
        times = np.full(len(frames), np.nan)
        times[inv] = tab["t"]
    return frames, uv, times



IMAGES_NEED = "a dataset 'images' of shape (frames, H, W)"


class _H5Frames:
    """Frames of an HDF5 dataset ``images`` read in blocks (the file may exceed memory);
    the dataset must be stored in the file (no group, dangling or external link) and
    hold at least one frame of at least 3×3 numbers (:mod:`core.io.h5`)."""

    def __init__(self, path: Path, block: int = 64):
        self.path, self.block = path, block
        self.file = open_h5(path, IMAGES_NEED)
        try:
            self.ds = h5_dataset(self.file, "images", str(path), IMAGES_NEED)
            check_frames(self.ds.shape, self.ds.dtype, str(path))
        except InputError:
            self.file.close()
            raise

    def __len__(self) -> int:
        return int(self.ds.shape[0])

    def __iter__(self):
        for i in range(0, len(self), self.block):
            arr = read_dataset(self.ds, str(self.path), np.s_[i:i + self.block])
            if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
                raise InputError("dataset 'images' holds NaN or infinite values", str(self.path))
            yield from arr

    def close(self) -> None:
        self.file.close()


def load_images(paths):
    """HDF5 file with dataset ``images`` (F, H, W) (read in blocks), or one or more
    PNG/TIFF files (:func:`core.io.arrays.read_image`); returns a sized iterable of 2-D
    frames (close it when done if it has a ``close``)."""
    paths = list(paths)
    first = Path(paths[0])
    if not first.exists():
        raise InputError("file not found; give an HDF5 file with a dataset 'images' or "
                         "image files", str(first))
    if len(paths) == 1 and first.suffix.lower() in (".h5", ".hdf5", ".hdf"):
        return _H5Frames(first)
    out = []
    for p in paths:
        img = read_image(p)
        if out and img.shape != out[0].shape:
            raise InputError(f"image size {img.shape[::-1]} differs from the first image's "
                             f"{out[0].shape[::-1]}; all images must have one size", str(p))
        out.append(img)
    return out



def _write_h5_images(path: Path, images, frames) -> None:
    import h5py

    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as f:
            f.create_dataset("images", data=images, compression="gzip", compression_opts=1)
            f.create_dataset("frames", data=frames)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_near_simulation(sim, d: Path) -> list[str]:
    """Write a :class:`core.near.sim.NearSimulation` into directory ``d`` as the near
    commands' input files; returns the names written."""
    deg = np.degrees
    write_json(d / "camera.json", sim.camera.as_json())
    write_json(d / "target.json", target_json(sim.target, "ids"))
    F, n = sim.uv.shape[:2]
    fr = np.repeat(np.arange(F), n)
    names = np.tile(np.array(sim.target.names), F)
    write_table(d / "obs.csv", {"frame": fr, "point": names, "u": sim.uv[..., 0].ravel(),
                                "v": sim.uv[..., 1].ravel(), "t": np.repeat(sim.time, n)})
    write_table(d / "truth.csv", {"frame": np.arange(F), "t": sim.time,
                                  **sim.pose.columns(degrees=True),
                                  "distance": sim.distance_mm})
    write_table(d / "tilt.csv", {"t": sim.tilt_time, "pitch": deg(sim.tilt[:, 0]),
                                 "roll": deg(sim.tilt[:, 1])},
                comments=[f"tilt sensor: zero offset pitch {deg(sim.tilt_offset[0]):.4f} deg, "
                          f"roll {deg(sim.tilt_offset[1]):.4f} deg (truth), noise "
                          f"{deg(sim.tilt_sigma):.4f} deg 1 sigma"])
    files = ["camera.json", "target.json", "obs.csv", "truth.csv", "tilt.csv"]
    if len(sim.images):
        _write_h5_images(d / "images.h5", sim.images, sim.image_frames)
        k = len(sim.image_frames)
        write_table(d / "images_truth.csv", {
            "frame": np.repeat(np.arange(k), n), "sim_frame": np.repeat(sim.image_frames, n),
            "point": np.tile(np.array(sim.target.names), k),
            "u": sim.uv_true[sim.image_frames, :, 0].ravel(),
            "v": sim.uv_true[sim.image_frames, :, 1].ravel()})
        files += ["images.h5", "images_truth.csv"]
    return files

