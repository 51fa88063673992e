"""The text writer: a :class:`~core.session.report.model.Report` as the fixed-width summary
that ``posemeter report`` prints (and the PNG report saves as ``summary.txt``).

Layout: the title, the session's facts, warnings, then each section under its underlined
title, sections separated by a blank line. A sub-section is a heading line with its blocks
indented two spaces; a table is its title, then its rows indented two spaces.
"""

from __future__ import annotations

from core.session.report.model import (
    Block,
    Facts,
    Figures,
    Items,
    KeyFigures,
    Note,
    Report,
    Section,
    Table,
    shown,
)

TITLE = "posemeter session report"
MEDIUM = "text"


def render(report: Report) -> str:
    """The whole summary, ending with a newline."""
    out = [TITLE, "=" * len(TITLE)]
    out += _facts(report.facts, "")
    out += [f"WARNING: {w.text}" for w in report.warnings if shown(w, MEDIUM)]
    out.append("")
    chunks = [lines for sec in report.sections if shown(sec, MEDIUM)
              if (lines := _section(sec, 0, ""))]
    for k, lines in enumerate(chunks):
        out += ([""] if k else []) + lines
    return "\n".join(out) + "\n"


def _section(sec: Section, depth: int, indent: str) -> list[str]:
    """A section's lines, or none when it shows nothing in text. ``depth`` 0: a titled,
    underlined section; deeper: a heading line at ``indent``, its blocks two spaces in."""
    inner = indent if depth == 0 else indent + "  "
    parts = [lines for b in sec.blocks if shown(b, MEDIUM) if (lines := _block(b, depth, inner))]
    if not parts:
        return []
    out = ([sec.title, "-" * len(sec.title)] if sec.title else []) if depth == 0 \
        else [f"{indent}{sec.title}"]
    for k, lines in enumerate(parts):
        out += ([""] if k and sec.spaced else []) + lines
    return out


def _block(b: Block, depth: int, indent: str) -> list[str]:
    if isinstance(b, Section):
        return _section(b, depth + 1, indent)
    if isinstance(b, Table):
        return _table(b, indent)
    if isinstance(b, Note):
        return [f"{indent}  ({b.text})" if b.style == "empty" else f"{indent}{b.text}"]
    if isinstance(b, Items):
        return [x for head, detail in b.items for x in (f"{indent}{head}", f"{indent}  {detail}")]
    if isinstance(b, KeyFigures):
        return [f"{indent}{x}" for x in b.lines] + ([f"{indent}{b.goal}"] if b.goal else [])
    if isinstance(b, Facts):
        return _facts(b, indent)
    if isinstance(b, Figures):
        return []
    raise TypeError(f"the text writer has no layout for {type(b).__name__}")


def _facts(f: Facts, indent: str) -> list[str]:
    if not f.rows:
        return []
    w = max(len(k) for k, _ in f.rows)
    return [f"{indent}{k:<{w}}  {v}" for k, v in f.rows]


def _table(t: Table, indent: str) -> list[str]:
    rows = indent + "  "
    out = [f"{indent}{t.title}"] if t.title else []
    out += [rows + x for x in t.before]
    if t.header:
        out.append(rows + "".join(
            (c.sep if i else "") + (f"{c.head:<{c.width}}" if c.left else f"{c.head:>{c.width}}")
            for i, c in enumerate(t.columns)))
    for r in t.rows:
        out.append(rows + "".join((c.sep if i else "") + format(v, c.fmt)
                                  for i, (c, v) in enumerate(zip(t.columns, r))))
    out += [rows + x for x in t.after]
    return out
