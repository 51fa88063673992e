"""The report as data: sections of tables, key figures, notes and figures.

:func:`core.session.report.sections.build_report` builds one :class:`Report` from a session;
the text writer (:mod:`core.session.report.text_writer`) and the HTML writer
(:mod:`core.session.report.html_writer`) render the same object, so a number is computed and
worded once. The model holds values, not layout: a :class:`Table` holds the numbers and,
per column, the format of its cells (a Python format spec such as ``"9.4f"``); each writer
lays them out its own way.

A block with ``only="html"`` (or ``"text"``) is shown by that writer alone; it is kept for
detail the fixed-width summary leaves out (the series descriptions, a failed-status banner).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any, Union

import numpy as np


def fixed(x: float | None, nd: int = 3) -> str:
    """``x`` with ``nd`` decimals; "—" when missing or not finite; never "-0.000"."""
    if x is None or not np.isfinite(x):
        return "—"
    return f"{0.0 if abs(x) < 0.5 * 10 ** -nd else x:.{nd}f}"


@dataclass(frozen=True)
class Column:
    """One table column: its heading and the format spec of its cells.

    ``fmt`` is a Python format spec (``"<6"``, ``"9.4f"``, ``"6d"``, ``".6g"``); its width
    (if any) is the column's width in the text table, a leading ``<`` makes it left-aligned.
    ``sep`` is what stands before the column in the text table."""
    head: str
    fmt: str = ""
    sep: str = " "

    @property
    def width(self) -> int:
        m = re.match(r"[<>^]?(\d*)", self.fmt)
        return int(m.group(1)) if m and m.group(1) else 0

    @property
    def left(self) -> bool:
        return self.fmt.startswith("<") or not self.fmt

    @property
    def decimals(self) -> int | None:
        """Digits after the point for fixed-point columns (``"9.4f"`` → 4), else None."""
        m = re.search(r"\.(\d+)f$", self.fmt)
        return int(m.group(1)) if m else None


@dataclass(frozen=True)
class Table:
    """A table of values: a title, optional notes before and after it, rows of cells."""
    title: str
    columns: tuple[Column, ...]
    rows: tuple[tuple[Any, ...], ...]
    before: tuple[str, ...] = ()       # notes between the title and the table
    after: tuple[str, ...] = ()        # notes under the table
    header: bool = True                # False: the text table has no heading row
    only: str | None = None


@dataclass(frozen=True)
class Note:
    """A sentence. ``style``: ``"plain"``, ``"minor"`` (secondary detail) or ``"empty"``
    (says that something is absent)."""
    text: str
    style: str = "plain"
    only: str | None = None


@dataclass(frozen=True)
class Items:
    """A list of entries, each a heading line and a detail line (e.g. the raw streams)."""
    items: tuple[tuple[str, str], ...]
    only: str | None = None


@dataclass(frozen=True)
class Facts:
    """Name → value pairs (the session's identity, the series descriptions)."""
    rows: tuple[tuple[str, str], ...]
    only: str | None = None


@dataclass(frozen=True)
class KeyFigures:
    """The headline numbers, one sentence each, and the papers' figures for context."""
    lines: tuple[str, ...]
    goal: str = ""
    only: str | None = None


@dataclass(frozen=True)
class Figures:
    """Plots (:class:`core.session.report.figures.Figure`: name, title, caption, PNG bytes).
    The text summary has none; the PNG report writes each as a file."""
    figures: tuple[Any, ...]
    only: str | None = "html"


@dataclass(frozen=True)
class Section:
    """A titled part of the report; ``blocks`` may hold sub-sections.

    ``spaced``: blank lines between the blocks in the text summary. ``boxed``: a headline
    section, which the HTML page shows first, in a box."""
    id: str
    title: str
    blocks: tuple["Block", ...]
    spaced: bool = False
    boxed: bool = False
    only: str | None = None


Block = Union[Table, Note, Items, Facts, KeyFigures, Figures, Section]


@dataclass(frozen=True)
class Report:
    """A whole report: what the session is, its identity, warnings, then the sections."""
    subject: str                        # the session's title (or kind)
    kind_text: str                      # one line: which system measured
    explanation: str                    # for a reader who never saw the rig (HTML)
    facts: Facts
    warnings: tuple[Note, ...] = ()
    sections: tuple[Section, ...] = field(default_factory=tuple)


def shown(block: Block, medium: str) -> bool:
    """Whether the writer for ``medium`` ("text" or "html") shows ``block``."""
    return block.only in (None, medium)
