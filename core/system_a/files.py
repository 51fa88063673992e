"""System A's input files (``INTERFACES.md``, "System A"): FEATURES.csv, COLLINEAR.csv,
CHECK.csv, REPEATS.csv, BEAMS.json, RIG.json, SPOTS.csv (pixels or world) and the
turntable REFERENCE.csv.  Readers check what they read (``InputError`` with file:line)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.io.errors import InputError
from core.io.fileio import json_get, read_json, read_table
from core.system_a import beams as beams_mod
from core.system_a.chain import SPOTS, BeamsRig, rig_from_dict
from core.system_a.crossratio import CollinearSet
from core.system_a.planecal import Features, parse_lines


def read_features(path: str) -> Features:
    """FEATURES.csv: ``id,u,v,X,Y[,lines]``; ids unique; ``lines`` labels split on ``;``."""
    t = read_table(path, ["id", "u", "v", "X", "Y"], numeric=["u", "v", "X", "Y"],
                   optional=["lines"])
    ids = t["id"]
    _unique_ids(t)
    lines = tuple(parse_lines(s) for s in (t["lines"] if "lines" in t else [""] * len(t)))
    return Features(ids, np.c_[t["u"], t["v"]], np.c_[t["X"], t["Y"]], lines)


def _unique_ids(t) -> None:
    ids = t["id"]
    _, first, counts = np.unique(ids, return_index=True, return_counts=True)
    if np.any(counts > 1):
        dup = str(ids[np.sort(first[counts > 1])[0]])
        row = int(np.flatnonzero(ids == dup)[1])
        raise t.error(f"duplicate point id {dup!r}; every feature needs its own id", row)


def read_survey(path: str):
    """A survey of the wall's features before (or after) their pixels are extracted:
    ``id,X,Y[,lines][,u,v]`` (mm; px).  Returns ``(ids (N,), xy (N, 2) mm, lines, uv (N, 2)
    px)`` with ``uv`` NaN where the pixel cells are empty or absent; ids unique."""
    t = read_table(path, ["id", "X", "Y"], numeric=["X", "Y"], optional=["lines", "u", "v"])
    _unique_ids(t)
    lines = tuple(parse_lines(s) for s in (t["lines"] if "lines" in t else [""] * len(t)))
    uv = np.full((len(t), 2), np.nan)
    if "u" in t and "v" in t:
        for c, k in enumerate(("u", "v")):
            for r, x in enumerate(t[k]):
                x = str(x).strip()
                if x:
                    try:
                        uv[r, c] = float(x)
                    except ValueError:
                        raise t.error(f"{k} = {x!r} is not a number (leave it empty for a "
                                      "point not yet extracted)", r) from None
    return t["id"], np.c_[t["X"], t["Y"]], lines, uv


def read_collinear(path: str) -> list[CollinearSet]:
    """COLLINEAR.csv: ``set,u,v,X,Y``; sets of ≥ 4 points."""
    t = read_table(path, ["set", "u", "v", "X", "Y"], numeric=["u", "v", "X", "Y"])
    sets = []
    for lab in dict.fromkeys(t["set"].tolist()):
        idx = np.flatnonzero(t["set"] == lab)
        if len(idx) < 4:
            raise t.error(f"collinear set {lab!r} has {len(idx)} points; at least 4 are needed",
                          int(idx[0]))
        sets.append(CollinearSet(str(lab), np.c_[t["u"][idx], t["v"][idx]],
                                 np.c_[t["X"][idx], t["Y"][idx]]))
    return sets


def read_check(path: str) -> tuple[np.ndarray, np.ndarray]:
    """CHECK.csv: ``u,v,X,Y`` verification points → ``(uv (N, 2) px, xy (N, 2) mm)``."""
    t = read_table(path, ["u", "v", "X", "Y"])
    return np.c_[t["u"], t["v"]], np.c_[t["X"], t["Y"]]


def read_repeats(path: str) -> tuple[np.ndarray, np.ndarray]:
    """REPEATS.csv: ``id,u,v`` repeated extractions → ``(ids (N,), uv (N, 2) px)``."""
    t = read_table(path, ["id", "u", "v"], numeric=["u", "v"])
    return t["id"], np.c_[t["u"], t["v"]]


def read_beams(path: str) -> np.ndarray:
    """BEAMS.json ``{"beams": [[ax, ay, az], [bx, by, bz]]}`` → ``(2, 3)`` unit vectors."""
    v = json_get(read_json(path), "beams", path, "array")
    return beams_mod.check_body_beams(v, path)


def load_rig(path: str) -> BeamsRig:
    """RIG.json (cameras with their ``calibration`` file, relative to RIG.json, and
    ``plane_to_world``; the camera of each spot; the body beams) → :class:`BeamsRig`."""
    rig = read_json(path)
    base = Path(path).parent
    cams = json_get(rig, "cameras", path, "object")
    records, files = {}, {}
    for name, c in cams.items():
        calib = json_get(c, "calibration", path, "string", where=f"cameras.{name}")
        files[name] = str(base / calib)
        records[name] = read_json(files[name])
    return rig_from_dict(rig, records, path, files)


def read_spot_pixels(path: str) -> tuple[np.ndarray, np.ndarray]:
    """SPOTS.csv ``t,spot,u,v`` (one row per spot 1–4 per sample) → sample times ``(N,)``
    s and pixels ``(N, 4, 2)`` (NaN where a spot is missing)."""
    table = read_table(path, ["t", "spot", "u", "v"], integer=["spot"])
    spot = table["spot"]
    bad = np.flatnonzero(~np.isin(spot, SPOTS))
    if bad.size:
        raise table.error(f"spot {spot[bad[0]]:g} is not 1-4", int(bad[0]))
    times, inv = np.unique(table["t"], return_inverse=True)
    key = inv * 4 + (spot.astype(int) - 1)
    _, first, counts = np.unique(key, return_index=True, return_counts=True)
    if np.any(counts > 1):
        row = int(np.sort(first[counts > 1])[0])
        dup_rows = np.flatnonzero(key == key[row])
        raise table.error(f"spot {int(spot[row])} appears twice at t = {table['t'][row]:g}; one "
                          "row per spot per sample is needed", int(dup_rows[1]))
    uv = np.full((len(times), 4, 2), np.nan)
    uv[inv, spot.astype(int) - 1] = np.c_[table["u"], table["v"]]
    return times, uv


def read_world_spots(path: str) -> tuple[np.ndarray, np.ndarray]:
    """SPOTS.csv ``t,x1,y1,z1,...,x4,y4,z4`` (world mm) → times ``(N,)``, spots ``(N, 4, 3)``."""
    cols = ["t"] + [f"{a}{k}" for k in SPOTS for a in "xyz"]
    t = read_table(path, cols)
    spots = np.stack([np.c_[t[f"x{k}"], t[f"y{k}"], t[f"z{k}"]] for k in SPOTS], axis=1)
    return t["t"], spots


def read_reference(path: str, times: np.ndarray) -> np.ndarray:
    """REFERENCE.csv ``t,pitch,yaw,roll`` (deg) → angles ``(N, 3)`` rad at ``times``
    (linear interpolation inside its span)."""
    r = read_table(path, ["t", "pitch", "yaw", "roll"])
    order = np.argsort(r["t"])
    rt = r["t"][order]
    if np.any(np.diff(rt) <= 0):
        raise InputError("reference times must be distinct", path)
    if times.min() < rt[0] - 1e-9 or times.max() > rt[-1] + 1e-9:
        raise InputError(f"reference covers t = {rt[0]:g}..{rt[-1]:g} s but the measurement "
                         f"spans {times.min():g}..{times.max():g} s", path)
    return np.stack([np.interp(times, rt, np.unwrap(np.deg2rad(r[k][order])))
                     for k in ("pitch", "yaw", "roll")], -1)
