#!/usr/bin/env python3
"""Run benchmarks and update their sections of ``docs/benchmarks.md``.

    python benchmarks/run.py            # every benchmarks/bench_*.py
    python benchmarks/run.py attitude   # only bench_attitude.py

Each ``benchmarks/bench_<topic>.py`` defines ``run() -> str`` returning a Markdown
section (a heading, what was measured, the alternative it was compared with and
the ratio).  The section is stored between ``<!-- bench:<topic> -->`` markers, so
running one topic leaves the others' figures as they were.
"""

from __future__ import annotations

import fcntl
import importlib.util
import os
import platform
import re
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DOC = HERE.parent / "docs" / "benchmarks.md"
HEADER = """# Benchmarks

Produced by `make bench` (`python benchmarks/run.py [topic ...]`); each section is
rewritten by its own benchmark. Machine: 2 cores, numbers are wall-clock on one core
unless a section says otherwise. Ratios compare posemeter with the obvious
alternative measured in the same run.
"""


def _load(topic: str):
    path = HERE / f"bench_{topic}.py"
    spec = importlib.util.spec_from_file_location(f"bench_{topic}", path)
    mod = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(HERE.parent))
    sys.path.insert(0, str(HERE))  # benchtime, as when a bench_*.py runs as a script
    spec.loader.exec_module(mod)
    return mod


def main(argv: list[str]) -> int:
    topics = argv or sorted(p.stem[len("bench_"):] for p in HERE.glob("bench_*.py"))
    for topic in topics:
        t0 = time.perf_counter()
        body = _load(topic).run().strip()
        stamp = (f"\n\n_{time.strftime('%Y-%m-%d')}, Python {platform.python_version()}, "
                 f"{time.perf_counter() - t0:.0f} s_")
        section = f"<!-- bench:{topic} -->\n{body}{stamp}\n<!-- /bench:{topic} -->"
        _store(topic, section)
        print(section, flush=True)
    return 0


def _store(topic: str, section: str) -> None:
    """Replace one section, re-reading the file under a lock just before writing, so
    benchmarks run at the same time never wipe each other's sections."""
    DOC.parent.mkdir(exist_ok=True)
    with open(DOC.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        text = DOC.read_text(encoding="utf-8") if DOC.exists() else HEADER
        pat = re.compile(rf"<!-- bench:{re.escape(topic)} -->.*?<!-- /bench:{re.escape(topic)} -->",
                         re.S)
        if pat.search(text):
            text = pat.sub(lambda _: section, text)
        else:
            text = text.rstrip() + "\n\n" + section + "\n"
        tmp = DOC.with_suffix(".md.tmp")
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, DOC)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
