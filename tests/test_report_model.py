"""The report is one model of sections rendered by a text and an HTML writer."""

from __future__ import annotations

import dataclasses
import html
import re

import numpy as np
import pytest

from core.session import read_session, record_session
from core.session.report import build_report, html_writer, sections, summary_text, text_writer
from core.session.report.analysis import build_model
from core.session.report.model import Column, Note, Section, Table


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A far session with a reference, per-point residuals and a calibration record."""
    p = tmp_path_factory.mktemp("r") / "s.h5"
    n = 200
    t = np.arange(n) * 0.05
    rng = np.random.default_rng(1)
    x = 5000 + 100 * t
    record_session(p, "far", calibrations={"rig": {"kind": "line-camera-rig", "rmse_mm": 1.25}},
                   streams={"peaks": {"t": t, "frame": np.arange(n), "u": rng.normal(0, 1, n)}},
                   results={"position": {"t": t, "X": x + rng.normal(0, 2, n), "Y": np.zeros(n),
                                         "Z": np.full(n, 300.0)}},
                   reference={"position": {"t": t, "X": x, "Y": np.zeros(n),
                                           "Z": np.full(n, 300.0)}},
                   residuals={"points": {"point": np.arange(9), "dX": rng.normal(0, 1, 9)}})
    return read_session(p, streams="1d")


NUMBER = re.compile(r"(?<![\w.])[-+]?\d+(?:\.\d+)?(?![\w])")


def _numbers(text: str) -> list[str]:
    return sorted(NUMBER.findall(text))


def test_text_and_html_show_the_same_numbers(session):
    report = build_report(session)
    text = text_writer.render(report)
    page = html_writer.render(report)
    visible = html.unescape(re.sub(r"<[^>]+>", " ", re.sub(r"<style>.*?</style>", "", page,
                                                             flags=re.S)))
    shown = _numbers(visible)
    for tok in set(_numbers(text)):
        assert shown.count(tok) >= _numbers(text).count(tok), tok
    assert "RMSE/mm" in text and "RMSE/mm" in visible
    assert summary_text(session) == text


def test_a_section_is_one_function(session, monkeypatch):
    def table_2(s, m):
        return Section("table2", "Table 2", (
            Table("Spot residuals:", (Column("spot", "<6"), Column("σ/mm", "8.3f")),
                  (("1", 0.12345), ("2", float("nan")))),
            Note("nothing else", "empty")))

    monkeypatch.setattr(sections, "SECTIONS", sections.SECTIONS + (table_2,))
    report = build_report(session)
    text = text_writer.render(report)
    assert ("Table 2\n-------\nSpot residuals:\n  spot       σ/mm\n  1         0.123\n"
            "  2           nan\n  (nothing else)\n") in text
    page = html_writer.render(report)
    assert "<h2 id=table2>Table 2</h2>" in page and "<a href='#table2'>Table 2</a>" in page
    assert "<td>0.123</td>" in page and "<td>—</td>" in page


def test_html_only_blocks_stay_out_of_the_text(session):
    m = build_model(session)
    report = build_report(session, m)
    extra = Section("x", "Only on the page", (Note("detail", only="html"),))
    r2 = dataclasses.replace(report, sections=report.sections + (extra,))
    assert text_writer.render(r2) == text_writer.render(report)
    assert "Only on the page" in html_writer.render(r2)
