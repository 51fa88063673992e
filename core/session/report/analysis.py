"""What a report is computed from: the comparisons of a session's results with its
reference, their statistics, and the residual figures of its calibration records.

The tables are the papers' (computed from the recorded series by
:mod:`core.session.statistics`): attitude error per axis (mean, 1σ, max |e|, RMS in
arcminutes), raw and with the fixed reference misalignment removed; position RMSE
per axis and relative error δ (seed 001 eq. 25); calibration residuals (seed 000
Fig. 8, seed 001 Fig. 13 and Table 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable

import numpy as np

from core.session import layout as L
from core.session.reader import Session
from core.session.statistics import Comparison, comparison_statistics, comparisons

RESIDUAL_KEYS = ("rms", "rmse", "resid", "error", "delta", "sigma", "max_", "mean_")


@dataclass(frozen=True)
class ReportModel:
    """A session and what its report is computed from (built once by :func:`build_model`)."""
    session: Session
    comparisons: list[Comparison]
    tables: dict[str, dict]          # group -> comparison_statistics
    calibration_figures: dict[str, list[tuple[str, float]]]  # calibration -> [(key, value)]


def build_model(s: Session) -> ReportModel:
    """Compare every result group with its reference and compute the paper tables."""
    cmps = comparisons(s.results, s.reference, s.units, s.path)
    tables = {c.key: comparison_statistics(c) for c in cmps}
    cal = {name: list(calibration_record_figures(rec)) for name, rec in s.calibrations.items()}
    return ReportModel(s, cmps, tables, {k: v for k, v in cal.items() if v})


def calibration_record_figures(rec: Any) -> Iterable[tuple[str, float]]:
    """Scalar residual statistics of a calibration record: top-level numbers named like
    rmse/residual/error/sigma; every number inside sub-objects named like that or
    ``check``, ``verification``, ``table*``; and those of the chosen model (``mapping``)
    and its entry under ``methods``/``models``."""
    if not isinstance(rec, dict):
        return
    chosen = rec.get("mapping") if isinstance(rec.get("mapping"), str) else None

    def walk(obj: dict, prefix: str, depth: int, take_all: bool):
        for k, v in obj.items():
            key = f"{prefix}.{k}" if prefix else str(k)
            name = str(k).lower()
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                if take_all or any(w in name for w in RESIDUAL_KEYS):
                    yield key, float(v)
            elif isinstance(v, dict) and depth < 3:
                if name in ("methods", "models"):
                    if chosen and isinstance(v.get(chosen), dict):
                        yield from walk(v[chosen], f"{key}.{chosen}", depth + 1, False)
                elif k == chosen:
                    yield from walk(v, key, depth + 1, take_all)
                elif (name in ("check", "verification") or name.startswith("table")
                      or any(w in name for w in RESIDUAL_KEYS)):
                    yield from walk(v, key, depth + 1, True)

    yield from walk(rec, "", 0, False)


def data_span_s(s: Session) -> float:
    """Seconds from the first to the last time stamp of any stream, result or reference."""
    lo, hi = math.inf, -math.inf
    for sec in (s.streams, s.results, s.reference):
        for cols in sec.values():
            t = cols.get("t")
            if t is not None and len(t) and np.issubdtype(np.asarray(t).dtype, np.number):
                lo, hi = min(lo, float(np.nanmin(t))), max(hi, float(np.nanmax(t)))
    return hi - lo if hi > lo else 0.0


def stream_rows(s: Session) -> list[dict]:
    """Per raw-stream group: rows, columns and shapes, time span, rate, frame gaps."""
    out = []
    for key, n in s.n_samples.items():
        if not key.startswith("streams/"):
            continue
        g = key.split("/", 1)[1]
        cols = s.streams.get(g, {})
        shapes = {k.rsplit("/", 1)[1]: v for k, v in s.stream_shapes.items()
                  if k.startswith(key + "/")}
        row = {"group": g, "rows": n, "columns": ", ".join(
            f"{c}{'' if len(sh) == 1 else '[' + '×'.join(map(str, sh[1:])) + ']'}"
            f" ({s.unit('streams', g, c) or '-'})" for c, sh in shapes.items()),
            "span_s": float("nan"), "rate_hz": float("nan"), "missing_frames": None,
            "every": int(getattr(s, "record_every", {}).get(key, 1))}
        t = cols.get("t")
        if t is not None and n > 1 and np.issubdtype(t.dtype, np.number):
            span = float(np.nanmax(t) - np.nanmin(t))
            row["span_s"] = span
            row["rate_hz"] = (n - 1) / span if span > 0 else float("nan")
        fr = cols.get("frame")
        if fr is not None and n > 1 and np.issubdtype(fr.dtype, np.integer):
            d = np.diff(fr.astype(np.int64))
            k = row["every"]
            # a thinned stream keeps the frames whose counter is a multiple of k: steps of
            # k are by design; a longer step lost (step // k − 1) frames it would have kept
            row["missing_frames"] = int(np.sum(d[d > 1] - 1)) if k == 1 else \
                int(np.sum(d[d > k] // k - 1))
            if row["span_s"] > 0:    # the device's frame rate, whatever was lost
                row["rate_hz"] = float(fr[-1] - fr[0]) / row["span_s"]
        out.append(row)
    return out


def residual_stats(cols: dict[str, np.ndarray], s: Session, g: str):
    """Per residual quantity of group ``g``: (name, unit, n, mean, RMS, max |e|); a vector
    quantity counts by its norm."""
    axis = L.axis_name(cols) if cols else None
    for name, a in cols.items():
        if name == axis or not np.issubdtype(np.asarray(a).dtype, np.floating):
            continue
        v = np.asarray(a, float).reshape(len(a), -1)
        v = v[np.all(np.isfinite(v), axis=1)]
        if not len(v):
            continue
        norm = np.linalg.norm(v, axis=1) if v.shape[1] > 1 else np.abs(v[:, 0])
        yield name, s.unit("residuals", g, name), len(v), float(v.mean()), \
            float(np.sqrt(np.mean(norm ** 2))), float(norm.max())
