"""Keep C libraries' own messages off stderr.

libpng, libtiff and OpenCV print warnings and errors straight to file descriptor 2
(``libpng error: IHDR: ...``, ``imread_('x.png'): can't read header``) before
returning a failure.  The contract allows exactly one line on stderr for bad input,
so calls into such libraries run inside :func:`captured_stderr`, and what they said
becomes part of that one line (or is dropped when the call succeeds).

The redirection is of the process's descriptor 2, so it is held only around single
library calls (milliseconds) and serialised by a lock.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import threading
from typing import Iterator

_LOCK = threading.Lock()


class Captured:
    """What was written to descriptor 2 inside :func:`captured_stderr` (``text``)."""

    text: str = ""

    def first_line(self) -> str:
        lines = [ln.strip() for ln in self.text.splitlines() if ln.strip()]
        return lines[0] if lines else ""


@contextlib.contextmanager
def captured_stderr() -> Iterator[Captured]:
    """Redirect descriptor 2 to a temporary file for the duration of the block."""
    cap = Captured()
    with _LOCK:
        try:
            sys.stderr.flush()
        except (AttributeError, ValueError, OSError):
            pass
        try:
            saved = os.dup(2)
        except OSError:      # no descriptor 2 at all: nothing can reach it either
            yield cap
            return
        with tempfile.TemporaryFile() as tmp:
            os.dup2(tmp.fileno(), 2)
            try:
                yield cap
            finally:
                os.dup2(saved, 2)
                os.close(saved)
                tmp.seek(0)
                cap.text = tmp.read().decode("utf-8", "replace")
