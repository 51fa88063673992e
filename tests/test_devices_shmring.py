"""Shared-memory image rings do not outlive their process in /dev/shm: names carry the
owner's pid, and a killed owner's blocks are removed by whoever learns of its death
(``unlink_owned_by``) or by the next sweep (``unlink_orphans``); a live owner's stay.

The blocks are made by a child that is then SIGKILLed together with its multiprocessing
resource tracker (which would otherwise unlink a lone dead process's blocks), as a process
group is; they are named for a *stand-in owner* process the test controls, so that other
processes on the machine sweeping orphans cannot take them before the test looks."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

from devices.shmring import PREFIX, ShmRing, block_name, owner_of, unlink_orphans, unlink_owned_by

ROOT = Path(__file__).resolve().parent.parent

CHILD = """
import os, signal, sys
from multiprocessing import resource_tracker
from devices.shmring import ShmRing, block_name
owner = int(sys.argv[1])
rings = [ShmRing(3, (16, 8), name=block_name(owner)),
         ShmRing(2, (4, 4), 'uint16', name=block_name(owner))]
rings[0].slot(0)[:] = 7
rings[0].commit(0)
print(' '.join(r.name for r in rings), flush=True)
sys.stdin.readline()
os.kill(resource_tracker._resource_tracker._pid, signal.SIGKILL)
os.kill(os.getpid(), signal.SIGKILL)
"""


def _exists(n: str) -> bool:
    return os.path.exists(f"/dev/shm/{n.lstrip('/')}")


def _left_behind(owner: int) -> list[str]:
    p = subprocess.Popen([sys.executable, "-c", CHILD, str(owner)], stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True, cwd=ROOT,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    names = p.stdout.readline().split()
    p.stdin.write("\n")
    p.stdin.flush()
    assert p.wait(10) == -signal.SIGKILL
    assert all(_exists(n) for n in names)                # nobody removed them
    return names


def _stand_in():
    return subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])


def test_names_carry_the_owner_pid():
    r = ShmRing(2, (4, 4))
    try:
        assert r.name.startswith(f"{PREFIX}{os.getpid()}_") and owner_of(r.name) == os.getpid()
        assert owner_of(block_name(1234)) == 1234 and owner_of("psm_abc") is None
        assert block_name() != block_name()
    finally:
        r.close()
    assert not _exists(r.name)


def test_a_dead_owners_blocks_are_removed_by_who_saw_it_die():
    owner = _stand_in()
    try:
        names = _left_behind(owner.pid)
        # another process can still read what the dead one wrote
        r = ShmRing.attach(names[0], 3, (16, 8))
        assert r.valid(0) and np.all(r.images[0] == 7)
        assert owner.pid not in [owner_of(n) for n in unlink_orphans()]   # owner "alive"
        assert all(_exists(n) for n in names)
        assert sorted(unlink_owned_by(owner.pid)) == sorted(names)
        assert not any(_exists(n) for n in names) and unlink_owned_by(owner.pid) == []
    finally:
        owner.kill()
        owner.wait()


def test_orphans_swept_and_live_owners_blocks_kept():
    mine = ShmRing(2, (4, 4))
    owner = _stand_in()
    try:
        names = _left_behind(owner.pid)
        owner.kill()
        owner.wait()
        swept = unlink_orphans()
        assert mine.name.lstrip("/") not in swept and _exists(mine.name)
        # swept here (or, on a shared machine, by another process's sweep just before)
        assert not any(_exists(n) for n in names)
    finally:
        owner.kill()
        mine.close()
