"""The HTML writer: a :class:`~core.session.report.model.Report` as one self-contained page
(plots embedded as PNG data URIs), with an introduction for a reader who never saw the rig,
the key figures in a box at the top, a table of contents and a glossary at the end.
"""

from __future__ import annotations

import base64
import html
import re
from typing import Any

from core.session.report.model import (
    Block,
    Column,
    Facts,
    Figures,
    Items,
    KeyFigures,
    Note,
    Report,
    Section,
    Table,
    fixed,
    shown,
)

MEDIUM = "html"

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


def _cell(c: Column, v: Any) -> str:
    if c.decimals is not None:
        return fixed(v, c.decimals)
    return _esc(format(v, re.sub(r"^[<>^]?\d*", "", c.fmt)))


def _table(t: Table, level: int) -> str:
    out = [f"<h{level}>{_esc(t.title.rstrip(':'))}</h{level}>"] if t.title else []
    out += [f"<p class=note>{_esc(x)}</p>" for x in t.before if x]
    cls = [" class=l" if c.left else "" for c in t.columns]
    out.append("<table><tr>" + "".join(f"<th{k}>{_esc(c.head)}</th>"
                                       for k, c in zip(cls, t.columns)) + "</tr>" + "".join(
        "<tr>" + "".join(f"<td{k}>{_cell(c, v)}</td>" for k, c, v in zip(cls, t.columns, r))
        + "</tr>" for r in t.rows) + "</table>")
    out += [f"<p>{_esc(x)}</p>" for x in t.after if x]
    return "".join(out)


def _facts(f: Facts) -> str:
    return "<table class=meta>" + "".join(
        f"<tr><td>{_esc(k)}</td><td>{_esc(v)}</td></tr>" for k, v in f.rows) + "</table>"


def _figures(f: Figures) -> str:
    out = []
    for fg in f.figures:
        b64 = base64.b64encode(fg.png).decode("ascii")
        out.append(f"<figure><img alt='{_esc(fg.title)}' src='data:image/png;base64,{b64}'>"
                   f"<figcaption><b>{_esc(fg.title)}.</b> {_esc(fg.caption)}</figcaption>"
                   "</figure>")
    return "\n".join(out)


def _block(b: Block, depth: int) -> str:
    level = min(depth + 3, 6)
    if isinstance(b, Section):
        return _section(b, depth + 1)
    if isinstance(b, Table):
        return _table(b, level)
    if isinstance(b, Note):
        return f"<p{'' if b.style == 'plain' else ' class=note'}>{_esc(b.text)}</p>"
    if isinstance(b, Items):
        return "<ul>" + "".join(f"<li>{_esc(h)}<br><span class=note>{_esc(d)}</span></li>"
                                for h, d in b.items) + "</ul>"
    if isinstance(b, KeyFigures):
        return "<ul>" + "".join(f"<li>{_esc(x)}</li>" for x in b.lines) + "</ul>" + (
            f"<p class=note>{_esc(b.goal)}</p>" if b.goal else "")
    if isinstance(b, Facts):
        return _facts(b)
    if isinstance(b, Figures):
        return _figures(b)
    raise TypeError(f"the HTML writer has no layout for {type(b).__name__}")


def _section(sec: Section, depth: int) -> str:
    """A section: ``depth`` 0 under an ``<h2 id=…>``, sub-sections one heading level down."""
    body = "\n".join(_block(b, depth) for b in sec.blocks if shown(b, MEDIUM))
    if not sec.title:
        return body
    if depth == 0:
        return f"<h2 id={sec.id}>{_esc(sec.title)}</h2>\n{body}"
    return f"<h{depth + 2}>{_esc(sec.title)}</h{depth + 2}>\n{body}"


def render(report: Report) -> str:
    """The whole page."""
    subject = _esc(report.subject)
    parts = ["<!DOCTYPE html><html lang=en><head><meta charset=utf-8>",
             f"<title>posemeter report — {subject}</title>",
             f"<style>{CSS}</style></head><body>",
             f"<h1>Measurement report: {subject}</h1>",
             f"<p>{_esc(report.kind_text)}. {_esc(report.explanation)} This page summarises "
             "one recorded session: what was measured, how far the measurement lies from the "
             "reference, and how good the calibrations were. Terms are explained at the end "
             "(<a href='#glossary'>how to read this report</a>).</p>"]
    parts += [f"<p class=warn><b>Warning:</b> {_esc(w.text)}</p>"
              for w in report.warnings if shown(w, MEDIUM)]
    sections = [s for s in report.sections if shown(s, MEDIUM)]
    for sec in (s for s in sections if s.boxed):
        parts.append(f"<div class=key><h2 style='margin-top:0' id={sec.id}>{_esc(sec.title)}</h2>"
                     + "".join(_block(b, 0) for b in sec.blocks if shown(b, MEDIUM)) + "</div>")
    rest = [s for s in sections if not s.boxed]
    toc = [("session", "Session")] + [(s.id, s.title) for s in rest if s.title] + \
        [("glossary", "How to read this report")]
    parts.append("<p class=note>Contents: " + " · ".join(
        f"<a href='#{a}'>{_esc(t)}</a>" for a, t in toc) + "</p>")
    parts.append("<h2 id=session>Session</h2>" + _facts(report.facts))
    parts += [_section(s, 0) for s in rest]
    parts.append("<h2 id=glossary>How to read this report</h2><dl class=gloss>" + "".join(
        f"<dt>{_esc(k)}</dt><dd>{_esc(v)}</dd>" for k, v in GLOSSARY) + "</dl>")
    parts.append("<p class=note>Generated by posemeter from the session file named above; the "
                 "same figures can be recomputed with <code>posemeter report</code>.</p>")
    parts.append("</body></html>")
    return "\n".join(parts)
