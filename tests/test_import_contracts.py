"""The layering contract of pyproject.toml ``[tool.importlinter]``, checked by tools/lint_imports.py.

Layers (a layer imports only those below it): app > devices > core.cli > core.session >
core.system_a | core.segmented > core.far | core.near > core.stats > core.geometry > core.io;
System A imports nothing of System B; core and devices never import Qt; devices never imports
app. Chains through other modules count, and so do ``importlib.import_module``/``__import__``
calls (a literal name, an f-string's prefix, or any module named in a string of a module that
imports a computed name). tests/test_layering.py checks the Qt rule at run time as well.
"""

from __future__ import annotations

import importlib.util
import json
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("lint_imports", ROOT / "tools" / "lint_imports.py")
lint_imports = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("lint_imports", lint_imports)
_spec.loader.exec_module(lint_imports)


def _contracts(root: Path) -> dict:
    return tomllib.loads((root / "pyproject.toml").read_text(encoding="utf-8"))["tool"][
        "importlinter"]


def test_the_layering_contract_holds_with_nothing_ignored():
    cfg = _contracts(ROOT)
    assert all(not c.get("ignore_imports") for c in cfg["contracts"])
    n_broken, report = lint_imports.lint(ROOT)
    assert n_broken == 0, report
    assert f"Contracts: {len(cfg['contracts'])} kept, 0 broken." in report


def test_the_cli_loads_no_layer_above_it_by_name():
    """core.cli.main once loaded devices.cli and app by name; the graph sees such loads."""
    g = lint_imports.build_graph(ROOT, ["core", "devices", "app"])
    up = [str(e) for m, es in g.edges.items() if m.startswith("core.") for e in es
          if e.imported.split(".")[0] in ("devices", "app")]
    assert up == []


def _toml(value) -> str:
    return json.dumps(value) if not isinstance(value, bool) else str(value).lower()


def _planted_tree(tmp_path: Path, files: dict[str, str]) -> Path:
    """The project's contracts on a tree of empty layer packages plus ``files``."""
    cfg = _contracts(ROOT)
    lines = ["[tool.importlinter]"] + [f"{k} = {_toml(v)}" for k, v in cfg.items()
                                       if k != "contracts"]
    modules = set(cfg["root_packages"])
    for c in cfg["contracts"]:
        lines.append("[[tool.importlinter.contracts]]")
        lines += [f"{k} = {_toml(v)}" for k, v in c.items() if k != "ignore_imports"]
        for layer in c.get("layers", []):
            modules.update(x.strip() for x in layer.replace(":", "|").split("|"))
        modules.update(c.get("source_modules", []))
        modules.update(m for m in c.get("forbidden_modules", [])
                       if m.split(".")[0] in cfg["root_packages"])
    (tmp_path / "pyproject.toml").write_text("\n".join(lines) + "\n", encoding="utf-8")
    for m in modules:
        d = tmp_path.joinpath(*m.split("."))
        d.mkdir(parents=True, exist_ok=True)
        (d / "__init__.py").write_text("")
    for rel, text in files.items():
        (tmp_path / rel).write_text(text, encoding="utf-8")
    return tmp_path


def test_an_empty_tree_keeps_every_contract(tmp_path):
    n_broken, report = lint_imports.lint(_planted_tree(tmp_path, {}))
    assert n_broken == 0, report


def test_the_contract_catches_upward_qt_and_dynamic_imports(tmp_path):
    root = _planted_tree(tmp_path, {
        "core/io/bad.py": "import core.session\n",
        "devices/view.py": "import pyqtgraph\n",
        "core/far/relative.py": "from ..system_a import x\n",
        "core/geometry/late.py": "import importlib\n\ndef f():\n"
                                "    return importlib.import_module('core.cli')\n",
        "core/stats.py": "def f():\n    return __import__('PySide6.QtCore')\n",
        "core/cli/launch.py": "import importlib\nTABLE = {'gui': 'app'}\n\ndef f(k):\n"
                              "    return importlib.import_module(TABLE[k])\n",
        "core/near/plugin.py": "import importlib\n\ndef f(k):\n"
                               "    return importlib.import_module(f'devices.{k}')\n",
        "core/session/via.py": "import core.cli.launch\n",
        "devices/gui.py": "from app import window\n",
        "core/system_a/peek.py": "from core.far import survey\n",
    })
    n_broken, report = lint_imports.lint(root)
    assert n_broken == 4, report
    for chain in ("core.io.bad -> core.session",
                  "devices.view -> pyqtgraph",
                  "core.far.relative -> core.system_a",
                  "core.geometry.late -> core.cli (l.4, dynamic: literal name)",
                  "core.stats -> PySide6 (l.2, dynamic: literal name)",
                  "core.cli.launch -> app (l.2, dynamic: name from a string, call at l.5)",
                  "core.near.plugin -> devices (l.4, dynamic: f-string prefix)",
                  "devices.gui -> app (l.1)",
                  "core.system_a.peek -> core.far (l.1)",
                  # a chain through another module counts
                  "core.session.via -> core.cli.launch -> app"):
        assert chain in report, chain
