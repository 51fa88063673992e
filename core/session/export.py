"""CSV and JSON export of a session's series, for spreadsheets and other tools.

Files follow the project's file conventions (``INTERFACES.md``): angles in degrees,
positions in mm, time in seconds, CSV with 12 significant digits and a ``#`` line
naming the units.  A results group exported to CSV gets, when the session holds a
reference group of the same name, the reference (``ref_<name>``) and the error
(``err_<name>``: arcminutes for angles, mm for positions) beside each column.
Columns with more than one value per sample (raw lines) become ``name_0 … name_k``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from core.io.errors import InputError
from core.io.fileio import output_subdir, write_json, write_table
from core.session import layout as L
from core.session.reader import Session
from core.session.statistics import compare

SECTIONS_DEFAULT = ("results", "reference", "residuals")


def _file_units(values: np.ndarray, unit: str, name: str) -> tuple[np.ndarray, str]:
    """Convert angles to degrees (files are in degrees); other units unchanged."""
    if unit in L.ANGLE_UNITS and values.dtype.kind == "f":
        return np.rad2deg(values * L.ANGLE_UNITS[unit]), "deg"
    return values, unit


def group_columns(s: Session, section: str, group: str,
                  with_reference: bool = True) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Flat file columns of ``section/group`` and their units."""
    cols = getattr(s, section)[group]
    if not cols:
        raise InputError(f"{section}/{group} holds no data to export (streams are read only on "
                         "request)", s.path)
    axis = L.axis_name(cols)
    out: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    for name in [axis] + [n for n in cols if n != axis]:
        v, u = _file_units(np.asarray(cols[name]), s.unit(section, group, name), name)
        if v.ndim == 1:
            out[name], units[name] = v, u
        else:
            flat = v.reshape(len(v), -1)
            for k in range(flat.shape[1]):
                out[f"{name}_{k}"], units[f"{name}_{k}"] = flat[:, k], u
    if with_reference and section == "results" and group in s.reference:
        c = compare(group, cols, s.reference[group], s.units, s.path)
        if c is not None:
            for i, a in enumerate(c.axes):
                out[f"ref_{a}"], units[f"ref_{a}"] = np.rad2deg(c.att_ref[:, i]), "deg"
                out[f"err_{a}"], units[f"err_{a}"] = c.err_raw[:, i], "arcmin"
                out[f"err_{a}_aligned"], units[f"err_{a}_aligned"] = c.err_aligned[:, i], "arcmin"
            if c.pos_meas is not None:
                for i, a in enumerate(L.POSITION):
                    out[f"ref_{a}"], units[f"ref_{a}"] = c.pos_ref[:, i], "mm"
                    out[f"err_{a}"], units[f"err_{a}"] = c.pos_meas[:, i] - c.pos_ref[:, i], "mm"
    return out, units


def _blank_nan(v: np.ndarray) -> np.ndarray:
    """Float column with missing values (NaN) as text with empty cells, for spreadsheets."""
    if v.dtype.kind != "f" or np.all(np.isfinite(v)):
        return v
    text = np.char.mod("%.12g", v).astype(object)
    text[~np.isfinite(v)] = ""
    return text.astype(str)


def _groups(s: Session, sections, group: str | None) -> list[tuple[str, str]]:
    pairs = [(sec, g) for sec in sections for g, cols in getattr(s, sec).items()
             if cols and (group is None or g == group)]
    if not pairs:
        avail = ", ".join(f"{sec}/{g}" for sec in L.SERIES_SECTIONS
                          for g in getattr(s, sec)) or "none"
        what = f"group {group!r}" if group else "series"
        raise InputError(f"the session has no {what} in {', '.join(sections)} to export "
                         f"(groups: {avail})", s.path)
    return pairs


def export_session(s: Session, out: str | os.PathLike, fmt: str | None = None,
                   sections=None, group: str | None = None) -> list[str]:
    """Export to ``out``: ``.json`` one JSON object; ``.csv`` one group; else a directory of
    CSV files ``<section>_<group>.csv``.  Returns the files written."""
    out = Path(out)
    if fmt is None:
        fmt = {".json": "json", ".csv": "csv"}.get(out.suffix.lower(), "dir")
    # one CSV file: the results (with their reference and errors) unless asked otherwise
    sections = tuple(sections or (("results",) if fmt == "csv" else SECTIONS_DEFAULT))
    pairs = _groups(s, sections, group)
    if fmt == "json":
        data: dict = {}
        units: dict = {}
        for sec, g in pairs:
            cols, u = group_columns(s, sec, g, with_reference=False)
            data.setdefault(sec, {})[g] = {k: v.tolist() for k, v in cols.items()}
            units.update({f"{sec}/{g}/{k}": v for k, v in u.items()})
        write_json(out, {"format": "posemeter-session-export", "format_version": L.FORMAT_VERSION,
                         "session": {"file": s.path, "uuid": s.uuid, "kind": s.kind,
                                     "status": s.status, "start_time": s.start_time,
                                     "end_time": s.end_time},
                         "units": units, "statistics": s.statistics, **data})
        return [str(out)]
    if fmt == "csv":
        if len(pairs) > 1:
            raise InputError("several groups to export (" + ", ".join(
                f"{a}/{b}" for a, b in pairs) + "); choose one with --group and --section, or "
                "give a directory to get one CSV per group", str(out))
        targets = [(pairs[0], out)]
    else:
        output_subdir(out, "name a .csv or .json file, or a directory")
        targets = [((sec, g), out / f"{sec}_{g}.csv") for sec, g in pairs]
    written = []
    for (sec, g), path in targets:
        cols, units = group_columns(s, sec, g)
        cols = {k: _blank_nan(v) for k, v in cols.items()}
        comments = [f"posemeter session {s.uuid} ({s.kind}), {sec}/{g}, status {s.status}",
                    "units: " + ", ".join(f"{k} [{u or '-'}]" for k, u in units.items())]
        write_table(path, cols, comments=comments)
        written.append(str(path))
    return written
