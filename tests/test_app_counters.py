"""Counters after Stop → Start (issue 14, item 2): the frames the simulated boards made
while the acquisition was stopped are not losses, and every figure restarts at Start."""

import re
import time

import pytest

pytest.importorskip("pytestqt")

from app.main import MainWindow  # noqa: E402


def _panel_value(panel, key):
    t = panel.counters
    for r in range(t.rowCount()):
        if t.item(r, 0).text() == key:
            return float(t.item(r, 1).text())
    return 0.0


def test_stop_start_counts_no_phantom_losses(qtbot):
    w = MainWindow()
    qtbot.addWidget(w)
    w.show()
    try:
        w.start()
        qtbot.waitUntil(lambda: w.dashboard.samples >= 5, timeout=20000)
        w.stop()
        stopped_s = 2.0
        t_end = time.time() + stopped_s       # the twins keep making frames meanwhile
        qtbot.waitUntil(lambda: time.time() > t_end, timeout=10000)
        w.start()

        def delivered():
            w._poll_stats()
            return w.frames_delivered > 4000
        qtbot.waitUntil(delivered, timeout=20000)
        w._poll_stats()
        # a 2 s stop at 2 kHz per board would be ≥ 4000 "missing" per board
        assert w.frames_lost_device < 1000, w.status.text()
        for name in ("1L", "1R", "2L", "2R"):
            assert _panel_value(w.panels[name], "missing") < 500
        text = w.events.toPlainText()
        m = re.search(r"acquisition stopped (\d+\.\d) s", text)
        assert m and float(m.group(1)) >= stopped_s
        after = text[m.end():]
        gaps = [int(g) for g in re.findall(r"(\d+) frame\(s\) missing", after)]
        assert not gaps or max(gaps) < 1000, gaps
        assert "lost" in w.status.text() and "drops" not in w.status.text()
    finally:
        w.shutdown()
