"""Devices under the operator's control (issue 14 item 4), asserted on what the window
shows: a killed simulator process is a fault in the panels, in red in the status bar
with what to do, and an ALARM in Events; Restart on a panel and Stop/Start recover it
without restarting the application; one device disconnected while the others keep
acquiring; a parameter reaches the twin (its signal changes) and a bad value is
refused with the driver's reason.  The default rig in the worker process, its twins in
the sim server process (loopback sockets, a pseudo-terminal)."""

from __future__ import annotations

import os
import re
import signal

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from app.devicecontrol import FaultMonitor, fault_message  # noqa: E402
from app.main import MainWindow  # noqa: E402

BOARDS = ("1L", "1R", "2L", "2R")
SERVED = BOARDS + ("tilt",)
WAIT = 30000


def _window(qtbot):
    w = MainWindow(worker=True)
    qtbot.addWidget(w)
    w.resize(1024, 640)
    w.show()
    return w


def _shown(w, name):
    return w.panels[name].state_label.text()


def _delivered(w, name):
    return int(w.acq.stats().get(name, {}).get("delivered", 0))


def _all_connected(w, names=None):
    return all(_shown(w, n) == "connected" for n in (names or w.panels))


def test_killed_simulator_is_a_fault_then_restart_and_stop_start_recover_it(qtbot):
    w = _window(qtbot)
    try:
        w.start()
        qtbot.waitUntil(lambda: _all_connected(w), timeout=WAIT)
        qtbot.waitUntil(lambda: w.status.text().startswith("acquiring"), timeout=5000)

        # ---- the simulator process dies (kill -9)
        pid = w.acq.twin_pids[0]
        os.kill(pid, signal.SIGKILL)
        qtbot.waitUntil(lambda: all(_shown(w, n) == "reconnecting" for n in SERVED),
                        timeout=WAIT)
        qtbot.waitUntil(lambda: w.status.text().startswith("FAULT"), timeout=5000)
        st = w.status.text()
        assert f"simulator process (pid {pid}) killed by signal 9" in st
        assert "1L, 1R, 2L, 2R, tilt gone" in st and "Restart" in st
        assert "acquiring" not in st and "frames delivered" in st and "#c62828" in w.status.styleSheet()
        assert "#c62828" in w.panels["1L"].state_label.styleSheet(), (
            w.acq.stats().get("1L"), w.events.toPlainText()[-3000:])
        assert _shown(w, "area") == "connected"         # the camera lives in the worker
        ev = w.events.toPlainText()
        assert re.search(r"1L\s+ALARM\s+Line board 1L: simulator process", ev)
        assert re.search(r"tilt\s+ALARM\s+Tilt sensor tilt: simulator process", ev)

        # ---- Restart on one panel starts the simulator again; every device comes back
        w.tabs.setCurrentWidget(w.device_tabs)
        w.device_tabs.setCurrentWidget(w.panels["2L"])
        qtbot.mouseClick(w.controls["2L"].restart_button, qtbot_button())
        qtbot.waitUntil(lambda: _all_connected(w), timeout=WAIT)
        qtbot.waitUntil(lambda: w.status.text().startswith("acquiring"), timeout=5000)
        assert w.status.styleSheet() == ""
        assert "simulator started again for 1L, 1R, 2L, 2R, tilt" in \
            w.controls["2L"].result.text()
        n = _delivered(w, "1L")
        qtbot.waitUntil(lambda: _delivered(w, "1L") > n + 2000, timeout=WAIT)
        ev = w.events.toPlainText()
        assert "Line board 1L: recovered (connected)" in ev
        assert "simulated device process started again" in ev
        assert w.acq.twin_pids[0] != pid

        # ---- killed again: Stop, then Start recovers it too
        pid2 = w.acq.twin_pids[0]
        os.kill(pid2, signal.SIGKILL)
        qtbot.waitUntil(lambda: w.status.text().startswith("FAULT"), timeout=WAIT)
        w.stop()
        # after Stop: no latency counting up, the range marked as the last one, the
        # fault still named (the simulator is still gone)
        qtbot.wait(1500)
        assert w.dashboard.lag_label.text() == "latency — (stopped)"
        assert w.dashboard.range_label.text() in ("range: —",) or \
            w.dashboard.range_label.text().endswith("(stopped)")
        assert f"pid {pid2}" in w.status.text()
        w.start()
        qtbot.waitUntil(lambda: _all_connected(w), timeout=WAIT)
        qtbot.waitUntil(lambda: w.status.text().startswith("acquiring"), timeout=WAIT)
        n = _delivered(w, "2R")
        qtbot.waitUntil(lambda: _delivered(w, "2R") > n + 2000, timeout=WAIT)
        assert w.acq.twin_pids[0] not in (pid, pid2)
    finally:
        w.close()


def qtbot_button():
    from PySide6.QtCore import Qt
    return Qt.LeftButton


def test_one_device_disconnected_while_the_others_keep_acquiring(qtbot):
    w = _window(qtbot)
    try:
        w.start()
        qtbot.waitUntil(lambda: _all_connected(w), timeout=WAIT)
        c = w.controls["2R"]
        assert not c.connect_button.isEnabled() and c.disconnect_button.isEnabled()
        qtbot.mouseClick(c.disconnect_button, qtbot_button())
        qtbot.waitUntil(lambda: _shown(w, "2R") == "disconnected", timeout=WAIT)
        qtbot.waitUntil(lambda: c.connect_button.isEnabled(), timeout=5000)
        assert "#777777" in w.panels["2R"].state_label.styleSheet()     # grey, not red
        qtbot.wait(1200)
        n = {b: _delivered(w, b) for b in BOARDS + ("tilt", "area")}
        qtbot.wait(2000)
        m = {b: _delivered(w, b) for b in n}
        assert m["2R"] == n["2R"]                       # nothing from the closed board
        for b in ("1L", "1R", "2L"):                    # the others at their rate
            assert m[b] - n[b] > 1000, (b, n, m)
        assert m["tilt"] > n["tilt"] and m["area"] > n["area"]
        assert not w.status.text().startswith("FAULT")  # on purpose: not a fault
        assert w.status.text().startswith("acquiring")
        assert "2R     info     disconnected by the operator" in w.events.toPlainText()
        # it stays disconnected across Stop/Start
        w.stop()
        w.start()
        qtbot.waitUntil(lambda: _all_connected(w, ("1L", "1R", "2L", "tilt")), timeout=WAIT)
        qtbot.wait(1000)
        assert _shown(w, "2R") == "disconnected" and _delivered(w, "2R") == 0
        qtbot.mouseClick(c.connect_button, qtbot_button())
        qtbot.waitUntil(lambda: _shown(w, "2R") == "connected", timeout=WAIT)
        qtbot.waitUntil(lambda: _delivered(w, "2R") > 1000, timeout=WAIT)
        assert w.acq.stats()["2R"].get("missing", 0) == 0   # not a loss either
    finally:
        w.close()


def _amplitudes(w, qtbot, name, n=12):
    """Peak amplitudes (DN) the line panel shows, from ``n`` different frames."""
    p = w.panels[name]
    seen = {}
    while len(seen) < n:
        qtbot.waitUntil(lambda: p.frame is not None and p.frame.counter not in seen
                        and "amplitude" in p.info.text(), timeout=WAIT)
        qtbot.wait(40)
        m = re.search(r"frame (\d+).*amplitude\s+([\d.]+) DN", p.info.text())
        if m:
            seen[int(m.group(1))] = float(m.group(2))
    return np.array(list(seen.values()))


def test_a_parameter_reaches_the_twin_and_a_bad_value_is_refused(qtbot):
    w = _window(qtbot)
    try:
        w.start()
        w.tabs.setCurrentWidget(w.device_tabs)
        w.device_tabs.setCurrentWidget(w.panels["1L"])
        w.panels["1L"].side.setCurrentWidget(w.controls["1L"])
        qtbot.waitUntil(lambda: _shown(w, "1L") == "connected", timeout=WAIT)
        c = w.controls["1L"]
        p, ed = c.editors["exposure_us"]
        assert p.unit == "us" and ed.text() == "100"
        # the values the device has in the worker, not the driver's defaults: the rig
        # runs a simulated board on the host's clock
        assert c.editors["clock_sync"][1].isChecked() is False
        # the target comes closer (the LEDs brighten as 1/Z²): every comparison is
        # between measurements taken one after the other
        before = _amplitudes(w, qtbot, "1L", 8)
        ed.setText("50")
        qtbot.mouseClick(c.apply_button, qtbot_button())
        assert c.result.text() == "applied: exposure_us = 50 us"
        assert w.acq.devices["1L"].params["exposure_us"] == 50
        qtbot.wait(300)                      # frames exposed before the change drain out
        half = _amplitudes(w, qtbot, "1L", 8)

        # out of range: refused with the driver's reason, nothing changes on the board
        ed.setText("0")
        qtbot.mouseClick(c.apply_button, qtbot_button())
        assert c.result.text() == ("refused: 1L.exposure_us = 0 us is out of range; "
                                   "allowed 1 to 100000 us")
        assert "#c62828" in c.result.styleSheet()
        assert ed.text() == "50" and w.acq.devices["1L"].params["exposure_us"] == 50
        ed.setText("lots")
        qtbot.mouseClick(c.apply_button, qtbot_button())
        assert c.result.text().startswith("refused: 1L.exposure_us: 'lots' is not a number")
        still = _amplitudes(w, qtbot, "1L", 8)
        ed.setText("100")
        qtbot.mouseClick(c.apply_button, qtbot_button())
        assert c.result.text() == "applied: exposure_us = 100 us"
        qtbot.wait(300)
        full = _amplitudes(w, qtbot, "1L", 8)
        # the twin's signal halved at 50 us and stayed so after the refused values
        ratio = np.median(half) / (0.5 * (np.median(before) + np.median(full)))
        assert 0.4 < ratio < 0.6, (before, half, full)
        assert 0.4 < np.median(still) / np.median(full) < 0.6, (still, full)
        mode = c.editors["mode"][1]
        assert [mode.itemText(i) for i in range(mode.count())] == ["raw", "peaks"]
    finally:
        w.close()


# ---------------------------------------------------------------- no Qt, no worker
def test_fault_messages_say_what_to_do_and_alarm_once():
    c = {"link": "reconnecting", "enabled": True, "port": "/dev/pts/5",
         "last_error": "cannot connect: [Errno 2] could not open port /dev/pts/5: [Errno 2] "
                       "No such file or directory: '/dev/pts/5'"}
    assert fault_message("linecam", "2L", c, True) == (
        "Line board 2L: port /dev/pts/5 gone (no such file or directory) — check the "
        "board's cable and power, then Restart")
    assert fault_message("linecam", "2L", {**c, "enabled": False}, True) is None
    assert fault_message("tilt", "tilt", {"link": "faulted"}, True).startswith(
        "Tilt sensor tilt: connected but sends nothing")
    assert fault_message("linecam", "2L", c, False) is None      # stopped: no link fault
    fm = FaultMonitor({"1L": "linecam", "tilt": "tilt", "area": "areacam"})
    ok = {"link": "connected", "enabled": True}
    assert fm.update({"1L": ok, "tilt": ok, "area": ok}, True) == []
    assert fm.status_text() is None
    lines = fm.update({"1L": c, "tilt": ok, "area": ok}, True)
    assert [(d, k) for d, k, _ in lines] == [("1L", "ALARM")]
    assert fm.status_text().startswith("FAULT — Line board 1L: port /dev/pts/5 gone")
    assert fm.update({"1L": {**c, "last_error": "connection lost: x"}, "tilt": ok,
                      "area": ok}, True) == []               # still the same fault
    lines = fm.update({"1L": ok, "tilt": ok, "area": ok}, True)
    assert lines == [("1L", "info", "Line board 1L: recovered (connected)")]
    dead = {**c, "twin_fault": "simulator process (pid 7) killed by signal 9"}
    fm.update({"1L": dead, "tilt": dead, "area": ok}, True)
    assert fm.status_text() == (
        "FAULT — simulator process (pid 7) killed by signal 9: 1L, tilt gone — press "
        "Restart on a device panel (starts the simulator again), or Stop then Start")
