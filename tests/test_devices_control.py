"""Operator control of single devices (issue 14, "devices out of control"): disconnect /
connect / restart one device while the others keep acquiring, the link state the
operator sees, and a simulated device process that is killed and started again on the
same endpoints.  Real transports: the board twins on loopback sockets, the tilt twin on
a pseudo-terminal, the sim server as a separate process."""

from __future__ import annotations

import os
import signal
import time

import pytest
from helpers import wait_for

from devices.engine import Engine
from devices.linecam_board import LineBoard
from devices.rigconfig import DEFAULT_RIG, Rig, load_rig
from devices.scene import SimpleScene
from devices.sim_board import FakeLineBoard


def _boards(n=3):
    epoch = time.time()
    scene = SimpleScene(t0=epoch)
    twins = [FakeLineBoard(i, ("1L", "1R", "2L")[i], scene, epoch=epoch).start()
             for i in range(n)]
    devs = [LineBoard(t.camera, url=t.url, camera_id=t.camera_id) for t in twins]
    return twins, devs


def test_disconnect_one_board_the_others_keep_acquiring_then_connect_and_restart():
    twins, devs = _boards()
    eng = Engine(devs, sync=[d.name for d in devs], retry_min_s=0.05, retry_max_s=0.2)
    seen = {d.name: 0 for d in devs}
    sets = []

    def count(fs):
        seen[fs[0].device] += len(fs)

    eng.subscribe(count)
    eng.subscribe(lambda ss: sets.extend((time.time(), s.complete, set(s.frames)) for s in ss),
                  "aligned")
    try:
        eng.start()
        wait_for(lambda: all(v > 200 for v in seen.values()))
        assert {eng.link(n) for n in seen} == {"connected"}
        eng.control("1R", "disconnect")
        wait_for(lambda: eng.link("1R") == "disconnected" and not twins[1].connected())
        t_off = time.time()
        n1 = dict(seen)
        time.sleep(0.6)
        # the other boards kept delivering, 1R did not
        assert seen["1L"] - n1["1L"] > 500 and seen["2L"] - n1["2L"] > 500
        assert seen["1R"] - n1["1R"] < 50
        # sets without the disconnected board are emitted at once, not after the window
        late = [s for s in sets if s[0] > t_off + 0.1]
        assert late and all(s[2] == {"1L", "2L"} and not s[1] for s in late)
        st = eng.stats()
        assert st["1R"]["link"] == "disconnected" and st["1R"]["enabled"] is False
        assert "last_error" not in st["1R"]           # on purpose: not a fault

        eng.control("1R", "connect")
        wait_for(lambda: eng.link("1R") == "connected")
        n2 = seen["1R"]
        wait_for(lambda: seen["1R"] > n2 + 200)
        # a disconnection on purpose is not a loss: the counter sequence starts afresh
        assert eng.stats()["1R"].get("missing", 0) == 0

        conns = twins[0].stats["connections"]
        eng.control("1L", "restart")
        wait_for(lambda: twins[0].stats["connections"] == conns + 1
                 and eng.link("1L") == "connected")
        n3 = seen["1L"]
        wait_for(lambda: seen["1L"] > n3 + 200)
        st = eng.stats()
        assert st["1L"]["operator_restart"] == 1 and st["1L"].get("missing", 0) == 0
        with pytest.raises(ValueError, match="one of connect, disconnect, restart"):
            eng.control("1L", "reboot")
        with pytest.raises(ValueError, match="no device 'XX'"):
            eng.control("XX", "restart")
    finally:
        eng.stop()
        for t in twins:
            t.stop()
    assert eng.stats()["engine"]["threads_not_stopped"] == 0


def test_a_lost_board_is_reconnecting_with_its_reason_and_restart_skips_the_back_off():
    twins, devs = _boards(1)
    eng = Engine(devs, retry_min_s=1.5, retry_max_s=3.0)
    try:
        eng.start()
        wait_for(lambda: eng.link("1L") == "connected")
        twins[0].inject("disconnect", 0.3)      # the port is gone for 0.3 s
        wait_for(lambda: eng.link("1L") == "reconnecting", timeout=5)
        assert "connection lost" in eng.stats()["1L"]["last_error"]
        time.sleep(0.5)                        # the port is back; the engine waits 1.5 s
        t0 = time.monotonic()
        eng.control("1L", "restart")
        wait_for(lambda: eng.link("1L") == "connected", timeout=5)
        assert time.monotonic() - t0 < 1.0
        assert "last_error" not in eng.stats()["1L"]
    finally:
        eng.stop()
        twins[0].stop()


def test_killed_sim_server_is_named_and_started_again_on_the_same_endpoints():
    cfg = load_rig(DEFAULT_RIG)
    rig = Rig(cfg).start()
    try:
        assert not rig.in_process and rig._server is not None
        urls = {d.name: d.params["url"] for d in rig.devices if "url" in d.params}
        tilt_url = urls["tilt"]
        assert os.path.islink(tilt_url)       # a stable name, as /dev/serial/by-id
        eng = rig.engine(retry_min_s=0.05, retry_max_s=0.3)
        eng.start()
        try:
            wait_for(lambda: all(eng.link(n) == "connected" for n in urls), timeout=30)
            assert rig.twin_faults() == {}
            pid = rig._server.proc.pid
            os.kill(pid, signal.SIGKILL)
            wait_for(lambda: all(eng.link(n) == "reconnecting" for n in urls), timeout=15)
            faults = rig.twin_faults()
            assert set(faults) == set(urls)
            assert faults["1L"] == f"simulator process (pid {pid}) killed by signal 9"
            assert rig.restart_twins() == ["1L", "1R", "2L", "2R", "tilt"]
            assert rig._server.proc.pid != pid and rig.twin_faults() == {}
            # the same endpoints: the drivers reconnect by themselves
            assert {d.name: d.params["url"] for d in rig.devices if "url" in d.params} == urls
            wait_for(lambda: all(eng.link(n) == "connected" for n in urls), timeout=30)
            st = eng.stats()
            assert all(st[n]["reconnects"] >= 1 for n in urls)
        finally:
            eng.stop()
    finally:
        rig.stop()
    assert not os.path.exists(os.path.dirname(tilt_url))
