"""The posemeter session file: an HDF5 layout in the NeXus style (``docs/session_format.md``).

One file holds one session::

    /                         NXroot    default="entry", posemeter_format, posemeter_format_version
    /entry                    NXentry   default="attitude" | "position" | "data"
        definition            "posemeter-session"
        format_version        "1.0"
        uuid, kind, title, start_time (ISO 8601 UTC)
        config                JSON text: the rig configuration
        calibrations/         NXcollection: one JSON text dataset per calibration record
        streams/<group>/      NXdata: raw streams (t [s] first, then the signals)
        results/<group>/      NXdata: estimated series (positions, attitudes, labels, quality)
        reference/<group>/    NXdata: the reference series (turntable, tilt sensor, truth)
        residuals/<group>/    NXdata: calibration residuals per point (Fig. 8, 13 of the papers)
        statistics            JSON text: the error statistics (paper tables)
        provenance/           NXcollection: version, command, host, operator note, derived_from ...
        attitude/, position/  NXdata: default plots, hard links into results/<group>
        data/                 NXdata: default plot when there are no results (first stream)
        end/                  NXcollection, written LAST: status, stop_time, n_samples
        end_time              ISO 8601 UTC (written with end/)

Every dataset carries a ``units`` attribute (``""`` for text, ``"1"`` for counts and
labels).  Large metadata is stored as datasets, never attributes (64 kB limit).
A series group is a set of equal-length datasets whose first axis is the sample
index; its axis dataset is ``t`` (seconds) when present, else its first dataset.

Version rule: ``MAJOR.MINOR``.  A reader accepts any file of its own major version
(newer minors only add groups or datasets, which readers ignore) and refuses other
majors with a clear message.
"""

from __future__ import annotations

import json
import math
from typing import Any, Mapping

from core.io.fileio import jsonable

FORMAT_NAME = "posemeter-session"
FORMAT_VERSION = "1.0"
FORMAT_MAJOR = 1

ENTRY = "entry"
#: sections holding series groups (name -> NeXus class)
SERIES_SECTIONS = ("streams", "results", "reference", "residuals")
PLOT_GROUPS = ("attitude", "position", "data")
END_GROUP = "end"
#: allowed end statuses
STATUSES = ("success", "aborted", "failed")

ANGLES = ("pitch", "yaw", "roll")
POSITION = ("X", "Y", "Z")

#: per-sample bookkeeping columns, never chosen as the plotted NXdata signal
BOOKKEEPING = ("frame", "frame_counter", "counter", "host_time", "timestamp", "valid",
               "strobe", "n_peaks", "segment", "label", "quality", "id", "point", "spot")

#: units used when the caller names none (code units: mm, px, radians, seconds)
DEFAULT_UNITS = {
    "t": "s", "time": "s", "host_time": "s", "timestamp": "s",
    "frame": "1", "frame_counter": "1", "counter": "1", "id": "1", "point": "1",
    "segment": "1", "label": "1", "quality": "1", "valid": "1", "spot": "1",
    "X": "mm", "Y": "mm", "Z": "mm", "x": "mm", "y": "mm", "z": "mm",
    "dX": "mm", "dY": "mm", "dZ": "mm",
    "u": "px", "v": "px", "du": "px", "dv": "px",
    "pitch": "rad", "yaw": "rad", "roll": "rad",
    "amplitude": "DN", "intensity": "DN", "signal": "DN", "signals": "DN", "line": "DN",
    "area": "px^2",
}

#: angle units the reader converts (to radians)
ANGLE_UNITS = {"rad": 1.0, "radian": 1.0, "radians": 1.0,
               "deg": math.pi / 180.0, "degree": math.pi / 180.0, "degrees": math.pi / 180.0,
               "arcmin": math.pi / 10800.0, "arcsec": math.pi / 648000.0}
#: length units the reader converts (to mm)
LENGTH_UNITS = {"mm": 1.0, "m": 1000.0, "cm": 10.0, "um": 1e-3}


def resolve_units(section: str, group: str, name: str, units: Mapping[str, str] | None) -> str:
    """Units of dataset ``name`` of ``section/group``.

    ``units`` may name ``"section/group/name"``, ``"group/name"`` or ``"name"``
    (most specific first); otherwise :data:`DEFAULT_UNITS`.  Raises ``ValueError``
    (a programming error, not bad input) when nothing names it.
    """
    units = units or {}
    for key in (f"{section}/{group}/{name}", f"{group}/{name}", name):
        if key in units:
            return str(units[key])
    if name in DEFAULT_UNITS:
        return DEFAULT_UNITS[name]
    raise ValueError(f"no units for {section}/{group}/{name}: give them in the units mapping "
                     f"(e.g. {{'{group}/{name}': 'mm'}})")


def axis_name(names) -> str:
    """The axis dataset of a series group: ``t`` when present, else the first name."""
    names = list(names)
    return "t" if "t" in names else names[0]


def dumps(obj: Any) -> str:
    """JSON text of ``obj`` as stored in a session (floats round-trip exactly)."""
    return json.dumps(jsonable(obj), indent=1, allow_nan=False, sort_keys=False)
