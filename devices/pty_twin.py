"""What the twins on a pseudo-terminal share (the inclinometer, the turntable controller).

The driver opens the slave side of ``os.openpty`` like any serial port; with ``link_dir``
the port's path is a symbolic link there (as ``/dev/serial/by-id`` links are), so the port
can vanish (``unplug``: pty closed, link removed) and come back under the same name.
A subclass implements ``_serve`` (its protocol, on the server thread): each turn it calls
:meth:`PtyTwin._port_ready` (which takes the injected faults and unplugs and replugs the port),
spoils its replies by the pending ``garbage`` and ``bad_checksum`` counts in its own protocol's
way, and writes them with :meth:`PtyTwin._send`.
"""

from __future__ import annotations

import os
import select
import time
import tty
from pathlib import Path

from devices.twin import Twin

#: the faults every pty twin can be told to show (:meth:`PtyTwin.inject`)
FAULTS = ("silent", "garbage", "checksum", "unplug")


class PtyTwin(Twin):
    """A simulated serial instrument served on a pty by one thread (``start``/``stop``,
    or ``with``); ``stats`` counts what it sent and spoiled, for exact test comparisons."""

    FAULTS = FAULTS
    thread_name = "fake-pty"

    def __init__(self, link_dir: str | os.PathLike | None, link_name: str):
        super().__init__()
        self.link = None if link_dir is None else Path(link_dir) / link_name
        self._master = self._slave = None
        self.slave_name = ""
        # the injected faults in force (read and decremented by the subclass's _serve)
        self.silent_until = 0.0      # time.time() until which nothing is answered
        self.down_until = 0.0        # time.time() at which an unplugged port comes back
        self.garbage = 0             # bytes of line noise to put before the next reply
        self.bad_checksum = 0        # replies still to send with a wrong checksum

    @property
    def path(self) -> str:
        """The port the driver opens: the link when there is one, else the pty's slave."""
        return str(self.link) if self.link is not None else self.slave_name

    def _open_transport(self) -> None:
        self._plug()

    def _close_transport(self) -> None:
        self._unplug_now()

    def _port_ready(self) -> bool:
        """Take the injected faults; False while the port is unplugged and on the turn it
        comes back (the caller starts its next turn), True when the turn may serve."""
        now = time.time()
        for kind, n in self._take_faults():
            if kind == "silent":
                self.silent_until = now + n
            elif kind == "garbage":
                self.garbage += int(n)
            elif kind == "checksum":
                self.bad_checksum += int(n)
            elif kind == "unplug":
                self.stats["unplugged"] += 1
                self._unplug_now()
                self.down_until = now + n
                self._on_unplug()
        if self._master is None:
            if now >= self.down_until:
                self._plug()
                self._on_plug()
            else:
                time.sleep(0.005)
            return False
        return True

    def _on_plug(self) -> None:
        """Called when an unplugged port comes back (a fresh parser, say)."""

    def _on_unplug(self) -> None:
        """Called when the port is unplugged (a power cycle)."""

    def _silent(self) -> bool:
        """Whether a reply now is swallowed (the ``silent`` fault); counts it as ignored."""
        if time.time() < self.silent_until:
            self.stats["ignored"] += 1
            return True
        return False

    def _receive(self, wait: float) -> bytes:
        """What the driver wrote within ``wait`` s (b"" when nothing came)."""
        r, _, _ = select.select([self._master], [], [], wait)
        if not r:
            return b""
        try:
            return os.read(self._master, 4096)
        except OSError:
            return b""

    def _send(self, data: bytes) -> None:
        try:
            os.write(self._master, data)
        except OSError:
            self.stats["write_errors"] += 1

    # ------------------------------------------------------------------ the pty
    def _plug(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)          # no echo, no line editing: bytes pass unchanged
        self._master, self._slave = master, slave
        self.slave_name = os.ttyname(slave)
        if self.link is not None:
            tmp = self.link.with_suffix(".tmp")
            if tmp.is_symlink() or tmp.exists():
                tmp.unlink()
            os.symlink(self.slave_name, tmp)
            os.replace(tmp, self.link)

    def _unplug_now(self) -> None:
        if self.link is not None and self.link.is_symlink():
            self.link.unlink()
        for fd in (self._master, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = None
