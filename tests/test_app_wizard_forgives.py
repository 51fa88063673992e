"""The wall-calibration wizard forgives (issue 14, item 3): each test first does what an
operator did wrong and asserts on what the widgets show."""

import json

import numpy as np
import pytest

pytest.importorskip("pytestqt")
from PySide6.QtCore import Qt  # noqa: E402

from app.qtbridge import Bridge  # noqa: E402
from app.wallcal import WallCalibrationWizard  # noqa: E402
from app.wallcal_model import WallCalModel, mark_test  # noqa: E402


class Asked:
    """Stands in for the confirmation dialog: records the questions, answers ``answer``."""

    def __init__(self, answer: bool):
        self.answer, self.questions = answer, []

    def __call__(self, title, text):
        self.questions.append((title, text))
        return self.answer


@pytest.fixture
def wizard(qtbot):
    w = WallCalibrationWizard(Bridge())
    qtbot.addWidget(w)
    w.confirm = Asked(True)
    w.resize(1400, 850)
    w.show()
    qtbot.waitExposed(w)
    w.load_simulated(0)
    w.go(1)
    return w


def true_uv(w):
    return w.sim_wall.camera.project(w.sim_wall.feature_xy_true)


def click(qtbot, w, u, v):
    qtbot.mouseClick(w.view.viewport(), Qt.LeftButton, pos=w.widget_pos(u, v))


def calibrated(qtbot, w):
    with qtbot.waitSignal(w.calibrated, timeout=30000):
        assert w.calibrate()


def test_a_click_on_blank_wall_or_a_dim_line_dot_is_refused_with_the_reason(wizard, qtbot):
    w = wizard
    click(qtbot, w, 1017.56, 166.81)                 # the blank wall of the report
    assert not w.model.placed.any()
    assert "refused" in w.hint.text() and "no mark here" in w.hint.text()
    assert w.features.item(0, 4).text() == ""        # F1's u stays empty
    uv = true_uv(w)
    for u, v in uv[:3]:
        click(qtbot, w, u, v)
    assert w.model.placed.sum() == 3
    _lab, _, lxy = w.sim_wall.collinear_sets[0]      # a plumb-line dot: half as bright
    pu, pv = w.sim_wall.camera.project(lxy)[0]
    click(qtbot, w, pu, pv)
    assert w.model.placed.sum() == 3
    assert "too faint for a feature" in w.hint.text()
    # the same dot in collinear mode is a collinear point
    w.mode_collinear.setChecked(True)
    click(qtbot, w, pu, pv)
    assert len(w.model.collinear) == 1


def test_mark_test_measures_contrast_and_shape():
    from app.wallimage import render_dots
    img = render_dots((200, 150), [[60.3, 70.6]], sigma_px=2.0, noise=3.0, seed=1)
    ok = mark_test(img, 61, 70)
    assert ok.refused is None and abs(ok.u - 60.3) < 0.1 and abs(ok.v - 70.6) < 0.1
    assert mark_test(img, 150, 40).refused.startswith("no mark here")
    edge = np.zeros((150, 200), np.uint8)
    edge[:, 100:] = 200                                  # a bright half-plane is no dot
    assert mark_test(edge, 100, 75).refused is not None


def test_ctrl_z_undoes_a_click_and_ctrl_shift_z_redoes_it_backspace_deletes(wizard, qtbot):
    w = wizard
    uv = true_uv(w)
    for u, v in uv[:4]:
        click(qtbot, w, u, v)
    assert w.model.placed.sum() == 4
    w.features.setFocus()
    qtbot.keyClick(w.features, Qt.Key_Z, Qt.ControlModifier)
    assert w.model.placed.sum() == 3 and not w.model.placed[3]
    assert w.features.item(3, 4).text() == ""
    qtbot.keyClick(w.features, Qt.Key_Z, Qt.ControlModifier | Qt.ShiftModifier)
    assert w.model.placed[3]
    assert float(w.features.item(3, 4).text()) == pytest.approx(uv[3, 0], abs=0.05)
    w.features.setCurrentCell(1, 4)                   # delete F2 only
    qtbot.keyClick(w.features, Qt.Key_Backspace)
    assert list(w.model.placed[:4]) == [True, False, True, True]
    assert "removed" in w.hint.text()
    assert w.b_undo.isEnabled()
    w.b_undo.click()
    assert w.model.placed[:4].all()


def test_rendering_the_wall_again_asks_and_a_no_keeps_everything(wizard, qtbot):
    w = wizard
    for u, v in true_uv(w):
        w.place(u, v)
    calibrated(qtbot, w)
    assert w.b_save.isEnabled()
    w.confirm = Asked(False)
    assert not w.load_simulated(0)
    assert w.confirm.questions and "9 placed feature" in w.confirm.questions[0][1]
    assert "and the calibration made from them" in w.confirm.questions[0][1]
    assert w.model.placed.sum() == 9 and w.model.result_valid
    w.confirm = Asked(True)
    assert w.load_simulated(1)
    # nothing of the old wall survives: clicks, residual vectors, results, Save, "saved"
    assert not w.model.placed.any() and w.model.result is None
    assert not w.b_save.isEnabled() and w.save_info.text() == ""
    assert w.residuals.rowCount() == 0 and w.summary.text() == ""
    assert len(w.imview.resid_lines.getData()[0] or []) == 0


def test_results_are_invalidated_when_their_inputs_change(wizard, qtbot, tmp_path):
    w = wizard
    uv = true_uv(w)
    for u, v in uv:
        w.place(u, v)
    calibrated(qtbot, w)
    w.save(str(tmp_path / "CAMERA.json"))
    assert w.save_info.text().startswith("saved")
    w.go(1)
    w.features.setCurrentCell(4, 4)
    w.delete_selected()                               # an input changed
    assert not w.b_save.isEnabled()
    assert w.summary.text().startswith("outdated")
    assert w.save_info.text() == ""
    with pytest.raises(ValueError, match="calibrate again"):
        w.save(str(tmp_path / "stale.json"))
    w.undo_stack.undo()                               # back to the inputs it was made from
    assert w.model.result_valid is False              # a new revision: calibrate again
    calibrated(qtbot, w)
    assert w.b_save.isEnabled()


def test_next_is_blocked_with_the_reason_beside_it(wizard, qtbot):
    w = wizard
    uv = true_uv(w)
    for u, v in uv[:5]:
        w.place(u, v)
    assert not w.b_next.isEnabled()
    assert "5 of 9 features placed" in w.reason.text() and "at least 6" in w.reason.text()
    assert not w.go(4)                                # jumping to Calibrate is refused
    assert w.step == "features"
    assert not w.calibrate()                          # the Calibrate shortcut says why
    assert "Cannot calibrate" in w.hint.text() and w.step == "features"
    w.place(*uv[5])
    assert w.b_next.isEnabled() and w.reason.text() == ""


def test_expected_positions_are_shown_once_three_features_are_placed(wizard):
    w = wizard
    uv = true_uv(w)
    for u, v in uv[:2]:
        w.place(u, v)
    assert w.model.expected_uv() is None
    assert len(w.imview.expected.data) == 0
    w.place(*uv[2])
    exp = w.model.expected_uv()
    assert len(w.imview.expected.data) == 6               # the six not yet placed
    # a guide within the lens distortion (a few px), far closer than the next dot
    assert np.max(np.hypot(*(exp[3:] - uv[3:]).T)) < 15
    w.place(*uv[3])                                       # F1, F2, F4 on one line
    exp = w.model.expected_uv()
    assert np.max(np.hypot(*(exp[4:] - uv[4:]).T)) < 15


def test_a_wrong_click_is_named_after_the_calibration(wizard, qtbot):
    w = wizard
    uv = true_uv(w)
    m = w.model
    for i, (u, v) in enumerate(uv):
        if i != 6:                                    # F7 not placed yet
            w.features.setCurrentCell(i, 4)
            w.place(u, v)
    ids = m.ids
    # F6 clicked on the dot of F7 (the operator mixed them up; F7's mark is still free,
    # so the click itself is not refused)
    w.features.setCurrentCell(5, 4)
    assert w.place(*uv[6]) is not None
    calibrated(qtbot, w)
    text = w.summary.text() if w.error is None else w.error
    assert f"look at {ids[5]}" in text, text
    # and a good calibration names nobody
    m.set_uv(5, uv[5], amplitude=1.0)
    m.set_uv(6, uv[6], amplitude=1.0)
    calibrated(qtbot, w)
    assert w.error is None and "look at" not in w.summary.text()


def test_a_mark_already_placed_is_refused_for_another_point_naming_it(wizard, qtbot):
    """Two points on one mark would share a pixel (the cross ratio divides by zero): the
    click is refused with the point that has it; pixels typed in anyway are refused by
    the calibration, naming both."""
    w = wizard
    uv = true_uv(w)
    m = w.model
    click(qtbot, w, *uv[0])
    assert m.placed[0] and w.features.currentRow() == 1
    click(qtbot, w, uv[0, 0] + 2, uv[0, 1] - 1)          # F1's mark again, for F2
    assert not m.placed[1]
    assert "refused" in w.hint.text() and f"that mark is {m.ids[0]} already" in w.hint.text()
    w.features.setCurrentCell(0, 4)                      # F1 itself may be clicked again
    assert w.place(*uv[0]) is not None
    w.mode_collinear.setChecked(True)                    # a collinear point twice
    _lab, _, lxy = w.sim_wall.collinear_sets[0]
    pu, pv = w.sim_wall.camera.project(lxy)[0]
    click(qtbot, w, pu, pv)
    click(qtbot, w, pu + 1, pv + 1)
    assert len(m.collinear) == 1 and "point 1 of set" in w.hint.text()
    w.mode_collinear.setChecked(False)
    m.collinear = []
    for i in range(9):
        m.set_uv(i, uv[i], amplitude=1.0)
    m.set_uv(2, uv[1], amplitude=1.0)                    # typed into the table
    calibrated(qtbot, w)
    assert w.error is not None and f"{m.ids[1]} and {m.ids[2]} are at the same pixel" in w.error


def test_a_failed_calibration_names_the_point_and_the_bar_is_not_full(wizard, qtbot):
    w = wizard
    w._failed("k1 = 3e-6 px⁻² folds the image within radius 820 px")
    assert w.progress.value() == 0 and "look at" not in w.summary.text()   # < 6 placed
    uv = true_uv(w)
    for u, v in uv:
        w.place(u, v)
    w.model.uv[2] += [40.0, 25.0]
    w.model.touch()
    w._failed("k1 = 3e-6 px⁻² folds the image within radius 820 px")
    assert f"look at {w.model.ids[2]}" in w.summary.text()
    assert w.progress.value() == 0 and "border" in w.progress.styleSheet()
    assert not w.b_save.isEnabled()


def test_a_half_done_calibration_is_saved_and_reloaded(wizard, qtbot, tmp_path):
    w = wizard
    uv = true_uv(w)
    for u, v in uv[:5]:
        w.place(u, v)
    w.mode_collinear.setChecked(True)
    _lab, _, lxy = w.sim_wall.collinear_sets[0]
    for u, v in w.sim_wall.camera.project(lxy)[:3]:
        w.place(u, v)
    p = tmp_path / "half.json"
    w.save_project(str(p))
    d = json.loads(p.read_text())
    assert d["kind"] == "posemeter-wallcal-project"

    w2 = WallCalibrationWizard(Bridge())
    qtbot.addWidget(w2)
    w2.confirm = Asked(True)
    assert w2.open_project(str(p)) is None
    assert w2.model.placed.sum() == 5 and len(w2.model.collinear) == 3
    np.testing.assert_allclose(w2.model.uv[:5], w.model.uv[:5])
    assert w2.img is not None and w2.img.shape == w.img.shape          # image re-rendered
    assert w2.features.item(4, 4).text() == w.features.item(4, 4).text()
    assert "5 of 9 features placed" in w2.hint.text()
    # go on where it was left: the rest of the clicks, then calibrate
    w2.go(1)
    for u, v in uv[5:]:
        w2.place(u, v)
    w2.mode_collinear.setChecked(True)
    for u, v in w2.sim_wall.camera.project(lxy)[3:]:
        w2.place(u, v)
    calibrated(qtbot, w2)
    assert w2.error is None, w2.error
    cam = tmp_path / "CAMERA.json"
    w2.save(str(cam))
    # CAMERA.json reopens for inspection with the same clicks
    w3 = WallCalibrationWizard(Bridge())
    qtbot.addWidget(w3)
    assert w3.open_project(str(cam)) is None
    np.testing.assert_allclose(w3.model.uv, w2.model.uv)
    assert len(w3.model.collinear) == len(w2.model.collinear)


def test_a_wrong_project_file_changes_nothing_and_says_what_it_is(wizard, tmp_path):
    w = wizard
    for u, v in true_uv(w)[:4]:
        w.place(u, v)
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"kind": "rig"}))
    msg = w.open_project(str(other))
    assert "other.json" in msg and "not a wall-calibration project" in msg
    assert w.model.placed.sum() == 4 and "other.json" in w.hint.text()
    garbage = tmp_path / "garbage.json"
    garbage.write_text("{not json")
    assert "garbage.json" in w.open_project(str(garbage))
    cli = tmp_path / "cli_camera.json"
    cli.write_text(json.dumps({"kind": "plane-camera", "k1": 1e-8}))
    assert "without the wizard's inputs" in w.open_project(str(cli))
    assert w.model.placed.sum() == 4


def test_a_wrong_survey_file_changes_nothing(wizard, tmp_path):
    w = wizard
    for u, v in true_uv(w)[:4]:
        w.place(u, v)
    w.confirm = Asked(True)
    bad = tmp_path / "survey.csv"
    bad.write_text("id,X,Y\nA,1,2\nA,3,4\n")
    msg = w.import_survey(str(bad))
    assert "duplicate point id" in msg and "survey.csv" in msg
    assert not w.confirm.questions                      # nothing asked for a wrong file
    assert w.model.placed.sum() == 4


def test_the_model_is_qt_free_and_round_trips():
    import subprocess
    import sys
    code = ("import sys, app.wallcal_model; "
            "sys.exit(any(m.startswith('PySide6') for m in sys.modules))")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
    m = WallCalModel()
    m.set_image((1280, 1024), "x.png")
    m.set_survey(["A", "B"], [[0, 0], [100, 0]], ["L1;L2", ""])
    m.set_uv(0, (10.5, 20.25))
    m2 = WallCalModel.from_project(json.loads(json.dumps(m.to_project())))
    assert m2.ids == ["A", "B"] and m2.lines == [("L1", "L2"), ()]
    np.testing.assert_array_equal(m2.uv[0], [10.5, 20.25])
    assert np.isnan(m2.uv[1]).all() and m2.image_size == (1280, 1024)
