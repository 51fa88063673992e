"""Reports of a recorded session: a text summary, and an HTML page or PNG files with plots.

The tables are the papers' (computed from the recorded series by
:mod:`core.session.statistics`): attitude error per axis (mean, 1σ, max |e|, RMS in
arcminutes), raw and with the fixed reference misalignment removed; position RMSE
per axis and relative error δ (seed 001 eq. 25); calibration residuals (seed 000
Fig. 8, seed 001 Fig. 13 and Table 1).

Plots use matplotlib's object API (``Figure`` + the Agg canvas, no pyplot state):
it makes static, print-quality figures headless and deterministic, which is what a
report needs; pyqtgraph is kept for the live GUI, where speed matters and its
exporters would need a Qt application.
"""

from __future__ import annotations

import base64
import html
import io
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from core import stats
from core.io.errors import InputError
from core.io.fileio import atomic_write
from core.session import layout as L
from core.session.reader import Session
from core.session.statistics import Comparison, comparison_statistics, comparisons

KIND_TEXT = {
    "beams": "System A: attitude from laser-beam vectors (four lasers, spots on two walls "
             "filmed by wall cameras)",
    "far": "System B far segment: position from four line-scan cameras (5–35 m)",
    "near": "System B near segment: full pose from one area camera and four LEDs (under 5 m)",
    "segmented": "System B: segmented large-range pose (far segment above 5 m, near segment "
                 "below)",
}

#: what the measurement is, for a reader who never saw the rig
KIND_EXPLAIN = {
    "beams": "Four lasers fixed to the object shoot two straight beam lines onto two walls "
             "(8 m apart in the paper); a camera films each wall. From where the four spots "
             "land, the object's attitude (pitch, yaw, roll) is computed and compared with the "
             "turntable the object sits on.",
    "far": "Four line-scan cameras (two per side, one measuring the horizontal and one the "
           "vertical angle) see LEDs on the target from 5 to 35 m; each camera gives a plane "
           "through the LED, and the planes meet at its 3-D position.",
    "near": "One area camera sees four LEDs on a ring of the target (under 5 m) and solves "
            "the target's full pose (position and attitude); a tilt sensor on the target "
            "gives the reference pitch and roll.",
    "segmented": "The target approaches from 35 m to 1 m: above 5 m the line cameras track "
                 "its position (far segment), below 5 m the area camera tracks its full pose "
                 "(near segment); a tracker hands over between them without a gap.",
}

#: the papers' figures, for context (not a pass/fail verdict)
KIND_GOALS = {
    "beams": "Paper (seed 000 §4.2): over a ±10° sinusoidal sweep, roll and yaw errors < 1.5′, "
             "pitch < 3′, all axes < 1′ (1σ); wall check points < 1.5 mm.",
    "far": "Paper (seed 001 §5.1): over 5–35 m, RMSE X 7.48, Y 2.35, Z 33.42 mm; relative error "
           "max 0.37 %, mean 0.13 % (goal < 0.5 %, RMSE < 40 mm).",
    "near": "Paper (seed 001 §5.2): at 1 m and 3 m, roll and pitch within ±1° of the tilt sensor "
            "after zero alignment.",
    "segmented": "Paper (seed 001 §5): far segment relative error < 0.5 %; near segment roll and "
                 "pitch within ±1° of the tilt sensor.",
}

RESIDUAL_KEYS = ("rms", "rmse", "resid", "error", "delta", "sigma", "max_", "mean_")


# --------------------------------------------------------------------------- the model
@dataclass(frozen=True)
class ReportModel:
    session: Session
    comparisons: list[Comparison]
    tables: dict[str, dict]          # group -> comparison_statistics
    calibration_figures: dict[str, list[tuple[str, float]]]  # calibration -> [(key, value)]


def build_model(s: Session) -> ReportModel:
    cmps = comparisons(s.results, s.reference, s.units, s.path)
    tables = {c.key: comparison_statistics(c) for c in cmps}
    cal = {name: list(_residual_figures(rec)) for name, rec in s.calibrations.items()}
    return ReportModel(s, cmps, tables, {k: v for k, v in cal.items() if v})


def _residual_figures(rec: Any) -> Iterable[tuple[str, float]]:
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


def _duration(s: Session) -> float:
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


def _f(x: float, nd: int = 3) -> str:
    if x is None or not np.isfinite(x):
        return "—"
    return f"{0.0 if abs(x) < 0.5 * 10 ** -nd else x:.{nd}f}"   # no "-0.000"


def _header_rows(s: Session) -> list[tuple[str, str]]:
    p = s.provenance
    status = s.status if s.complete else "INTERRUPTED (no end marker: the recording was " \
                                         "killed; data up to the last flush)"
    if s.message:
        status += f" — {s.message}"
    rows = [("file", s.path), ("kind", f"{s.kind} — {KIND_TEXT.get(s.kind, 'session')}"),
            ("title", s.title), ("session id", s.uuid), ("status", status),
            ("start (UTC)", s.start_time), ("stop (UTC)", s.end_time or "—"),
            ("data span", f"{_duration(s):.3f} s"),
            ("samples", ", ".join(f"{k} {v}" for k, v in s.n_samples.items()) or "none"),
            ("recorded by", f"posemeter {p.get('posemeter_version', '?')} on "
                            f"{p.get('host', '?')}: {p.get('command', '')}")]
    if p.get("operator_note"):
        rows.append(("operator note", p["operator_note"]))
    if p.get("derived_from"):
        rows.append(("derived from", f"{p['derived_from']} (session {p.get('derived_from_uuid')}, "
                                     f"sha256 {p.get('derived_from_sha256', '')[:16]}…)"))
        if p.get("replaced_calibrations") not in (None, "[]"):
            rows.append(("replaced calibrations", p["replaced_calibrations"]))
    rows.append(("format", f"{L.FORMAT_NAME} {s.format_version}"))
    return rows


# --------------------------------------------------------------------------- text
def _att_lines(t: dict, which: str) -> list[str]:
    table = {a: stats.AxisStats(**t[which][a]) for a in t["axes"]}
    return stats.format_attitude_table(table).splitlines()


def _alignment_text(al: dict, short: bool = False) -> str:
    if "segments" in al:
        return "fixed misalignment estimated per segment and removed: " + "; ".join(
            f"{k}: {_alignment_text(v, True)}" for k, v in al["segments"].items())
    if "euler_deg" in al:
        e = [60 * x for x in al["euler_deg"]]
        text = f"pitch {e[0]:+.3f}′, yaw {e[1]:+.3f}′, roll {e[2]:+.3f}′"
        return text if short else (f"fixed misalignment estimated from the series and removed: "
                                   f"{text} ({al['angle_arcmin']:.3f}′ in all)")
    if "offset_arcmin" in al:
        text = ", ".join(f"{a} {v:+.3f}′" for a, v in al["offset_arcmin"].items())
        return text if short else "zero offset per axis removed: " + text
    return ""


def _pos_lines(p: dict) -> list[str]:
    lines = [f"{'axis':<6} {'RMSE/mm':>10} {'mean/mm':>10} {'max|e|/mm':>10}"]
    for a in L.POSITION:
        lines.append(f"{a:<6} {p['rmse_mm'][a]:10.3f} {p['mean_error_mm'][a]:10.3f} "
                     f"{p['max_abs_error_mm'][a]:10.3f}")
    lines.append(f"relative error δ = |P − P̄|/|P̄|: max {100 * p['delta_max']:.3f} %, "
                 f"mean {100 * p['delta_mean']:.3f} %  (n = {p['n']})")
    return lines


def _tables_text(t: dict, indent: str = "  ", segment: bool = False) -> list[str]:
    out = []
    if "attitude" in t:
        a = t["attitude"]
        out.append(f"{indent}Attitude error, raw (arcminutes; measured − reference):")
        out += [indent + "  " + x for x in _att_lines(a, "raw")]
        if segment:
            out.append(f"{indent}Attitude error, alignment removed (arcminutes):")
        else:
            out.append(f"{indent}Attitude error, alignment removed (arcminutes):")
            out.append(f"{indent}  {_alignment_text(a['alignment'])}")
        out += [indent + "  " + x for x in _att_lines(a, "aligned")]
    if "position" in t:
        out.append(f"{indent}Position error (mm; measured − reference):")
        out += [indent + "  " + x for x in _pos_lines(t["position"])]
    return out


def _residual_stats(cols: dict[str, np.ndarray], s: Session, g: str):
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


def _key_line(label: str, t: dict) -> list[str]:
    out = []
    if "attitude" in t:
        a = t["attitude"]
        sig = ", ".join(f"{x} {a['aligned'][x]['std']:.3f}′" for x in a["axes"])
        mx = ", ".join(f"{x} {a['aligned'][x]['max_abs']:.3f}′" for x in a["axes"])
        out.append(f"{label}: attitude error 1σ {sig}; max |e| {mx} (alignment removed)")
    if "position" in t:
        p = t["position"]
        r = ", ".join(f"{x} {p['rmse_mm'][x]:.2f}" for x in L.POSITION)
        out.append(f"{label}: position RMSE {r} mm; relative error max "
                   f"{100 * p['delta_max']:.3f} %, mean {100 * p['delta_mean']:.3f} %")
    return out


def key_figures(m: ReportModel) -> list[str]:
    """The headline numbers of each comparison (per segment where there are segments)."""
    out = []
    for c in m.comparisons:
        t = m.tables[c.key]
        desc = m.session.descriptions.get(f"reference/{c.reference_group}")
        label = f"{c.group} vs {re.split(r' [(]|, ', desc)[0]}" if desc else c.label
        if t.get("segments"):
            for lab, st in t["segments"].items():
                out += _key_line(f"{label}, {lab} segment", st)
        else:
            out += _key_line(label, t)
    return out


def summary_text(s: Session, model: ReportModel | None = None) -> str:
    """The report's text: session facts, the paper tables, calibration residuals."""
    m = model or build_model(s)
    w = max(len(k) for k, _ in _header_rows(s))
    out = ["posemeter session report", "=" * 24]
    out += [f"{k:<{w}}  {v}" for k, v in _header_rows(s)]
    if not s.complete:
        out.append("WARNING: this session was interrupted; figures cover the recorded part only.")
    out.append("")
    streams = stream_rows(s)
    if streams:
        out.append("Raw streams")
        out.append("-" * 11)
        for r in streams:
            extra = "" if r["missing_frames"] is None else f", {r['missing_frames']} frames missing"
            if r["every"] > 1 and r["missing_frames"] is not None:
                extra = (f", thinned: every {r['every']}th frame recorded, "
                         f"{r['missing_frames']} of those missing")
            rate = "" if not np.isfinite(r["rate_hz"]) else f", {r['rate_hz']:.6g} Hz over " \
                                                             f"{r['span_s']:.3f} s"
            out.append(f"streams/{r['group']}: {r['rows']} rows{rate}{extra}")
            out.append(f"  {r['columns']}")
        out.append("")
    if m.comparisons:
        out.append("Key figures")
        out.append("-" * 11)
        out += key_figures(m)
        if s.kind in KIND_GOALS:
            out.append(KIND_GOALS[s.kind])
        out.append("")
    out.append("Results against the reference")
    out.append("-" * 29)
    if not m.comparisons:
        out.append("  (the session holds no reference series to compare the results with)")
        out.append("")
    for c in m.comparisons:
        t = m.tables[c.key]
        out.append(f"{c.label}: {t['n']} samples")
        desc = s.descriptions.get(f"reference/{c.reference_group}")
        if desc:
            out.append(f"  reference: {desc}")
        out += _tables_text(t)
        for label, st in t.get("segments", {}).items():
            if "attitude" in st or "position" in st:
                out.append(f"  segment {label}: {st['n']} samples")
                out += _tables_text(st, indent="    ", segment=True)
        out.append("")
    unmatched = [g for g in s.results if g not in {c.group for c in m.comparisons}]
    if unmatched:
        out.append("Results without a reference: " + ", ".join(
            f"{g} ({s.n_samples.get('results/' + g, 0)} samples)" for g in unmatched))
        out.append("")
    if not m.comparisons and s.statistics.get("groups"):
        out.append("Recorded statistics: " + L.dumps(s.statistics).replace("\n", " "))
        out.append("")
    out.append("Calibration residuals")
    out.append("-" * 21)
    any_res = False
    for g, cols in s.residuals.items():
        rows = list(_residual_stats(cols, s, g))
        if rows:
            any_res = True
            out.append(f"residuals/{g}:")
            out.append(f"  {'quantity':<14} {'n':>5} {'mean':>10} {'RMS':>10} {'max|e|':>10}  units")
            for name, u, n, mean, rms, mx in rows:
                out.append(f"  {name:<14} {n:5d} {mean:10.4f} {rms:10.4f} {mx:10.4f}  {u}")
    for name, figs in m.calibration_figures.items():
        any_res = True
        out.append(f"calibration {name} (from its record):")
        out += [f"  {k:<36} {v:.6g}" for k, v in figs]
    if not any_res:
        out.append("  (no calibration residuals recorded)")
    out.append("")
    out.append("Calibrations used: " + (", ".join(
        f"{n} ({r.get('kind', 'record')})" for n, r in s.calibrations.items()) or "none"))
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------- figures
@dataclass(frozen=True)
class Figure:
    name: str       # file stem
    title: str
    caption: str
    png: bytes


def _mpl():
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure as MplFigure
    except ImportError:
        raise InputError("HTML and PNG reports need matplotlib; install posemeter[report] "
                         "(the text summary works without it)") from None
    return MplFigure, FigureCanvasAgg


def _png(fig) -> bytes:
    _, Canvas = _mpl()
    Canvas(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


COLORS = {"meas": "#1f77b4", "ref": "#9a9a9a", "raw": "#ff7f0e", "aligned": "#1f77b4"}
#: the reference is drawn wide and grey under the measurement, so both stay visible
REF_STYLE = dict(color=COLORS["ref"], lw=4.0, alpha=0.6, solid_capstyle="round")


def _segment_shading(ax, c: Comparison) -> None:
    if c.segment is None:
        return
    labels = np.unique(c.segment)
    palette = ["#f0f0ff", "#fff3e0", "#e8f5e9", "#fce4ec"]
    for k, lab in enumerate(labels):
        on = c.segment == lab
        edges = np.flatnonzero(np.diff(np.r_[0, on.astype(int), 0]))
        for a, b in zip(edges[::2], edges[1::2]):
            ax.axvspan(c.t[a], c.t[b - 1], color=palette[k % len(palette)], lw=0,
                       label=f"segment {lab}" if a == edges[0] else None, zorder=0)


def _against_time(c: Comparison, names, meas, ref, unit: str, mk: dict, key: str,
                  what: str, caption: str) -> Figure:
    """One panel per axis: the measured series over the reference, against time."""
    MplFigure, _ = _mpl()
    k = len(names)
    fig = MplFigure(figsize=(9, 2.2 * k + 0.6), layout="constrained")
    axs = fig.subplots(k, 1, sharex=True, squeeze=False)[:, 0]
    for i, a in enumerate(names):
        axs[i].plot(c.t, ref[:, i], label="reference", **REF_STYLE)
        axs[i].plot(c.t, meas[:, i], color=COLORS["meas"], label="measured", **mk)
        _segment_shading(axs[i], c)
        axs[i].set_ylabel(f"{a} / {unit}")
        axs[i].grid(alpha=0.3)
    axs[0].legend(loc="upper right", fontsize=8)
    axs[-1].set_xlabel("time / s")
    fig.suptitle(f"{what} against time ({c.label})")
    return Figure(f"{key}_{c.key}", f"{what} against time — {c.label}", caption, _png(fig))


def _figures_for(c: Comparison, t: dict) -> list[Figure]:
    """Plots of one comparison; a secondary reference (``g_*``) gets only its error plot."""
    MplFigure, _ = _mpl()
    figs = []
    primary = c.reference_group == c.group
    n = len(c.t)
    mk = dict(lw=0.9) if n > 200 else dict(lw=0.9, marker=".", ms=3)
    if c.axes:
        k = len(c.axes)
    if c.axes and primary:
        figs.append(_against_time(
            c, c.axes, np.rad2deg(c.att_meas), np.rad2deg(c.att_ref), "°", mk, "attitude",
            "Attitude", "Measured attitude angles (thin blue) over the reference (wide grey). "
            "Angles in degrees, order pitch, yaw, roll."))
    if c.axes:
        fig = MplFigure(figsize=(9, 2.2 * k + 0.6), layout="constrained")
        axs = fig.subplots(k, 1, sharex=True, squeeze=False)[:, 0]
        for i, a in enumerate(c.axes):
            axs[i].plot(c.t, c.err_raw[:, i], color=COLORS["raw"], label="raw", alpha=0.8, **mk)
            axs[i].plot(c.t, c.err_aligned[:, i], color=COLORS["aligned"],
                        label="alignment removed", **mk)
            axs[i].axhline(0, color="k", lw=0.6)
            _segment_shading(axs[i], c)
            axs[i].set_ylabel(f"{a} error / ′")
            axs[i].grid(alpha=0.3)
        axs[0].legend(loc="upper right", fontsize=8)
        axs[-1].set_xlabel("time / s")
        fig.suptitle(f"Attitude error against the reference ({c.label})")
        figs.append(Figure(f"attitude_error_{c.key}", f"Attitude error — {c.label}",
                           "Measured minus reference, in arcminutes (1′ = 1/60°), raw (orange) and "
                           "after removing the fixed misalignment between the reference and the "
                           "measuring frame (blue). Compare seed 000 Fig. 9.", _png(fig)))
    if c.axes and primary:
        fig = MplFigure(figsize=(9, 2.8), layout="constrained")
        axs = fig.subplots(1, k, squeeze=False)[0]
        for i, a in enumerate(c.axes):
            e = c.err_aligned[:, i]
            e = e[np.isfinite(e)]
            if len(e):
                axs[i].hist(e, bins=min(50, max(5, len(e) // 20)), color=COLORS["aligned"],
                            alpha=0.85)
            st = t["attitude"]["aligned"][a]
            axs[i].set_title(f"{a}: mean {_f(st['mean'])}′, 1σ {_f(st['std'])}′", fontsize=9)
            axs[i].set_xlabel("error / ′")
            axs[i].grid(alpha=0.3)
        axs[0].set_ylabel("samples")
        fig.suptitle(f"Attitude error histograms, alignment removed ({c.label})")
        figs.append(Figure(f"attitude_hist_{c.key}", f"Attitude error histograms — {c.label}",
                           "Distribution of the attitude errors after alignment removal.",
                           _png(fig)))
    if c.pos_meas is not None and primary:
        figs.append(_against_time(
            c, L.POSITION, c.pos_meas, c.pos_ref, "mm", mk, "position", "Position",
            "Measured position (thin blue) over the reference (wide grey), in mm. "
            "Shaded bands mark the active segment where recorded."))
    if c.pos_meas is not None:
        d = c.pos_meas - c.pos_ref
        fig = MplFigure(figsize=(9, 7.2), layout="constrained")
        axs = fig.subplots(3, 1, sharex=True)
        for i, a in enumerate(L.POSITION):
            axs[i].plot(c.t, d[:, i], color=COLORS["meas"], **mk)
            axs[i].axhline(0, color="k", lw=0.6)
            _segment_shading(axs[i], c)
            rm = t.get("position", {}).get("rmse_mm", {}).get(a, float("nan"))
            axs[i].set_ylabel(f"{a} error / mm")
            axs[i].set_title(f"{a}: RMSE {_f(rm, 2)} mm", fontsize=9, loc="left")
            axs[i].grid(alpha=0.3)
        axs[-1].set_xlabel("time / s")
        fig.suptitle(f"Position error against the reference ({c.label})")
        figs.append(Figure(f"position_error_{c.key}", f"Position error — {c.label}",
                           "Measured minus reference position per axis, in mm (compare seed 001 "
                           "Fig. 13).", _png(fig)))
    if c.pos_meas is not None and primary:
        fig = MplFigure(figsize=(9, 2.8), layout="constrained")
        axs = fig.subplots(1, 3)
        for i, a in enumerate(L.POSITION):
            e = d[:, i][np.isfinite(d[:, i])]
            if len(e):
                axs[i].hist(e, bins=min(50, max(5, len(e) // 20)), color=COLORS["meas"], alpha=0.85)
            axs[i].set_xlabel(f"{a} error / mm")
            axs[i].grid(alpha=0.3)
        axs[0].set_ylabel("samples")
        fig.suptitle(f"Position error histograms ({c.label})")
        figs.append(Figure(f"position_hist_{c.key}", f"Position error histograms — {c.label}",
                           "Distribution of the position errors per axis.", _png(fig)))
    return figs


def _unreferenced_figures(s: Session, groups: list[str]) -> list[Figure]:
    MplFigure, _ = _mpl()
    figs = []
    for g in groups:
        cols = s.results[g]
        if "t" not in cols:
            continue
        names = [n for n in (*L.POSITION, *L.ANGLES) if n in cols]
        if not names:
            continue
        fig = MplFigure(figsize=(9, 1.9 * len(names) + 0.6), layout="constrained")
        axs = fig.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0]
        for ax, n in zip(axs, names):
            y = np.asarray(cols[n], float)
            unit = s.unit("results", g, n)
            if n in L.ANGLES and unit in L.ANGLE_UNITS:
                y, unit = np.rad2deg(y * L.ANGLE_UNITS[unit]), "°"
            ax.plot(cols["t"], y, lw=0.9)
            ax.set_ylabel(f"{n} / {unit}")
            ax.grid(alpha=0.3)
        axs[-1].set_xlabel("time / s")
        fig.suptitle(f"Results against time ({g}, no reference recorded)")
        figs.append(Figure(f"results_{g}", f"Results — {g}",
                           "Recorded results; the session holds no reference for them.", _png(fig)))
    return figs


def _residual_figures_plot(s: Session) -> list[Figure]:
    MplFigure, _ = _mpl()
    figs = []
    for g, cols in s.residuals.items():
        rows = list(_residual_stats(cols, s, g))
        if not rows:
            continue
        axis = L.axis_name(cols)
        x = np.asarray(cols[axis]) if np.issubdtype(np.asarray(cols[axis]).dtype, np.number) \
            else np.arange(len(cols[axis]))
        fig = MplFigure(figsize=(9, 2.2 * len(rows) + 0.6), layout="constrained")
        axs = fig.subplots(len(rows), 1, sharex=True, squeeze=False)[:, 0]
        for ax, (name, u, _n, _mean, rms, _mx) in zip(axs, rows):
            v = np.asarray(cols[name], float)
            if v.ndim > 1:
                v = np.linalg.norm(v.reshape(len(v), -1), axis=1)
            ax.plot(x, v, marker="o", ms=3, lw=0.8)
            ax.axhline(0, color="k", lw=0.6)
            ax.axhspan(-rms, rms, color="#1f77b4", alpha=0.08, label=f"±RMS {rms:.3g} {u}")
            ax.set_ylabel(f"{name} / {u}")
            ax.legend(loc="upper right", fontsize=8)
            ax.grid(alpha=0.3)
        axs[-1].set_xlabel(axis)
        fig.suptitle(f"Calibration residuals ({g})")
        desc = s.descriptions.get(f"residuals/{g}")
        figs.append(Figure(f"residuals_{g}", f"Calibration residuals — {g}",
                           (f"{desc[0].upper()}{desc[1:]}. " if desc else "")
                           + "Residual of each calibration or verification point (compare seed 000 "
                           "Fig. 8: wall reconstruction errors; seed 001 Fig. 13: X, Y, Z "
                           "reconstruction errors of the line-camera calibration points).",
                           _png(fig)))
    return figs


#: raw-data figures: at most this many stream groups, and lines per waterfall
RAW_GROUPS = 4
RAW_LINES = 400


def _raw_figures(s: Session) -> list[Figure]:
    """A look at the raw data: a camera frame, or a line signal and a waterfall of lines.

    Reads only the few rows it shows (the streams themselves stay on disk)."""
    import h5py

    MplFigure, _ = _mpl()
    figs = []
    wide = [(k.split("/")[1], k.split("/")[2], sh) for k, sh in s.stream_shapes.items()
            if len(sh) >= 2 and int(np.prod(sh[1:])) >= 256 and sh[0] > 0]
    try:
        f = h5py.File(s.path, "r", locking=False)
    except OSError:
        return figs
    with f:
        # image-point streams (u, v per point): where the points travel on the sensor
        uv_groups = [g for g in dict.fromkeys(k.split("/")[1] for k in s.stream_shapes)
                     if f"streams/{g}/u" in s.stream_shapes and f"streams/{g}/v" in
                     s.stream_shapes and s.stream_shapes[f"streams/{g}/u"] ==
                     s.stream_shapes[f"streams/{g}/v"]]
        for g in uv_groups[:RAW_GROUPS]:
            u = np.asarray(f[f"entry/streams/{g}/u"][()], float)
            v = np.asarray(f[f"entry/streams/{g}/v"][()], float)
            u, v = u.reshape(len(u), -1), v.reshape(len(v), -1)
            fig = MplFigure(figsize=(9, 6), layout="constrained")
            ax = fig.subplots()
            for k in range(u.shape[1]):
                ax.plot(u[:, k], v[:, k], ".", ms=2, label=f"point {k + 1}")
            ax.invert_yaxis()              # image convention: v down
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_xlabel("u / px")
            ax.set_ylabel("v / px")
            ax.grid(alpha=0.3)
            ax.legend(loc="upper right", fontsize=8, markerscale=4)
            fig.suptitle(f"Raw data: image points of streams/{g}")
            desc = s.descriptions.get(f"streams/{g}")
            figs.append(Figure(f"raw_{g}", f"Raw data — {g}",
                               (f"{desc[0].upper()}{desc[1:]}. " if desc else "")
                               + "Every recorded image position of each point over the session "
                               "(image coordinates, v down).", _png(fig)))
        for g, name, sh in wide[:RAW_GROUPS]:
            ds = f[f"entry/streams/{g}/{name}"]
            unit = s.unit("streams", g, name) or "-"
            if not np.issubdtype(ds.dtype, np.number):
                continue
            if len(sh) == 3:          # images (N, H, W)
                img = ds[0]
                fig = MplFigure(figsize=(9, 9 * sh[1] / sh[2] + 0.8), layout="constrained")
                ax = fig.subplots()
                im = ax.imshow(img, cmap="gray", interpolation="nearest")
                fig.colorbar(im, ax=ax, label=unit, shrink=0.8)
                ax.set_xlabel("u / px")
                ax.set_ylabel("v / px")
                fig.suptitle(f"Raw data: first frame of streams/{g}")
                figs.append(Figure(f"raw_{g}", f"Raw data — {g}",
                                   f"The first recorded frame of {g} ({sh[1]}×{sh[2]} px, "
                                   f"{sh[0]} frames recorded).", _png(fig)))
            elif len(sh) == 2:        # lines (N, pixels)
                n = min(sh[0], RAW_LINES)
                block = ds[:n].astype(float)
                k = int(np.argmax(block.max(axis=1) - np.median(block, axis=1)))
                fig = MplFigure(figsize=(9, 6), layout="constrained")
                a1, a2 = fig.subplots(2, 1, height_ratios=[1, 1.4])
                a1.plot(block[k], lw=0.8)
                a1.set_ylabel(f"{name} / {unit}")
                a1.set_title(f"line {k}: the strongest of the first {n}", fontsize=9, loc="left")
                a1.grid(alpha=0.3)
                a1.set_xlim(0, sh[1] - 1)
                im = a2.imshow(block, aspect="auto", cmap="viridis", interpolation="nearest")
                a2.set_xlabel("pixel")
                a2.set_ylabel("line (row)")
                fig.colorbar(im, ax=a2, label=unit)
                fig.suptitle(f"Raw data: streams/{g}")
                figs.append(Figure(f"raw_{g}", f"Raw data — {g}",
                                   f"One raw line (top) and the first {n} lines as an image "
                                   "(bottom, one row per line): the LED images are the bright "
                                   f"peaks. {sh[0]} lines of {sh[1]} px recorded.", _png(fig)))
    return figs


def figures(s: Session, model: ReportModel | None = None) -> list[Figure]:
    """Every plot of the report, as PNG bytes."""
    m = model or build_model(s)
    out = []
    for c in m.comparisons:
        out += _figures_for(c, m.tables[c.key])
    out += _unreferenced_figures(s, [g for g in s.results
                                     if g not in {c.group for c in m.comparisons}])
    out += _residual_figures_plot(s)
    out += _raw_figures(s)
    return out


# --------------------------------------------------------------------------- HTML
CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',Roboto,sans-serif;margin:2em auto;
max-width:60em;color:#222;line-height:1.45;padding:0 1em}
h1{font-size:1.6em;margin-bottom:.2em}h2{border-bottom:2px solid #ddd;padding-bottom:.2em;
margin-top:2em}h3{margin-bottom:.3em}
table{border-collapse:collapse;margin:.5em 0 1em}td,th{border:1px solid #ccc;padding:.25em .6em;
text-align:right}th{background:#f4f4f4}td.l,th.l{text-align:left}
table.meta td{text-align:left}table.meta td:first-child{font-weight:600;background:#fafafa;
white-space:nowrap}
.warn{background:#fff3cd;border:1px solid #e0c060;padding:.6em 1em;border-radius:4px}
.note{color:#555;font-size:.92em}figure{margin:1.2em 0}figure img{max-width:100%;
border:1px solid #ddd}figcaption{color:#444;font-size:.92em}
dl.gloss dt{font-weight:600}dl.gloss dd{margin:0 0 .5em 1.5em}
.key{background:#eef5ff;border:1px solid #b8d0f0;border-radius:6px;padding:.8em 1.2em;
margin:1em 0}.key li{margin:.2em 0}
"""

GLOSSARY = [
    ("pitch, yaw, roll", "the three attitude angles of the measured object, rotations about "
     "its x, y and z axes (seed 001 eq. 11); always listed in this order."),
    ("arcminute (′)", "1/60 of a degree; the papers' attitude accuracy unit (System A aims at "
     "< 1′ 1σ)."),
    ("mean, 1σ, max |e|, RMS", "the average error (a bias), its standard deviation (the random "
     "part), the largest absolute error and the root-mean-square error."),
    ("alignment removed", "the reference (turntable, tilt sensor) and the measuring system are "
     "never perfectly aligned; that fixed rotation is estimated from the whole series and "
     "taken out, leaving the measurement's own error."),
    ("RMSE", "root-mean-square position error per axis, in millimetres."),
    ("relative error δ", "|P − P̄| / |P̄|: the position error as a fraction of the distance from "
     "the origin (seed 001 eq. 25; the paper's goal is < 0.5 %)."),
    ("calibration residuals", "how far calibration or check points land from their surveyed "
     "positions after calibration."),
]


def _esc(x: Any) -> str:
    return html.escape(str(x))


def _att_html(a: dict, which: str) -> str:
    rows = "".join(
        f"<tr><td class=l>{ax}</td><td>{_f(a[which][ax]['mean'])}</td>"
        f"<td>{_f(a[which][ax]['std'])}</td><td>{_f(a[which][ax]['max_abs'])}</td>"
        f"<td>{_f(a[which][ax]['rms'])}</td><td>{a[which][ax]['n']}</td></tr>" for ax in a["axes"])
    return ("<table><tr><th class=l>axis</th><th>mean (′)</th><th>1σ (′)</th>"
            f"<th>max |e| (′)</th><th>RMS (′)</th><th>n</th></tr>{rows}</table>")


def _pos_html(p: dict) -> str:
    rows = "".join(f"<tr><td class=l>{a}</td><td>{_f(p['rmse_mm'][a])}</td>"
                   f"<td>{_f(p['mean_error_mm'][a])}</td><td>{_f(p['max_abs_error_mm'][a])}</td>"
                   "</tr>" for a in L.POSITION)
    return ("<table><tr><th class=l>axis</th><th>RMSE (mm)</th><th>mean (mm)</th>"
            f"<th>max |e| (mm)</th></tr>{rows}</table>"
            f"<p>Relative error δ: max <b>{100 * p['delta_max']:.3f} %</b>, mean "
            f"<b>{100 * p['delta_mean']:.3f} %</b> over {p['n']} samples.</p>")


def _tables_html(t: dict, segment: bool = False) -> str:
    out = []
    if "attitude" in t:
        a = t["attitude"]
        note = "" if segment else _alignment_text(a["alignment"])
        out.append("<h4>Attitude error, raw (measured − reference)</h4>" + _att_html(a, "raw"))
        out.append("<h4>Attitude error, alignment removed</h4>"
                   f"<p class=note>{_esc(note)}</p>" + _att_html(a, "aligned"))
    if "position" in t:
        out.append("<h4>Position error (measured − reference)</h4>" + _pos_html(t["position"]))
    return "\n".join(out)


def html_report(s: Session, model: ReportModel | None = None,
                figs: list[Figure] | None = None) -> str:
    """A self-contained HTML page (plots embedded as PNG data URIs)."""
    m = model or build_model(s)
    figs = figures(s, m) if figs is None else figs
    parts = ["<!DOCTYPE html><html lang=en><head><meta charset=utf-8>",
             f"<title>posemeter report — {_esc(s.title or s.kind)}</title>",
             f"<style>{CSS}</style></head><body>",
             f"<h1>Measurement report: {_esc(s.title or s.kind)}</h1>",
             f"<p>{_esc(KIND_TEXT.get(s.kind, 'A posemeter session.'))}. "
             f"{_esc(KIND_EXPLAIN.get(s.kind, ''))} This page summarises "
             "one recorded session: what was measured, how far the measurement lies from the "
             "reference, and how good the calibrations were. Terms are explained at the end "
             "(<a href='#glossary'>how to read this report</a>).</p>"]
    if not s.complete:
        parts.append("<p class=warn><b>Interrupted session.</b> The recording stopped without "
                     "its end marker (the program was killed); everything below covers the data "
                     "written up to the last flush.</p>")
    elif s.status != "success":
        parts.append(f"<p class=warn><b>Session ended with status {_esc(s.status)}.</b> "
                     f"{_esc(s.message)}</p>")
    if m.comparisons:
        parts.append("<div class=key><h2 style='margin-top:0'>Key figures</h2><ul>" + "".join(
            f"<li>{_esc(x)}</li>" for x in key_figures(m)) + "</ul>"
            + (f"<p class=note>{_esc(KIND_GOALS[s.kind])}</p>" if s.kind in KIND_GOALS else "")
            + "</div>")
    toc = [("session", "Session"), ("streams", "Raw streams"), ("accuracy", "Accuracy"),
           ("residuals", "Calibration residuals"), ("plots", "Plots"),
           ("glossary", "How to read this report")]
    parts.append("<p class=note>Contents: " + " · ".join(
        f"<a href='#{a}'>{t}</a>" for a, t in toc) + "</p>")
    parts.append("<h2 id=session>Session</h2><table class=meta>" + "".join(
        f"<tr><td>{_esc(k)}</td><td>{_esc(v)}</td></tr>" for k, v in _header_rows(s)) + "</table>")
    streams = stream_rows(s)
    if streams:
        parts.append("<h2 id=streams>Raw streams</h2><table><tr><th class=l>group</th><th>rows</th>"
                     "<th>rate (Hz)</th><th>span (s)</th><th>missing frames</th>"
                     "<th class=l>columns (units)</th></tr>" + "".join(
                         f"<tr><td class=l>{_esc(r['group'])}</td><td>{r['rows']}</td>"
                         f"<td>{_f(r['rate_hz'], 2)}</td><td>{_f(r['span_s'], 3)}</td>"
                         f"<td>{'—' if r['missing_frames'] is None else r['missing_frames']}"
                         f"{'' if r['every'] == 1 else ' (thinned: every ' + str(r['every']) + 'th)'}"
                         "</td>"
                         f"<td class=l>{_esc(r['columns'])}</td></tr>" for r in streams)
                     + "</table>")
    if s.descriptions:
        parts.append("<p class=note>What the recorded series are:</p><table class=meta>" + "".join(
            f"<tr><td>{_esc(k)}</td><td>{_esc(v)}</td></tr>" for k, v in s.descriptions.items())
            + "</table>")
    parts.append("<h2 id=accuracy>Accuracy against the reference</h2>")
    if not m.comparisons:
        parts.append("<p>The session holds no reference series, so no errors can be computed.</p>")
    for c in m.comparisons:
        t = m.tables[c.key]
        parts.append(f"<h3>{_esc(c.label)} ({t['n']} samples)</h3>")
        desc = s.descriptions.get(f"reference/{c.reference_group}")
        if desc:
            parts.append(f"<p class=note>Reference: {_esc(desc)}.</p>")
        parts.append(_tables_html(t))
        for label, st in t.get("segments", {}).items():
            if "attitude" in st or "position" in st:
                parts.append(f"<h3>{_esc(c.label)}, segment {_esc(label)} ({st['n']} "
                             "samples)</h3>")
                parts.append(_tables_html(st, segment=True))
    parts.append("<h2 id=residuals>Calibration residuals</h2>")
    res_rows = []
    for g, cols in s.residuals.items():
        for name, u, n, mean, rms, mx in _residual_stats(cols, s, g):
            res_rows.append(f"<tr><td class=l>{_esc(g)}</td><td class=l>{_esc(name)}</td><td>{n}"
                            f"</td><td>{_f(mean, 4)}</td><td>{_f(rms, 4)}</td><td>{_f(mx, 4)}</td>"
                            f"<td class=l>{_esc(u)}</td></tr>")
    if res_rows:
        parts.append("<p>Per-point residuals recorded in the session (plots below):</p>"
                     "<table><tr><th class=l>set</th><th class=l>quantity</th><th>n</th>"
                     "<th>mean</th><th>RMS</th><th>max |e|</th><th class=l>units</th></tr>"
                     + "".join(res_rows) + "</table>")
    for name, figs_ in m.calibration_figures.items():
        parts.append(f"<p>Residual statistics in the calibration record <b>{_esc(name)}</b>:</p>"
                     "<table><tr><th class=l>figure</th><th>value</th></tr>" + "".join(
                         f"<tr><td class=l>{_esc(k)}</td><td>{v:.6g}</td></tr>"
                         for k, v in figs_) + "</table>")
    if not res_rows and not m.calibration_figures:
        parts.append("<p>No calibration residuals were recorded.</p>")
    parts.append("<p class=note>Calibrations used (full records are stored in the session file): "
                 + _esc(", ".join(f"{n} ({r.get('kind', 'record')})"
                                  for n, r in s.calibrations.items()) or "none") + "</p>")
    if figs:
        parts.append("<h2 id=plots>Plots</h2>")
        for fg in figs:
            b64 = base64.b64encode(fg.png).decode("ascii")
            parts.append(f"<figure><img alt='{_esc(fg.title)}' src='data:image/png;base64,{b64}'>"
                         f"<figcaption><b>{_esc(fg.title)}.</b> {_esc(fg.caption)}</figcaption>"
                         "</figure>")
    parts.append("<h2 id=glossary>How to read this report</h2><dl class=gloss>" + "".join(
        f"<dt>{_esc(k)}</dt><dd>{_esc(v)}</dd>" for k, v in GLOSSARY) + "</dl>")
    parts.append("<p class=note>Generated by posemeter from the session file named above; the "
                 "same figures can be recomputed with <code>posemeter report</code>.</p>")
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(s: Session, out: str | os.PathLike, fmt: str | None = None) -> list[str]:
    """Write the HTML report (``.html``/``.htm`` or ``fmt="html"``) or a directory of PNG files
    plus ``summary.txt`` (``fmt="png"`` or any other name).  Returns the files written."""
    out = Path(out)
    if fmt is None:
        fmt = "html" if out.suffix.lower() in (".html", ".htm") else "png"
    m = build_model(s)
    figs = figures(s, m)
    if fmt == "html":
        text = html_report(s, m, figs)
        with atomic_write(out) as fh:
            fh.write(text)
        return [str(out)]
    if out.exists() and not out.is_dir():
        raise InputError("exists and is not a directory; PNG reports go to a directory "
                         "(or name a .html file)", str(out))
    if not out.parent.is_dir():
        raise InputError(f"output directory {str(out.parent)!r} does not exist; create it first",
                         str(out))
    out.mkdir(exist_ok=True)
    written = []
    for fg in figs:
        p = out / f"{fg.name}.png"
        with atomic_write(p, "wb") as fh:
            fh.write(fg.png)
        written.append(str(p))
    p = out / "summary.txt"
    with atomic_write(p) as fh:
        fh.write(summary_text(s, m))
    written.append(str(p))
    return written
