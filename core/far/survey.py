"""Total-station points: CSV and Leica GSI-8/GSI-16 import, id matching.

CSV (``INTERFACES.md``): ``id,X,Y,Z``.  Units are mm unless declared: a comment
line ``# units: m`` (or ``mm``) before the header, a ``unit`` column (``m``/``mm``
per row; mixing them is an error), or the caller's ``units`` argument.  Two
declarations that disagree are an error.

Leica GSI: one block per line, words separated by blanks.  A word is
``WI(2 digits) info(4 chars) sign(+/-) data(8 chars, GSI-8 | 16 chars, GSI-16)``;
a block starting with ``*`` is GSI-16.  Word 11 holds the point id (leading zeros
dropped), 81/82/83 easting/northing/height → X/Y/Z.  The last info character of a
coordinate word is its unit: 0 = 1 mm, 6 = 1/10 mm, 8 = 1/100 mm (1 and 7: 1/1000
and 1/10000 ft).  Words may come in any order; blocks with no coordinate word
(angle/distance measurements: words 21, 22, 31, …) are skipped and counted.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from core.io.errors import InputError
from core.io.fileio import read_table, read_text

#: mm per data unit, by the unit digit of a GSI coordinate word
GSI_UNITS = {"0": 1.0, "6": 0.1, "8": 0.01, "1": 0.3048, "7": 0.03048}
GSI_COORD_WORDS = {"81": 0, "82": 1, "83": 2}
UNIT_FACTORS = {"mm": 1.0, "m": 1000.0}


@dataclass(frozen=True, eq=False)
class SurveyPoints:
    """Surveyed points: ``ids`` ``(N,)`` str, ``xyz`` ``(N, 3)`` mm (X easting,
    Y northing, Z height as the file has them), ``lines`` source line per point,
    ``skipped`` blocks without coordinates (GSI), ``format`` ``"csv"``/``"gsi"``."""

    file: str
    ids: np.ndarray
    xyz: np.ndarray
    lines: np.ndarray
    format: str
    skipped: int = 0
    notes: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.ids)


def _check_duplicates(ids, lines, file):
    order = np.argsort(ids, kind="stable")
    s = ids[order]
    same = np.flatnonzero(s[1:] == s[:-1])
    if same.size:
        a, b = order[same[0]], order[same[0] + 1]
        raise InputError(f"duplicate point id {str(ids[b])!r} (also on line {lines[a]}); every "
                         "surveyed point needs a unique id", file, int(lines[b]))


def read_points_csv(path, units: str | None = None) -> SurveyPoints:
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
    ids = t["id"]
    _check_duplicates(ids, t.lines, spath)
    return SurveyPoints(spath, ids, xyz, t.lines, "csv")


_WORD = re.compile(r"^(\d{2})(.{4})([+-])(.*)$")


def _gsi_id(data: str) -> str:
    s = data.lstrip("0")
    return s if s else "0"


def read_points_gsi(path) -> SurveyPoints:
    """Read a Leica GSI-8 / GSI-16 file (see the module docstring)."""
    spath = str(path)
    ids, xyz, lines = [], [], []
    skipped = 0
    for lineno, raw in enumerate(read_text(path).splitlines(), 1):
        line = raw.strip()
        if not line:
            continue
        gsi16 = line.startswith("*")
        body = line[1:] if gsi16 else line
        width = 16 if gsi16 else 8
        words: dict[str, tuple[str, str, str]] = {}
        for tok in body.split():
            m = _WORD.match(tok)
            if not m or len(m.group(4)) != width:
                fmt = "GSI-16 (block starts with *)" if gsi16 else "GSI-8"
                raise InputError(
                    f"broken GSI word {tok!r}; a {fmt} word is 2 digits of word index, 4 "
                    f"information characters, a sign and {width} data characters", spath, lineno)
            wi, info, sign, data = m.groups()
            if wi in words:
                raise InputError(f"word {wi} appears twice in one block; one per block is "
                                 "needed", spath, lineno)
            words[wi] = (info, sign, data)
        present = [w for w in GSI_COORD_WORDS if w in words]
        if not present:
            skipped += 1
            continue
        if len(present) < 3:
            missing = [w for w in GSI_COORD_WORDS if w not in words]
            raise InputError(f"block has coordinate word(s) {', '.join(present)} but not "
                             f"{', '.join(missing)}; easting 81, northing 82 and height 83 are "
                             "all needed", spath, lineno)
        if "11" not in words:
            raise InputError("block has coordinates but no point id (word 11)", spath, lineno)
        p = np.empty(3)
        for w, k in GSI_COORD_WORDS.items():
            info, sign, data = words[w]
            unit = info[-1]
            if unit not in GSI_UNITS:
                raise InputError(f"word {w} has unit digit {unit!r}; 0 (mm), 6 (1/10 mm) or 8 "
                                 "(1/100 mm) is needed for coordinates", spath, lineno)
            if not data.isdigit():
                raise InputError(f"word {w} data {data!r} is not a number; {width} digits are "
                                 "needed", spath, lineno)
            p[k] = (-1.0 if sign == "-" else 1.0) * int(data) * GSI_UNITS[unit]
        ids.append(_gsi_id(words["11"][2]))
        xyz.append(p)
        lines.append(lineno)
    if not ids:
        raise InputError(f"no block with coordinates (words 81, 82, 83) found ({skipped} blocks "
                         "without coordinates); a GSI export of coordinates is needed", spath)
    ids_a = np.array(ids, dtype=str)
    lines_a = np.array(lines, dtype=np.int64)
    _check_duplicates(ids_a, lines_a, spath)
    return SurveyPoints(spath, ids_a, np.array(xyz), lines_a, "gsi", skipped)


def guess_format(path) -> str:
    """``"gsi"`` when the first data line looks like GSI words, else ``"csv"``."""
    for raw in read_text(path).splitlines():
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        return "gsi" if (s.startswith("*") or _WORD.match(s.split()[0])) else "csv"
    return "csv"


def read_points(path, fmt: str | None = None, units: str | None = None) -> SurveyPoints:
    """Read total-station points in ``fmt`` (``csv``/``gsi``; guessed when None)."""
    fmt = fmt or guess_format(path)
    if fmt == "gsi":
        if units is not None:
            raise InputError("GSI words carry their own units; --units applies to CSV only",
                             str(path))
        return read_points_gsi(path)
    if fmt == "csv":
        return read_points_csv(path, units)
    raise ValueError(fmt)


def format_gsi(ids, xyz, gsi16: bool = True, unit: str = "8", angle_blocks: bool = False,
               rng=None) -> str:
    """Write points as a GSI block per point (the simulator's survey export).

    With ``angle_blocks`` an angle/distance-only block (words 11, 21, 22, 31) is
    inserted before every coordinate block, as a real measurement export holds them.
    """
    width = 16 if gsi16 else 8
    star = "*" if gsi16 else ""
    factor = GSI_UNITS[unit]
    out = []
    rng = np.random.default_rng(0) if rng is None else rng
    for k, (pid, p) in enumerate(zip(ids, np.asarray(xyz, float)), 1):
        pid_w = f"11{k:04d}+{str(pid).rjust(width, '0')[-width:]}"
        if angle_blocks:
            hz, v, d = rng.uniform(0, 360), rng.uniform(80, 100), np.linalg.norm(p)
            out.append(star + " ".join([
                pid_w, f"21.324+{int(round(hz * 1e5)):0{width}d}",
                f"22.324+{int(round(v * 1e5)):0{width}d}", f"31..00+{int(round(d)):0{width}d}"]))
        words = [pid_w]
        for wi, val in zip(("81", "82", "83"), p):
            n = int(round(abs(val) / factor))
            words.append(f"{wi}..0{unit}{'-' if val < 0 else '+'}{n:0{width}d}")
        out.append(star + " ".join(words))
    return "\n".join(out) + "\n"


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
