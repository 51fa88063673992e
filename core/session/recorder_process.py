"""The session recorder in a process of its own: :class:`RecorderProcess`.

Why: a recording of the simulated System B rig writes 33 MB/s of raw lines.  In the
acquisition's interpreter, the recorder's appends, concatenations and h5py's writes
(LZF + shuffle run inside h5py, holding the GIL) took a fifth to a third of a core and
held the GIL for tens of milliseconds at each flush, so the live path's results waited
behind them: on a 2-core machine the dashboard's latency p99 went from 87 ms to
330–470 ms while recording (issue 13, ``docs/benchmarks.md``).  In a child process
the same :class:`~core.session.recorder.SessionRecorder` works on its own GIL, at
a lower CPU priority; the acquiring process only writes each append's columns into
a socket: the message is pickled with protocol 5 and its arrays' buffers follow it as
they are (:func:`send_message`), so the acquiring process holds the GIL for a small
pickle, not for a copy of the rows (the pickle's copy was 7 % of the worker's GIL time
at 33 MB/s) — the socket's writes release the GIL.

:class:`RecorderProcess` has the recorder's methods (``append``, ``add_calibration``,
``set_statistics``, ``flush``, ``n_samples``, ``close``; attributes ``path``, ``kind``,
``uuid``, ``start_time``), so :class:`devices.recorder.SessionSink` and the CLI use
either.  Differences:

* ``append`` checks its columns here (a known section, one length, the same columns and
  row shapes as the group's first append) and raises ``ValueError`` at once as the
  recorder does; what only the file can refuse (a full disk, a failed flush) comes back
  from the child and is raised by the *next* call, as the recorder's own background
  flush errors are.
* If the acquiring process dies, the child sees its socket end, writes what it has and
  closes the file with status ``failed`` and a note saying so: the session is complete
  and readable, not interrupted.  If the child dies, the next call raises
  ``RuntimeError``; the file is readable up to its last flush, as after a kill of the
  in-process recorder.

Starting the child costs ≈ 0.3 s (its interpreter imports numpy and h5py), which a
GUI's Record button must not wait for: :func:`prespawn` starts a spare child ahead,
``RecorderProcess(..., spare=True)`` takes it (its file is then open in milliseconds)
and starts the next one.

The child is ``python -m core.session.recorder_process FD`` (a bundle's executable runs
``-m`` of its own modules the same way), one end of a socket pair as a
``multiprocessing.connection.Connection``; not ``multiprocessing.Process``, whose spawn
start re-runs the parent's ``__main__`` (Qt, in the GUI's worker) in the child.

Messages (parent → child by :func:`send_message` / :func:`recv_message`, child → parent
as ``Connection.send`` pickles), parent → child: ``("open", path, kind, options)`` (answered ``("ok", info)`` or
``("failed", 0, type, text)``), ``("append", section, group, cols, units, description,
record_every)``, ``("cal", name, record)``, ``("stats", statistics)`` (not answered),
``("flush"|"n_samples", seq)``, ``("close", seq, status, note, statistics)`` (answered
``("done", seq, value)`` or ``("failed", seq, type, text)``).  Child → parent, any time:
``("error", type, text)`` for a call that was not answered.
"""

from __future__ import annotations

import builtins
import itertools
import os
import pickle
import subprocess
import sys
import threading
from typing import Any, Mapping

from core.session.recorder import (
    BACKGROUND_NICE,
    ClosesWithStatus,
    checked_columns,
    column_spec,
    matches_spec,
)

#: the note of a session whose acquiring process ended without closing it
ORPHAN_NOTE = ("the acquiring process ended without closing the recording; the recorder's "
               "process wrote what it had received and closed the file")
#: seconds to wait for the child to open the file
OPEN_TIMEOUT_S = 60.0


def send_message(conn, msg) -> None:
    """Send ``msg`` on ``conn`` (a ``multiprocessing.connection.Connection``): a protocol-5
    pickle whose contiguous buffers (numpy arrays) are not copied into it but sent after
    it, each as it is in memory."""
    bufs: list[pickle.PickleBuffer] = []
    head = pickle.dumps(msg, protocol=5, buffer_callback=bufs.append)
    conn.send_bytes(len(bufs).to_bytes(4, "little") + head)
    for b in bufs:
        conn.send_bytes(b.raw())


def recv_message(conn):
    """The message :func:`send_message` sent (its arrays are read-only views of the
    received bytes)."""
    data = conn.recv_bytes()
    n = int.from_bytes(data[:4], "little")
    bufs = [conn.recv_bytes() for _ in range(n)]
    return pickle.loads(memoryview(data)[4:], buffers=bufs)


def _error(kind: str, text: str) -> BaseException:
    """The exception named ``kind`` (a builtin exception type; else RuntimeError)."""
    t = getattr(builtins, kind, None)
    if isinstance(t, type) and issubclass(t, Exception):
        try:
            return t(text)
        except Exception:  # an exception type with another signature
            pass
    return RuntimeError(f"{kind}: {text}")


class _Child:
    """A started ``python -m core.session.recorder_process FD`` not yet told its file."""

    def __init__(self, nice: int):
        from core.io.child import spawn_with_socket

        self.popen, self.conn = spawn_with_socket(
            lambda fd: ([sys.executable, "-m", "core.session.recorder_process", str(fd)], {}),
            nice)
        self.nice = int(nice)

    def alive(self) -> bool:
        return self.popen.poll() is None

    def discard(self) -> None:
        self.conn.close()               # an idle child ends when its socket does
        try:
            self.popen.wait(5.0)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()


_spare_lock = threading.Lock()
_spare: _Child | None = None


def prespawn(nice: int = BACKGROUND_NICE) -> None:
    """Have a spare recorder process started (unless one waits already), so that the next
    ``RecorderProcess(..., spare=True)`` only opens its file: the child's interpreter
    start-up (≈ 0.3 s of importing numpy and h5py) happens before Record, not on it.
    A spare whose parent ends ends too."""
    global _spare
    with _spare_lock:
        if _spare is not None and _spare.alive() and _spare.nice == int(nice):
            return
        old, _spare = _spare, _Child(nice)
    if old is not None:
        old.discard()


def discard_spare() -> None:
    """End the spare recorder process, if any."""
    global _spare
    with _spare_lock:
        old, _spare = _spare, None
    if old is not None:
        old.discard()


def _take_spare(nice: int) -> _Child:
    global _spare
    with _spare_lock:
        c, _spare = _spare, None
    if c is not None and c.alive() and c.nice == int(nice):
        return c
    if c is not None:
        c.discard()
    return _Child(nice)


class RecorderProcess(ClosesWithStatus):
    """A :class:`~core.session.recorder.SessionRecorder` run in a child process.

    ``path``, ``kind`` and ``options`` are the recorder's (``config``,
    ``calibrations``, ``provenance``, ``title``, ``units``, ``flush_interval``,
    ``compression``, ``chunk_bytes``, ``max_pending_bytes``, ``overwrite``,
    ``session_uuid``); the file is created before the constructor returns, and the
    recorder's own errors (a file that exists, a config that is not JSON-able) are
    raised here.  ``nice``: how much lower than the caller's the child's CPU priority
    is (the recorder has seconds of buffer, the live path milliseconds).  ``spare``: take
    the child started by :func:`prespawn` (if there is one) and start the next one when
    this one is closed; the file is then open in milliseconds, not after the child's
    interpreter start-up."""

    def __init__(self, path: str | os.PathLike, kind: str, *, nice: int = BACKGROUND_NICE,
                 spare: bool = False, **options: Any):
        self.path = str(path)
        self.kind = str(kind)
        self._lock = threading.RLock()
        self._seq = itertools.count(1)
        self._error: BaseException | None = None
        self._spec: dict[tuple[str, str], dict] = {}
        self._closed = False
        child = _take_spare(nice) if spare else _Child(nice)
        self._popen, self._conn = child.popen, child.conn
        self.pid = self._popen.pid
        try:
            self._send(("open", self.path, self.kind, dict(options)))
            info = self._wait(0, OPEN_TIMEOUT_S)
        except BaseException:
            self._closed = True
            self._conn.close()
            self._popen.kill()
            self._popen.wait()
            raise
        finally:
            # the next recording's child: started when this one closes (its interpreter's
            # start-up took the CPU from the window's first paints when started here, at
            # Record, which is Start when the box is ticked), or now if this one failed
            self._next_spare = nice if spare else None
            if spare and self._closed:
                prespawn(nice)
        self.uuid = info["uuid"]
        self.start_time = info["start_time"]

    # ------------------------------------------------------------------ transport
    def _send(self, msg) -> None:
        try:
            send_message(self._conn, msg)
        except (OSError, EOFError) as exc:
            raise self._died() from exc

    def _died(self) -> RuntimeError:
        try:
            code = self._popen.wait(5.0)
        except subprocess.TimeoutExpired:
            code = None
        self._closed = True
        return RuntimeError(f"the session recorder's process ended (exit code {code}); "
                            f"{self.path} is readable up to its last flush")

    def _take(self, msg) -> Any:
        """Handle one message from the child; the reply's (seq, value) or None."""
        op = msg[0]
        if op == "error":
            if self._error is None:
                self._error = _error(msg[1], msg[2])
            return None
        if op == "ok":
            return 0, msg[1]
        if op == "done":
            return msg[1], msg[2]
        if op == "failed":
            return msg[1], _error(msg[2], msg[3])
        raise RuntimeError(f"session recorder process: unknown message {op!r}")

    def _poll(self) -> None:
        """Take the messages that came meanwhile (errors of earlier calls)."""
        try:
            while self._conn.poll(0):
                self._take(self._conn.recv())
        except (OSError, EOFError) as exc:
            raise self._died() from exc

    def _wait(self, seq: int, timeout: float | None = None) -> Any:
        """The value of reply ``seq`` (raised if it is an exception)."""
        waited = 0.0
        while True:
            try:
                if not self._conn.poll(0.5):
                    waited += 0.5
                    if self._popen.poll() is not None:
                        raise self._died()
                    if timeout is not None and waited >= timeout:
                        raise TimeoutError(f"the session recorder's process did not answer "
                                           f"in {timeout:.0f} s")
                    continue
                r = self._take(self._conn.recv())
            except (OSError, EOFError) as exc:    # the socket, not the reply (raised below)
                raise self._died() from exc
            if r is not None and r[0] == seq:
                if isinstance(r[1], BaseException):
                    raise r[1]
                return r[1]

    def _raise_error(self) -> None:
        self._poll()
        if self._error is not None:
            exc, self._error = self._error, None
            raise RuntimeError(f"session flush failed: {exc}") from exc

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("session recorder is closed")

    # ------------------------------------------------------------------ the recorder's API
    def add_calibration(self, name: str, record: Mapping) -> None:
        with self._lock:
            self._check_open()
            self._raise_error()
            self._send(("cal", str(name), record))

    def set_statistics(self, statistics: Mapping) -> None:
        with self._lock:
            self._check_open()
            self._send(("stats", statistics))

    def append(self, section: str, group: str, columns: Mapping[str, Any],
               units: Mapping[str, str] | None = None, description: str | None = None,
               record_every: int | None = None) -> None:
        """As :meth:`SessionRecorder.append`; the rows reach the file at the child's next
        flush."""
        with self._lock:
            self._check_open()
            self._raise_error()
            cols = checked_columns(section, group, columns)
            key = (section, str(group))
            spec = self._spec.get(key)
            if spec is None:
                self._spec[key] = column_spec(cols)
            else:
                matches_spec(section, group, cols, spec)
            self._send(("append", section, str(group), cols, units, description, record_every))

    def flush(self) -> None:
        """Write every queued row and flush the file (waits for the child)."""
        with self._lock:
            if self._closed:
                return
            seq = next(self._seq)
            self._send(("flush", seq))
            self._wait(seq)
            self._raise_error()

    def n_samples(self) -> dict[str, int]:
        """Rows on disk per ``section/group`` (after a flush)."""
        with self._lock:
            self._check_open()
            seq = next(self._seq)
            self._send(("n_samples", seq))
            return self._wait(seq)

    def close(self, status: str = "success", note: str | None = None,
              statistics: Mapping | None = None) -> None:
        """As :meth:`SessionRecorder.close`: the queued rows, the statistics, the end
        marker; returns when the child has closed the file and ended.  An error of an
        earlier append that only the file could refuse is raised here (the file is
        closed all the same)."""
        with self._lock:
            if self._closed:
                return
            seq = next(self._seq)
            try:
                self._send(("close", seq, status, note, statistics))
                self._wait(seq)
            finally:
                self._closed = True
                self._conn.close()
                try:
                    self._popen.wait(10.0)
                except subprocess.TimeoutExpired:
                    self._popen.kill()
                    self._popen.wait()
                if self._next_spare is not None:
                    prespawn(self._next_spare)     # the next recording's, now
            if self._error is not None:
                exc, self._error = self._error, None
                raise RuntimeError(f"session flush failed: {exc}") from exc


# ---------------------------------------------------------------------- the child
_ANSWERED = ("flush", "n_samples", "close")


def serve(conn) -> int:
    """The child's loop: open the recorder, apply the messages until ``close``; if the
    parent's end closes first, close the file with status ``failed`` (:data:`ORPHAN_NOTE`)."""
    from core.session.recorder import SessionRecorder

    try:
        first = recv_message(conn)
    except (EOFError, OSError):
        return 0                          # a spare whose parent ended without using it
    try:
        _, path, kind, options = first
        # this whole process is the background; its flush thread need not be nicer still
        rec = SessionRecorder(path, kind, background_nice=0, **options)
    except BaseException as exc:
        conn.send(("failed", 0, type(exc).__name__, str(exc)))
        return 1
    conn.send(("ok", {"uuid": rec.uuid, "start_time": rec.start_time}))
    while True:
        try:
            msg = recv_message(conn)
        except (EOFError, OSError):
            rec.close("failed", note=ORPHAN_NOTE)
            return 2
        op = msg[0]
        try:
            if op == "append":
                rec.append(*msg[1:])
            elif op == "cal":
                rec.add_calibration(msg[1], msg[2])
            elif op == "stats":
                rec.set_statistics(msg[1])
            elif op == "flush":
                rec.flush()
                conn.send(("done", msg[1], None))
            elif op == "n_samples":
                conn.send(("done", msg[1], rec.n_samples()))
            elif op == "close":
                rec.close(*msg[2:])
                conn.send(("done", msg[1], None))
                return 0
            else:
                raise ValueError(f"unknown message {op!r}")
        except Exception as exc:
            if op in _ANSWERED:
                conn.send(("failed", msg[1], type(exc).__name__, str(exc)))
                if op == "close":
                    return 1
            else:
                conn.send(("error", type(exc).__name__, str(exc)))


def main(argv: list[str] | None = None) -> int:
    from core.io.child import child_main
    return child_main(serve, "python -m core.session.recorder_process FD  (started by "
                      "RecorderProcess)", argv)


if __name__ == "__main__":
    sys.exit(main())
