"""The recorder in a child process: the same file as in-process, errors where they belong,
and a complete file when the acquiring process dies."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import h5py
import numpy as np
import pytest

from core.session import SessionRecorder, read_session
from core.session.recorder_process import ORPHAN_NOTE, RecorderProcess


def _feed(rec, rng):
    rec.add_calibration("toy", {"scale": 2.0})
    for k in range(20):
        t = np.arange(k * 50, (k + 1) * 50) * 1e-3
        rec.append("streams", "line_a", {"t": t, "frame": np.arange(k * 50, (k + 1) * 50),
                                         "signal": rng.integers(100, 400, (50, 2048))
                                         .astype(np.uint16)}, units={"signal": "DN"})
        rec.append("results", "pose", {"t": t, "X": rng.normal(size=50)})


def test_same_file_as_the_recorder_in_process(tmp_path):
    a, b = tmp_path / "in.h5", tmp_path / "child.h5"
    with SessionRecorder(a, "toy", config={"k": 1}, session_uuid="u1") as rec:
        _feed(rec, np.random.default_rng(0))
    rec = RecorderProcess(b, "toy", config={"k": 1}, session_uuid="u1")
    assert rec.uuid == "u1" and os.path.exists(b)      # the file exists on return
    _feed(rec, np.random.default_rng(0))
    rec.flush()
    assert rec.n_samples()["results/pose"] == 1000
    rec.close("success")
    rec.close("success")                                 # a second close does nothing
    sa, sb = read_session(a), read_session(b)
    assert sb.complete and sb.status == "success" and sb.n_samples == sa.n_samples
    for g in ("line_a",):
        for n, v in sa.streams[g].items():
            np.testing.assert_array_equal(sb.streams[g][n], v)
    np.testing.assert_array_equal(sb.results["pose"]["X"], sa.results["pose"]["X"])
    assert sb.calibrations["toy"] == {"scale": 2.0}


def test_errors_are_raised_in_the_caller(tmp_path):
    p = tmp_path / "s.h5"
    p.write_bytes(b"")
    with pytest.raises(FileExistsError):
        RecorderProcess(p, "toy")
    with pytest.raises(TypeError, match="JSON"):
        RecorderProcess(tmp_path / "j.h5", "toy", config={"x": {1, 2}})
    assert not (tmp_path / "j.h5").exists()
    with pytest.raises(TypeError, match="bogus"):
        RecorderProcess(tmp_path / "o.h5", "toy", bogus=1)
    rec = RecorderProcess(tmp_path / "ok.h5", "toy", flush_interval=None)
    rec.append("results", "pose", {"t": np.arange(3.0), "X": np.zeros(3)})
    with pytest.raises(ValueError, match="created with columns"):
        rec.append("results", "pose", {"t": np.arange(3.0)})
    with pytest.raises(ValueError, match="differ in length"):
        rec.append("results", "pose", {"t": np.arange(3.0), "X": np.zeros(2)})
    with pytest.raises(ValueError, match="section"):
        rec.append("nowhere", "pose", {"t": np.arange(3.0)})
    rec.close()
    s = read_session(tmp_path / "ok.h5")
    assert s.complete and s.n_samples == {"results/pose": 3}
    with pytest.raises(RuntimeError, match="closed"):
        rec.append("results", "pose", {"t": np.arange(3.0), "X": np.zeros(3)})


def test_a_killed_recorder_process_is_reported_and_the_file_stays_readable(tmp_path):
    p = tmp_path / "k.h5"
    rec = RecorderProcess(p, "toy", flush_interval=None)
    rec.append("results", "pose", {"t": np.arange(5.0), "X": np.zeros(5)})
    rec.flush()
    os.kill(rec.pid, signal.SIGKILL)
    with pytest.raises(RuntimeError, match="ended"):
        for _ in range(200):                      # the socket notices at the next call
            rec.append("results", "pose", {"t": np.arange(5.0), "X": np.zeros(5)})
            time.sleep(0.01)
    rec.close()                                   # nothing left to close: no error
    s = read_session(p)
    assert not s.complete and s.n_samples["results/pose"] == 5


def test_the_file_is_closed_when_the_acquiring_process_dies(tmp_path):
    p = tmp_path / "orphan.h5"
    code = textwrap.dedent(f"""
        import os, signal, sys, numpy as np
        from core.session.recorder_process import RecorderProcess
        rec = RecorderProcess({str(p)!r}, "toy", flush_interval=None)
        rec.append("streams", "line_a", {{"t": np.arange(300) * 1e-3,
                   "signal": np.ones((300, 2048), np.uint16)}}, units={{"signal": "DN"}})
        rec.append("results", "pose", {{"t": np.arange(7.0), "X": np.zeros(7)}})
        print(rec.pid, flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = {**os.environ, "PYTHONPATH": root}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, timeout=60)
    child = int(out.stdout.split()[0])
    for _ in range(300):                          # the child closes the file and ends
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        pytest.fail("the recorder's process outlived its parent by 15 s")
    s = read_session(p)
    assert s.complete and s.status == "failed"
    with h5py.File(p, "r") as f:
        assert f["entry/end/message"].asstr()[()] == ORPHAN_NOTE
    # every row it had received, the raw lines' partial chunk included
    assert s.n_samples == {"streams/line_a": 300, "results/pose": 7}


def test_a_spare_process_is_taken_and_the_next_one_started(tmp_path):
    import core.session.recorder_process as rp

    rp.prespawn()
    first = rp._spare.popen
    rec = RecorderProcess(tmp_path / "a.h5", "toy", spare=True)
    assert rec.pid == first.pid                          # the spare, not a new child
    # no next one while recording: its start-up would take the CPU from the live view
    assert rp._spare is None
    rec.append("results", "pose", {"t": np.arange(3.0), "X": np.zeros(3)})
    rec.close()
    nxt = rp._spare.popen
    assert nxt.pid != first.pid and nxt.poll() is None   # the next one waits already
    assert read_session(tmp_path / "a.h5").n_samples == {"results/pose": 3}
    rp.discard_spare()                                   # an unused spare ends cleanly
    assert nxt.wait(10) == 0 and rp._spare is None


def test_with_block_closes_with_the_status_of_how_it_ended(tmp_path):
    with RecorderProcess(tmp_path / "ok.h5", "toy") as rec:
        rec.append("results", "pose", {"t": np.arange(2.0), "X": np.zeros(2)})
    with pytest.raises(ZeroDivisionError):
        with RecorderProcess(tmp_path / "bad.h5", "toy") as rec:
            rec.append("results", "pose", {"t": np.arange(2.0), "X": np.zeros(2)})
            raise ZeroDivisionError("a failure inside the block")
    assert read_session(tmp_path / "ok.h5").status == "success"
    bad = read_session(tmp_path / "bad.h5")
    assert bad.status == "failed" and bad.n_samples == {"results/pose": 2}


def test_messages_carry_arrays_out_of_band_and_come_back_equal():
    """send_message / recv_message over a socket pair: every column comes back equal
    (dtype, shape, values), the contiguous arrays (strings too) travel as buffers of their
    own and the rest (a strided view, a scalar) inside the pickle."""
    import socket
    from multiprocessing.connection import Connection

    from core.session.recorder_process import recv_message, send_message

    a, b = socket.socketpair()
    ca, cb = Connection(a.detach()), Connection(b.detach())
    try:
        rng = np.random.default_rng(3)
        big = rng.integers(0, 4096, (300, 2048)).astype(np.uint16)
        msg = ("append", "streams", "line_1L", {"t": np.linspace(0, 1, 300), "line": big,
               "strided": big[::2, ::3], "name": np.array(["a", "bc"]), "one": np.float32(2.5)},
               {"t": "s"}, None, 4)
        sent = []
        orig = ca.send_bytes
        ca.send_bytes = lambda buf: (sent.append(len(memoryview(buf).cast("B"))), orig(buf))[1]
        t = threading.Thread(target=send_message, args=(ca, msg))
        t.start()                      # the socket's buffer is smaller than the message
        got = recv_message(cb)
        t.join()
        assert got[:3] == msg[:3] and got[4:] == msg[4:]
        for k, v in msg[3].items():
            assert got[3][k].dtype == np.asarray(v).dtype and np.array_equal(got[3][k], v)
        # the pickle (the strided view copied into it), then the contiguous arrays as
        # they are in memory
        assert sent[1:] == [300 * 8, big.nbytes, 2 * 2 * 4]
        assert big[::2, ::3].nbytes < sent[0] < big[::2, ::3].nbytes + 10_000
    finally:
        ca.close()
        cb.close()
