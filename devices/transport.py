"""Byte transports: any pyserial port or URL, read without busy-waiting.

``open_port(url)`` accepts whatever :func:`serial.serial_for_url` accepts: a
device path (``/dev/ttyUSB0``, a pseudo-terminal, a ``/dev/serial/by-id`` link),
``socket://host:port`` (a board behind a TCP bridge, or the simulated board on a
loopback socket), ``loop://``.  The port is put in non-blocking mode and
:func:`read_available` waits on its file descriptor with ``select``, then takes
everything that is there in one call: no per-byte reads, no polling loop.

:class:`ScriptedPort` is a serial-port stand-in for protocol tests in the style
of PyMeasure's ``expected_protocol``: it asserts that every write is exactly
the next expected byte string and answers with the scripted reply.
"""

from __future__ import annotations

import os
import select
from typing import Any, Callable, Sequence

import serial

from devices.base import Device, DeviceError

#: largest chunk taken from the OS in one read (bytes)
CHUNK = 1 << 18


def open_port(url: str, baudrate: int = 115200, **kwargs: Any) -> Any:
    """Open a pyserial port for ``url``; :class:`DeviceError` when it cannot."""
    try:
        port = serial.serial_for_url(url, baudrate=baudrate, timeout=0, write_timeout=2.0,
                                     **kwargs)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise DeviceError(f"cannot open {url}: {exc}") from exc
    return port


class SerialDevice(Device):
    """A driver on one byte port: its parameters ``url`` (any pyserial URL) and ``baudrate``
    open it, unless a ``port_factory`` is given (tests hand in a :class:`ScriptedPort`).
    ``_open`` sets ``self.port = self._port_factory()``; ``_close`` takes it back to None."""

    def __init__(self, name: str, port_factory: Callable[[], Any] | None = None, **params: Any):
        super().__init__(name, **params)
        self._port_factory = port_factory or (lambda: open_port(self.params["url"],
                                                                self.params["baudrate"]))
        self.port: Any = None

    def _frame_parser(self) -> Any:
        """The parser of the bytes from the port (its ``stats`` join the counters)."""
        return self.parser

    def counters(self) -> dict[str, int]:
        """The driver's counters with its parser's (CRC errors, resyncs, ...); the frame count
        is the driver's own."""
        c = dict(self.stats)
        for k, v in self._frame_parser().stats.items():
            if k != "frames":
                c[k] = v
        return c


def read_available(port: Any, timeout: float, max_bytes: int = CHUNK) -> bytes:
    """Wait up to ``timeout`` s for data on ``port`` and return what is there (maybe b'').

    A port with a file descriptor is waited on with ``select`` (it was opened with
    ``timeout=0``, so the read that follows returns at once).  Other ports
    (``loop://``, :class:`ScriptedPort`) are read with their own timeout.
    """
    try:
        fileno = getattr(port, "fileno", None)
        fd = None
        if fileno is not None:
            try:
                fd = fileno()
            except Exception:
                fd = None
        if fd is not None:
            ready, _, _ = select.select([fd], [], [], timeout)
            if not ready:
                return b""
            # one system call: pyserial's read() loops until it has `size` bytes, and if the
            # other end closes within that loop it raises and the bytes it had are lost
            sock = getattr(port, "_socket", None)
            if sock is not None:
                data = sock.recv(max_bytes)
            elif isinstance(getattr(port, "fd", None), int):
                data = os.read(port.fd, max_bytes)
            else:
                data = port.read(max_bytes)
            if not data:
                # readable but nothing to read: the other end has gone (EOF / hang-up)
                raise DeviceError("port closed by the other end")
            return data
        port.timeout = timeout
        n = port.in_waiting
        return port.read(max(1, min(n, max_bytes)))
    except BlockingIOError:        # readable, then not (another reader, a spurious wake-up)
        return b""
    except serial.SerialException as exc:
        raise DeviceError(str(exc)) from exc
    except (OSError, ValueError, TypeError) as exc:
        # pyserial raises TypeError/ValueError when its fd was closed under it
        raise DeviceError(f"read failed: {exc}") from exc


def write_all(port: Any, data: bytes) -> None:
    try:
        port.write(data)
    except (serial.SerialException, OSError, ValueError, TypeError) as exc:
        raise DeviceError(f"write failed: {exc}") from exc


def close_port(port: Any) -> None:
    """Close ``port``.  pyserial's ``socket://`` close sleeps 0.3 s "for quick reconnects";
    the socket is closed here directly so that a shutdown stays well under a second."""
    sock = getattr(port, "_socket", None)
    if sock is not None and getattr(port, "is_open", False):
        import socket as _socket
        try:
            sock.shutdown(_socket.SHUT_RDWR)
        except OSError:
            pass
        sock.close()
        port._socket = None
        port.is_open = False
        return
    port.close()


class ScriptedPort:
    """A serial port that plays a script of ``(expected_write, reply)`` pairs.

    ``expected_write`` may be ``None`` for a reply the device sends unasked.
    A write that differs from the script raises ``AssertionError`` naming both
    byte strings; ``done()`` asserts the whole script was played.
    """

    def __init__(self, script: Sequence[tuple[bytes | None, bytes | None]]):
        self.script = list(script)
        self.pos = 0
        self.rx = bytearray()
        self.written = bytearray()
        self.timeout = 0.0
        self.is_open = True
        self._advance_unsolicited()

    def _advance_unsolicited(self) -> None:
        while self.pos < len(self.script) and self.script[self.pos][0] is None:
            self.rx += self.script[self.pos][1] or b""
            self.pos += 1

    def write(self, data: bytes) -> int:
        data = bytes(data)
        self.written += data
        if self.pos >= len(self.script):
            raise AssertionError(f"unexpected write {data.hex(' ')} after the end of the script")
        want, reply = self.script[self.pos]
        if data != want:
            raise AssertionError(f"write #{self.pos}: expected {want.hex(' ')}, got {data.hex(' ')}")
        self.pos += 1
        self.rx += reply or b""
        self._advance_unsolicited()
        return len(data)

    @property
    def in_waiting(self) -> int:
        return len(self.rx)

    def read(self, size: int = 1) -> bytes:
        out = bytes(self.rx[:size])
        del self.rx[:size]
        return out

    def reset_input_buffer(self) -> None:
        self.rx.clear()

    def close(self) -> None:
        self.is_open = False

    def done(self) -> None:
        assert self.pos == len(self.script), (
            f"script not finished: {len(self.script) - self.pos} exchange(s) left, "
            f"next expects {self.script[self.pos][0]!r}")
