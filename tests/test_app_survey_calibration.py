"""The total-station page as System B's line-camera calibration step (issue 14, item 6):
import → match → `calibrate linecams` on a worker → Table-1 residuals per point → RIG.json.
Each test asserts on what the widgets show, and the page's result against the CLI's on the
same simulated files (109 surveyed points, known truth)."""

import json
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("pytestqt")
from PySide6.QtCore import Qt  # noqa: E402

from app.surveypage import RESIDUAL_COLS, SHORTCUTS, SurveyPage  # noqa: E402
from core.cli.main import main  # noqa: E402
from core.io.fileio import read_table, write_table  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")


class Asked:
    """Stands in for the confirmation dialog: records the questions, answers ``answer``."""

    def __init__(self, answer: bool):
        self.answer, self.questions = answer, []

    def __call__(self, title, text):
        self.questions.append((title, text))
        return self.answer


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """`posemeter simulate far` input set (points.gsi, OBS.csv, INTRINSICS.json, truth)
    and the CLI's RIG.json and stdout for it."""
    from core.far.sim import simulate_far, write_far_simulation
    d = tmp_path_factory.mktemp("surveycal")
    write_far_simulation(simulate_far(seed=5), d)
    return d


def cli_calibrate(d, points, obs, out, capsys, *extra):
    capsys.readouterr()
    code = main(["calibrate", "linecams", str(points), str(obs), "--intrinsics",
                 str(d / "INTRINSICS.json"), "-o", str(out), *extra])
    stdout, stderr = capsys.readouterr()
    return code, stdout, stderr


@pytest.fixture
def page(qtbot):
    w = SurveyPage()
    qtbot.addWidget(w)
    w.confirm = Asked(True)
    w.resize(1024, 640)
    w.show()
    qtbot.waitExposed(w)
    return w


def calibrate_and_wait(qtbot, w):
    with qtbot.waitSignal(w.calibrated, timeout=60000):
        assert w.calibrate()
    assert not w.busy


def cell(t, r, name, cols=RESIDUAL_COLS):
    return t.item(r, cols.index(name)).text()


def test_import_match_calibrate_residuals_save_equal_the_cli(qtbot, page, sim, tmp_path, capsys):
    w = page
    assert not w.b_next.isEnabled() and "open the total-station file" in w.reason.text()
    assert w.load(str(sim / "points.gsi"))
    assert w.table.rowCount() == 109 and "read 109 points" in w.summary.text()
    assert w.go(1) and w.step == "obs"
    assert "Next is blocked: open the line-camera observations" in w.reason.text()
    assert not w.go(2) and w.step == "obs"                 # cannot jump over a blocked step
    assert w.load_obs(str(sim / "OBS.csv"))
    assert "open the cameras' INTRINSICS.json" in w.reason.text()
    assert w.load_intrinsics(str(sim / "INTRINSICS.json"))
    assert w.reason.text() == "" and w.b_next.isEnabled()
    assert "109 points matched" in w.match_info.text()
    assert "1L 109, 1R 109, 2L 109, 2R 109" in w.match_info.text()
    mt = w.match_table
    assert mt.rowCount() == 109
    heads = [mt.horizontalHeaderItem(c).text() for c in range(mt.columnCount())]
    assert heads[4:8] == ["u 1L (px)", "u 1R (px)", "u 2L (px)", "u 2R (px)"]
    obs = read_table(sim / "OBS.csv", ["id", "camera", "u"], numeric=["u"])
    row = next(r for r in range(mt.rowCount()) if mt.item(r, 0).text() == "C017")
    k = np.flatnonzero((obs["id"] == "C017") & (obs["camera"] == "2L"))[0]
    assert mt.item(row, heads.index("u 2L (px)")).text() == f"{obs['u'][k]:.2f}"
    assert mt.item(row, heads.index("status")).text() == "seen by 4 camera(s)"

    calibrate_and_wait(qtbot, w)
    assert w.step == "calibrate" and "calibrated 4 cameras" in w.cal_status.text()
    assert w.progress.value() == w.progress.maximum() and w.progress.format() == "done"
    code, stdout, _ = cli_calibrate(sim, sim / "points.gsi", sim / "OBS.csv",
                                    tmp_path / "cli.json", capsys)
    assert code == 0
    assert w.cli_text.toPlainText() == stdout.rstrip("\n")   # the CLI's Table 1 and cameras

    # residuals per point: the CLI's rig reconstructing the same observations
    from core.far.linecam import locate, observation_matrix, rig_from_dict
    from core.far.survey import read_points
    rig = rig_from_dict(json.loads((tmp_path / "cli.json").read_text()))
    ids, U = observation_matrix(rig, obs["id"], obs["camera"], obs["u"])
    P = locate(rig, U).points
    pts = read_points(str(sim / "points.gsi"))
    S = pts.xyz[[list(pts.ids).index(i) for i in ids]]
    d = P - S
    delta = 100 * np.linalg.norm(d, axis=1) / np.linalg.norm(S, axis=1)
    assert w.go(3) and w.step == "residuals"
    t = w.residual_table
    assert t.rowCount() == 109
    shown = {cell(t, r, "id"): r for r in range(t.rowCount())}
    for i, pid in enumerate(ids):
        r = shown[pid]
        assert cell(t, r, "ΔX (mm)") == f"{d[i, 0]:.2f}"
        assert cell(t, r, "ΔY (mm)") == f"{d[i, 1]:.2f}"
        assert cell(t, r, "ΔZ (mm)") == f"{d[i, 2]:.2f}"
        assert cell(t, r, "δ (%)") == f"{delta[i]:.3f}"
    # sorted by δ, the worst five marked
    order = np.argsort(-delta)
    assert [cell(t, r, "id") for r in range(5)] == list(ids[order[:5]])
    assert t.item(0, 0).background().color().name() == "#ffe0a0"
    assert t.item(5, 0).background().style() == Qt.NoBrush
    t.sortItems(RESIDUAL_COLS.index("ΔZ (mm)"), Qt.AscendingOrder)   # a header click
    assert cell(t, 0, "id") == ids[np.argmin(d[:, 2])]
    t1 = json.loads((tmp_path / "cli.json").read_text())["table1"]
    s = w.res_summary.text()
    assert (f"RMSE X {t1['rmse_x_mm']:.2f}, Y {t1['rmse_y_mm']:.2f}, Z {t1['rmse_z_mm']:.2f} mm"
            in s)
    assert f"δ max {t1['relative_error_max_percent']:.3f} %" in s
    assert f"mean {t1['relative_error_mean_percent']:.3f} %" in s
    assert f"worst: {ids[order[0]]} {delta[order[0]]:.3f} %" in s

    # the view: cameras drawn, positions named
    assert w.go(4)
    assert all(f"camera {n}: at" in w.view_info.text() for n in ("1L", "1R", "2L", "2R"))
    items = w.views[(0, 2)].getPlotItem().listDataItems()
    assert len(items) >= 2 + 2 * 4

    # save: byte-identical to the CLI's RIG.json, which `posemeter locate` reads
    assert w.go(5) and w.b_save_rig.isEnabled()
    out = tmp_path / "RIG.json"
    assert w.save_rig(str(out)) == str(out)
    assert "saved" in w.save_info.text()
    assert out.read_bytes() == (tmp_path / "cli.json").read_bytes()
    assert main(["locate", str(out), str(sim / "verify_obs.csv"), "-o",
                 str(tmp_path / "loc.csv")]) == 0


def test_unmatched_ids_are_listed_first_with_the_reason(qtbot, page, sim, tmp_path, capsys):
    w = page
    obs = read_table(sim / "OBS.csv", ["id", "camera", "u"], numeric=["u"])
    keep = obs["id"] != "C010"                             # surveyed, never observed
    ids = np.concatenate([obs["id"][keep], ["X99", "X99", "X99"]])
    cams = np.concatenate([obs["camera"][keep], ["1L", "1R", "2L"]])
    us = np.concatenate([obs["u"][keep], [1000.0, 1001.0, 1002.0]])
    two = (ids == "C020") & np.isin(cams, ["1R", "2R"])   # C020 only on 1L and 2L
    f = tmp_path / "obs_gaps.csv"
    write_table(f, {"id": ids[~two], "camera": cams[~two], "u": us[~two]})
    w.load(str(sim / "points.csv"))
    w.load_obs(str(f))
    w.load_intrinsics(str(sim / "INTRINSICS.json"))
    assert w.b_next.isEnabled() or w.go(1)
    mt = w.match_table
    heads = [mt.horizontalHeaderItem(c).text() for c in range(mt.columnCount())]
    status = {mt.item(r, 0).text(): mt.item(r, heads.index("status")).text()
              for r in range(mt.rowCount())}
    assert status["C010"] == "not observed by any camera (not in the observations)"
    assert status["X99"] == "observed but not in the survey (id not surveyed)"
    assert status["C020"].startswith("seen by 2 camera(s); calibrates them, but fewer than 3")
    assert {mt.item(r, 0).text() for r in range(2)} == {"C010", "X99"}   # problems first
    assert mt.item(0, 0).foreground().color().name() == "#c62828"
    assert "2 id(s) cannot calibrate" in w.match_info.text()
    assert "1 observed ids not in the survey (X99)" in w.match_info.text()
    calibrate_and_wait(qtbot, w)
    _c, stdout, _e = cli_calibrate(sim, sim / "points.csv", f, tmp_path / "cli.json", capsys)
    assert w.cli_text.toPlainText() == stdout.rstrip("\n")
    w.go(3)
    t = w.residual_table
    assert t.rowCount() == 108
    r = next(r for r in range(t.rowCount()) if cell(t, r, "id") == "C020")
    assert cell(t, r, "cams") == "2" and cell(t, r, "δ (%)") == "—"   # not reconstructed
    assert "107 of 108 points reconstructed, 1 not" in w.res_summary.text()
    assert w.save_rig(str(tmp_path / "RIG.json"))
    assert (tmp_path / "RIG.json").read_bytes() == (tmp_path / "cli.json").read_bytes()


def test_a_wrong_file_gives_the_one_line_error_where_the_operator_looks(page, sim, tmp_path):
    w = page
    assert not w.load(str(sim / "INTRINSICS.json"))       # JSON as survey
    assert "not read" in w.summary.text() and w.table.rowCount() == 0
    assert w.reason.text().startswith("Next is blocked: ") and "\n" not in w.reason.text()
    assert w.load(str(sim / "points.gsi"))
    w.go(1)
    assert not w.load_obs(str(sim / "points.gsi"))         # the survey as observations
    assert "observations not read" in w.obs_info.text()
    assert "missing columns id, camera, u" in w.obs_info.text()
    assert "missing columns id, camera, u" in w.reason.text() and "\n" not in w.reason.text()
    assert not w.load_intrinsics(str(sim / "OBS.csv"))
    assert "intrinsics not read" in w.obs_info.text() and "invalid JSON" in w.obs_info.text()
    assert w.load_intrinsics(str(sim / "INTRINSICS.json"))
    # unknown camera name
    obs = read_table(sim / "OBS.csv", ["id", "camera", "u"], numeric=["u"])
    cams = obs["camera"].copy()
    cams[7] = "3L"
    f = tmp_path / "obs_3L.csv"
    write_table(f, {"id": obs["id"], "camera": cams, "u": obs["u"]})
    assert w.load_obs(str(f))                              # the file reads; matching refuses
    assert "unknown camera '3L'" in w.match_info.text() and "has 1L, 1R, 2L, 2R" in \
        w.match_info.text()
    assert f"obs_3L.csv:{7 + 2}: unknown camera '3L'" in w.reason.text()
    assert not w.calibrate() and "cannot calibrate: " in w.cal_status.text()
    # too few points for one camera
    few = ~((obs["camera"] == "2R") & ~np.isin(obs["id"], obs["id"][:20:4]))
    f = tmp_path / "obs_few.csv"
    write_table(f, {"id": obs["id"][few], "camera": obs["camera"][few], "u": obs["u"][few]})
    w.load_obs(str(f))
    assert "camera 2R: 5 calibration points; at least 7" in w.reason.text()
    assert not w.b_next.isEnabled()
    # degenerate geometry: coplanar survey
    pts = read_table(sim / "points.csv", ["id", "X", "Y", "Z"], numeric=["X", "Y", "Z"])
    f = tmp_path / "flat.csv"
    write_table(f, {"id": pts["id"], "X": pts["X"], "Y": pts["Y"], "Z": 0 * pts["Z"] + 20000})
    w.load_obs(str(sim / "OBS.csv"))
    w.go(0)
    w.load(str(f))
    w.go(1)
    assert "coplanar or collinear" in w.reason.text()
    assert "coplanar or collinear" in w.match_info.text()


def slow_refinement(monkeypatch, seconds=0.4):
    import core.far.linecal as lc
    orig = lc.refine_camera

    def slow(*a, **k):
        time.sleep(seconds)
        return orig(*a, **k)
    monkeypatch.setattr(lc, "refine_camera", slow)


def test_cancel_stops_the_worker_and_changes_nothing(qtbot, page, sim, monkeypatch):
    w = page
    w.load(str(sim / "points.csv"))
    w.load_obs(str(sim / "OBS.csv"))
    w.load_intrinsics(str(sim / "INTRINSICS.json"))
    slow_refinement(monkeypatch)
    assert w.calibrate() and w.busy
    assert w.b_cancel.isEnabled() and not w.b_cal.isEnabled()
    assert "the calibration is running" in w.reason.text()
    qtbot.waitUntil(lambda: w.progress.maximum() == 6 and w.progress.value() >= 1, timeout=10000)
    assert "camera" in w.progress.format()                  # progress by stage
    w.b_next.click()                                        # the GUI answers meanwhile
    assert w.step == "calibrate"
    qtbot.keyClick(w.b_cal, Qt.Key_Escape)                 # the page's Cancel key
    assert w.cal_status.text() == "cancelling…"
    qtbot.waitUntil(lambda: not w.busy, timeout=10000)
    assert w.cal_status.text() == "cancelled: nothing was changed"
    assert w.model.result is None and not w.b_save_rig.isEnabled()
    assert "calibrate to go on" in w.reason.text()
    assert w.progress.value() == 0
    monkeypatch.undo()
    calibrate_and_wait(qtbot, w)                           # and it calibrates afterwards
    assert w.model.result_valid


def test_overwrite_asks_and_no_keeps_the_file(qtbot, page, sim, tmp_path):
    w = page
    w.load(str(sim / "points.gsi"))
    w.load_obs(str(sim / "OBS.csv"))
    w.load_intrinsics(str(sim / "INTRINSICS.json"))
    w.go(5)
    assert w.step == "calibrate" and not w.b_save_rig.isEnabled()   # not past Calibrate
    assert w.save_rig(str(tmp_path / "x.json")) is None and "nothing to save" in \
        w.save_info.text()
    calibrate_and_wait(qtbot, w)
    out = tmp_path / "RIG.json"
    out.write_text("{\"precious\": 1}\n")
    w.confirm = Asked(False)
    w.go(5)
    assert w.save_rig(str(out)) is None
    assert w.confirm.questions and "exists" in w.confirm.questions[0][1]
    assert out.read_text() == "{\"precious\": 1}\n" and "not saved" in w.save_info.text()
    w.confirm = Asked(True)
    assert w.save_rig(str(out)) == str(out)
    assert json.loads(out.read_text())["kind"] == "line-camera-rig"
    assert not list(tmp_path.glob("*.tmp*"))               # atomic: no temporary left


def test_changed_inputs_ask_then_make_the_calibration_outdated(qtbot, page, sim, tmp_path):
    w = page
    w.load(str(sim / "points.gsi"))
    w.load_obs(str(sim / "OBS.csv"))
    w.load_intrinsics(str(sim / "INTRINSICS.json"))
    calibrate_and_wait(qtbot, w)
    w.confirm = Asked(False)
    assert not w.load_obs(str(sim / "verify_obs.csv"))     # refused: nothing changes
    assert w.model.result_valid and w.residual_table.rowCount() == 109
    assert "was not saved" in w.confirm.questions[0][1]
    w.confirm = Asked(True)
    w.refine.setCurrentText("joint")                       # another refinement: outdated
    assert not w.model.result_valid and not w.b_save_rig.isEnabled()
    assert w.residual_table.rowCount() == 0 and w.res_summary.text().startswith("outdated")
    w.go(2)
    assert "calibrate again" in w.reason.text()
    calibrate_and_wait(qtbot, w)
    assert w.cli_text.toPlainText().startswith("Table 1: calibration points (joint refinement")


def test_joint_refinement_equals_the_cli(qtbot, page, sim, tmp_path, capsys):
    w = page
    w.load(str(sim / "points.csv"))
    w.load_obs(str(sim / "OBS.csv"))
    w.load_intrinsics(str(sim / "INTRINSICS.json"))
    w.refine.setCurrentText("joint")
    calibrate_and_wait(qtbot, w)
    w.save_rig(str(tmp_path / "gui.json"))
    _c, stdout, _e = cli_calibrate(sim, sim / "points.csv", sim / "OBS.csv",
                                   tmp_path / "cli.json", capsys, "--refine", "joint")
    assert (tmp_path / "gui.json").read_bytes() == (tmp_path / "cli.json").read_bytes()
    assert w.cli_text.toPlainText() == stdout.rstrip("\n")


def test_keys_and_the_help_list(qtbot, page, sim):
    from app import shortcuts
    w = page
    rows = [r for r in shortcuts.rows() if r[0] == "total station"]
    assert [(k, t) for _w, k, t in rows] == [(k, t) for k, _n, t in SHORTCUTS]
    w.load(str(sim / "points.csv"))
    w.load_obs(str(sim / "OBS.csv"))
    w.load_intrinsics(str(sim / "INTRINSICS.json"))
    w.table.setFocus()
    qtbot.waitUntil(w.table.hasFocus)
    qtbot.keyClick(w.table, Qt.Key_Right, Qt.AltModifier)
    assert w.step == "obs"
    with qtbot.waitSignal(w.calibrated, timeout=60000):
        qtbot.keyClick(w.table, Qt.Key_Return, Qt.ControlModifier)
    assert w.model.result_valid


def test_the_model_is_qt_free(sim):
    code = ("import sys, app.surveycal_model; "
            "sys.exit(any(m.startswith('PySide6') for m in sys.modules))")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
    from app.surveycal_model import SurveyCalModel
    m = SurveyCalModel()
    assert m.load_points(sim / "points.gsi") is None
    shutil.copy(sim / "OBS.csv", sim / "obs_copy.csv")
    assert m.load_obs(sim / "obs_copy.csv") is None and m.blocked("obs").startswith("open the")


def test_a_selected_row_is_marked_in_the_projections(qtbot, page, sim):
    import pyqtgraph as pg
    w = page
    w.load(str(sim / "points.gsi"))
    w.load_obs(str(sim / "OBS.csv"))
    w.load_intrinsics(str(sim / "INTRINSICS.json"))
    calibrate_and_wait(qtbot, w)
    w.go(3)
    t = w.residual_table
    worst = t.item(0, 0).text()                            # sorted by δ: the worst first
    t.selectRow(0)
    assert w.selected == worst
    w.go(4)
    assert w.sel_info.text().startswith(f"selected {worst} at (")
    assert f"δ {cell(t, 0, 'δ (%)')} %" in w.sel_info.text()
    for pw in w.views.values():
        texts = [i.textItem.toPlainText() for i in pw.getPlotItem().items
                 if isinstance(i, pg.TextItem)]
        assert worst in texts
    w.go(1)
    w.match_table.selectRow(3)
    other = w.match_table.item(3, 0).text()
    assert w.selected == other and w.sel_info.text().startswith(f"selected {other}")
    w.go(4)
    texts = [i.textItem.toPlainText() for i in w.views[(0, 1)].getPlotItem().items
             if isinstance(i, pg.TextItem)]
    assert other in texts and worst not in texts


def test_a_refused_reread_keeps_the_choices_shown(qtbot, page, sim):
    w = page
    w.load(str(sim / "points.gsi"))
    w.load_obs(str(sim / "OBS.csv"))
    w.load_intrinsics(str(sim / "INTRINSICS.json"))
    calibrate_and_wait(qtbot, w)
    w.confirm = Asked(False)
    w.go(0)
    w.dup.setCurrentText("first")                         # would re-read: asks, refused
    assert w.confirm.questions
    assert w.dup.currentText() == "error" and w.model.result_valid
    w.fmt.setCurrentText("csv")
    assert w.fmt.currentText() == "auto" and w.model.result_valid


def test_the_page_is_usable_at_1024x640_in_the_window(qtbot, sim):
    from app.main import MainWindow
    w = MainWindow()
    qtbot.addWidget(w)
    w.resize(1024, 640)
    w.show()
    qtbot.waitExposed(w)
    try:
        page = w.survey
        page.confirm = Asked(True)
        w.tabs.setCurrentWidget(page)
        page.load(str(sim / "points.gsi"))
        page.load_obs(str(sim / "OBS.csv"))
        page.load_intrinsics(str(sim / "INTRINSICS.json"))
        calibrate_and_wait(qtbot, page)
        page.go(3)
        qtbot.wait(100)
        assert page.residual_table.viewport().height() >= 250
        h = page.residual_table.horizontalHeader()
        assert all(h.sectionSize(c) >= h.fontMetrics().horizontalAdvance(
            page.residual_table.horizontalHeaderItem(c).text()) for c in range(h.count()))
        page.go(4)
        qtbot.wait(100)
        for pw in page.views.values():
            assert pw.height() >= 150 and pw.width() >= 250
        for b in (page.b_next, page.b_back):               # the navigation stays on screen
            top_left = b.mapTo(w, b.rect().topLeft())
            assert 0 <= top_left.y() and top_left.y() + b.height() <= w.height()
    finally:
        w.shutdown()
