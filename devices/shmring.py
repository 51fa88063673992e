"""A ring of image slots in shared memory: frames are moved without copies.

A camera (or its twin) writes frame ``k`` straight into slot ``k % slots`` of one
``multiprocessing.shared_memory`` block and hands out a numpy *view* of that slot
(the ``Frame.data``); nothing is copied between the camera, the engine, the
pipeline and the recorder (which copies only the images it keeps).  Like a V4L2
driver's mmap buffers, a slot is reused ``slots`` frames later: a consumer that is
later than that sees a newer image in the view, which :meth:`ShmRing.valid` tells
(the slot's header holds the counter of the frame in it).  Another process can
attach by ``name`` (:meth:`ShmRing.attach`) and read the same pixels.

Names carry the creating process's id (``posemeter_<pid>_<random>``): a process killed
before it could unlink its blocks leaves them in ``/dev/shm`` when its ``multiprocessing``
resource tracker (which unlinks a dead process's blocks) died with it — a SIGKILLed
process group, an OOM kill of both, a tracker already gone — or before the tracker's
clean-up has run; then
whoever learns of its death removes them (:func:`unlink_owned_by`, the GUI when its worker
died), or anyone later (:func:`unlink_orphans`: blocks whose owner is no longer running,
swept when a worker starts).
"""

from __future__ import annotations

import mmap
import os
import secrets
from multiprocessing import shared_memory

import numpy as np

PREFIX = "posemeter_"
SHM_DIR = "/dev/shm"


def block_name(pid: int | None = None) -> str:
    """A new block name owned by process ``pid`` (default: this one)."""
    return f"{PREFIX}{os.getpid() if pid is None else int(pid)}_{secrets.token_hex(6)}"


def owner_of(name: str) -> int | None:
    """The process id in a block name made by :func:`block_name` (None for other names)."""
    name = name.lstrip("/")
    if not name.startswith(PREFIX):
        return None
    pid = name[len(PREFIX):].split("_", 1)[0]
    return int(pid) if pid.isdigit() else None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:                   # another user's process: running
        return True
    return True


def _blocks() -> list[str]:
    try:
        return [n for n in os.listdir(SHM_DIR) if n.startswith(PREFIX)]
    except OSError:
        return []


def _unlink(names) -> list[str]:
    done = []
    for n in names:
        try:
            os.unlink(os.path.join(SHM_DIR, n))
            done.append(n)
        except OSError:
            pass
    return done


def unlink_owned_by(pid: int) -> list[str]:
    """Remove every block made by process ``pid`` (it died); returns their names."""
    return _unlink(n for n in _blocks() if owner_of(n) == int(pid))


def unlink_orphans() -> list[str]:
    """Remove the blocks whose owner process is no longer running; returns their names."""
    return _unlink(n for n in _blocks() if (p := owner_of(n)) is not None and not _alive(p))


class ShmRing:
    def __init__(self, slots: int, shape: tuple[int, int], dtype=np.uint8, name: str | None = None,
                 create: bool = True):
        self.slots, self.shape, self.dtype = int(slots), tuple(shape), np.dtype(dtype)
        n_img = self.slots * int(np.prod(self.shape)) * self.dtype.itemsize
        size = n_img + 8 * self.slots
        if create and name is None:
            name = block_name()
        shm = shared_memory.SharedMemory(name=name, create=create, size=size if create else 0)
        self.shm, self.owner = shm, create
        # Map the block with mmap and never unmap it explicitly: the arrays hold the mmap
        # object, so the pages stay mapped while any frame view lives (SharedMemory.close
        # would unmap under live numpy views, which then crash on access).
        fd = os.open(f"/dev/shm/{shm.name.lstrip('/')}", os.O_RDWR)
        try:
            mm = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        shm.close()                           # its own mapping: nothing refers to it yet
        if not create:
            # Python < 3.13 registers an attached block with this process's resource
            # tracker, which would unlink it (and warn) when this process ends: the block
            # is its creator's
            try:
                from multiprocessing import resource_tracker
                resource_tracker.unregister(shm._name, "shared_memory")
            except Exception:                 # pragma: no cover - newer Pythons
                pass
        self.images = np.frombuffer(mm, self.dtype, n_img // self.dtype.itemsize
                                    ).reshape((self.slots,) + self.shape)
        self.counters = np.frombuffer(mm, np.int64, self.slots, offset=n_img)
        if create:
            self.counters[:] = -1

    @classmethod
    def attach(cls, name: str, slots: int, shape: tuple[int, int], dtype=np.uint8) -> "ShmRing":
        return cls(slots, shape, dtype, name=name, create=False)

    @property
    def name(self) -> str:
        return self.shm.name

    def slot(self, counter: int) -> np.ndarray:
        """The slot frame ``counter`` is written into (a view), marked as being written."""
        i = counter % self.slots
        self.counters[i] = -1
        return self.images[i]

    def commit(self, counter: int) -> None:
        self.counters[counter % self.slots] = counter

    def valid(self, counter: int) -> bool:
        """True while the slot still holds frame ``counter`` (not yet reused or released)."""
        return self.counters is not None and bool(self.counters[counter % self.slots] == counter)

    def close(self) -> None:
        """Remove the block's name; its pages go when the last frame view does."""
        self.images = self.counters = None
        if self.owner:
            self.owner = False
            try:
                self.shm.unlink()
            except FileNotFoundError:
                pass
