"""Check that two source trees give the same ``posemeter report`` for the same sessions.

Used when the report code is restructured: the text on stdout, the self-contained HTML page
and the PNG directory (``summary.txt`` and every figure) of each session are produced by both
trees and compared byte for byte; only the line naming the written report may differ (it
names the output path). A text baseline from elsewhere (``--text SESSION=FILE``) is compared
with the file path, session id and timestamps masked.

    git worktree add /tmp/base <commit>
    python tools/report_parity.py --base /tmp/base --new . S1.h5 S2.h5 ... [--text S1.h5=S1.txt]

With ``--html equivalent`` the HTML pages need not be byte-identical but equivalent: the same
plots (PNG bytes, titles, captions) in the same order, the same session facts, and every number
shown on the old page shown on the new one (to the old page's printed precision).

Exit 0 when everything matches; otherwise it prints the first differing lines and exits 1.
"""

from __future__ import annotations

import argparse
import bisect
import difflib
import html
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

#: what may differ between two runs on the same session file (masked before comparing)
MASKS = [(re.compile(r"^(file|session id|start \(UTC\)|stop \(UTC\)|recorded by)(\s+).*$", re.M),
          r"\1\2<masked>"),
         (re.compile(r"^report written: .*$", re.M), "report written: <path>"),
         (re.compile(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d(\.\d+)?Z"), "<time>")]


def mask(text: str) -> str:
    for rx, sub in MASKS:
        text = rx.sub(sub, text)
    return text


def run_report(tree: Path, session: str, out: Path) -> str:
    """``posemeter report SESSION -o out`` with ``tree`` first on the path; returns stdout."""
    env = dict(os.environ, PYTHONPATH=str(tree.resolve()), QT_QPA_PLATFORM="offscreen")
    p = subprocess.run([sys.executable, "-m", "core.cli.main", "report", session, "-o", str(out)],
                       cwd=tree, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"{tree}: report {session} failed ({p.returncode}):\n{p.stderr}")
    return p.stdout


FIGURE = re.compile(r"<figure><img alt='([^']*)' src='data:image/png;base64,([^']*)'>"
                    r"<figcaption>(.*?)</figcaption></figure>", re.S)
NUMBER = re.compile(r"(?<![\w.])[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?(?![\w])")
META = re.compile(r"<h2 id=session>Session</h2><table class=meta>(.*?)</table>", re.S)


def visible(page: str) -> str:
    """The page's words and numbers: no style sheet, no images, no tags."""
    page = re.sub(r"<style>.*?</style>", "", page, flags=re.S)
    page = FIGURE.sub("", page)
    return html.unescape(re.sub(r"<[^>]+>", " ", page))


def html_equivalent(old: str, new: str, what: str) -> list[str]:
    """Problems found when comparing two report pages for equivalence (empty: equivalent)."""
    out = []
    if FIGURE.findall(old) != FIGURE.findall(new):
        out.append(f"DIFFERS: {what}: the plots (PNG, title or caption, or their order)")
    if META.findall(old) != META.findall(new):
        out.append(f"DIFFERS: {what}: the session facts table")
    new_numbers = sorted(float(m.group()) for m in NUMBER.finditer(visible(new)))
    used = [False] * len(new_numbers)
    missing = []

    def tolerance(tok: str) -> float:          # half a unit of the old page's last digit
        dec = len(tok.split(".")[1]) if "." in tok and "e" not in tok.lower() else 0
        return 0.5 * 10.0 ** -dec * (1 + 1e-9) + 1e-12

    # the most precise numbers first, each to the nearest unused number of the new page
    for tok in sorted((m.group() for m in NUMBER.finditer(visible(old))), key=tolerance):
        v, tol = float(tok), tolerance(tok)
        lo = bisect.bisect_left(new_numbers, v - tol)
        hi = bisect.bisect_right(new_numbers, v + tol)
        free = [k for k in range(lo, hi) if not used[k]]
        if free:
            used[min(free, key=lambda k: abs(new_numbers[k] - v))] = True
        else:
            missing.append(tok)
    if missing:
        out.append(f"DIFFERS: {what}: {len(missing)} numbers of the old page not on the new one: "
                   + " ".join(missing[:30]))
    return out


def diff(a: str, b: str, what: str) -> list[str]:
    if a == b:
        return []
    d = list(difflib.unified_diff(a.splitlines(), b.splitlines(), "base", "new", lineterm="", n=1))
    return [f"DIFFERS: {what}"] + d[:40]


def compare(base: Path, new: Path, session: str, work: Path, html_mode: str) -> list[str]:
    problems = []
    outs = {}
    for name, tree in (("base", base), ("new", new)):
        d = work / name / Path(session).stem
        d.mkdir(parents=True, exist_ok=True)
        html = d / "report.html"
        text = run_report(tree, session, html)
        run_report(tree, session, d / "png")
        outs[name] = (mask(text), html.read_bytes(),
                      {p.name: p.read_bytes() for p in sorted((d / "png").iterdir())})
    (tb, hb, pb), (tn, hn, pn) = outs["base"], outs["new"]
    problems += diff(tb, tn, f"{session}: text on stdout")
    if html_mode == "identical" and hb != hn:
        problems += diff(hb.decode(), hn.decode(), f"{session}: HTML")
    elif html_mode == "equivalent":
        problems += html_equivalent(hb.decode(), hn.decode(), f"{session}: HTML")
    if sorted(pb) != sorted(pn):
        problems.append(f"DIFFERS: {session}: PNG files {sorted(pb)} vs {sorted(pn)}")
    for k in sorted(set(pb) & set(pn)):
        if pb[k] != pn[k]:
            problems.append(f"DIFFERS: {session}: {k} of the PNG directory")
    return problems


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sessions", nargs="+", metavar="SESSION.h5")
    ap.add_argument("--base", required=True, type=Path, help="source tree of the reference code")
    ap.add_argument("--new", default=Path("."), type=Path, help="source tree under test")
    ap.add_argument("--text", action="append", default=[], metavar="SESSION=FILE",
                    help="also compare the new text with a stored baseline (ids, times masked)")
    ap.add_argument("--html", choices=("identical", "equivalent"), default="identical",
                    help="how the HTML pages must agree (default: byte for byte)")
    a = ap.parse_args(argv)
    problems = []
    with tempfile.TemporaryDirectory() as tmp:
        for s in a.sessions:
            p = compare(a.base, a.new, s, Path(tmp), a.html)
            print(f"{'same' if not p else 'DIFFERENT'}: {s} (text, HTML {a.html}, PNG directory)")
            problems += p
        for item in a.text:
            s, _, f = item.partition("=")
            new = mask(run_report(a.new, s, Path(tmp) / "t.html"))
            old = mask(Path(f).read_text(encoding="utf-8"))
            new = "\n".join(x for x in new.splitlines() if not x.startswith("report written"))
            old = "\n".join(x for x in old.splitlines() if not x.startswith("report written"))
            p = diff(old, new, f"{s}: text against {f}")
            print(f"{'same' if not p else 'DIFFERENT'}: {s} against {f} (paths, ids, times masked)")
            problems += p
    print("\n".join(problems))
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
