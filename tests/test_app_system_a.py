"""The application on the simulated System A rig: the System A dashboard shows live attitude
and error statistics against the turntable, the wall-camera panels show the tracked spots,
and a recording is a `beams` session that the report and replay take."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from app.main import MainWindow  # noqa: E402
from devices.rigconfig import SYSTEM_A_RIG  # noqa: E402


@pytest.fixture
def window(qtbot):
    w = MainWindow(str(SYSTEM_A_RIG))
    qtbot.addWidget(w)
    w.resize(1400, 900)
    w.show()
    yield w
    w.shutdown()


def test_system_a_dashboard_live_statistics_and_recording(window, qtbot, tmp_path):
    from core.session import read_session
    w = window
    assert w.system_a is not None and w.tabs.currentWidget() is w.system_a
    path = tmp_path / "live.h5"
    w.record_path.setText(str(path))
    w.record_box.setChecked(True)
    w.start()
    d = w.system_a
    qtbot.waitUntil(lambda: d.samples >= 150 and d.misalignment_deg is not None
                    and d.table_values.get("pitch") is not None
                    and d.table_values["pitch"].n >= 100,
                    timeout=120000)     # includes the worker's start on a loaded machine

    def status_samples():                       # the status bar counts this dashboard's samples
        text = w.status.text()
        return int(text.split("dashboard samples")[1].split()[0]) if "dashboard samples" in text else 0
    qtbot.waitUntil(lambda: status_samples() >= 150, timeout=20000)
    assert w.dashboard.samples == 0             # System B's dashboard has none on this rig
    raw = dict(d.table_values)
    # raw errors carry the turntable base's misalignment, (1.5, -2, 1)' in the twin
    assert abs(raw["yaw"].mean) > 1.0
    d.remove_btn.setChecked(True)
    qtbot.waitUntil(lambda: d.table_values["yaw"].n >= raw["yaw"].n and
                    abs(d.table_values["yaw"].mean) < 0.2, timeout=20000)
    for axis in ("pitch", "yaw", "roll"):
        assert d.table_values[axis].std < 1.0          # seed 000: < 1' (1 sigma)
    m = d.misalignment_deg * 60
    assert np.all(np.abs(m - [-1.5, 2.0, -1.0]) < 0.5), m
    assert "misalignment: pitch" in d.mis_label.text()
    # the wall-camera panel: live image, two spots with their ids, exposure and gain
    w.tabs.setCurrentWidget(w.device_tabs)
    panel = w.panels["wall1"]
    w.device_tabs.setCurrentWidget(panel)
    qtbot.waitUntil(lambda: len(panel.labels) == 2, timeout=40000)
    assert sorted(lab.toPlainText() for lab in panel.labels) == ["spot 1", "spot 2"]
    img, counter = panel.grab_frame()        # what the wizard's "Grab frame" takes
    assert img.shape == (1024, 1280) and img.dtype == np.uint8
    assert not np.shares_memory(img, panel.frame.data)
    # the nine-point wizard grabs a live frame of wall 2; on the simulated camera it gets
    # that wall's survey too; rough clicks on the nine marks refine onto them
    wz = w.wizard
    w.tabs.setCurrentWidget(wz)                  # the window now shows the wall cameras
    qtbot.waitUntil(lambda: w.panels["wall2"].frame is not None, timeout=20000)
    wz.grab_combo.setCurrentText("wall2")
    assert wz.grab_frame()
    assert wz.img.shape == (1024, 1280) and "wall2 (live, frame" in wz.image_info.text()
    assert wz.features.rowCount() == 9 and len(wz.model.check[0]) > 0
    truth = w.acq.rig.scene.feature_uv("wall2")
    off = []
    for k, (u, v) in enumerate(truth):
        wz.features.setCurrentCell(k, 4)
        ru, rv = wz.place(u + 0.8, v - 0.6)
        off.append(np.hypot(ru - u, rv - v))
    # the wizard's mark fit on the textured, lamp-lit wall (tools/wallclick_accuracy.py:
    # 0.05 px RMS, largest 0.25 px; the window centroid it replaced was 0.1-1 px off)
    assert max(off) < 0.3, np.round(off, 2)
    assert wz.calibrate()
    qtbot.waitUntil(lambda: not wz.busy, timeout=60000)
    assert wz.error is None and wz.result is not None
    used = wz.result.record["methods"][wz.result.record["mapping"]]
    assert used["features_rms_px"] < 1.5
    assert used["check"]["rms_mm"] < 1.0     # 0.29 mm median over 40 walls (centroid: 1.9)
    panel.gain.setValue(2.0)
    assert w.acq.devices["wall1"].params["gain"] == 2.0
    qtbot.waitUntil(lambda: "fps" in panel.rate.text(), timeout=10000)
    w.stop()
    s = read_session(path)
    assert s.kind == "beams" and s.complete
    assert len(s.results["attitude"]["t"]) >= 100 and len(s.reference["attitude"]["t"]) >= 100
    st = s.statistics["groups"]["attitude"]["attitude"]["aligned"]
    assert all(st[a]["std"] < 1.0 for a in ("pitch", "yaw", "roll")), \
        (st, w.acq.stats())
