"""Read and validate a session file; every problem is an :class:`InputError`.

A file that is not HDF5, is HDF5 but not a posemeter session, is of another major
format version, is truncated, or has a corrupted chunk (Fletcher-32 checksum) gives
one clear message naming the file.  A session without its ``end/`` marker (the
recording was killed) is *readable*: :attr:`Session.complete` is False, its status
is ``"interrupted"``, and every series group is cut to the rows all its datasets
hold.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from core.io.errors import InputError
from core.session import layout as L

Series = dict[str, dict[str, np.ndarray]]


@dataclass(frozen=True)
class Session:
    """A session as read back (arrays exactly as stored, units in :attr:`units`)."""

    path: str
    format_version: str
    uuid: str
    kind: str
    title: str
    start_time: str
    end_time: str | None
    status: str                       # success | aborted | failed | interrupted
    message: str
    config: dict
    calibrations: dict[str, dict]
    streams: Series                   # empty groups when read with streams=False
    results: Series
    reference: Series
    residuals: Series
    statistics: dict
    provenance: dict[str, str]
    units: dict[str, str]             # "section/group/name" -> units
    n_samples: dict[str, int]         # "section/group" -> rows
    stream_shapes: dict[str, tuple] = field(default_factory=dict)  # "streams/g/name" -> shape
    descriptions: dict[str, str] = field(default_factory=dict)     # "section/group" -> text
    #: "streams/g" -> K for thinned streams (every K-th device frame recorded)
    record_every: dict[str, int] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        """True when the end marker was written (the recording was closed)."""
        return self.status != "interrupted"

    def unit(self, section: str, group: str, name: str) -> str:
        return self.units.get(f"{section}/{group}/{name}", "")

    def series_units(self) -> dict[str, str]:
        return dict(self.units)


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 of a file's bytes (provenance of derived sessions)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _text(node: h5py.Group, name: str, path: str, required: bool = True) -> str | None:
    if name not in node:
        if required:
            raise InputError(f"not a complete posemeter session: {node.name}/{name} is missing; "
                             "a file written by posemeter's session recorder is needed", path)
        return None
    ds = node[name]
    if not isinstance(ds, h5py.Dataset) or ds.shape != ():
        raise InputError(f"corrupt session: {ds.name} is not a text value", path)
    v = ds[()]
    return v.decode("utf-8") if isinstance(v, bytes) else str(v)


def _json(node: h5py.Group, name: str, path: str, required: bool = True) -> dict:
    """A JSON record of the session: always one object (config, a calibration, the
    statistics); anything else is a corrupt session."""
    text = _text(node, name, path, required)
    if text is None:
        return {}
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"corrupt session: {node.name}/{name} is not valid JSON ({exc.msg})",
                         path) from None
    except RecursionError:
        raise InputError(f"corrupt session: {node.name}/{name} is JSON nested too deeply",
                         path) from None
    if not isinstance(obj, dict):
        raise InputError(f"corrupt session: {node.name}/{name} is {json.dumps(obj)[:40]}; a "
                         "JSON object {...} is needed", path)
    return obj


def _verify(ds: h5py.Dataset) -> None:
    """Read every chunk so that checksum and decompression errors surface now."""
    if ds.size == 0:
        return
    if ds.chunks is None:
        ds[()]
        return
    for sl in ds.iter_chunks():
        ds[sl]


def _read_series(entry: h5py.Group, section: str, path: str, load, complete: bool,
                 units: dict, n_samples: dict, shapes: dict, verify: bool,
                 descriptions: dict, record_every: dict | None = None) -> Series:
    out: Series = {}
    if section not in entry:
        return out
    sec = entry[section]
    for gname, g in sec.items():
        if not isinstance(g, h5py.Group):
            raise InputError(f"corrupt session: {g.name} should be a group of series", path)
        names = [n for n, d in g.items() if isinstance(d, h5py.Dataset)]
        if not names:
            continue
        lengths = {n: g[n].shape[0] if g[n].shape else 0 for n in names}
        n = min(lengths.values())
        if complete and len(set(lengths.values())) > 1:
            raise InputError(f"corrupt session: the datasets of {g.name} differ in length "
                             f"({lengths}); they must all have one row per sample", path)
        cols = {}
        for name in names:
            ds = g[name]
            key = f"{section}/{gname}/{name}"
            if "units" not in ds.attrs:
                raise InputError(f"corrupt session: {ds.name} has no units attribute", path)
            u = ds.attrs["units"]
            units[key] = u.decode() if isinstance(u, bytes) else str(u)
            shapes[key] = (n,) + ds.shape[1:]
            try:
                if load is True or (load == "1d" and ds.ndim == 1):
                    if ds.dtype.kind == "O":
                        cols[name] = np.asarray(ds.asstr()[:n], dtype=str)
                    else:
                        cols[name] = ds[:n]
                elif verify:
                    _verify(ds)
            except OSError as exc:
                reason = " ".join(str(exc).split())[:120]
                raise InputError(f"damaged session file: {ds.name} cannot be read, a chunk is "
                                 f"corrupt ({reason})", path) from None
        out[gname] = cols
        n_samples[f"{section}/{gname}"] = int(n)
        d = g.attrs.get("description")
        if d is not None:
            descriptions[f"{section}/{gname}"] = d.decode() if isinstance(d, bytes) else str(d)
        k = g.attrs.get("record_every")
        if record_every is not None and k is not None and int(k) > 1:
            record_every[f"{section}/{gname}"] = int(k)
    return out


def read_session(path: str | os.PathLike, streams: bool | str = True,
                 verify: bool = True) -> Session:
    """Read a session file, raising :class:`InputError` for anything that is not one.

    ``streams=False`` leaves the (possibly large) raw streams on disk but, with
    ``verify``, still reads every chunk once to prove the file is intact;
    ``streams="1d"`` loads only their one-value-per-sample columns (times, frame
    counters, peaks), not raw lines or images.
    """
    spath = str(path)
    p = Path(path)
    if not p.exists():
        raise InputError("file not found; give the path of a session file (.h5)", spath)
    if p.is_dir():
        raise InputError("is a directory; a session file (.h5) is needed", spath)
    if p.stat().st_size == 0:
        raise InputError("empty file; a posemeter session (HDF5) is needed", spath)
    try:
        is_h5 = h5py.is_hdf5(spath)
    except OSError as exc:
        raise InputError(f"cannot read file ({exc})", spath) from None
    if not is_h5:
        raise InputError("not an HDF5 file; a posemeter session file (.h5) is needed", spath)
    try:
        f = h5py.File(spath, "r")
    except OSError as exc:
        msg = str(exc).lower()
        # a file lock held by a writer (not "sblock", the superblock, in a truncation error)
        if "truncated" not in msg and re.search(r"\b(lock|locked|locking)\b", msg):
            raise InputError("the file is open for writing by another program (a recording "
                             "in progress?); read it once the recording is closed",
                             spath) from None
        reason = str(exc).split("(")[0].strip() or "unreadable"
        raise InputError(f"damaged HDF5 file, truncated or corrupt ({reason}); "
                         "it cannot be read as a session", spath) from None
    try:
        with f:
            return _read(f, spath, streams, verify)
    except InputError:
        raise
    except (OSError, KeyError, ValueError, RuntimeError, TypeError) as exc:
        reason = " ".join(str(exc).split())[:200]
        raise InputError(f"damaged session file, truncated or corrupt ({reason})", spath) from None


def _read(f: h5py.File, path: str, load_streams: bool, verify: bool) -> Session:
    fmt = f.attrs.get("posemeter_format")
    fmt = fmt.decode() if isinstance(fmt, bytes) else fmt
    if L.ENTRY not in f or fmt != L.FORMAT_NAME:
        raise InputError("not a posemeter session (HDF5 file without the posemeter-session "
                         "layout: no /entry with definition 'posemeter-session')", path)
    e = f[L.ENTRY]
    definition = _text(e, "definition", path)
    if definition != L.FORMAT_NAME:
        raise InputError(f"not a posemeter session (/entry/definition is {definition!r})", path)
    version = _text(e, "format_version", path)
    try:
        major = int(version.split(".")[0])
    except ValueError:
        raise InputError(f"corrupt session: format_version {version!r} is not MAJOR.MINOR",
                         path) from None
    if major != L.FORMAT_MAJOR:
        raise InputError(f"session format {version} is not readable by this posemeter "
                         f"(reads {L.FORMAT_MAJOR}.x); use the posemeter version that wrote it",
                         path)
    complete = L.END_GROUP in e
    status, message, end_time = "interrupted", "", None
    if complete:
        end = e[L.END_GROUP]
        status = _text(end, "status", path)
        message = _text(end, "message", path, required=False) or ""
        end_time = _text(end, "stop_time", path)
        if status not in L.STATUSES:
            raise InputError(f"corrupt session: end status {status!r} is not one of "
                             f"{', '.join(L.STATUSES)}", path)
    config = _json(e, "config", path)
    calibrations = {}
    if "calibrations" in e:
        for name in e["calibrations"]:
            calibrations[name] = _json(e["calibrations"], name, path)
    provenance = {}
    if "provenance" in e:
        for name in e["provenance"]:
            provenance[name] = _text(e["provenance"], name, path)
    units: dict[str, str] = {}
    n_samples: dict[str, int] = {}
    shapes: dict[str, tuple] = {}
    descriptions: dict[str, str] = {}
    every: dict[str, int] = {}
    series = {s: _read_series(e, s, path, load_streams if s == "streams" else True, complete,
                              units,
                              n_samples, shapes, verify, descriptions, every)
              for s in L.SERIES_SECTIONS}
    statistics = _json(e, "statistics", path, required=False) if "statistics" in e else {}
    return Session(
        path=path, format_version=version, uuid=_text(e, "uuid", path), kind=_text(e, "kind", path),
        title=_text(e, "title", path, required=False) or "", start_time=_text(e, "start_time", path),
        end_time=end_time, status=status, message=message, config=config,
        calibrations=calibrations, streams=series["streams"], results=series["results"],
        reference=series["reference"], residuals=series["residuals"], statistics=statistics,
        provenance=provenance, units=units, n_samples=n_samples,
        stream_shapes={k: v for k, v in shapes.items() if k.startswith("streams/")},
        descriptions=descriptions, record_every=every)
