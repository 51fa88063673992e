"""The layering contract of ``pyproject.toml`` ``[tool.importlinter]``, checked without import-linter.

The contracts are written in import-linter's format (``layers`` and ``forbidden``, with
``ignore_imports``), so the real ``lint-imports`` reads the same table when it is installed; it is
not one of the project's packages, so this module checks them itself and also sees what a static
import graph misses: ``importlib.import_module(...)`` and ``__import__(...)`` calls. A call with a
literal name is an import of that module; a call with a computed name (``import_module(TABLE[k])``)
counts as an import of every module named by a string in the calling module (the table), and an
f-string counts as an import of the package of its literal prefix (``f"core.pipelines.{kind}"``
imports ``core.pipelines``).

Semantics (as import-linter's): a module belongs to a layer when it is the layer's module or below
it; a layer may import the layers below it, never those above; layers written ``a | b`` on one line
are independent (neither imports the other), ``a : b`` may import each other. A ``forbidden``
contract forbids every chain, direct or through other modules of the root packages, from a source
module to a forbidden one. External packages are one node each (``PySide6.QtCore`` is ``PySide6``).

    python tools/lint_imports.py [--root DIR]      # exit 0 when every contract is kept
"""

from __future__ import annotations

import argparse
import ast
import fnmatch
import sys
import tomllib
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Edge:
    importer: str
    imported: str
    line: int
    how: str = ""   # "" for an import statement, else "dynamic: ..."

    def __str__(self) -> str:
        how = f", {self.how}" if self.how else ""
        return f"{self.importer} -> {self.imported} (l.{self.line}{how})"


@dataclass
class Graph:
    modules: set[str] = field(default_factory=set)          # modules of the root packages
    edges: dict[str, list[Edge]] = field(default_factory=dict)

    def add(self, edge: Edge) -> None:
        if edge.importer != edge.imported:
            self.edges.setdefault(edge.importer, []).append(edge)

    def out(self, module: str) -> list[Edge]:
        return self.edges.get(module, [])


def _module_name(root: Path, path: Path) -> tuple[str, bool]:
    rel = path.relative_to(root).with_suffix("")
    is_pkg = rel.name == "__init__"
    parts = rel.parts[:-1] if is_pkg else rel.parts
    return ".".join(parts), is_pkg


def _strings(tree: ast.AST) -> list[tuple[int, str]]:
    return [(n.lineno, n.value) for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and isinstance(n.value, str)]


def _is_import_call(node: ast.Call) -> bool:
    f = node.func
    name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""
    return name in ("import_module", "__import__")


def build_graph(root: Path, root_packages: list[str]) -> Graph:
    g = Graph()
    files = []
    for pkg in root_packages:
        for path in sorted((root / pkg).rglob("*.py")):
            name, is_pkg = _module_name(root, path)
            g.modules.add(name)
            files.append((path, name, is_pkg))

    def resolve(name: str) -> str | None:
        """The node an imported name stands for: the deepest module of the root packages it
        names, or the top-level package of an external one."""
        if name.split(".")[0] not in root_packages:
            return name.split(".")[0]
        parts = name.split(".")
        while parts and ".".join(parts) not in g.modules:
            parts.pop()
        return ".".join(parts) if parts else None

    for path, module, is_pkg in files:
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        package = module if is_pkg else module.rpartition(".")[0]
        for node in ast.walk(tree):
            targets: list[tuple[str, str]] = []
            if isinstance(node, ast.Import):
                targets = [(a.name, "") for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")
                    up = up[:len(up) - (node.level - 1)]
                    base = ".".join([*up, base] if base else up)
                targets = [(f"{base}.{a.name}", "") for a in node.names]
            elif isinstance(node, ast.Call) and _is_import_call(node) and node.args:
                arg = node.args[0]
                if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                    targets = [(arg.value, "dynamic: literal name")]
                elif isinstance(arg, ast.JoinedStr):
                    head = arg.values[0] if arg.values else None
                    prefix = head.value if isinstance(head, ast.Constant) else ""
                    if prefix.rstrip("."):
                        targets = [(prefix.rstrip("."), "dynamic: f-string prefix")]
                else:
                    # a computed name: every module-like string of this module may be it
                    for line, s in _strings(tree):
                        if s.split(".")[0] in root_packages and s.replace(".", "").replace(
                                "_", "").isalnum():
                            g.add(Edge(module, resolve(s) or s, line,
                                       f"dynamic: name from a string, call at l.{node.lineno}"))
                    continue
            for name, how in targets:
                target = resolve(name)
                if target:
                    g.add(Edge(module, target, node.lineno, how))
    return g


def _members(g: Graph, prefixes: list[str]) -> set[str]:
    out = set()
    for m in g.modules | {e.imported for es in g.edges.values() for e in es}:
        if any(m == p or m.startswith(p + ".") for p in prefixes):
            out.add(m)
    return out


def _ignored(edge: Edge, patterns: list[str]) -> bool:
    for p in patterns:
        a, _, b = (x.strip() for x in p.partition("->"))
        if fnmatch.fnmatchcase(edge.importer, a) and fnmatch.fnmatchcase(edge.imported, b):
            return True
    return False


def _chains(g: Graph, sources: set[str], targets: set[str], ignore: list[str],
            through: set[str] | None = None) -> list[list[Edge]]:
    """The shortest chain from each source that reaches a target (one per source), walking
    only through modules of ``through`` (default: every module of the root packages)."""
    through = g.modules if through is None else through
    found = []
    for s in sorted(sources):
        prev: dict[str, Edge | None] = {s: None}
        queue = deque([s])
        hit = None
        while queue and hit is None:
            m = queue.popleft()
            for e in g.out(m):
                if _ignored(e, ignore) or e.imported in prev:
                    continue
                prev[e.imported] = e
                if e.imported in targets:
                    hit = e.imported
                    break
                if e.imported in through and e.imported not in sources:
                    queue.append(e.imported)
        if hit is not None:
            chain, m = [], hit
            while prev[m] is not None:
                chain.append(prev[m])
                m = prev[m].importer
            found.append(chain[::-1])
    return found


def check_forbidden(g: Graph, c: dict) -> list[list[Edge]]:
    return _chains(g, _members(g, c["source_modules"]), _members(g, c["forbidden_modules"]),
                   c.get("ignore_imports", []))


def check_layers(g: Graph, c: dict) -> list[list[Edge]]:
    layers = []
    for line in c["layers"]:
        independent = "|" in line
        names = [x.strip() for x in line.replace(":", "|").split("|")]
        layers.append((names, independent))
    broken = []
    ignore = c.get("ignore_imports", [])
    for i, (upper, _) in enumerate(layers):
        for lower, _ in layers[i + 1:]:
            broken += _chains(g, _members(g, lower), _members(g, upper), ignore)
    for names, independent in layers:
        if independent:
            for a in names:
                for b in names:
                    if a != b:
                        broken += _chains(g, _members(g, [a]), _members(g, [b]), ignore)
    return broken


CHECKS = {"layers": check_layers, "forbidden": check_forbidden}


def lint(root: Path = ROOT) -> tuple[int, str]:
    """(number of broken contracts, the report) for the contracts of ``root``/pyproject.toml."""
    cfg = tomllib.loads((root / "pyproject.toml").read_text(encoding="utf-8"))
    cfg = cfg["tool"]["importlinter"]
    g = build_graph(root, list(cfg["root_packages"]))
    lines, n_broken = [], 0
    contracts = cfg.get("contracts", [])
    details = []
    for c in contracts:
        if c["type"] not in CHECKS:
            raise ValueError(f"pyproject.toml: contract {c.get('id')!r}: type {c['type']!r} is not "
                             f"checked here (known: {', '.join(CHECKS)})")
        chains = CHECKS[c["type"]](g, c)
        lines.append(f"{c['name']} {'BROKEN' if chains else 'KEPT'}")
        if chains:
            n_broken += 1
            details.append(f"\n{c['name']}\n" + "\n".join(
                "  " + " -> ".join([ch[0].importer] + [e.imported for e in ch]) + "\n" +
                "\n".join(f"    {e}" for e in ch) for ch in chains))
    n_edges = sum(len(v) for v in g.edges.values())
    head = f"Analyzed {len(g.modules)} modules, {n_edges} imports."
    tail = f"Contracts: {len(contracts) - n_broken} kept, {n_broken} broken."
    return n_broken, "\n".join([head, *lines, *details, "", tail])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", type=Path, default=ROOT, help="tree with pyproject.toml")
    args = ap.parse_args(argv)
    n_broken, report = lint(args.root)
    print(report)
    return 1 if n_broken else 0


if __name__ == "__main__":
    sys.exit(main())
