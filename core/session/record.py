"""Write a whole session in one call (simulations, replays, exports from other tools)."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from core.io.fileio import output_parent
from core.session.recorder import SessionRecorder

SeriesIn = Mapping[str, Mapping[str, Any]]


def record_session(path: str | os.PathLike, kind: str, *, config: Mapping | None = None,
                   calibrations: Mapping[str, Mapping] | None = None,
                   streams: SeriesIn | None = None, results: SeriesIn | None = None,
                   reference: SeriesIn | None = None, residuals: SeriesIn | None = None,
                   statistics: Mapping | None = None, provenance: Mapping | None = None,
                   units: Mapping[str, str] | None = None, title: str = "",
                   status: str = "success", compression: str | None = "auto",
                   descriptions: Mapping[str, str] | None = None) -> str:
    """Write a complete session file atomically (temporary file, then rename).

    ``streams``, ``results``, ``reference`` and ``residuals`` are named groups of
    equal-length arrays, one row per sample, normally with a time axis ``t`` in
    seconds::

        results={"attitude": {"t": t, **Attitude.from_matrix(R).columns()}}   # rad

    ``units`` maps ``"group/name"`` or ``"name"`` to units for names that
    :data:`core.session.layout.DEFAULT_UNITS` does not cover (code units are the
    defaults: s, mm, px, **rad**).  ``statistics`` None: computed from results
    against the reference group of the same name.  ``descriptions`` maps
    ``"section/group"`` to one line saying what the group is.  Returns the session's uuid.
    """
    path = Path(path)
    directory = output_parent(path, file=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    os.close(fd)
    os.unlink(tmp)
    try:
        rec = SessionRecorder(tmp, kind, config=config, calibrations=calibrations,
                              provenance=provenance, title=title, units=units,
                              flush_interval=None, compression=compression)
        try:
            for section, groups in (("streams", streams), ("results", results),
                                    ("reference", reference), ("residuals", residuals)):
                for name, cols in (groups or {}).items():
                    if cols:
                        rec.append(section, name, cols,
                                   description=(descriptions or {}).get(f"{section}/{name}"))
        except BaseException:
            rec.close("failed")
            raise
        rec.close(status, statistics=statistics)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return rec.uuid


def record_simulation(path: str | os.PathLike, kind: str, config: Mapping,
                      calibrations: Mapping[str, Mapping], streams: SeriesIn,
                      results: SeriesIn, reference: SeriesIn, statistics: Mapping | None = None,
                      provenance: Mapping | None = None, *, residuals: SeriesIn | None = None,
                      units: Mapping[str, str] | None = None, seed: int | None = None,
                      descriptions: Mapping[str, str] | None = None) -> str:
    """``posemeter simulate KIND -o DIR`` writes ``DIR/session.h5`` with this one call.

    See :func:`record_session` for the arguments; ``seed`` goes to the provenance.
    """
    prov = {"source": "simulation"}
    if seed is not None:
        prov["seed"] = str(int(seed))
    prov.update(provenance or {})
    return record_session(path, kind, config=config, calibrations=calibrations, streams=streams,
                          results=results, reference=reference, residuals=residuals,
                          statistics=statistics, provenance=prov, units=units,
                          title=f"simulated {kind} session", descriptions=descriptions)


def as_series(columns: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Columns as numpy arrays (a convenience for callers building groups)."""
    return {k: np.asarray(v) for k, v in columns.items()}
