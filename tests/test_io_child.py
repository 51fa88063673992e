"""core.io.child: a child on a socket pair (the worker's and the recorder's start), /proc."""

from __future__ import annotations

import os
import sys

import pytest

from core.io.child import ROOT, cpu_seconds, proc_stat, spawn_with_socket

CHILD = r"""
import os, sys, time
from multiprocessing.connection import Connection
c = Connection(int(sys.argv[1]))
c.send({"pythonpath": os.environ["PYTHONPATH"], "extra": os.environ.get("POSEMETER_X"),
        "stdin": sys.stdin.read()})
if c.recv() == "burn":
    t = time.process_time()
    while time.process_time() - t < 0.3:
        pass
    # the priority is set by the parent once the child runs: asked after a round trip
    c.send(("burnt", os.getpriority(os.PRIO_PROCESS, 0)))
    c.recv()
"""


def _spawn(nice=0):
    return spawn_with_socket(lambda fd: ([sys.executable, "-c", CHILD, str(fd)],
                                         {"POSEMETER_X": "yes"}), nice)


def test_the_child_talks_on_its_end_with_the_project_first_on_its_path():
    popen, conn = _spawn(nice=3)
    try:
        hello = conn.recv()
        assert hello["pythonpath"].split(os.pathsep)[0] == ROOT
        assert os.path.isdir(os.path.join(ROOT, "core", "io"))
        assert hello["extra"] == "yes" and hello["stdin"] == ""          # /dev/null
        conn.send("burn")
        assert conn.recv() == ("burnt", min(19, os.getpriority(os.PRIO_PROCESS, 0) + 3))
        st = proc_stat(str(popen.pid))
        assert st is not None and st[0] in "RSD"
        assert 0.25 < cpu_seconds(str(popen.pid)) < 30
        conn.send("bye")
        assert popen.wait(10) == 0
    finally:
        popen.kill()
        conn.close()
    assert proc_stat(str(popen.pid)) is None and cpu_seconds(str(popen.pid)) == 0.0


def test_a_child_that_dies_ends_the_parents_receive():
    popen, conn = _spawn()
    try:
        conn.recv()
        popen.kill()
        popen.wait(10)
        with pytest.raises(EOFError):        # the child's end was closed in the parent
            conn.recv()
    finally:
        conn.close()


def test_a_child_that_cannot_start_leaves_no_socket_open():
    before = len(os.listdir("/proc/self/fd"))
    with pytest.raises(FileNotFoundError):
        spawn_with_socket(lambda fd: (["/nonexistent/python", str(fd)], {}))
    assert len(os.listdir("/proc/self/fd")) == before
