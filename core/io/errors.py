"""The one exception type for bad input.

Every entry point that reads user data raises :class:`InputError` when the data are
unusable.  The command line turns it into the contract's one-line message
``posemeter: error: <file>[:<line>]: <what is wrong and what is needed>`` and exit 2.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input: unreadable file, missing column, NaN, too few or degenerate points.

    Parameters
    ----------
    message:
        What is wrong *and* what is needed, in one sentence.
    file:
        The file the problem was found in (path as the user gave it), if any.
    line:
        1-based line number in that file, if the problem is on one line.
    """

    def __init__(self, message: str, file: str | None = None, line: int | None = None):
        super().__init__(message)
        self.message = message
        self.file = None if file is None else str(file)
        self.line = line

    def located(self, file: str | None = None, line: int | None = None) -> "InputError":
        """Return a copy that names ``file``/``line`` where this one names none."""
        return InputError(self.message, self.file or (None if file is None else str(file)),
                          self.line if self.line is not None else line)

    def __str__(self) -> str:
        where = ""
        if self.file:
            where = self.file if self.line is None else f"{self.file}:{self.line}"
            where += ": "
        return where + self.message
