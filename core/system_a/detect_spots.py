"""``detect spots``: laser spots of the wall cameras' image files, identified by beam.

The chain behind ``posemeter detect spots RIG.json IMAGES.h5 [IMAGES.h5 ...]``
(INTERFACES.md): the rig names the camera of each spot and gives ``spot_start``; one
:class:`core.system_a.spots.SpotTracker` per camera follows that camera's spots
through its frames (two passes: the first learns the fixed wall); frames of the
cameras are paired by their equal trigger times.  The result holds one row per spot
per sample in which all four spots were found.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.io.errors import InputError
from core.io.fileio import json_get, read_json
from core.system_a.spots import SpotParams, track_spots
from core.system_a.wallimages import WallImages, check_paired

SPOT_IDS = (1, 2, 3, 4)


@dataclass(frozen=True)
class SpotRig:
    """What spot detection needs of a System A rig: camera names, the camera of each
    spot, each spot's approximate pixel position in the first frame."""

    cameras: tuple[str, ...]
    spot_camera: dict
    start: dict


@dataclass(frozen=True)
class SpotTable:
    """Detections, one row per spot per kept sample: ``t`` s, ``spot`` 1–4, ``u``, ``v``
    px, ``amplitude`` (grey levels above the wall, of the fitted Gaussian),
    ``sigma_major``, ``sigma_minor`` px, ``angle`` deg, ``saturated`` pixels; and
    ``n_samples`` in all, ``missing`` {spot: samples in which it was not found}."""

    columns: dict
    n_samples: int
    missing: dict

    @property
    def n_kept(self) -> int:
        return len(np.unique(self.columns["t"]))


def read_spot_rig(path: str) -> SpotRig:
    """Cameras, ``spots`` and ``spot_start`` of RIG.json (the ``measure beams`` rig)."""
    rig = read_json(path)
    cams = json_get(rig, "cameras", path, "object")
    if not cams:
        raise InputError("'cameras' is empty; at least one camera is needed", path)
    spots = json_get(rig, "spots", path, "object")
    start_obj = rig.get("spot_start")
    if not isinstance(start_obj, dict):
        raise InputError("no 'spot_start' object; detect spots needs {\"1\": [u, v], ..., "
                         "\"4\": [u, v]}, each spot's pixel position (within 40 px) in the "
                         "first frame", path)
    spot_camera, start = {}, {}
    for k in SPOT_IDS:
        key = str(k)
        if key not in spots:
            raise InputError(f"'spots' must name the camera of spots 1-4; spot {k} is missing",
                             path)
        if spots[key] not in cams:
            raise InputError(f"spot {k} names camera {spots[key]!r}, which 'cameras' does not "
                             "define", path)
        if key not in start_obj:
            raise InputError(f"'spot_start' has no position for spot {k}; [u, v] in pixels is "
                             "needed for each of spots 1-4", path)
        uv = json_get(start_obj, key, path, "array", (2,), where="spot_start")
        spot_camera[k], start[k] = spots[key], uv
    return SpotRig(tuple(cams), spot_camera, start)


def match_files(rig: SpotRig, files: list[WallImages], rig_path: str) -> dict[str, WallImages]:
    """The file of each camera that has spots; bad input when a file's ``camera`` is not
    in the rig or has no spots, when two files name one camera, or when a camera with
    spots has no file.  Also checks the frame pairing and ``spot_start`` in the image."""
    by_cam: dict[str, WallImages] = {}
    used = set(rig.spot_camera.values())
    for f in files:
        if f.camera not in rig.cameras:
            raise InputError(f"attribute 'camera' is {f.camera!r}, which the rig's 'cameras' "
                             f"does not define ({', '.join(rig.cameras)}; {rig_path})", f.path)
        if f.camera not in used:
            raise InputError(f"camera {f.camera!r} has no spots in the rig's 'spots' "
                             f"({rig_path}); give the files of the cameras that see spots",
                             f.path)
        if f.camera in by_cam:
            raise InputError(f"camera {f.camera!r} is also in {by_cam[f.camera].path}; one file "
                             "per wall camera is needed", f.path)
        by_cam[f.camera] = f
    for k, cam in sorted(rig.spot_camera.items()):
        if cam not in by_cam:
            raise InputError(f"no image file for camera {cam!r} (spot {k}); give one IMAGES.h5 "
                             "per wall camera, its attribute 'camera' naming it", rig_path)
    check_paired(list(by_cam.values()))
    for k, cam in rig.spot_camera.items():
        H, W = by_cam[cam].shape
        u, v = rig.start[k]
        if not (-0.5 <= u <= W - 0.5 and -0.5 <= v <= H - 0.5):
            raise InputError(f"spot_start of spot {k} is ({u:g}, {v:g}), outside camera "
                             f"{cam!r}'s {W}x{H} image", rig_path)
    return by_cam


def detect_spots(rig: SpotRig, by_cam: dict[str, WallImages],
                 params: SpotParams | None = None, passes: int = 2, progress=None) -> SpotTable:
    """Track every camera's spots through its frames; keep the samples in which all
    four spots are found.  ``progress(k)`` is called with the number of frames done (of
    ``passes × frames × cameras``)."""
    ref = next(iter(by_cam.values()))
    n = len(ref)
    t = ref.t
    uv = np.full((n, 4, 2), np.nan)
    extra = np.full((n, 4, 5), np.nan)
    done = [0]

    def frames_of(f):
        for fr in f.frames():
            yield fr
            done[0] += 1
            if progress and done[0] % 16 == 0:
                progress(done[0])

    for cam, f in by_cam.items():
        ids = [k for k in SPOT_IDS if rig.spot_camera[k] == cam]
        dets = track_spots(lambda f=f: frames_of(f), {k: rig.start[k] for k in ids},
                           params or SpotParams(),
                           passes)
        for j, k in enumerate(ids):
            uv[:, k - 1] = [d.uv[j] for d in dets]
            extra[:, k - 1] = [(d.amplitude[j], d.sigma[j, 0], d.sigma[j, 1],
                                np.degrees(d.angle[j]), d.saturated[j]) for d in dets]
    found = np.all(np.isfinite(uv), axis=2)              # (n, 4)
    keep = np.all(found, axis=1)
    missing = {k: int(np.sum(~found[:, k - 1])) for k in SPOT_IDS if np.any(~found[:, k - 1])}
    m = int(keep.sum())
    cols = {"t": np.repeat(t[keep], 4), "spot": np.tile(np.arange(1, 5), m),
            "u": uv[keep, :, 0].ravel(), "v": uv[keep, :, 1].ravel()}
    for i, name in enumerate(("amplitude", "sigma_major", "sigma_minor", "angle", "saturated")):
        cols[name] = extra[keep, :, i].ravel()
    cols["saturated"] = cols["saturated"].astype(int)
    return SpotTable(cols, n, missing)
