"""Shared-memory image rings do not outlive their process in /dev/shm: names carry the
owner's pid, and a killed owner's blocks are removed by whoever learns of its death
(``unlink_owned_by``) or by the next sweep (``unlink_orphans``); a live owner's stay."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from devices.shmring import PREFIX, ShmRing, block_name, owner_of, unlink_orphans, unlink_owned_by

ROOT = Path(__file__).resolve().parent.parent

# the owner and its multiprocessing resource tracker (which would otherwise unlink the
# blocks of a process that died alone) SIGKILLed together, as a process group is
CHILD = """
import os, signal, sys
from multiprocessing import resource_tracker
from devices.shmring import ShmRing
rings = [ShmRing(3, (16, 8)), ShmRing(2, (4, 4), 'uint16')]
rings[0].slot(0)[:] = 7
rings[0].commit(0)
print(' '.join(r.name for r in rings), flush=True)
sys.stdin.readline()
os.kill(resource_tracker._resource_tracker._pid, signal.SIGKILL)
os.kill(os.getpid(), signal.SIGKILL)
"""


def _killed_owner() -> tuple[int, list[str]]:
    p = subprocess.Popen([sys.executable, "-c", CHILD], stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True, cwd=ROOT,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    names = p.stdout.readline().split()
    assert all(os.path.exists(f"/dev/shm/{n}") for n in names)
    p.stdin.write("\n")
    p.stdin.flush()
    assert p.wait(10) == -signal.SIGKILL
    time.sleep(0.5)
    assert all(os.path.exists(f"/dev/shm/{n}") for n in names)     # left behind
    return p.pid, names


def test_names_carry_the_owner_pid():
    r = ShmRing(2, (4, 4))
    try:
        assert r.name.startswith(f"{PREFIX}{os.getpid()}_") and owner_of(r.name) == os.getpid()
        assert owner_of(block_name(1234)) == 1234 and owner_of("psm_abc") is None
        assert block_name() != block_name()
    finally:
        r.close()
    assert not os.path.exists(f"/dev/shm/{r.name}")


def test_a_killed_owners_blocks_are_removed_by_who_saw_it_die():
    pid, names = _killed_owner()
    # another process can still read what the dead one wrote
    r = ShmRing.attach(names[0], 3, (16, 8))
    assert r.valid(0) and np.all(r.images[0] == 7)
    assert sorted(unlink_owned_by(pid)) == sorted(names)
    assert not any(os.path.exists(f"/dev/shm/{n}") for n in names)
    assert unlink_owned_by(pid) == []


def test_orphans_swept_and_live_owners_blocks_kept():
    mine = ShmRing(2, (4, 4))
    try:
        pid, names = _killed_owner()
        swept = unlink_orphans()
        assert set(names) <= set(swept) and mine.name.lstrip("/") not in swept
        assert not any(os.path.exists(f"/dev/shm/{n}") for n in names)
        assert os.path.exists(f"/dev/shm/{mine.name.lstrip('/')}")
    finally:
        mine.close()
