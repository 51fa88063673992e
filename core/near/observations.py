"""``OBS.csv`` of the area camera: ``frame,point,u,v[,t]`` (INTERFACES.md, ``pose``)."""

from __future__ import annotations

import numpy as np

from core.io.fileio import read_table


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
