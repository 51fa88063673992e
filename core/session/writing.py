"""What the session recorder writes besides the series: provenance, UTF-8 text datasets,
column checks and the NeXus default plots (see ``docs/session_format.md``)."""

from __future__ import annotations

import datetime as _dt
import getpass
import os
import platform
import socket
import sys
from pathlib import Path
from typing import Any

import h5py
import numpy as np

import core
from core.session import layout as L

#: the HDF5 type of every text dataset and text column
TEXT = h5py.string_dtype("utf-8")


def utc_now() -> str:
    """The current time as ISO 8601 UTC with microseconds (``2026-12-12T20:45:21.123456Z``)."""
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def default_provenance() -> dict[str, str]:
    """What every session records about where it came from."""
    try:
        user = getpass.getuser()
    except Exception:  # no user name in a container is not an error
        user = ""
    return {
        "program": "posemeter",
        "posemeter_version": core.__version__,
        "command": " ".join([Path(sys.argv[0]).name] + sys.argv[1:]) if sys.argv else "",
        "host": socket.gethostname(),
        "user": user,
        "pid": str(os.getpid()),
        "python_version": platform.python_version(),
        "h5py_version": h5py.__version__,
        "hdf5_version": h5py.version.hdf5_version,
        "numpy_version": np.__version__,
        "operator_note": "",
    }


def write_text(group: h5py.Group, name: str, text: str, **attrs) -> h5py.Dataset:
    """A scalar UTF-8 text dataset (``units=""``), replacing any dataset of that name."""
    if name in group:
        del group[name]
    ds = group.create_dataset(name, data=str(text), dtype=TEXT)
    ds.attrs["units"] = ""
    for k, v in attrs.items():
        ds.attrs[k] = v
    return ds


def as_column(value: Any, name: str) -> np.ndarray:
    """``value`` as a column of one row per sample (text as ``str``); numbers and text only."""
    a = np.asarray(value)
    if a.ndim == 0:
        raise ValueError(f"column {name!r} must be an array with one row per sample, got a scalar")
    if a.dtype.kind in "USO":
        a = np.asarray(a, dtype=str)
    elif a.dtype.kind not in "biuf":
        raise ValueError(f"column {name!r} has unsupported dtype {a.dtype}")
    return a


def link_default_plots(e: h5py.Group, section: str, group: str, order, spec) -> None:
    """Hard-link the default plots (``attitude``, ``position``, ``data``) of the new group
    ``section/group`` into the entry ``e`` (NeXus ``NXdata``, so that silx and h5web open on
    a plot) and name the first of them the entry's ``default``. ``order``: the group's
    columns, the axis first; ``spec``: column name → (dtype, row shape)."""
    g = e[section][group]
    axis = order[0]

    def link(plot: str, names: list[str]) -> None:
        p = e.create_group(plot, track_order=True)
        p.attrs["NX_class"] = "NXdata"
        for n in [axis] + names:
            p[n] = g[n]  # hard link: same dataset, no copy
        p.attrs["signal"] = names[0]
        if len(names) > 1:
            p.attrs["auxiliary_signals"] = names[1:]
        p.attrs["axes"] = [axis] + ["."] * len(spec[names[0]][1])
        p.attrs[f"{axis}_indices"] = 0
        p.attrs["title"] = f"{plot}: {section}/{group}"

    if section == "results":
        if "attitude" not in e and all(n in spec for n in L.ANGLES) and axis not in L.ANGLES:
            link("attitude", list(L.ANGLES))
        if "position" not in e and all(n in spec for n in L.POSITION) and axis not in L.POSITION:
            link("position", list(L.POSITION))
    elif section == "streams" and "data" not in e:
        sig = g.attrs["signal"]
        if sig != axis:
            link("data", [sig])
    for plot in L.PLOT_GROUPS:
        if plot in e:
            e.attrs["default"] = plot
            break
