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
    text = page.summary.text()
    assert "read 3 points" in text and "3 with coordinates" in text
    assert "skipped 3 blocks with neither coordinates nor a distance" in text
    out = tmp_path / "pts.csv"
    page.save(str(out))
    back = read_points(str(out))
    np.testing.assert_allclose(back.xyz, xyz, atol=0.01)
    bad = tmp_path / "angles.gsi"
    bad.write_text("110001+0000000000000101 21.324+0000000012345678\n")
    assert not page.load(str(bad))
    assert "not read" in page.summary.text() and page.table.rowCount() == 0


def test_survey_page_offers_the_duplicates_choice_and_says_what_was_dropped(qtbot, tmp_path):
    """Issue 10: ids restarting at a new station are refused with the way out named;
    "first"/"last" keep that occurrence and the summary says what was dropped."""
    from tests.test_far_gsi_field import restarting_export
    text, xyz = restarting_export(n1=5, n2=3)              # ids 1..5, then 1..3 again
    f = tmp_path / "field.gsi"
    f.write_bytes(text.encode())
    page = SurveyPage()
    qtbot.addWidget(page)
    assert [page.dup.itemText(i) for i in range(page.dup.count())] == ["error", "first", "last"]
    assert not page.load(str(f))
    assert "duplicate point id" in page.summary.text() and "--duplicates first" in page.summary.text()
    assert "<i>first</i> or <i>last</i> under" in page.summary.text()
    assert page.table.rowCount() == 0 and not page.b_save.isEnabled()
    page.dup.setCurrentText("last")                        # the choice re-reads the file
    assert page.points is not None and page.table.rowCount() == 5
    assert "dropped 3 repeated occurrences of 1, 2, 3" in page.summary.text()
    got = {page.table.item(r, 0).text(): float(page.table.item(r, 1).text()) for r in range(5)}
    assert got["1"] == xyz[5, 0] and got["4"] == xyz[3, 0]           # last: the second station
    assert page.load(str(f), duplicates="first") and page.dup.currentText() == "first"
    got = {page.table.item(r, 0).text(): float(page.table.item(r, 1).text()) for r in range(5)}
    assert got["1"] == xyz[0, 0]
    out = tmp_path / "pts.csv"
    page.save(str(out))
    assert len(read_points_csv_ids(out)) == 5


def test_survey_page_says_which_points_were_reduced_from_polar_observations(qtbot, tmp_path):
    from tests.test_far_gsi_field import a16, pid16, w16
    # station at the origin, hi = 1.5 m: Hz 100 gon, V 100 gon, SD 10 m, ht 0 -> (10 m, 0, 1.5 m)
    blk = " ".join([pid16("P1"), a16("21", "2", "10000000"), a16("22", "2", "10000000"),
                    w16("31", "0", 10000), w16("87", "0", 0), w16("88", "0", 1500)])
    f = tmp_path / "polar.gsi"
    f.write_text("*" + blk + "\n")
    page = SurveyPage()
    qtbot.addWidget(page)
    assert page.load(str(f))
    assert page.table.item(0, 4).text() == "polar"
    assert "1 reduced from polar observations" in page.summary.text()
    np.testing.assert_allclose([float(page.table.item(0, c).text()) for c in (1, 2, 3)],
                               [10000.0, 0.0, 1500.0], atol=0.01)


def read_points_csv_ids(path):
    from core.far.survey import read_points
    return list(read_points(str(path)).ids)
