"""Report page: the summary of a session is core.session.report's, HTML export works,
a damaged file shows the reader's message; total-station page shows read/skipped."""

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from app.qtbridge import Bridge  # noqa: E402
from app.reportview import ReportView  # noqa: E402
from app.surveypage import SurveyPage  # noqa: E402


@pytest.fixture
def session_file(tmp_path):
    from core.session import SessionRecorder
    p = tmp_path / "s.h5"
    t = np.arange(200) * 0.05
    rng = np.random.default_rng(0)
    truth = np.c_[np.sin(t), np.cos(t), 5000 + 10 * t]
    with SessionRecorder(p, "far", flush_interval=None) as rec:
        rec.append("results", "far_points", {"t": t, "X": truth[:, 0] + rng.normal(0, 1, 200),
                                             "Y": truth[:, 1], "Z": truth[:, 2]})
        rec.append("reference", "far_points", {"t": t, "X": truth[:, 0], "Y": truth[:, 1],
                                               "Z": truth[:, 2]})
    return p


def test_summary_and_html_export(qtbot, session_file, tmp_path):
    from core.session import read_session
    from core.session.report import summary_text
    v = ReportView(Bridge())
    qtbot.addWidget(v)
    with qtbot.waitSignal(v.finished, timeout=20000):
        v.open_session(str(session_file))
    assert v.error is None
    assert v.view.toPlainText() == summary_text(read_session(session_file, streams="1d"))
    assert "far_points" in v.text
    out = tmp_path / "r.html"
    with qtbot.waitSignal(v.finished, timeout=30000):
        v.export_html(str(out))
    assert v.error is None, v.error
    assert out.read_text().lstrip().lower().startswith("<!doctype html")


def test_data_export_writes_what_posemeter_export_writes(qtbot, session_file, tmp_path):
    import json

    from core.io.fileio import read_table
    from core.session import read_session
    from core.session.export import export_session
    v = ReportView(Bridge())
    qtbot.addWidget(v)
    assert not v.b_data.isEnabled()
    with qtbot.waitSignal(v.finished, timeout=20000):
        v.open_session(str(session_file))
    assert v.b_data.isEnabled()
    for name in ("r.json", "r.csv", "folder"):
        out = tmp_path / name
        with qtbot.waitSignal(v.finished, timeout=30000):
            v.export_data(str(out))
        assert v.error is None, v.error
        assert str(out) in v.status.text()
        ref = tmp_path / f"cli_{name}"
        export_session(read_session(session_file, streams="1d"), ref)
        if name.endswith(".json"):
            a, b = json.loads(out.read_text()), json.loads(ref.read_text())
            assert a["results"] == b["results"] and a["results"]["far_points"]["X"]
        elif name.endswith(".csv"):
            assert out.read_text() == ref.read_text()
            assert len(read_table(out, ["t", "X"])) == 200
        else:
            assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in ref.iterdir())
    # a folder that is a file: the reader's reason, nothing written
    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    with qtbot.waitSignal(v.finished, timeout=30000):
        v.export_data(str(blocker))
    assert v.error is not None and "not a directory" in v.error
    assert "error" in v.status.text()


def test_damaged_session_shows_the_reader_message(qtbot, tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not a session at all")
    v = ReportView(Bridge())
    qtbot.addWidget(v)
    with qtbot.waitSignal(v.finished, timeout=5000):
        v.open_session(str(bad))
    assert v.error is not None and "bad.h5" in v.error and "HDF5" in v.error
    assert not v.b_html.isEnabled()


def test_survey_page_reports_read_and_skipped(qtbot, tmp_path):
    from core.far.survey import format_gsi, read_points
    ids = ["101", "102", "103"]
    xyz = np.array([[1000.0, 2000.0, 300.0], [-1500.5, 2500.25, 310.0], [0.0, 0.0, 0.0]])
    f = tmp_path / "pts.gsi"
    f.write_text(format_gsi(ids, xyz, angle_blocks=True))
    page = SurveyPage()
    qtbot.addWidget(page)
    assert page.load(str(f))
    assert page.table.rowCount() == 3
    assert "3 points read" in page.summary.text() and "3 block(s)" in page.summary.text()
    out = tmp_path / "pts.csv"
    page.save(str(out))
    back = read_points(str(out))
    np.testing.assert_allclose(back.xyz, xyz, atol=0.01)
    bad = tmp_path / "angles.gsi"
    bad.write_text("110001+0000000000000101 21.324+0000000012345678\n")
    assert not page.load(str(bad))
    assert "not read" in page.summary.text() and page.table.rowCount() == 0
