"""The layering contract of pyproject.toml ``[tool.importlinter]``, checked by import-linter.

Layers (a layer imports only those below it): app > devices > core.cli > core.session >
core.system_a | core.segmented > core.far | core.near > core.stats > core.geometry > core.io;
System A imports nothing of System B; core and devices never import Qt; devices never imports
app. tests/test_layering.py checks the Qt rule at run time as well.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _lint_imports(cwd: Path) -> subprocess.CompletedProcess:
    """``lint-imports`` on the configuration in ``cwd``/pyproject.toml, with ``cwd`` first on
    the path (so the packages of this tree are analysed, not an installed copy)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(cwd), *filter(None, [os.environ.get("PYTHONPATH")])]))
    code = ("import sys; from importlinter.cli import lint_imports_command; "
            "sys.argv = ['lint-imports', '--no-cache']; lint_imports_command()")
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def test_the_layering_contract_holds():
    p = _lint_imports(ROOT)
    assert p.returncode == 0, p.stdout[-4000:] + p.stderr[-2000:]
    n = len(tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
            ["tool"]["importlinter"]["contracts"])
    assert f"Contracts: {n} kept, 0 broken." in p.stdout


def _toml(value) -> str:
    return json.dumps(value) if not isinstance(value, bool) else str(value).lower()


def test_the_contract_catches_an_upward_import_and_qt(tmp_path):
    """The same contracts on a tree of empty layer packages with two violations planted."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    cfg = cfg["tool"]["importlinter"]
    lines = ["[tool.importlinter]"] + [f"{k} = {_toml(v)}" for k, v in cfg.items()
                                       if k != "contracts"]
    modules = set(cfg["root_packages"])
    for c in cfg["contracts"]:
        lines.append("[[tool.importlinter.contracts]]")
        lines += [f"{k} = {_toml(v)}" for k, v in c.items() if k != "ignore_imports"]
        for layer in c.get("layers", []):
            modules.update(x.strip() for x in layer.replace(":", "|").split("|"))
        modules.update(m for m in c.get("source_modules", []))
        modules.update(m for m in c.get("forbidden_modules", []) if m.split(".")[0] in
                       cfg["root_packages"])
    (tmp_path / "pyproject.toml").write_text("\n".join(lines) + "\n", encoding="utf-8")
    for m in modules:
        d = tmp_path.joinpath(*m.split("."))
        d.mkdir(parents=True, exist_ok=True)
        (d / "__init__.py").write_text("")
    (tmp_path / "core" / "io" / "bad.py").write_text("import core.session\n")
    (tmp_path / "devices" / "view.py").write_text("import pyqtgraph\n")
    p = _lint_imports(tmp_path)
    assert p.returncode != 0
    assert "core.io.bad -> core.session" in p.stdout
    assert "devices.view -> pyqtgraph" in p.stdout
