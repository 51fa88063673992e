"""Errors of recorded results against the recorded reference, as the papers tabulate them.

A results group ``g`` is compared with the reference group ``g`` and with every
reference group named ``g_<something>`` (``attitude_truth`` in simulations).  Samples are
matched by ``t`` (identical times, else linear interpolation of the reference, NaN
outside its time span).  Angles are compared per axis present in both
(``pitch``, ``yaw``, ``roll``), positions when both have ``X``, ``Y``, ``Z``.

* Attitude (seed 000 §4.2, seed 001 §5.2): mean, 1σ, RMS, max |e| in arcminutes,
  raw and with the fixed reference misalignment removed: the rotation
  ``R_meas ≈ R_ref·Q`` (:func:`core.stats.estimate_alignment`) when all three axes
  have a reference, else the per-axis zero offset (the tilt sensor gives no yaw;
  seed 001 §5.2 aligns the zero before comparing); estimated per segment label when
  the results have a ``segment`` column (each segment measures in its own way).
* Position (seed 001 Tables 1–2): RMSE per axis in mm and the relative error
  ``δ = |P − P̄| / |P̄|`` (eq. 25), max and mean.
* Where the results have a ``segment`` column, the same per segment label.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from core import stats
from core.geometry.rotation import ARCMIN, euler_to_matrix, matrix_to_euler
from core.io.errors import InputError
from core.session import layout as L


def _scale(units: Mapping[str, str], key: str, table: Mapping[str, float], what: str,
           file: str | None) -> float:
    u = str(units.get(key, ""))
    if u not in table:
        raise InputError(f"{key} has units {u!r}; {what} units ({', '.join(table)}) are needed",
                         file)
    return table[u]


def _match(t_res, t_ref, y_ref: np.ndarray, angular: bool, n: int) -> np.ndarray:
    """Reference values at the ``n`` result times (rows of ``y_ref`` are samples).

    Without a ``t`` on either side, rows are paired by index (equal lengths needed).
    """
    if t_res is None or t_ref is None:
        return y_ref if len(y_ref) == n else np.full((n,) + y_ref.shape[1:], np.nan)
    if t_ref.shape == t_res.shape and np.array_equal(t_ref, t_res):
        return y_ref
    order = np.argsort(t_ref, kind="stable")
    ts, ys = t_ref[order], y_ref[order]
    out = np.full((len(t_res),) + ys.shape[1:], np.nan)
    if len(ts) == 0:
        return out
    inside = (t_res >= ts[0]) & (t_res <= ts[-1])
    for k in range(ys.shape[1]):
        col = np.unwrap(ys[:, k]) if angular else ys[:, k]
        out[inside, k] = np.interp(t_res[inside], ts, col)
    return out


def _align(err_raw, att_meas, att_ref, rows, axes, err_al) -> dict:
    """Remove the fixed misalignment estimated over ``rows``; fills ``err_al[rows]``."""
    if rows.sum() < 1:
        return {}
    if len(axes) == 3:
        Rm, Rr = euler_to_matrix(att_meas[rows]), euler_to_matrix(att_ref[rows])
        Q = stats.estimate_alignment(Rm, Rr)
        err_al[rows] = stats.attitude_errors_arcmin(
            matrix_to_euler(stats.remove_alignment(Rm, Q)), att_ref[rows])
        return {"method": "rotation: R_meas = R_ref·Q, Q the chordal mean",
                "euler_deg": np.rad2deg(matrix_to_euler(Q)).tolist(),
                "angle_arcmin": float(np.arccos(np.clip((np.trace(Q) - 1) / 2, -1, 1)) * ARCMIN)}
    off = err_raw[rows].mean(axis=0)
    err_al[rows] = err_raw[rows] - off
    return {"method": "zero offset per axis (no full reference attitude)",
            "offset_arcmin": dict(zip(axes, off.tolist()))}


@dataclass(frozen=True)
class Comparison:
    """One results group against its reference (angles in radians, positions in mm)."""

    group: str                             # results group
    reference_group: str
    t: np.ndarray
    axes: tuple[str, ...]                  # attitude axes compared
    att_meas: np.ndarray | None            # (N, k) rad
    att_ref: np.ndarray | None             # (N, k) rad
    err_raw: np.ndarray | None             # (N, k) arcmin
    err_aligned: np.ndarray | None         # (N, k) arcmin
    alignment: dict
    pos_meas: np.ndarray | None            # (N, 3) mm
    pos_ref: np.ndarray | None             # (N, 3) mm
    segment: np.ndarray | None

    @property
    def key(self) -> str:
        """Name of this comparison in the statistics: the reference group's name."""
        return self.reference_group

    @property
    def label(self) -> str:
        return f"results/{self.group} vs reference/{self.reference_group}"


def compare(group: str, res: Mapping[str, np.ndarray], ref: Mapping[str, np.ndarray],
            units: Mapping[str, str], file: str | None = None,
            reference_group: str | None = None) -> Comparison | None:
    """Compare ``results/<group>`` with ``reference/<reference_group>`` (default the same
    name); None if nothing is comparable."""
    rg = group if reference_group is None else reference_group
    t_res = np.asarray(res["t"], float) if "t" in res else None
    t_ref = np.asarray(ref["t"], float) if "t" in ref else None
    n = len(next(iter(res.values())))
    t = t_res if t_res is not None else np.arange(n, dtype=float)
    axes = tuple(a for a in L.ANGLES if a in res and a in ref)
    att_meas = att_ref = err_raw = err_al = None
    alignment: dict = {}
    if axes:
        cm = np.column_stack([np.asarray(res[a], float) * _scale(
            units, f"results/{group}/{a}", L.ANGLE_UNITS, "angle", file) for a in axes])
        cr = np.column_stack([np.asarray(ref[a], float) * _scale(
            units, f"reference/{rg}/{a}", L.ANGLE_UNITS, "angle", file) for a in axes])
        att_meas, att_ref = cm, _match(t_res, t_ref, cr, True, n)
        err_raw = stats.attitude_errors_arcmin(att_meas, att_ref)
        ok = np.all(np.isfinite(err_raw), axis=1)
        err_al = np.full_like(err_raw, np.nan)
        seg = np.asarray(res["segment"]) if "segment" in res else None
        if seg is None:
            alignment = _align(err_raw, att_meas, att_ref, ok, axes, err_al)
        else:  # each segment has its own frame relation to the reference (seed 001 §5.2)
            alignment = {"method": "per segment",
                         "segments": {str(lab): _align(err_raw, att_meas, att_ref,
                                                       ok & (seg == lab), axes, err_al)
                                      for lab in np.unique(seg)}}
    pos_meas = pos_ref = None
    if all(c in res for c in L.POSITION) and all(c in ref for c in L.POSITION):
        pm = np.column_stack([np.asarray(res[c], float) * _scale(
            units, f"results/{group}/{c}", L.LENGTH_UNITS, "length", file) for c in L.POSITION])
        pr = np.column_stack([np.asarray(ref[c], float) * _scale(
            units, f"reference/{rg}/{c}", L.LENGTH_UNITS, "length", file) for c in L.POSITION])
        pos_meas, pos_ref = pm, _match(t_res, t_ref, pr, False, n)
    if not axes and pos_meas is None:
        return None
    seg = np.asarray(res["segment"]) if "segment" in res else None
    return Comparison(group, rg, t, axes, att_meas, att_ref, err_raw, err_al, alignment,
                      pos_meas, pos_ref, seg)


def _tables(c: Comparison, rows: np.ndarray) -> dict:
    out: dict = {"n": int(rows.sum())}
    if c.axes:
        raw = {a: stats.axis_stats(c.err_raw[rows, k]).as_dict() for k, a in enumerate(c.axes)}
        al = {a: stats.axis_stats(c.err_aligned[rows, k]).as_dict() for k, a in enumerate(c.axes)}
        if any(v["n"] for v in raw.values()):
            out["attitude"] = {"axes": list(c.axes), "units": "arcmin", "raw": raw, "aligned": al,
                               "alignment": c.alignment}
    if c.pos_meas is not None:
        ok = rows & np.all(np.isfinite(c.pos_meas), axis=1) & np.all(np.isfinite(c.pos_ref), axis=1)
        if ok.any():
            d = c.pos_meas[ok] - c.pos_ref[ok]
            ps = stats.position_stats(c.pos_meas[ok], c.pos_ref[ok])
            out["position"] = {
                "units": "mm", "n": ps.n, "rmse_mm": dict(zip(L.POSITION, ps.rmse)),
                "mean_error_mm": dict(zip(L.POSITION, d.mean(axis=0).tolist())),
                "max_abs_error_mm": dict(zip(L.POSITION, np.abs(d).max(axis=0).tolist())),
                "delta_max": ps.delta_max, "delta_mean": ps.delta_mean}
    return out


def comparison_statistics(c: Comparison) -> dict:
    """The paper tables of one comparison (JSON-able), per segment label when present."""
    out = _tables(c, np.ones(len(c.t), bool))
    if c.segment is not None:
        out["segments"] = {str(s): _tables(c, c.segment == s) for s in np.unique(c.segment)}
    return out


def comparisons(results: Mapping[str, Mapping[str, np.ndarray]],
                reference: Mapping[str, Mapping[str, np.ndarray]],
                units: Mapping[str, str], file: str | None = None) -> list[Comparison]:
    """Every (results group, reference group ``g`` or ``g_*``) pair that is comparable."""
    out = []
    for g, res in results.items():
        if not res:
            continue
        for r in reference:
            if (r == g or r.startswith(g + "_")) and reference[r]:
                c = compare(g, res, reference[r], units, file, r)
                if c is not None:
                    out.append(c)
    return out


def compute_statistics(results, reference, units, file: str | None = None) -> dict:
    """``{"groups": {reference group: tables}}`` for every comparison (each table also
    names its ``results`` and ``reference`` groups)."""
    return {"groups": {c.key: {"results": c.group, "reference": c.reference_group,
                               **comparison_statistics(c)}
                       for c in comparisons(results, reference, units, file)}}
