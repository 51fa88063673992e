"""Reports of a recorded session: a text summary, and an HTML page or PNG files with plots.

One model, two writers:

* :mod:`~core.session.report.analysis` — the comparisons with the reference and the paper
  tables computed from the session (:func:`build_model`);
* :mod:`~core.session.report.sections` — the report as sections (:func:`build_report`;
  one function per section, listed in ``SECTIONS``);
* :mod:`~core.session.report.model` — the frozen blocks a report is made of (tables, key
  figures, notes, facts, figures);
* :mod:`~core.session.report.text_writer` and :mod:`~core.session.report.html_writer` — the
  fixed-width summary and the self-contained HTML page;
* :mod:`~core.session.report.figures` — the plots as PNG bytes (matplotlib, headless).
"""

from __future__ import annotations

import os
from pathlib import Path

from core.io.fileio import atomic_write, output_subdir
from core.session.reader import Session
from core.session.report import html_writer, text_writer
from core.session.report.analysis import ReportModel, build_model, stream_rows
from core.session.report.figures import Figure, figures
from core.session.report.model import Report
from core.session.report.sections import SECTIONS, build_report, key_figures

__all__ = ["SECTIONS", "Figure", "Report", "ReportModel", "build_model", "build_report",
           "figures", "html_report", "key_figures", "stream_rows", "summary_text",
           "write_report"]


def summary_text(s: Session, model: ReportModel | None = None) -> str:
    """The report's text: session facts, the paper tables, calibration residuals."""
    return text_writer.render(build_report(s, model))


def html_report(s: Session, model: ReportModel | None = None,
                figs: list[Figure] | None = None) -> str:
    """A self-contained HTML page (plots embedded as PNG data URIs)."""
    m = model or build_model(s)
    return html_writer.render(build_report(s, m, figures(s, m) if figs is None else figs))


def write_report(s: Session, out: str | os.PathLike, fmt: str | None = None) -> list[str]:
    """Write the HTML report (``.html``/``.htm`` or ``fmt="html"``) or a directory of PNG files
    plus ``summary.txt`` (``fmt="png"`` or any other name).  Returns the files written."""
    out = Path(out)
    if fmt is None:
        fmt = "html" if out.suffix.lower() in (".html", ".htm") else "png"
    m = build_model(s)
    figs = figures(s, m)
    report = build_report(s, m, figs)
    if fmt == "html":
        with atomic_write(out) as fh:
            fh.write(html_writer.render(report))
        return [str(out)]
    output_subdir(out, "PNG reports go to a directory (or name a .html file)")
    written = []
    for fg in figs:
        p = out / f"{fg.name}.png"
        with atomic_write(p, "wb") as fh:
            fh.write(fg.png)
        written.append(str(p))
    p = out / "summary.txt"
    with atomic_write(p) as fh:
        fh.write(text_writer.render(report))
    written.append(str(p))
    return written
