"""Leica GSI-8 / GSI-16 total-station exports: words, units, polar reduction.

A block is one line of blank-separated words.  A word is ``WI`` (2 ASCII digits, the
word index), 4 information characters (the last one is the unit digit), a sign and
8 (GSI-8) or 16 (GSI-16) data characters; a block starting with ``*`` is GSI-16.
Everything is ASCII: a word holding any other character (``²``, Arabic-Indic or
full-width digits) is a broken word, never a number.

Words used (Leica GSI manual):

====  =========================================  ============================
WI    meaning                                    unit digits
====  =========================================  ============================
11    point id (leading zeros dropped)           —
21    horizontal angle Hz                        angle
22    zenith angle V                             angle
31    slope distance SD                          length
32    horizontal distance HD                     length
81-3  easting / northing / height → X / Y / Z    length
84-6  station easting / northing / height        length
87    reflector height ht                        length
88    instrument height hi                       length
====  =========================================  ============================

Unit digits: lengths 0 = 1 mm (metre, 3 decimals), 1 = 1/1000 ft, 6 = 1/10 mm,
7 = 1/10000 ft, 8 = 1/100 mm; angles 2 = 400 gon (5 decimals), 3 = 360° decimal
(5 decimals), 4 = 360° sexagesimal ``DDDMMSSs`` (tenths of a second), 5 = 6400 mil
(4 decimals).

Polar reduction (``INTERFACES.md``, ``points``): a block with a distance but no
coordinates is reduced from the station,

    HD = SD·sin V,  X = Xs + HD·sin Hz,  Y = Ys + HD·cos Hz,  Z = Zs + hi + SD·cos V − ht

(with word 32 instead of 31: ``SD·cos V = HD·cot V``).  The station ``(Xs, Ys, Zs)``
is that of the last station block (words 84/85/86) before it, else the origin; ``hi``
is the station block's word 88, else the block's own word 88, else 0; ``ht`` the
block's word 87, else 0.  Hz is used as recorded (no orientation correction).  A
zero distance is an orientation sighting (skipped and counted).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from core.io.errors import InputError

#: mm per data unit, by the unit digit of a GSI length word
LENGTH_UNITS = {"0": 1.0, "1": 0.3048, "6": 0.1, "7": 0.03048, "8": 0.01}
LENGTH_NAMES = {"0": "m", "1": "ft", "6": "1/10 mm", "7": "1/10000 ft", "8": "1/100 mm"}
#: radians per data unit (DMS handled apart), by the unit digit of a GSI angle word
ANGLE_UNITS = {"2": math.pi / 200 * 1e-5, "3": math.pi / 180 * 1e-5, "5": 2 * math.pi / 6400 * 1e-4}
ANGLE_NAMES = {"2": "gon", "3": "decimal degrees", "4": "DMS", "5": "mil"}
COORD_WORDS = ("81", "82", "83")
STATION_WORDS = ("84", "85", "86")
#: a coordinate (or station) farther than this from the origin is no survey of a hall (mm)
MAX_COORD_MM = 1e7

_WORD = re.compile(r"([0-9]{2})([!-~]{4})([+-])([!-~]*)", re.ASCII)
_DIGITS = re.compile(r"[0-9]+", re.ASCII)


def looks_like_gsi(line: str) -> bool:
    """True when the first word of ``line`` is a GSI word (or it starts with ``*``)."""
    s = line.strip()
    return s.startswith("*") or bool(s and _WORD.fullmatch(s.split()[0]))


@dataclass(frozen=True, eq=False)
class GsiPoints:
    """Points read from a GSI file: ``ids``, ``xyz`` ``(N, 3)`` mm, ``lines`` (1-based),
    ``polar`` True where the point was reduced from polar observations; counts of
    ``stations`` blocks, ``orientation`` sightings (zero distance) and ``no_data``
    blocks (neither coordinates nor a distance); the angle and length units seen in
    polar blocks; ``origin`` True when a polar block had no station before it."""

    ids: np.ndarray
    xyz: np.ndarray
    lines: np.ndarray
    polar: np.ndarray
    stations: int
    orientation: int
    no_data: int
    angle_units: tuple[str, ...]
    length_units: tuple[str, ...]
    distance_words: tuple[str, ...]
    origin: bool


def _gsi_id(data: str) -> str:
    s = data.lstrip("0")
    return s if s else "0"


class _Block:
    """The words of one block, with typed accessors that raise at the block's line."""

    def __init__(self, line: str, file: str, lineno: int):
        self.file, self.lineno = file, lineno
        gsi16 = line.startswith("*")
        body = line[1:] if gsi16 else line
        width = 16 if gsi16 else 8
        self.words: dict[str, tuple[str, str, str]] = {}
        for tok in body.split():
            m = _WORD.fullmatch(tok)
            if not m or len(m.group(4)) != width:
                fmt = "GSI-16 (block starts with *)" if gsi16 else "GSI-8"
                raise InputError(
                    f"broken GSI word {tok!r}; a {fmt} word is 2 digits of word index, 4 "
                    f"information characters, a sign and {width} data characters, all ASCII",
                    file, lineno)
            wi, info, sign, data = m.groups()
            if wi in self.words:
                raise self.error(f"word {wi} appears twice in one block; one per block is needed")
            self.words[wi] = (info, sign, data)

    def __contains__(self, wi: str) -> bool:
        return wi in self.words

    def error(self, message: str) -> InputError:
        return InputError(message, self.file, self.lineno)

    def _integer(self, wi: str) -> tuple[str, int]:
        info, sign, data = self.words[wi]
        if not _DIGITS.fullmatch(data):
            raise self.error(f"word {wi} data {data!r} is not a number; {len(data)} ASCII "
                             "digits 0-9 are needed")
        return info[-1], (-1 if sign == "-" else 1) * int(data)

    def length(self, wi: str) -> float:
        """Word ``wi`` as a length in mm."""
        unit, n = self._integer(wi)
        if unit not in LENGTH_UNITS:
            raise self.error(f"word {wi} has unit digit {unit!r}, not a length unit; 0 (mm), "
                             "1 (1/1000 ft), 6 (1/10 mm), 7 (1/10000 ft) or 8 (1/100 mm) is "
                             "needed")
        return n * LENGTH_UNITS[unit]

    def angle(self, wi: str) -> float:
        """Word ``wi`` as an angle in radians."""
        unit, n = self._integer(wi)
        if unit == "4":   # DDDMMSSs: degrees, minutes, seconds, tenths of a second
            a = abs(n)
            deg, minutes, tenths = a // 100000, (a // 1000) % 100, a % 1000
            if minutes >= 60 or tenths >= 600:
                raise self.error(f"word {wi} is {deg}°{minutes}'{tenths / 10}\" (DMS); minutes "
                                 "and seconds below 60 are needed")
            return math.copysign(math.radians(deg + minutes / 60 + tenths / 36000), n)
        if unit not in ANGLE_UNITS:
            raise self.error(f"word {wi} has unit digit {unit!r}, not an angle unit; 2 (gon), "
                             "3 (decimal degrees), 4 (DMS) or 5 (mil) is needed")
        return n * ANGLE_UNITS[unit]

    def unit(self, wi: str) -> str:
        return self.words[wi][0][-1]

    def triple(self, names: tuple[str, ...], what: str) -> np.ndarray | None:
        """The three length words ``names`` (all or none), checked against the hall."""
        present = [w for w in names if w in self]
        if not present:
            return None
        if len(present) < 3:
            missing = [w for w in names if w not in self]
            raise self.error(f"block has {what} word(s) {', '.join(present)} but not "
                             f"{', '.join(missing)}; words {', '.join(names)} are all needed")
        p = np.array([self.length(w) for w in names])
        check_extent(p, self.file, self.lineno, what)
        return p


def check_extent(p, file: str, line: int, what: str = "point") -> None:
    """A coordinate beyond ±:data:`MAX_COORD_MM` is bad input at ``line``."""
    for axis, v in zip("XYZ", p):
        if not abs(v) <= MAX_COORD_MM:
            raise InputError(f"{what} {axis} = {v:.6g} mm is far outside any hall; "
                             f"|{axis}| ≤ {MAX_COORD_MM:.0e} mm is needed (check the units)",
                             file, line)


def read_gsi(text: str, file: str) -> GsiPoints:
    """Parse GSI ``text`` (see the module docstring); errors name ``file`` and line."""
    ids: list[str] = []
    xyz: list[np.ndarray] = []
    lines: list[int] = []
    polar: list[bool] = []
    station, hi_station = None, None
    stations = orientation = no_data = 0
    angle_units: set[str] = set()
    length_units: set[str] = set()
    dist_words: set[str] = set()
    origin = False
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line:
            continue
        b = _Block(line, file, lineno)
        s = b.triple(STATION_WORDS, "station")
        if s is not None:
            station = s
            hi_station = b.length("88") if "88" in b else None
            stations += 1
        p = b.triple(COORD_WORDS, "coordinate")
        if p is None and s is None and ("31" in b or "32" in b):
            dw = "31" if "31" in b else "32"
            d = b.length(dw)
            if d < 0:
                raise b.error(f"word {dw} is a negative distance ({d:g} mm); a distance ≥ 0 "
                              "is needed")
            if d == 0:
                orientation += 1
                continue
            for wi, name in (("21", "horizontal angle Hz"), ("22", "zenith angle V")):
                if wi not in b:
                    raise b.error(f"block has a distance (word {dw}) but no {name} (word "
                                  f"{wi}); both angles 21 and 22 are needed to reduce it")
            hz, v = b.angle("21"), b.angle("22")
            if dw == "31":
                hd, dz = d * math.sin(v), d * math.cos(v)
            else:
                if abs(math.sin(v)) < 1e-12:
                    raise b.error("a horizontal distance (word 32) with a zenith angle of 0 or "
                                  "200 gon gives no height; the slope distance 31 is needed")
                hd, dz = d, d * math.cos(v) / math.sin(v)
            hi = hi_station if hi_station is not None else (b.length("88") if "88" in b else 0.0)
            ht = b.length("87") if "87" in b else 0.0
            base = station if station is not None else np.zeros(3)
            origin |= station is None
            p = np.array([base[0] + hd * math.sin(hz), base[1] + hd * math.cos(hz),
                          base[2] + hi + dz - ht])
            check_extent(p, file, lineno, "reduced point")
            angle_units |= {b.unit("21"), b.unit("22")}
            length_units.add(b.unit(dw))
            dist_words.add(dw)
            is_polar = True
        elif p is None:
            if s is None:
                no_data += 1
            continue
        else:
            is_polar = False
        if "11" not in b:
            raise b.error("block has coordinates but no point id (word 11)" if not is_polar else
                          "block has polar observations but no point id (word 11)")
        ids.append(_gsi_id(b.words["11"][2]))
        xyz.append(p)
        lines.append(lineno)
        polar.append(is_polar)
    if not ids:
        parts = [f"{no_data} blocks with neither coordinates nor a distance"]
        if orientation:
            parts.append(f"{orientation} orientation sightings (zero distance)")
        raise InputError(f"no block with coordinates (words 81, 82, 83) or polar observations "
                         f"(21, 22, 31) found ({'; '.join(parts)}); a GSI export of "
                         "coordinates or measurements is needed", file)
    return GsiPoints(np.array(ids, dtype=str), np.array(xyz, dtype=float),
                     np.array(lines, dtype=np.int64), np.array(polar, dtype=bool), stations,
                     orientation, no_data, tuple(sorted(angle_units)),
                     tuple(sorted(length_units)), tuple(sorted(dist_words)), origin)


def format_gsi(ids, xyz, gsi16: bool = True, unit: str = "8", angle_blocks: bool = False,
               rng=None) -> str:
    """Write points as a GSI block per point (the simulator's survey export).

    With ``angle_blocks`` an angle-only sighting (words 11, 21, 22; no distance, so the
    reader skips it) is inserted before every coordinate block, as a real export holds
    them.
    """
    width = 16 if gsi16 else 8
    star = "*" if gsi16 else ""
    factor = LENGTH_UNITS[unit]
    out = []
    rng = np.random.default_rng(0) if rng is None else rng
    for k, (pid, p) in enumerate(zip(ids, np.asarray(xyz, float)), 1):
        pid_w = f"11{k % 10000:04d}+{str(pid).rjust(width, '0')[-width:]}"
        if angle_blocks:
            hz, v = rng.uniform(0, 360), rng.uniform(80, 100)
            out.append(star + " ".join([
                pid_w, f"21.323+{int(round(hz * 1e5)):0{width}d}",
                f"22.323+{int(round(v * 1e5)):0{width}d}"]))
        words = [pid_w]
        for wi, val in zip(COORD_WORDS, p):
            n = int(round(abs(val) / factor))
            words.append(f"{wi}..0{unit}{'-' if val < 0 else '+'}{n:0{width}d}")
        out.append(star + " ".join(words))
    return "\n".join(out) + "\n"
