"""Crash safety (kill -9 while recording) and damaged files (clear errors, never tracebacks)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from core.cli.main import main
from core.io.errors import InputError
from core.session import SessionRecorder, read_session, record_session

ROOT = Path(__file__).resolve().parent.parent

# A recording process at a soak-like rate: 2048-px uint16 lines and per-sample peaks,
# flushed by the recorder's timer every 50 ms; it reports the rows it knows are on disk.
CHILD = textwrap.dedent("""
    import sys, time
    import numpy as np
    from core.session import SessionRecorder
    rec = SessionRecorder(sys.argv[1], "toy", flush_interval=0.05, units={"line": "DN"},
                          max_pending_bytes=int(sys.argv[2]))
    px = np.arange(2048)
    total, seen, prev_total = 0, 0, 0
    while True:
        k = 100
        i = np.arange(total, total + k)
        rec.append("streams", "board", {"t": i * 5e-4, "frame": i.astype(np.uint64),
                   "line": ((i[:, None] + px) % 4096).astype(np.uint16)})
        rec.append("results", "peaks", {"t": i * 5e-4, "u": i * 0.25})
        if rec.flush_count != seen:
            # a flush happened after the previous check: all rows appended before it are on disk
            seen = rec.flush_count
            print(seen, prev_total, flush=True)
        prev_total = total + k
        total += k
        time.sleep(0.002)
""")


@pytest.mark.parametrize("max_pending", [64 << 20, 1 << 20])   # 1 MiB: writes between flushes
def test_kill_9_while_recording_leaves_a_readable_session(tmp_path, max_pending):
    path = tmp_path / "live.h5"
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path), str(max_pending)],
                            cwd=ROOT, stdout=subprocess.PIPE, text=True)
    on_disk_at_least = 0
    try:
        deadline = time.monotonic() + 30
        for line in proc.stdout:
            flushes, rows = map(int, line.split())
            on_disk_at_least = rows
            if flushes >= 4 or time.monotonic() > deadline:
                break
        time.sleep(np.random.default_rng().uniform(0, 0.05))   # anywhere in a flush interval
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    assert on_disk_at_least > 0
    s = read_session(path)
    assert not s.complete and s.status == "interrupted"
    board = s.streams["board"]
    n = len(board["t"])
    # lost: at most the rows since the last flush plus less than one whole raw-line chunk
    with h5py.File(path, "r") as f:
        chunk = f["entry/streams/board/line"].chunks[0]
    assert chunk == 256 and n >= on_disk_at_least - (chunk - 1) and n % chunk == 0
    i = np.arange(n)
    assert np.array_equal(board["frame"], i)             # no gap, no garbage
    assert np.array_equal(board["t"], i * 5e-4)
    assert np.array_equal(board["line"], ((i[:, None] + np.arange(2048)) % 4096).astype(np.uint16))
    assert np.array_equal(s.results["peaks"]["u"], np.arange(len(s.results["peaks"]["u"])) * 0.25)
    # and report works on it, warning that it is incomplete
    r = subprocess.run([sys.executable, "-m", "core.cli.main", "report", str(path)], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "INTERRUPTED" in r.stdout and "incomplete" in r.stderr


def test_timer_flushes_without_being_asked(tmp_path):
    path = tmp_path / "t.h5"
    rec = SessionRecorder(path, "toy", flush_interval=0.02)
    rec.append("results", "g", {"t": np.arange(10.0), "X": np.arange(10.0)})
    deadline = time.monotonic() + 5
    while rec.flush_count == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert rec.flush_count > 0
    # another process sees the rows while the recording goes on (without file locking)
    code = ("import h5py,sys; f=h5py.File(sys.argv[1],'r',locking=False); "
            "print(f['entry/results/g/X'].shape[0])")
    r = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True)
    assert r.stdout.strip() == "10", r.stderr
    # a normal reader is told that a recording holds the file
    r = subprocess.run([sys.executable, "-m", "core.cli.main", "report", str(path)], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 2 and "open for writing" in r.stderr, r.stderr
    rec.close()
    assert read_session(path).n_samples == {"results/g": 10}


def test_context_manager_marks_failure(tmp_path):
    path = tmp_path / "f.h5"
    with pytest.raises(RuntimeError):
        with SessionRecorder(path, "toy", flush_interval=None) as rec:
            rec.append("results", "g", {"t": np.arange(3.0)})
            raise RuntimeError("camera unplugged")
    s = read_session(path)
    assert s.status == "failed" and "camera unplugged" in s.message


# --------------------------------------------------------------------------- damaged files
@pytest.fixture
def good(tmp_path):
    p = tmp_path / "good.h5"
    rng = np.random.default_rng(0)
    record_session(p, "toy", streams={"s": {"t": np.arange(4000) * 1e-3,
                                            "line": rng.integers(0, 4096, (4000, 256),
                                                                 dtype=np.uint16)}},
                   results={"g": {"t": np.arange(20000) * 1e-3, "X": rng.normal(size=20000)}},
                   units={"line": "DN"})
    return p


def _one_error_line(path, capsys, *extra):
    rc = main(["report", str(path), *extra])
    err = capsys.readouterr().err
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("posemeter: error: "), err
    assert "Traceback" not in err
    return lines[0]


def test_truncated_file_is_bad_input(good, tmp_path, capsys):
    data = good.read_bytes()
    for frac in (0.5, 0.95):
        p = tmp_path / f"trunc{frac}.h5"
        p.write_bytes(data[: int(len(data) * frac)])
        line = _one_error_line(p, capsys)
        assert str(p) in line and ("truncated" in line or "corrupt" in line)


def test_corrupted_chunk_is_caught_by_checksum(good, tmp_path, capsys):
    with h5py.File(good, "r") as f:
        info = f["entry/streams/s/line"].id.get_chunk_info(1)
    data = bytearray(good.read_bytes())
    for k in range(info.byte_offset + 10, info.byte_offset + 30):
        data[k] ^= 0xFF
    p = tmp_path / "flipped.h5"
    p.write_bytes(bytes(data))
    line = _one_error_line(p, capsys)
    assert "corrupt" in line
    with pytest.raises(InputError):
        read_session(p, streams=False)   # verification reads every chunk even when not loading


def test_not_a_session(tmp_path, capsys):
    cases = {"text.h5": b"hello, this is not HDF5\n", "empty.h5": b""}
    for name, content in cases.items():
        (tmp_path / name).write_bytes(content)
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["signals"] = np.zeros((3, 4))
    assert "not an HDF5" in _one_error_line(tmp_path / "text.h5", capsys)
    assert "empty" in _one_error_line(tmp_path / "empty.h5", capsys)
    assert "not a posemeter session" in _one_error_line(tmp_path / "other.h5", capsys)
    assert "not found" in _one_error_line(tmp_path / "missing.h5", capsys)
    assert "directory" in _one_error_line(tmp_path, capsys)


def test_newer_major_version_is_refused(good, tmp_path, capsys):
    p = tmp_path / "v2.h5"
    p.write_bytes(good.read_bytes())
    with h5py.File(p, "r+") as f:
        del f["entry/format_version"]
        f["entry/format_version"] = "2.0"
    assert "format 2.0" in _one_error_line(p, capsys)


def test_damaged_file_leaves_no_report(good, tmp_path, capsys):
    p = tmp_path / "t.h5"
    p.write_bytes(good.read_bytes()[:4000])
    out = tmp_path / "r.html"
    _one_error_line(p, capsys, "-o", str(out))
    assert not out.exists()
    assert sorted(x.name for x in tmp_path.iterdir()) == ["good.h5", "t.h5"]


def test_unequal_lengths_in_a_complete_session_are_corrupt(good, tmp_path):
    p = tmp_path / "u.h5"
    p.write_bytes(good.read_bytes())
    with h5py.File(p, "r+") as f:
        f["entry/results/g/X"].resize((10,))
    with pytest.raises(InputError, match="differ in length"):
        read_session(p)
    os.unlink(p)
