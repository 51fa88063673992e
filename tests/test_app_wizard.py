"""Nine-point wall calibration wizard: clicks on the image → the same calibration as
calling core.system_a.planecal.calibrate_plane directly."""

import json

import numpy as np
import pytest

pytest.importorskip("pytestqt")
from PySide6.QtCore import Qt  # noqa: E402

from app.qtbridge import Bridge  # noqa: E402
from app.wallcal import WallCalibrationWizard  # noqa: E402
from app.wallimage import refine_click, render_dots  # noqa: E402


def test_refine_click_finds_the_dot_centre():
    rng = np.random.default_rng(3)
    uv = np.c_[rng.uniform(20, 180, 20), rng.uniform(20, 130, 20)]
    for u, v in uv:
        img = render_dots((200, 150), [[u, v]], sigma_px=2.0, noise=0.0)
        ru, rv = refine_click(img, round(u) + 2, round(v) - 2)   # a click 2-3 px off
        assert abs(ru - u) < 0.03 and abs(rv - v) < 0.03
    flat = np.full((50, 50), 20, np.uint8)
    assert refine_click(flat, 10.0, 12.0) == (10.0, 12.0)       # nothing to refine on


@pytest.fixture
def wizard(qtbot):
    b = Bridge()
    w = WallCalibrationWizard(b)
    qtbot.addWidget(w)
    w.resize(1400, 850)
    w.show()
    qtbot.waitExposed(w)
    w.load_simulated(0)
    return w


def _click_all(qtbot, w, uv):
    vp = w.view.viewport()
    for u, v in uv:
        qtbot.mouseClick(vp, Qt.LeftButton, pos=w.widget_pos(u, v))


def test_clicks_give_the_direct_calibration(wizard, qtbot, tmp_path):
    from core.system_a.planecal import calibrate_plane
    wall = wizard.sim_wall
    true_uv = wall.camera.project(wall.feature_xy_true)
    _click_all(qtbot, wizard, true_uv)
    rows = wizard.feature_rows()
    assert np.all(np.isfinite(rows["uv"]))
    # the clicks land within a display pixel; the centroid takes them to the dot centre
    assert np.max(np.abs(rows["uv"] - true_uv)) < 0.05
    assert wizard.calibrate()
    with qtbot.waitSignal(wizard.calibrated, timeout=20000):
        pass
    assert wizard.error is None, wizard.error
    inp = wizard.inputs
    direct = calibrate_plane(inp["features"], inp["image_size"], check=inp["check"])
    rec, ref = wizard.result.record, direct.record
    assert rec["k1"] == ref["k1"]
    assert rec["mapping"] == ref["mapping"]
    for name, m in ref["methods"].items():
        assert rec["methods"][name]["check"]["rms_mm"] == m["check"]["rms_mm"]
        assert rec["methods"][name]["check"]["max_mm"] == m["check"]["max_mm"]
    # and the calibration is a good one: true k1 of the simulated wall, paper's < 1.5 mm
    assert abs(rec["k1"] - wall.camera.k1) < 0.1 * abs(wall.camera.k1)
    assert rec["methods"][rec["mapping"]]["check"]["max_mm"] < 1.5
    # the tables show it
    for name in ref["methods"]:
        assert name in wizard.summary.text()
    assert "<- mapping" in wizard.summary.text()
    assert wizard.residuals.rowCount() == 9
    out = tmp_path / "CAMERA.json"
    wizard.save(str(out))
    saved = json.loads(out.read_text())
    assert saved["kind"] == "plane-camera" and saved["k1"] == rec["k1"]
    assert len(saved["inputs"]["features"]) == 9


def test_collinear_clicks_and_incomplete_input(wizard, qtbot):
    wall = wizard.sim_wall
    assert not wizard.calibrate()            # nothing clicked yet: refused, says why
    assert "at least 6" in wizard.summary.text()
    wizard.mode_collinear.setChecked(True)
    label, _, lxy = wall.collinear_sets[0]
    _click_all(qtbot, wizard, wall.camera.project(lxy))
    sets = wizard.collinear_rows()
    assert [s[0] for s in sets] == [label]
    np.testing.assert_allclose(sets[0][2], lxy)              # X, Y from the simulated tape
    np.testing.assert_allclose(sets[0][1], wall.camera.project(lxy), atol=0.05)


def test_collinear_sets_enter_the_calibration(wizard, qtbot):
    from core.system_a.planecal import calibrate_plane
    wall = wizard.sim_wall
    for u, v in wall.camera.project(wall.feature_xy_true):
        wizard.place(u + 0.7, v - 0.4)
    wizard.mode_collinear.setChecked(True)
    for _label, _, lxy in wall.collinear_sets:
        for u, v in wall.camera.project(lxy):
            wizard.place(u, v)
    with qtbot.waitSignal(wizard.calibrated, timeout=20000):
        assert wizard.calibrate()
    assert wizard.error is None, wizard.error
    inp = wizard.inputs
    assert [s.label for s in inp["extra_sets"]] == [lab for lab, _, _ in wall.collinear_sets]
    direct = calibrate_plane(inp["features"], inp["image_size"], extra_sets=inp["extra_sets"],
                             check=inp["check"])
    assert wizard.result.record["k1"] == direct.record["k1"]
    assert set(wizard.result.record["features"]["collinear_sets"]) >= {"plumb", "string"}


def test_imported_files_give_the_command_line_calibration(qtbot, tmp_path):
    """Survey, collinear and check files of `posemeter simulate beams` imported into the
    wizard give what `posemeter calibrate plane` computes from the same files."""
    from core.cli.system_a import run_calibrate_plane
    from core.system_a.sim import simulate_beams, write_beams_simulation
    write_beams_simulation(simulate_beams(1), tmp_path)
    w = WallCalibrationWizard(Bridge())
    qtbot.addWidget(w)
    w.set_image(np.zeros((1024, 1280), np.uint8), "blank")
    assert w.import_survey(str(tmp_path / "wall2_features.csv")) is None
    w.import_collinear(str(tmp_path / "wall2_collinear.csv"))
    assert w.import_check(str(tmp_path / "wall2_check.csv")) is None
    with qtbot.waitSignal(w.calibrated, timeout=20000):
        assert w.calibrate()
    assert w.error is None, w.error
    cli = run_calibrate_plane(str(tmp_path / "wall2_features.csv"), (1280, 1024),
                              str(tmp_path / "cli.json"),
                              collinear=str(tmp_path / "wall2_collinear.csv"),
                              check=str(tmp_path / "wall2_check.csv"))
    np.testing.assert_allclose(w.result.record["k1"], cli.record["k1"], rtol=1e-12)
    for name, m in cli.record["methods"].items():
        np.testing.assert_allclose(w.result.record["methods"][name]["check"]["rms_mm"],
                                   m["check"]["rms_mm"], rtol=1e-9)
    bad = tmp_path / "bad.csv"
    bad.write_text("id,X\nA,1\n")
    msg = w.import_survey(str(bad))
    assert msg is not None and "bad.csv" in msg and "Y" in msg
