"""Regenerate the reference outputs with this tree and compare them with a baseline.

    python tools/compare_baseline.py [--baseline /work/baseline] [--out DIR] [--tol 1e-12]

The baseline holds the outputs of the code before a restructure (issue 9): ``demo beams``,
``simulate beams|far|near|segmented --seed 3``, ``track`` on the segmented set (directory
and session) and ``report`` on three sessions.  This script runs the same commands with
the tree it lives in and compares every file the baseline holds:

* CSV: headers and text fields exactly, numbers to ``tol`` (|a - b| <= tol * max(1, |a|));
* JSON: the same, recursively;
* ``.npy`` and HDF5 sessions: every dataset and attribute (numbers to ``tol``, strings
  exactly), ignoring what differs from run to run (uuid, times, host, pid, paths);
* text (stdout, reports): exactly, after replacing the output paths and dropping the
  lines or fields that hold times and session ids.

Prints one line per compared file and a summary; exit 1 when anything differs.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
#: HDF5 entries that legitimately change between runs
H5_VOLATILE = ("uuid", "start_time", "end_time", "stop_time", "file_time", "host", "pid",
               "derived_from", "replay_seconds",
               "user", "python_version", "h5py_version", "hdf5_version", "numpy_version",
               "command", "source")
#: text lines that legitimately change between runs
TEXT_VOLATILE = re.compile(r"^(session id|start \(UTC\)|stop \(UTC\)|file |derived from)")
#: intended changes, reported as such: (file, baseline line, new line) patterns
EXPECTED = [
    # issue 9: every `simulate` kind records the command line it ran (before, the near and
    # segmented kinds recorded the short "simulate near" / "simulate segmented")
    ("seg_report.txt", r"^recorded by  .*: simulate segmented$",
     r"^recorded by  .*: posemeter simulate segmented -o \S+ --seed 3$"),
]
#: JSON keys not compared (set while comparing the in-memory demo's files: the counts of
#: optimiser evaluations and iterations follow the inputs' last digits)
SKIP_KEYS: tuple[str, ...] = ()
#: files whose numbers change with the in-memory demo (issue 9: it computes in memory
#: instead of reading back the CSV files it wrote, so its inputs are no longer rounded to
#: the files' 12 significant digits; the ill-conditioned iterative fits — Tsai's focal
#: length and k1, the ML homography — move in the 6th-7th digit): compared to this looser
#: relative tolerance (text: every number in the line, the rest exactly), reported as such
IN_MEMORY_DEMO = {"beams/attitude.csv": 1e-8, "beams/attitude_paper.csv": 1e-8,
                  "beams/summary.json": 1e-5, "beams/wall1_camera.json": 1e-5,
                  "beams/wall2_camera.json": 1e-5, "beams/session.h5": 1e-5,
                  "demo.stdout": 1e-5, "beams_report.txt": 1e-5}
#: a number in a text line (compared by value in the in-memory demo's text files)
NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


class Diff:
    def __init__(self, tol: float):
        self.tol, self.max_abs, self.problems, self.expected = tol, 0.0, [], []

    def num(self, a: float, b: float, where: str) -> None:
        if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
            return
        d = abs(a - b)
        if not math.isfinite(d):
            if a != b:
                self.problems.append(f"{where}: {a!r} != {b!r}")
            return
        self.max_abs = max(self.max_abs, d / max(1.0, abs(a)))
        if d > self.tol * max(1.0, abs(a)):
            self.problems.append(f"{where}: {a!r} != {b!r} (diff {d:.3g})")

    def arrays(self, a, b, where: str) -> None:
        a, b = np.asarray(a), np.asarray(b)
        if a.shape != b.shape:
            self.problems.append(f"{where}: shape {a.shape} != {b.shape}")
            return
        if a.dtype.kind in "fciub" and b.dtype.kind in "fciub":
            a64, b64 = a.astype(complex if "c" in a.dtype.kind + b.dtype.kind else float), \
                b.astype(complex if "c" in a.dtype.kind + b.dtype.kind else float)
            same_nan = np.isnan(a64) & np.isnan(b64)
            d = np.where(same_nan, 0, np.abs(a64 - b64))
            scale = np.maximum(1.0, np.nan_to_num(np.abs(a64), nan=1.0))
            rel = np.where(np.isfinite(d), d / scale, np.where(a64 == b64, 0, np.inf))
            if rel.size:
                m = float(np.max(rel))
                self.max_abs = max(self.max_abs, m if math.isfinite(m) else 0)
                if not m <= self.tol:
                    k = int(np.argmax(rel))
                    self.problems.append(f"{where}: element {k} {a64.ravel()[k]!r} != "
                                         f"{b64.ravel()[k]!r} (rel {m:.3g})")
        elif not np.array_equal(a, b):
            self.problems.append(f"{where}: differs")


def _cell(x: str):
    try:
        return float(x)
    except ValueError:
        return x


def compare_csv(a: Path, b: Path, d: Diff) -> None:
    ra = list(csv.reader(l for l in a.read_text().splitlines() if not l.startswith("#")))
    rb = list(csv.reader(l for l in b.read_text().splitlines() if not l.startswith("#")))
    if len(ra) != len(rb) or (ra and ra[0] != rb[0]):
        d.problems.append(f"{b.name}: {len(ra)} rows / header {ra[:1]} vs {len(rb)} / {rb[:1]}")
        return
    for i, (x, y) in enumerate(zip(ra[1:], rb[1:]), 2):
        for j, (p, q) in enumerate(zip(x, y)):
            p, q = _cell(p), _cell(q)
            if isinstance(p, float) and isinstance(q, float):
                d.num(p, q, f"{b.name}:{i}:{ra[0][j]}")
            elif p != q:
                d.problems.append(f"{b.name}:{i}:{ra[0][j]}: {p!r} != {q!r}")


def _json_walk(a, b, where: str, d: Diff, paths) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            d.problems.append(f"{where}: keys {sorted(set(a) ^ set(b))} differ")
        for k in set(a) & set(b):
            if k not in ("seconds",) + SKIP_KEYS:   # wall-clock time of the run
                _json_walk(a[k], b[k], f"{where}.{k}", d, paths)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            d.problems.append(f"{where}: length {len(a)} != {len(b)}")
        for i, (x, y) in enumerate(zip(a, b)):
            _json_walk(x, y, f"{where}[{i}]", d, paths)
    elif isinstance(a, (int, float)) and isinstance(b, (int, float)) and \
            not isinstance(a, bool) and not isinstance(b, bool):
        d.num(float(a), float(b), where)
    elif isinstance(a, str) and isinstance(b, str):
        if _norm(a, paths) != _norm(b, paths):
            d.problems.append(f"{where}: {a!r} != {b!r}")
    elif a != b:
        d.problems.append(f"{where}: {a!r} != {b!r}")


def compare_json(a: Path, b: Path, d: Diff, paths) -> None:
    _json_walk(json.loads(a.read_text()), json.loads(b.read_text()), b.name, d, paths)


def compare_h5(a: Path, b: Path, d: Diff, paths) -> None:
    import h5py

    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        na, nb = [], []
        fa.visit(na.append)
        fb.visit(nb.append)
        if na != nb:
            d.problems.append(f"{b.name}: entries differ: {sorted(set(na) ^ set(nb))[:8]}")
        for name in ["/"] + [n for n in na if n in set(nb)]:
            if name.split("/")[-1] in H5_VOLATILE:
                continue
            oa, ob = fa[name], fb[name]
            for k in set(oa.attrs) | set(ob.attrs):
                if k in H5_VOLATILE:
                    continue
                if k not in oa.attrs or k not in ob.attrs:
                    d.problems.append(f"{b.name}:{name}@{k}: only in one file")
                    continue
                va, vb = oa.attrs[k], ob.attrs[k]
                if isinstance(va, (str, bytes)) or isinstance(vb, (str, bytes)):
                    if va != vb:
                        d.problems.append(f"{b.name}:{name}@{k}: {va!r} != {vb!r}")
                else:
                    d.arrays(va, vb, f"{b.name}:{name}@{k}")
            if isinstance(oa, h5py.Dataset):
                va, vb = oa[()], ob[()]
                if isinstance(va, bytes) or (isinstance(va, np.ndarray) and va.dtype.kind in "SOU"):
                    va = va.decode() if isinstance(va, bytes) else va
                    vb = vb.decode() if isinstance(vb, bytes) else vb
                    if isinstance(va, str) and oa.attrs.get("content_type") == "application/json":
                        _json_walk(json.loads(va), json.loads(vb), f"{b.name}:{name}", d, paths)
                    elif isinstance(va, str):
                        if _norm(va, paths) != _norm(vb, paths):
                            d.problems.append(f"{b.name}:{name}: {va[:60]!r} != {vb[:60]!r}")
                    elif not np.array_equal(va, vb):
                        d.problems.append(f"{b.name}:{name}: strings differ")
                else:
                    d.arrays(va, vb, f"{b.name}:{name}")


def _norm(text: str, paths) -> str:
    for old, new in paths:
        text = text.replace(old, new)
    text = re.sub(r"\(\d+\.\d s\)", "(N s)", text)            # run time of the demo
    text = re.sub(r"\d+(\.\d+)?x real time.*", "", text)        # replay speed
    return text


def _text_numbers(la: list[str], lb: list[str], d: Diff, name: str) -> None:
    """Lines equal but for their numbers, which are compared to ``d.tol``: equal lines
    are replaced in ``la`` by their counterpart in ``lb``."""
    for i, (x, y) in enumerate(zip(la, lb)):
        if x != y and NUMBER.sub("#", x) == NUMBER.sub("#", y):
            before = len(d.problems)
            for p, q in zip(NUMBER.findall(x), NUMBER.findall(y)):
                d.num(float(p), float(q), f"{name}:{i + 1}")
            if len(d.problems) == before:
                la[i] = y


def compare_text(a: Path, b: Path, d: Diff, paths, numbers: bool = False) -> None:
    la = [_norm(x, paths) for x in a.read_text().splitlines() if not TEXT_VOLATILE.match(x)]
    lb = [_norm(x, paths) for x in b.read_text().splitlines() if not TEXT_VOLATILE.match(x)]
    for name, old, new in EXPECTED:
        if name == b.name:
            for i, (x, y) in enumerate(zip(la, lb)):
                if re.match(old, x) and re.match(new, y):
                    d.expected.append(f"{name}:{i + 1}: {x!r} -> {y!r}")
                    la[i] = lb[i]
    if numbers:
        _text_numbers(la, lb, d, b.name)
    if la != lb:
        for i, (x, y) in enumerate(zip(la, lb)):
            if x != y:
                d.problems.append(f"{b.name}:{i + 1}: {x!r} != {y!r}")
                break
        else:
            d.problems.append(f"{b.name}: {len(la)} lines != {len(lb)}")


def compare_file(a: Path, b: Path, tol: float, paths, numbers: bool = False) -> Diff:
    d = Diff(tol)
    if not b.exists():
        d.problems.append(f"{b}: missing")
        return d
    suf = a.suffix.lower()
    if suf == ".csv":
        compare_csv(a, b, d)
    elif suf == ".json":
        compare_json(a, b, d, paths)
    elif suf in (".h5", ".hdf5"):
        compare_h5(a, b, d, paths)
    elif suf == ".npy":
        d.arrays(np.load(a), np.load(b), b.name)
    else:
        compare_text(a, b, d, paths, numbers)
    return d


def _posemeter() -> list[str]:
    """The command as the console script runs it (``argv[0]`` is recorded in sessions)."""
    entry = "app.cli" if (ROOT / "app" / "cli.py").exists() else "core.cli.main"
    return [sys.executable, "-c", f"import sys; sys.argv[0] = 'posemeter'; "
            f"from {entry} import main_exit; main_exit()"]


def regenerate(base: Path, out: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT), QT_QPA_PLATFORM="offscreen")
    pm = _posemeter()

    def run(args, stdout=None):
        r = subprocess.run(pm + args, cwd=ROOT, env=env, capture_output=True, text=True)
        if r.returncode not in (0,):
            print(f"posemeter {' '.join(args)}: exit {r.returncode}\n{r.stderr}", file=sys.stderr)
        if stdout:
            (out / stdout).write_text(r.stdout)
        return r

    run(["demo", "beams", "-o", str(out / "beams")], "demo.stdout")
    for kind in ("beams", "far", "near", "segmented"):
        run(["simulate", kind, "-o", str(out / f"sim_{kind}"), "--seed", "3"])
    seg = out / "sim_segmented"
    run(["track", str(seg), "-o", str(out / "track_dir.csv")])
    run(["track", str(seg / "session.h5"), "-o", str(out / "track_sess.csv")])
    run(["report", str(base / "acq" / "session.h5")], "acq_report.txt")
    run(["report", str(seg / "session.h5")], "seg_report.txt")
    run(["report", str(out / "beams" / "session.h5")], "beams_report.txt")
    if (base / "replay_beams.h5").exists():   # replay of the baseline's own demo session
        (out / "replay_beams.h5").unlink(missing_ok=True)
        run(["replay", str(base / "beams" / "session.h5"), "-o", str(out / "replay_beams.h5")])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", default="/work/baseline")
    ap.add_argument("--out", help="where to regenerate (default: a temporary directory)")
    ap.add_argument("--tol", type=float, default=1e-12)
    ap.add_argument("--no-run", action="store_true", help="compare an existing --out")
    a = ap.parse_args(argv)
    base = Path(a.baseline)
    out = Path(a.out or tempfile.mkdtemp(prefix="posemeter-compare-"))
    out.mkdir(parents=True, exist_ok=True)
    if not a.no_run:
        regenerate(base, out)
    paths = [(str(out), "<OUT>"), (str(base), "<OUT>")]
    files = ["demo.stdout", "track_dir.csv", "track_sess.csv", "acq_report.txt",
             "seg_report.txt", "beams_report.txt"]
    if (base / "replay_beams.h5").exists():
        files.append("replay_beams.h5")
    for sub in ("beams", "sim_beams", "sim_far", "sim_near", "sim_segmented"):
        files += sorted(str(p.relative_to(base)) for p in (base / sub).rglob("*") if p.is_file())
    bad = 0
    worst = worst_demo = 0.0
    for rel in files:
        d = compare_file(base / rel, out / rel, a.tol, paths)
        if d.problems and rel in IN_MEMORY_DEMO:
            global SKIP_KEYS
            SKIP_KEYS = ("evaluations", "iterations")
            d = compare_file(base / rel, out / rel, IN_MEMORY_DEMO[rel], paths, numbers=True)
            SKIP_KEYS = ()
            if not d.problems:
                d.expected.append(f"in-memory demo: numbers equal to {d.max_abs:.1e} "
                                  f"(tolerance {IN_MEMORY_DEMO[rel]:g}), not {a.tol:g}")
                worst_demo = max(worst_demo, d.max_abs)
                print(f"{rel:<40} equal to {d.max_abs:.1e}: intended (in-memory demo)")
                continue
        status = "identical" if not d.problems and d.max_abs == 0 else \
            (f"equal to {d.max_abs:.1e}" if not d.problems else "DIFFERS")
        worst = max(worst, d.max_abs)
        if d.expected and not d.problems:
            status += " but for intended changes"
        print(f"{rel:<40} {status}")
        for p in d.expected:
            print(f"    intended: {p}")
        for p in d.problems[:5]:
            print(f"    {p}")
        bad += bool(d.problems)
    print(f"{len(files)} files compared with {out}: {len(files) - bad} equal (largest relative "
          f"difference {worst:.2e}, tolerance {a.tol:g}; in-memory demo files "
          f"{worst_demo:.2e}), {bad} differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
