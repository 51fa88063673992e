"""Replay: run a recorded session through its pipeline again, offline.

Pipelines are registered by session kind::

    def beams_pipeline(streams, calibrations, config) -> {"attitude": {"t": ..., "pitch": ...}}
    register_pipeline("beams", beams_pipeline, units={"pitch": "rad", ...})

``fn(streams, calibrations, config)`` gets the raw streams (``{group: {name:
array}}``), the calibration records by name (dicts, as recorded or as replaced by
the user) and the rig configuration, and returns the results groups.  It must be a
pure function of these: replaying an unchanged session reproduces its results.

Lookup of a kind not registered yet: the built-in table :data:`PIPELINE_MODULES`
(modules that call :func:`register_pipeline` when imported), then the module
``core.pipelines.<kind>`` if a system's owner provides one.

The replayed session is a new file: same config, streams and reference, the
(possibly replaced) calibrations, the new results and statistics, and provenance
``derived_from`` (path), ``derived_from_uuid``, ``derived_from_sha256``.
"""

from __future__ import annotations

import importlib
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

from core.io.errors import InputError
from core.session.layout import dumps
from core.session.reader import Series, file_sha256, read_session
from core.session.record import record_session

Pipeline = Callable[[Series, dict, dict], Mapping[str, Mapping[str, np.ndarray]]]

#: kind -> module that registers its pipeline on import
PIPELINE_MODULES = {"beams": "core.session.pipeline_beams",
                    "segmented": "core.session.pipeline_segmented",
                    "near": "core.session.pipeline_near",
                    "far": "core.session.pipeline_far"}


@dataclass(frozen=True)
class PipelineSpec:
    kind: str
    fn: Pipeline
    units: dict[str, str] = field(default_factory=dict)
    description: str = ""


_REGISTRY: dict[str, PipelineSpec] = {}


def register_pipeline(kind: str, fn: Pipeline, units: Mapping[str, str] | None = None,
                      description: str = "") -> None:
    """Make ``fn`` the replay pipeline of sessions of ``kind`` (replaces an earlier one).

    ``units`` names the units of the result datasets that the defaults
    (:data:`core.session.layout.DEFAULT_UNITS`: s, mm, px, rad) do not cover.
    """
    _REGISTRY[str(kind)] = PipelineSpec(str(kind), fn, dict(units or {}),
                                        description or (fn.__doc__ or "").strip().split("\n")[0])


def unregister_pipeline(kind: str) -> None:
    _REGISTRY.pop(str(kind), None)


def get_pipeline(kind: str, file: str | None = None) -> PipelineSpec:
    """The pipeline of ``kind``; InputError when no pipeline is known for it."""
    if kind not in _REGISTRY:
        for module in (PIPELINE_MODULES.get(kind), f"core.pipelines.{kind}"):
            if not module:
                continue
            try:
                importlib.import_module(module)
            except ModuleNotFoundError as exc:
                if exc.name and module.startswith(exc.name):
                    continue  # that module does not exist (yet)
                raise
            if kind in _REGISTRY:
                break
    if kind not in _REGISTRY:
        known = ", ".join(sorted(set(_REGISTRY) | set(PIPELINE_MODULES))) or "none"
        raise InputError(f"no replay pipeline for sessions of kind {kind!r} (pipelines: {known})",
                         file)
    return _REGISTRY[kind]


@dataclass(frozen=True)
class ReplayResult:
    path: str
    uuid: str
    n_samples: int          # result rows written
    data_seconds: float     # time span of the recorded data (0 when unknown)
    replay_seconds: float   # wall-clock time of the pipeline run

    @property
    def speedup(self) -> float:
        return self.data_seconds / self.replay_seconds if self.replay_seconds > 0 else float("inf")


def _span(series: Series) -> float:
    lo, hi = np.inf, -np.inf
    for cols in series.values():
        t = cols.get("t")
        if t is not None and len(t):
            lo, hi = min(lo, float(np.min(t))), max(hi, float(np.max(t)))
    return hi - lo if hi > lo else 0.0


def replay(source: str | os.PathLike, out: str | os.PathLike,
           calibrations: Mapping[str, Mapping] | None = None,
           provenance: Mapping[str, str] | None = None) -> ReplayResult:
    """Replay ``source`` into a new session ``out``; ``calibrations`` replace records by name."""
    src = str(source)
    s = read_session(src)
    spec = get_pipeline(s.kind, src)
    cals = {k: dict(v) for k, v in s.calibrations.items()}
    replaced = sorted(calibrations or {})
    for name in replaced:
        if name not in cals:
            raise InputError(f"the session has no calibration {name!r} to replace; it has "
                             f"{', '.join(sorted(cals)) or 'none'}", src)
        cals[name] = dict(calibrations[name])
    if not s.streams:
        raise InputError("the session holds no raw streams, so there is nothing to replay", src)
    t0 = time.perf_counter()
    results = spec.fn({g: dict(c) for g, c in s.streams.items()}, cals, dict(s.config))
    dt = time.perf_counter() - t0
    if not results:
        raise InputError("the replay pipeline produced no results from this session", src)
    # recorded units by "section/group/name" (old results excluded), then the pipeline's
    units = {k: v for k, v in s.units.items() if not k.startswith("results/")}
    units.update(spec.units)
    prov = {"source": "replay", "derived_from": str(Path(src).resolve()),
            "derived_from_uuid": s.uuid, "derived_from_sha256": file_sha256(src),
            "derived_from_status": s.status, "replaced_calibrations": dumps(replaced),
            "pipeline": f"{getattr(spec.fn, '__module__', '?')}.{getattr(spec.fn, '__qualname__', '?')}",
            "original_provenance": dumps(s.provenance)}
    prov.update(provenance or {})
    uid = record_session(out, s.kind, config=s.config, calibrations=cals, streams=s.streams,
                         results=results, reference=s.reference,
                         residuals=s.residuals if not replaced else None, provenance=prov,
                         units=units, title=f"replay of {s.title or s.kind}",
                         descriptions={k: v for k, v in s.descriptions.items()
                                       if not (replaced and k.startswith("residuals/"))})
    n = max((len(next(iter(c.values()))) for c in results.values() if c), default=0)
    return ReplayResult(str(out), uid, int(n), _span(s.streams), dt)
