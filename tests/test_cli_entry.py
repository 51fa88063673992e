"""The ``posemeter`` entry point: the full command set is composed in ``app.cli`` by
explicit imports, without Qt at import time; ``core.cli.main`` holds the core's commands."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
QT = ("PySide6", "pyqtgraph")


def _paths(commands) -> set[tuple[str, ...]]:
    return {c.path for c in commands}


def test_full_command_set_is_core_plus_acquire_and_gui():
    from app.cli import COMMANDS
    from core.cli.main import CORE_COMMANDS

    assert _paths(COMMANDS) - _paths(CORE_COMMANDS) == {("acquire",), ("gui",)}
    assert len(COMMANDS) == len(_paths(COMMANDS))        # no command twice
    for kind in ("beams", "far", "near", "segmented"):
        assert ("simulate", kind) in _paths(CORE_COMMANDS)


def test_entry_module_imports_no_qt():
    code = ("import sys, app.cli\n"
            f"print(sorted(k for k in sys.modules if k.split('.')[0] in {QT!r}))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                         check=True).stdout.strip()
    assert out == "[]"


def test_pyproject_script_points_at_the_entry_module():
    text = (ROOT / "pyproject.toml").read_text()
    assert 'posemeter = "app.cli:main_exit"' in text


def test_core_main_names_the_upper_commands_it_lacks():
    r = subprocess.run([sys.executable, "-m", "core.cli.main", "acquire", "-o", "x"], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "app.cli" in r.stderr
