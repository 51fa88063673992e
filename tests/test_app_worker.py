"""The acquisition worker process (issue 13): it starts, streams to the window, stops
when the window closes; a killed worker shows as a fault and leaves a readable
recording; on a reduced-rate rig the pipelines skip nothing and the samples reach the
GUI thread promptly (the tight figures are in app.measure / docs/benchmarks.md)."""

import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from app.main import MainWindow  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def _skipped(st: dict) -> tuple[int, int]:
    eng = st.get("engine", {})
    b = sum(int(v) for k, v in eng.items() if k.startswith("subscriber.")
            and k.endswith(".dropped_batches"))
    i = sum(int(v) for k, v in eng.items() if k.startswith("subscriber.")
            and k.endswith(".dropped_items"))
    return b, i


def test_worker_starts_streams_and_stops_on_close(qtbot):
    w = MainWindow(worker=True)
    qtbot.addWidget(w)
    w.show()
    assert w.acq.alive and w.acq.pid != os.getpid()
    w.start()
    qtbot.waitUntil(lambda: w.dashboard.samples >= 10, timeout=20000)
    # display frames come only for the panel shown, through the pipe / shared memory
    w.tabs.setCurrentWidget(w.device_tabs)
    w.device_tabs.setCurrentWidget(w.panels["area"])
    qtbot.waitUntil(lambda: w.panels["area"].frame is not None, timeout=10000)
    img = w.panels["area"].frame.data
    # the camera's 1280×720 image (far segment: noise, the inner ring is not lit yet)
    assert img.shape == (720, 1280) and img.dtype == np.uint8 and 5 < img.mean() < 30
    w.device_tabs.setCurrentWidget(w.panels["1L"])
    qtbot.waitUntil(lambda: w.panels["1L"].peak_u is not None, timeout=10000)
    # a panel not on screen gets no frames, unless a widget watches its device
    w.tabs.setCurrentWidget(w.dashboard)
    qtbot.wait(300)
    n_area = w.panels["area"].frame.counter
    qtbot.wait(500)
    assert w.panels["area"].frame.counter == n_area
    w.watch_device("area")
    qtbot.waitUntil(lambda: w.panels["area"].frame.counter > n_area, timeout=10000)
    w.watch_device("area", False)
    qtbot.waitUntil(lambda: w.acq.stats().get("1L", {}).get("delivered", 0) > 1000,
                    timeout=10000)
    pid = w.acq.pid
    # the view first: the worker and the twins it started run nicer than the GUI; the
    # recording's spare writer nicer still
    from app.worker import WORKER_NICE
    from core.session.recorder_process import BACKGROUND_NICE
    gui = os.getpriority(os.PRIO_PROCESS, 0)
    assert os.getpriority(os.PRIO_PROCESS, pid) == gui + WORKER_NICE
    assert all(os.getpriority(os.PRIO_PROCESS, p) == gui + WORKER_NICE
               for p in w.acq.twin_pids) and w.acq.twin_pids
    kids = [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    assert gui + WORKER_NICE + BACKGROUND_NICE in [os.getpriority(os.PRIO_PROCESS, k)
                                                  for k in kids]
    t0 = time.monotonic()
    w.close()
    took = time.monotonic() - t0
    assert not w.acq.alive and not Path(f"/proc/{pid}/status").exists() or \
        "zombie" in Path(f"/proc/{pid}/status").read_text().lower()
    assert took < 1.0 + 0.5, took       # 1 s for the worker, then it is ended
    assert w.close_stop_s is not None and w.close_stop_s < 1.0
    n = w.dashboard.samples
    qtbot.wait(200)
    assert w.dashboard.samples == n


def _no_worker_spawns(monkeypatch) -> None:
    """A worker process cannot be started from now on (as on a machine that forbids it)."""
    from app import worker as worker_mod

    def fail(*a, **k):
        raise OSError("cannot start processes here")

    monkeypatch.setattr(worker_mod._Proc, "spawn", classmethod(lambda cls, *a: fail()))


def _blocks_of(pid: int) -> list[str]:
    from devices.shmring import owner_of
    return [n for n in os.listdir("/dev/shm") if owner_of(n) == pid]


def test_killed_worker_is_a_fault_and_the_recording_stays_readable(qtbot, tmp_path):
    from core.session import read_session
    w = MainWindow(worker=True)
    qtbot.addWidget(w)
    w.show()
    try:
        path = tmp_path / "killed.h5"
        w.record_path.setText(str(path))
        w.line_every.setValue(50)
        w.record_box.setChecked(True)
        w.start()
        qtbot.waitUntil(lambda: w.dashboard.samples >= 5, timeout=20000)
        w.watch_device("area")                   # the worker makes an image block
        pid = w.acq.pid
        qtbot.waitUntil(lambda: bool(_blocks_of(pid)), timeout=10000)
        qtbot.wait(2500)                         # two of the recorder's timed flushes
        os.kill(pid, signal.SIGKILL)
        qtbot.waitUntil(lambda: w.worker_fault is not None, timeout=5000)
        qtbot.waitUntil(lambda: not _blocks_of(pid), timeout=3000)   # none left in /dev/shm
        assert "died" in w.worker_fault and "-9" in w.worker_fault
        assert "FAULT" in w.status.text() and "readable" in w.status.text()
        assert all(p.state == "faulted" for p in w.panels.values())
        assert w.act_start.isEnabled() and not w.act_stop.isEnabled()
        assert "FAULT" in w.events.toPlainText()
        # the recording's writer process outlived the worker and closed the file
        assert "closed by its writer" in w.status.text()
        s = read_session(path, streams="1d")
        assert s.complete and s.status == "failed"
        assert s.n_samples["results/far_points"] > 0 and s.n_samples["streams/tilt_tilt"] > 0
        # Start brings up a new worker
        w.record_box.setChecked(False)
        w.start()
        n0 = w.dashboard.samples
        qtbot.waitUntil(lambda: w.dashboard.samples > n0, timeout=30000)
        assert w.worker_fault is None and w.acq.alive
    finally:
        w.close()


def test_reduced_rate_rig_skips_nothing(qtbot, tmp_path):
    rig = json.loads((ROOT / "resources" / "rig_simulated.json").read_text())
    for d in rig["devices"].values():
        if d["type"] == "linecam":
            d["line_rate_hz"] = 250
        if d["type"] == "areacam":
            d["fps"] = 15
    p = tmp_path / "rig_reduced.json"
    p.write_text(json.dumps(rig))
    w = MainWindow(str(p), worker=True)
    qtbot.addWidget(w)
    w.show()
    lag = []
    w.bridge.on("sample", lambda s: lag.extend(time.time() - np.asarray(s["t"], float)))
    try:
        w.start()
        qtbot.waitUntil(lambda: w.dashboard.samples >= 5, timeout=20000)
        qtbot.wait(8000)
        w._poll_stats()
        st = w.acq.stats()
        assert _skipped(st) == (0, 0), st.get("engine")
        segs = {k for k, t in w.dashboard.last_seen.items() if np.isfinite(t)}
        assert segs == {"far"}                      # the default rig starts at 30 s (far)
        a = np.array(lag)
        assert len(a) >= 15          # a far sample needs the whole ring in one batch
        # generous: the machine is shared; app.measure has the real figures
        assert np.median(a) < 1.0 and np.percentile(a, 90) < 3.0, np.percentile(a, [50, 90])
    finally:
        w.close()


def test_worker_of_a_bundle_runs_through_the_posemeter_command(tmp_path, monkeypatch):
    """In a PyInstaller bundle ``sys.executable`` is the posemeter command itself: the
    worker is started as that command with POSEMETER_ACQUISITION_WORKER set."""
    import stat
    import sys

    from app.worker import WorkerAcquisition
    exe = tmp_path / "posemeter"
    exe.write_text(f"#!/bin/sh\nexec {sys.executable} -m app.cli \"$@\"\n")
    exe.chmod(exe.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setattr(sys, "frozen", True, raising=False)
    monkeypatch.setattr(sys, "executable", str(exe))
    got = []
    acq = WorkerAcquisition(None, lambda kind, payload, **kw: got.append(kind))
    try:
        acq.open()
        acq.start()
        end = time.time() + 30
        while time.time() < end and "sample" not in got:
            time.sleep(0.1)
        assert "sample" in got and acq.alive
    finally:
        acq.close()
    assert not acq.alive


def test_no_worker_means_the_acquisition_in_the_gui_process(qtbot, monkeypatch):
    from app import worker as worker_mod
    from app.acquisition import Acquisition

    _no_worker_spawns(monkeypatch)
    monkeypatch.setattr(worker_mod, "READY_TIMEOUT_S", 5.0)
    w = MainWindow(worker=True)
    qtbot.addWidget(w)
    try:
        assert isinstance(w.acq, Acquisition) and not w.worker
        assert "acquiring in the GUI process" in w.events.toPlainText()
        w.start()
        qtbot.waitUntil(lambda: w.dashboard.samples > 0, timeout=20000)
    finally:
        w.close()


def test_start_and_record_do_not_wait_for_the_worker(qtbot, tmp_path):
    # the worker takes 0.1-0.4 s to start (its pipelines' processes): the window's thread
    # goes on drawing and takes the answers from the bridge, in the order asked
    w = MainWindow(worker=True)
    qtbot.addWidget(w)
    try:
        w.record_path.setText(str(tmp_path / "s.h5"))
        w.record_box.setChecked(True)
        w.start()
        # nothing of the answer can have been handled yet: it comes through the bridge,
        # on this thread's event loop, which has not run since
        assert w.status.text() == "starting…" and w.acq.running
        assert w.rec_status.text() == "opening the recording…" and w.last_recording is None
        assert not w.act_start.isEnabled() and w.act_stop.isEnabled()
        qtbot.waitUntil(lambda: w.rec_status.text().startswith("● recording"), timeout=15000)
        assert w.last_recording == str(tmp_path / "s.h5") == w.acq.recording
        qtbot.waitUntil(lambda: w.dashboard.samples > 0, timeout=20000)
        assert w.status.text().startswith("acquiring") and w.worker_fault is None
        w.stop()
        assert not w.acq.running and w.acq.recording is None
        # a path that cannot be recorded to: said in the status bar and the events, the
        # box unticked, the acquisition running on
        (tmp_path / "a-file").write_text("")
        w.record_path.setText(str(tmp_path / "a-file" / "s.h5"))
        w.record_box.setChecked(True)
        w.start()
        qtbot.waitUntil(lambda: not w.record_box.isChecked(), timeout=15000)
        assert w.rec_status.text().startswith("cannot record:")
        assert f"{tmp_path / 'a-file'} is a file, not a folder" in w.rec_status.text()
        assert "cannot record:" in w.events.toPlainText()
        qtbot.waitUntil(lambda: w.status.text().startswith("acquiring"), timeout=15000)
        assert w.acq.running and w.acq.recording is None
    finally:
        w.close()


def test_calls_not_waited_for_are_answered_in_order_or_failed_when_the_worker_dies(tmp_path):
    from app.worker import WorkerAcquisition, WorkerError
    acq = WorkerAcquisition(None).open()
    got = []
    (tmp_path / "a-file").write_text("")
    try:
        acq.start(done=lambda r, e: got.append(("start", r, e)))
        acq.call_async("stats", done=lambda r, e: got.append(("stats", r["running"], e)))
        acq.start_recording(str(tmp_path / "a-file" / "x.h5"),      # not a directory
                            done=lambda r, e: got.append(("record", r, type(e))))
        # a call waited for after them is answered after them
        assert acq._call("stats")["running"] is True
        assert got == [("start", None, None), ("stats", True, None), ("record", None, OSError)]
        assert acq.running and acq.recording is None
        # a call the worker never answers: done gets the fault when its process ends
        done = []
        acq.call_async("stop", done=lambda r, e: done.append(e))
        os.kill(acq.pid, signal.SIGKILL)
        end = time.time() + 10
        while time.time() < end and not done:
            time.sleep(0.05)
        assert len(done) == 1 and isinstance(done[0], WorkerError) and not acq.running
        # and the dead worker's shared memory (its camera rings) is removed all the same
        assert not _blocks_of(acq.pid)
        with pytest.raises(WorkerError):
            acq.call_async("stats")
    finally:
        acq.close()


def test_a_start_whose_worker_cannot_be_started_is_said_in_the_window(qtbot, monkeypatch):
    w = MainWindow(worker=True)
    qtbot.addWidget(w)
    try:
        os.kill(w.acq.pid, signal.SIGKILL)
        qtbot.waitUntil(lambda: w.worker_fault is not None, timeout=10000)
        _no_worker_spawns(monkeypatch)
        w.start()                                  # raises nothing: the window says it
        assert w.status.text().startswith("cannot start:") and "processes" in w.status.text()
        assert w.act_start.isEnabled() and not w.act_stop.isEnabled()
        assert "cannot start:" in w.events.toPlainText() and not w.acq.running
    finally:
        w.close()
