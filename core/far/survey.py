"""Total-station points: CSV and Leica GSI-8/GSI-16 import, duplicates, id matching.

CSV (``INTERFACES.md``): ``id,X,Y,Z``.  Units are mm unless declared: a comment
line ``# units: m`` (or ``mm``) before the header, a ``unit`` column (``m``/``mm``
per row; mixing them is an error), or the caller's ``units`` argument.  Two
declarations that disagree are an error.

Leica GSI (words, unit digits, the polar reduction of blocks holding only angles and
a distance): :mod:`core.far.gsi`.

Every coordinate must lie within ±10⁷ mm of the survey's origin (no hall is 10 km
across: a larger value is a unit or typing error, reported at its line).  A point id
that appears twice is bad input unless ``duplicates`` says which occurrence to keep
(ids restart at every new station setup in many field exports).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from core.far.gsi import (
    ANGLE_NAMES,
    LENGTH_NAMES,
    LENGTH_UNITS,
    MAX_COORD_MM,
    check_extent,
    format_gsi,
    looks_like_gsi,
    read_gsi,
)
from core.io.errors import InputError
from core.io.fileio import read_table, read_text

__all__ = ["DUPLICATES", "SurveyPoints", "read_points", "read_points_csv", "read_points_gsi",
           "guess_format", "format_gsi", "match_ids", "Match"]

#: mm per data unit, by the unit digit of a GSI length word (kept for old callers)
GSI_UNITS = LENGTH_UNITS
UNIT_FACTORS = {"mm": 1.0, "m": 1000.0}
#: what to do with a point id that appears more than once (option ``--duplicates``)
DUPLICATES = ("error", "first", "last")


@dataclass(frozen=True, eq=False)
class SurveyPoints:
    """Surveyed points: ``ids`` ``(N,)`` str, ``xyz`` ``(N, 3)`` mm (X easting,
    Y northing, Z height as the file has them), ``lines`` source line per point,
    ``skipped`` blocks that gave no point (GSI: orientation sightings and blocks with
    neither coordinates nor a distance), ``format`` ``"csv"``/``"gsi"``.

    ``dropped`` the ids of the occurrences left out by ``duplicates`` (``"first"``/
    ``"last"``; one entry per dropped row, in file order) and ``dropped_lines`` their
    lines; GSI only: ``polar`` per point (reduced from polar observations),
    ``stations``, ``orientation``, ``no_data`` block counts and ``reduced_from`` (the
    words, units and stations the reduction used).
    """

    file: str
    ids: np.ndarray
    xyz: np.ndarray
    lines: np.ndarray
    format: str
    skipped: int = 0
    notes: list[str] = field(default_factory=list)
    dropped: tuple[str, ...] = ()
    dropped_lines: tuple[int, ...] = ()
    duplicates: str = "error"
    polar: np.ndarray | None = None
    stations: int = 0
    orientation: int = 0
    no_data: int = 0
    reduced_from: str = ""

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def reduced(self) -> int:
        """Number of points reduced from polar observations."""
        return 0 if self.polar is None else int(np.sum(self.polar))

    def summary(self) -> str:
        """What was read, reduced, skipped and dropped, in one line (``posemeter points``
        prints it on stderr; the survey page of the wizard shows it)."""
        parts = [f"read {len(self)} points from {self.file} ({self.format})"]
        if self.format == "gsi":
            direct = len(self) - self.reduced
            what = [f"{direct} with coordinates"]
            if self.reduced:
                what.append(f"{self.reduced} reduced from polar observations "
                            f"({self.reduced_from})")
            parts.append(": " + ", ".join(what))
            skipped = []
            if self.orientation:
                skipped.append(f"{self.orientation} orientation sightings (zero distance)")
            if self.no_data:
                skipped.append(f"{self.no_data} blocks with neither coordinates nor a distance")
            if skipped:
                parts.append("; skipped " + " and ".join(skipped))
        if self.dropped:
            parts.append(f"; --duplicates {self.duplicates}: dropped {len(self.dropped)} "
                         f"repeated occurrences of {_few(np.unique(self.dropped))} "
                         f"(lines {_few(list(self.dropped_lines))})")
        return "".join(parts)


def _few(a, n: int = 5) -> str:
    a = [str(x) for x in a]
    if len(a) > 1 and all(x.isdigit() for x in a):
        a.sort(key=int)
    s = ", ".join(a[:n])
    return s + (f" and {len(a) - n} more" if len(a) > n else "")


def _resolve_duplicates(ids, lines, file, duplicates):
    """Indices of the rows to keep (file order) and the dropped ``(ids, lines)``."""
    n = len(ids)
    if duplicates == "last":
        _, rfirst = np.unique(ids[::-1], return_index=True)
        keep = np.sort(n - 1 - rfirst)
    else:
        _, first = np.unique(ids, return_index=True)
        keep = np.sort(first)
    if len(keep) == n:
        return np.arange(n), ((), ())
    if duplicates == "error":
        order = np.argsort(ids, kind="stable")
        s = ids[order]
        same = np.flatnonzero(s[1:] == s[:-1])
        a, b = order[same[0]], order[same[0] + 1]
        raise InputError(
            f"duplicate point id {str(ids[b])!r} (also on line {lines[a]}); every surveyed "
            "point needs a unique id — if the ids restart at a new station, choose the "
            "occurrence to keep with --duplicates first or --duplicates last", file, int(lines[b]))
    gone = np.setdiff1d(np.arange(n), keep)
    return keep, (tuple(str(i) for i in ids[gone]), tuple(int(x) for x in lines[gone]))


def read_points_csv(path, units: str | None = None, duplicates: str = "error") -> SurveyPoints:
    """Read ``id,X,Y,Z`` (see the module docstring for units)."""
    spath = str(path)
    if units is not None and units not in UNIT_FACTORS:
        raise InputError(f"unknown unit {units!r}; use m or mm", spath)
    declared = None
    for k, raw in enumerate(read_text(path).splitlines(), 1):
        s = raw.strip()
        if s and not s.startswith("#"):
            break
        m = re.match(r"#\s*units?\s*[:=]\s*(\S+)", s, re.I)
        if m:
            declared = m.group(1).lower()
            if declared not in UNIT_FACTORS:
                raise InputError(f"unknown unit {m.group(1)!r} in the header comment; "
                                 "declare m or mm", spath, k)
    t = read_table(path, ["id", "X", "Y", "Z"], numeric=["X", "Y", "Z"], optional=["unit"])
    if units and declared and units != declared:
        raise InputError(f"the file declares units {declared} but {units} was asked for; "
                         "give one declaration", spath)
    unit = units or declared
    factor = np.full(len(t), UNIT_FACTORS[unit or "mm"])
    if "unit" in t:
        col = np.char.lower(t["unit"])
        bad = np.flatnonzero(~np.isin(col, list(UNIT_FACTORS)))
        if bad.size:
            raise t.error(f"unit is {str(t['unit'][bad[0]])!r}; m or mm is needed", int(bad[0]))
        kinds = np.unique(col)
        if len(kinds) > 1:
            k = int(np.flatnonzero(col != col[0])[0])
            raise t.error(f"mixed units ({', '.join(kinds)}) in the unit column; all points "
                          "must be in the same unit", k)
        if unit and kinds[0] != unit:
            raise InputError(f"the unit column says {kinds[0]} but {unit} was declared", spath)
        factor = np.full(len(t), UNIT_FACTORS[kinds[0]])
    xyz = np.column_stack([t["X"], t["Y"], t["Z"]]) * factor[:, None]
    far = np.flatnonzero(~np.all(np.abs(xyz) <= MAX_COORD_MM, axis=1))
    if far.size:
        check_extent(xyz[far[0]], spath, int(t.lines[far[0]]))
    keep, (d_ids, d_lines) = _resolve_duplicates(t["id"], t.lines, spath, duplicates)
    return SurveyPoints(spath, t["id"][keep], xyz[keep], t.lines[keep], "csv",
                        dropped=d_ids, dropped_lines=d_lines, duplicates=duplicates)


def read_points_gsi(path, duplicates: str = "error") -> SurveyPoints:
    """Read a Leica GSI-8 / GSI-16 file (words, units and the polar reduction:
    :mod:`core.far.gsi`)."""
    spath = str(path)
    g = read_gsi(read_text(path), spath)
    keep, (d_ids, d_lines) = _resolve_duplicates(g.ids, g.lines, spath, duplicates)
    return SurveyPoints(spath, g.ids[keep], g.xyz[keep], g.lines[keep], "gsi",
                        g.orientation + g.no_data, dropped=d_ids, dropped_lines=d_lines,
                        duplicates=duplicates,
                        polar=g.polar[keep], stations=g.stations, orientation=g.orientation,
                        no_data=g.no_data, reduced_from=_reduced_from(g))


def _reduced_from(g) -> str:
    if not g.polar.any():
        return ""
    words = {"31": "slope distance 31", "32": "horizontal distance 32"}
    units = ", ".join([ANGLE_NAMES[u] for u in g.angle_units]
                      + [LENGTH_NAMES[u] for u in g.length_units])
    where = []
    if g.stations:
        where.append(f"{g.stations} station block{'s' if g.stations > 1 else ''} (84/85/86)")
    if g.origin:
        where.append("from the origin where no station block precedes them")
    return (f"Hz 21, zenith angle 22, {' / '.join(words[w] for w in g.distance_words)}, "
            f"heights 87/88; {units}; {'; '.join(where)}")


def guess_format(path) -> str:
    """``"gsi"`` when the first data line looks like GSI words, else ``"csv"``."""
    for raw in read_text(path).splitlines():
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        return "gsi" if looks_like_gsi(s) else "csv"
    return "csv"


def read_points(path, fmt: str | None = None, units: str | None = None,
                duplicates: str = "error") -> SurveyPoints:
    """Read total-station points in ``fmt`` (``csv``/``gsi``; guessed when None).

    ``duplicates`` (one of :data:`DUPLICATES`): a point id that appears twice is bad
    input (``"error"``, the default: a calibration must not guess), or the first or
    the last occurrence is kept and the others listed in ``dropped``.
    """
    if duplicates not in DUPLICATES:
        raise ValueError(f"duplicates must be one of {DUPLICATES}, got {duplicates!r}")
    fmt = fmt or guess_format(path)
    if fmt == "gsi":
        if units is not None:
            raise InputError("GSI words carry their own units; --units applies to CSV only",
                             str(path))
        return read_points_gsi(path, duplicates)
    if fmt == "csv":
        return read_points_csv(path, units, duplicates)
    raise ValueError(fmt)


@dataclass(frozen=True)
class Match:
    """Point ids matched between a survey and camera observations."""

    matched: np.ndarray            # ids present in both
    obs_only: np.ndarray           # observed ids with no surveyed point
    survey_only: np.ndarray        # surveyed ids nobody observed

    def summary(self) -> str:
        def few(a):
            s = ", ".join(map(str, a[:5]))
            return s + (f" and {len(a) - 5} more" if len(a) > 5 else "")
        parts = [f"{len(self.matched)} points matched"]
        if len(self.obs_only):
            parts.append(f"{len(self.obs_only)} observed ids not in the survey ({few(self.obs_only)})")
        if len(self.survey_only):
            parts.append(f"{len(self.survey_only)} surveyed points not observed "
                         f"({few(self.survey_only)})")
        return "; ".join(parts)


def match_ids(survey_ids, obs_ids) -> Match:
    """Compare id sets (order of first appearance kept)."""
    s = np.asarray(survey_ids, dtype=str)
    o = np.asarray(obs_ids, dtype=str)
    _, first = np.unique(o, return_index=True)
    o_u = o[np.sort(first)]
    return Match(o_u[np.isin(o_u, s)], o_u[~np.isin(o_u, s)], s[~np.isin(s, o_u)])
