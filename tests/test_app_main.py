"""The application window on the simulated rig: data reach the dashboard and the device
panels, recording gives a readable session, stopping and closing end the engine fast."""

import threading
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from app.main import MainWindow  # noqa: E402

NEAR_RIG = Path(__file__).resolve().parent.parent / "resources" / "app_rig_near.json"


def _engine_threads():
    return [t for t in threading.enumerate() if t.name.startswith(("dev-", "dispatch", "sub-"))
            and t.is_alive()]


@pytest.fixture
def window(qtbot):
    w = MainWindow()
    qtbot.addWidget(w)
    w.show()
    yield w
    w.shutdown()


def test_far_segment_live_and_recorded(window, qtbot, tmp_path):
    from core.session import read_session
    w = window
    assert not w.acq.running
    path = tmp_path / "run.h5"
    w.record_path.setText(str(path))
    w.line_every.setValue(50)
    w.record_box.setChecked(True)
    w.start()
    assert w.acq.running                      # at once; the recording when the worker answers
    qtbot.waitUntil(lambda: w.acq.recording is not None, timeout=10000)
    qtbot.waitUntil(lambda: w.dashboard.samples >= 20, timeout=15000)
    w.tabs.setCurrentWidget(w.device_tabs)
    w.device_tabs.setCurrentWidget(w.panels["1L"])
    qtbot.waitUntil(lambda: w.panels["1L"].peak_u is not None, timeout=5000)
    w.dashboard.refresh()
    # "far" while far samples keep coming (within 0.5 s; a loaded machine can pause them)
    qtbot.waitUntil(lambda: w.dashboard.active_segment() == "far", timeout=5000)
    p = w.dashboard.pos.view()
    assert np.all(np.isfinite(p)) and 5000 < p[-1, 3] < 35000          # Z range (mm)
    # far segment errors against the simulated truth: a few mm, not metres
    assert w.dashboard.pos_stats.n[2] >= 20
    assert np.all(np.abs(w.dashboard.pos_stats.mean) < 50)
    # the worker sends its counters twice a second: the newest may predate the frames
    qtbot.waitUntil(lambda: (w._poll_stats(), w.frames_delivered > 1000)[1], timeout=5000)
    assert w.panels["1L"].state == "connected"
    stop_s = w.stop()
    assert stop_s < 1.0
    assert not w.acq.running and w.acq.recording is None
    assert not _engine_threads()
    s = read_session(path, streams="1d")
    assert s.complete and s.kind == "acquisition"
    assert s.n_samples["results/far_points"] > 100
    assert "streams/tilt_tilt" in s.n_samples and "streams/line_1L" in s.n_samples
    # a second recording to the same name never overwrites the first
    from app.acquisition import free_path
    assert free_path(path) == tmp_path / "run_1.h5"


def test_closing_the_window_stops_the_engine(qtbot):
    w = MainWindow()
    qtbot.addWidget(w)
    w.show()
    w.start()
    qtbot.waitUntil(lambda: w.dashboard.samples > 0, timeout=15000)
    assert w.acq.alive and w.acq.running        # the engine runs in the worker process
    # a board that stalls (no frame for its stall_timeout_s, 1 s) shows as "faulted" on its
    # panel, then recovers; the twins run in-process or in a sim server process
    panel = w.panels["2R"]
    qtbot.waitUntil(lambda: panel.state == "connected", timeout=5000)
    assert w.acq.inject("2R", "stall", 1.6)       # sim server or in-process twin
    qtbot.waitUntil(lambda: panel.state == "faulted", timeout=6000)
    qtbot.waitUntil(lambda: panel.state == "connected", timeout=8000)
    w.close()
    assert w.close_stop_s is not None and w.close_stop_s < 1.0
    assert not w.acq.running and not _engine_threads()
    assert not w.acq.alive                # the worker process has ended
    assert w.bridge.closed
    n = w.dashboard.samples
    qtbot.wait(200)                       # whatever was still queued is not delivered
    assert w.dashboard.samples == n


def test_near_segment_attitude_against_tilt_sensor(qtbot):
    w = MainWindow(str(NEAR_RIG))
    qtbot.addWidget(w)
    w.show()
    w.start()
    try:
        qtbot.waitUntil(lambda: w.dashboard.att_stats.n[0] >= 30, timeout=20000)
        w.dashboard.refresh()
        assert w.dashboard.active_segment() in ("near", "hand-over")
        st = w.dashboard.att_stats
        # pitch and roll against the tilt sensor: its mounting offset (0.3°, -0.2°) shows in
        # the mean, the scatter stays within the paper's ±1° (seed 001 §5.2)
        assert abs(st.mean[0] + 18.0) < 30 and abs(st.mean[2] - 12.0) < 30
        assert st.std[0] < 60 and st.std[2] < 60
        assert st.n[1] == 0                  # the tilt sensor has no yaw
        w.tabs.setCurrentWidget(w.device_tabs)
        w.device_tabs.setCurrentWidget(w.panels["area"])
        qtbot.waitUntil(lambda: w.panels["area"].n_blobs == 4, timeout=5000)
        w.device_tabs.setCurrentWidget(w.panels["tilt"])
        qtbot.waitUntil(lambda: w.panels["tilt"].last is not None, timeout=5000)
        w.panels["tilt"].zero_button.click()
        qtbot.waitUntil(lambda: abs(w.panels["tilt"].last[0]) < np.radians(2.0), timeout=5000)
    finally:
        w.close()
    assert w.close_stop_s < 1.0


def test_main_runs_and_returns_when_the_window_closes(qtbot):
    from PySide6.QtCore import QTimer
    from PySide6.QtWidgets import QApplication

    from app.main import main
    app = QApplication.instance()
    seen = {}

    def close_when_data():
        wins = [w for w in app.topLevelWidgets() if isinstance(w, MainWindow)]
        if wins and wins[0].dashboard.samples > 0:
            seen["samples"] = wins[0].dashboard.samples
            seen["window"] = wins[0]
            wins[0].close()
        else:
            QTimer.singleShot(100, close_when_data)

    QTimer.singleShot(100, close_when_data)
    assert main() == 0                      # the simulated rig, started by itself
    assert seen["samples"] > 0
    assert seen["window"].close_stop_s < 1.0 and not _engine_threads()


CRASH_CHILD = r"""
import os, signal, sys, time
os.environ["QT_QPA_PLATFORM"] = "offscreen"
from PySide6.QtCore import QEventLoop
from PySide6.QtWidgets import QApplication
app = QApplication([])
from app.main import MainWindow
w = MainWindow()
w.show()
w.record_path.setText(sys.argv[1])
w.line_every.setValue(50)
w.record_box.setChecked(True)
w.start()
end = time.time() + 60
while time.time() < end and w.dashboard.samples < 5:
    app.processEvents(QEventLoop.AllEvents, 50)
t = time.time() + 2.5                       # two timed flushes after the data came
while time.time() < t:
    app.processEvents(QEventLoop.AllEvents, 50)
print(w.acq.pid, flush=True)
os.kill(os.getpid(), signal.SIGKILL)        # the GUI crashes: no close
"""


def test_recording_survives_a_gui_crash(tmp_path):
    """The GUI process is killed: its worker sees the pipe end, closes the recording
    (status aborted, readable) and the rig, and exits."""
    import subprocess
    import sys
    import time

    from core.session import read_session
    path = tmp_path / "crash.h5"
    root = Path(__file__).resolve().parent.parent
    r = subprocess.run([sys.executable, "-c", CRASH_CHILD, str(path)], cwd=root,
                       capture_output=True, timeout=120)
    assert r.returncode == -9, r.stderr.decode()[-2000:]
    pid = int(r.stdout.decode().split()[-1])
    end = time.time() + 10
    while time.time() < end and Path(f"/proc/{pid}").exists() and \
            "zombie" not in Path(f"/proc/{pid}/status").read_text():
        time.sleep(0.1)
    assert not Path(f"/proc/{pid}").exists() or \
        "zombie" in Path(f"/proc/{pid}/status").read_text()
    s = read_session(path, streams="1d")
    assert s.status in ("aborted", "interrupted")
    assert s.n_samples["results/far_points"] > 0
    assert s.n_samples["streams/tilt_tilt"] > 0


def test_gui_command_with_a_bad_rig_file(tmp_path):
    import subprocess
    import sys
    bad = tmp_path / "rig.json"
    bad.write_text('{"kind": "posemeter-rig", "devices": {}}')
    r = subprocess.run([sys.executable, "-m", "app.cli", "gui", "--rig", str(bad)],
                       capture_output=True, text=True, timeout=60,
                       env={**__import__("os").environ, "QT_QPA_PLATFORM": "offscreen"})
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("posemeter: error: ") and "rig.json" in lines[0]
