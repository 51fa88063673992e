"""The sections of a session report, each built by one function from the session.

:func:`build_report` runs every builder in :data:`SECTIONS` in order and keeps the sections
they return (a builder returns ``None`` when its section does not apply). To add a section,
write a function ``(session, model) -> Section | None`` from the blocks of
:mod:`core.session.report.model` and add it to :data:`SECTIONS`: both writers show it.
"""

from __future__ import annotations

import math
import re

from core.session import layout as L
from core.session.reader import Session
from core.session.report.analysis import (
    ReportModel,
    build_model,
    data_span_s,
    residual_stats,
    stream_rows,
)
from core.session.report.model import (
    Column,
    Facts,
    Figures,
    Items,
    KeyFigures,
    Note,
    Report,
    Section,
    Table,
)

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


# --------------------------------------------------------------------------- the header
def header_facts(s: Session) -> Facts:
    """The session's identity: file, kind, status, times, samples, provenance, format."""
    p = s.provenance
    status = s.status if s.complete else "INTERRUPTED (no end marker: the recording was " \
                                         "killed; data up to the last flush)"
    if s.message:
        status += f" — {s.message}"
    rows = [("file", s.path), ("kind", f"{s.kind} — {KIND_TEXT.get(s.kind, 'session')}"),
            ("title", s.title), ("session id", s.uuid), ("status", status),
            ("start (UTC)", s.start_time), ("stop (UTC)", s.end_time or "—"),
            ("data span", f"{data_span_s(s):.3f} s"),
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
    return Facts(tuple(rows))


def warnings(s: Session) -> tuple[Note, ...]:
    """An interrupted recording; a session that did not end in success (HTML: the text
    summary shows the status among the facts)."""
    if not s.complete:
        return (Note("this session was interrupted; figures cover the recorded part only."),)
    if s.status != "success":
        return (Note(f"the session ended with status {s.status}. {s.message or ''}".rstrip(),
                     only="html"),)
    return ()


# --------------------------------------------------------------------------- the paper tables
ATTITUDE_COLUMNS = (Column("axis", "<6"), Column("mean/′", "9.4f"), Column("1σ/′", "9.4f"),
                    Column("max|e|/′", "9.4f"), Column("RMS/′", "9.4f"), Column("n", "6d"))
POSITION_COLUMNS = (Column("axis", "<6"), Column("RMSE/mm", "10.3f"), Column("mean/mm", "10.3f"),
                    Column("max|e|/mm", "10.3f"))


def alignment_text(al: dict, short: bool = False) -> str:
    """The fixed reference misalignment that was removed, in words (arcminutes)."""
    if "segments" in al:
        return "fixed misalignment estimated per segment and removed: " + "; ".join(
            f"{k}: {alignment_text(v, True)}" for k, v in al["segments"].items())
    if "euler_deg" in al:
        e = [60 * x for x in al["euler_deg"]]
        text = f"pitch {e[0]:+.3f}′, yaw {e[1]:+.3f}′, roll {e[2]:+.3f}′"
        return text if short else (f"fixed misalignment estimated from the series and removed: "
                                   f"{text} ({al['angle_arcmin']:.3f}′ in all)")
    if "offset_arcmin" in al:
        text = ", ".join(f"{a} {v:+.3f}′" for a, v in al["offset_arcmin"].items())
        return text if short else "zero offset per axis removed: " + text
    return ""


def _attitude_rows(a: dict, which: str) -> tuple[tuple, ...]:
    return tuple((ax, st["mean"], st["std"], st["max_abs"], st["rms"], st["n"])
                 for ax, st in ((ax, a[which][ax]) for ax in a["axes"]))


def error_tables(t: dict, segment: bool = False) -> list[Table]:
    """The paper's error tables of one comparison (or of one segment of it): attitude raw
    and with the alignment removed (seed 000 §4.2), position RMSE and δ (seed 001 eq. 25)."""
    out = []
    if "attitude" in t:
        a = t["attitude"]
        out.append(Table("Attitude error, raw (arcminutes; measured − reference):",
                         ATTITUDE_COLUMNS, _attitude_rows(a, "raw")))
        out.append(Table("Attitude error, alignment removed (arcminutes):", ATTITUDE_COLUMNS,
                         _attitude_rows(a, "aligned"),
                         before=() if segment else (alignment_text(a["alignment"]),)))
    if "position" in t:
        p = t["position"]
        out.append(Table("Position error (mm; measured − reference):", POSITION_COLUMNS,
                         tuple((x, p["rmse_mm"][x], p["mean_error_mm"][x],
                                p["max_abs_error_mm"][x]) for x in L.POSITION),
                         after=(f"relative error δ = |P − P̄|/|P̄|: max {100 * p['delta_max']:.3f} "
                                f"%, mean {100 * p['delta_mean']:.3f} %  (n = {p['n']})",)))
    return out


def _key_lines(label: str, t: dict) -> list[str]:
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
                out += _key_lines(f"{label}, {lab} segment", st)
        else:
            out += _key_lines(label, t)
    return out


# --------------------------------------------------------------------------- the sections
def streams_section(s: Session, m: ReportModel) -> Section | None:
    """Per raw-stream group: rows, rate, span, lost frames, columns with units."""
    items = []
    for r in stream_rows(s):
        extra = "" if r["missing_frames"] is None else f", {r['missing_frames']} frames missing"
        if r["every"] > 1 and r["missing_frames"] is not None:
            extra = (f", thinned: every {r['every']}th frame recorded, "
                     f"{r['missing_frames']} of those missing")
        rate = "" if not math.isfinite(r["rate_hz"]) else \
            f", {r['rate_hz']:.6g} Hz over {r['span_s']:.3f} s"
        items.append((f"streams/{r['group']}: {r['rows']} rows{rate}{extra}", r["columns"]))
    blocks = [Items(tuple(items))] if items else []
    if s.descriptions:
        blocks.append(Note("What the recorded series are:", "minor", only="html"))
        blocks.append(Facts(tuple(s.descriptions.items()), only="html"))
    return Section("streams", "Raw streams", tuple(blocks)) if blocks else None


def key_figures_section(s: Session, m: ReportModel) -> Section | None:
    if not m.comparisons:
        return None
    return Section("key", "Key figures", (KeyFigures(tuple(key_figures(m)),
                                                     KIND_GOALS.get(s.kind, "")),), boxed=True)


def accuracy_section(s: Session, m: ReportModel) -> Section:
    """Each result group against its reference: the paper tables, whole and per segment."""
    blocks: list = []
    if not m.comparisons:
        blocks.append(Note("the session holds no reference series to compare the results with",
                           "empty"))
    for c in m.comparisons:
        t = m.tables[c.key]
        inner: list = []
        desc = s.descriptions.get(f"reference/{c.reference_group}")
        if desc:
            inner.append(Note(f"reference: {desc}", "minor"))
        inner += error_tables(t)
        for label, st in t.get("segments", {}).items():
            if "attitude" in st or "position" in st:
                inner.append(Section(f"{c.key}_{label}", f"segment {label}: {st['n']} samples",
                                     tuple(error_tables(st, segment=True))))
        blocks.append(Section(c.key, f"{c.label}: {t['n']} samples", tuple(inner)))
    unmatched = [g for g in s.results if g not in {c.group for c in m.comparisons}]
    if unmatched:
        blocks.append(Note("Results without a reference: " + ", ".join(
            f"{g} ({s.n_samples.get('results/' + g, 0)} samples)" for g in unmatched)))
    if not m.comparisons and s.statistics.get("groups"):
        blocks.append(Note("Recorded statistics: " + L.dumps(s.statistics).replace("\n", " ")))
    return Section("accuracy", "Results against the reference", tuple(blocks), spaced=True)


RESIDUAL_COLUMNS = (Column("quantity", "<14"), Column("n", "5d"), Column("mean", "10.4f"),
                    Column("RMS", "10.4f"), Column("max|e|", "10.4f"), Column("units", sep="  "))


def residuals_section(s: Session, m: ReportModel) -> Section:
    """Per-point residuals recorded in the session, and the residual figures of each
    calibration record (seed 000 Fig. 8, seed 001 Table 1)."""
    blocks: list = []
    for g, cols in s.residuals.items():
        rows = tuple((name, n, mean, rms, mx, u)
                     for name, u, n, mean, rms, mx in residual_stats(cols, s, g))
        if rows:
            blocks.append(Table(f"residuals/{g}:", RESIDUAL_COLUMNS, rows))
    for name, figs in m.calibration_figures.items():
        blocks.append(Table(f"calibration {name} (from its record):",
                            (Column("figure", "<36"), Column("value", ".6g")),
                            tuple(figs), header=False))
    if not blocks:
        blocks.append(Note("no calibration residuals recorded", "empty"))
    return Section("residuals", "Calibration residuals", tuple(blocks))


def calibrations_section(s: Session, m: ReportModel) -> Section:
    """Which calibration records the session used (full records are in the file)."""
    return Section("calibrations", "", (Note("Calibrations used: " + (", ".join(
        f"{n} ({r.get('kind', 'record')})" for n, r in s.calibrations.items()) or "none")),))


#: the report's sections in order; each builder returns a Section or None
SECTIONS = (streams_section, key_figures_section, accuracy_section, residuals_section,
            calibrations_section)


def build_report(s: Session, model: ReportModel | None = None,
                 figures: list | None = None) -> Report:
    """The report of session ``s``: every section of :data:`SECTIONS` that applies, and the
    plots (``figures``, from :func:`core.session.report.figures.figures`) when given."""
    m = model or build_model(s)
    sections = [sec for build in SECTIONS if (sec := build(s, m)) is not None]
    if figures:
        sections.append(Section("plots", "Plots", (Figures(tuple(figures)),)))
    return Report(subject=s.title or s.kind, kind_text=KIND_TEXT.get(s.kind, "A posemeter session"),
                  explanation=KIND_EXPLAIN.get(s.kind, ""), facts=header_facts(s),
                  warnings=warnings(s), sections=tuple(sections))
