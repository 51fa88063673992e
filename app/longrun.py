"""A long run of the application on the simulated rig: ``python -m app.longrun [-m 10] DIR``.

Starts the window (offscreen unless a display is set), presses Start, and every
``--every`` seconds (60) saves a screenshot of the dashboard ``DIR/run_MMSS.png`` and a
row of figures: dashboard samples, frames delivered, losses (the status bar's
``drops``), pipeline batches skipped, events, the process's resident memory (MB) and
the ring buffers' fill.  Prints the table at the end and writes ``DIR/run.csv``.  Not
part of the test suite (it takes minutes); its figures are in docs/app.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

COLUMNS = ("t_s", "dashboard_samples", "frames", "drops", "pipeline_skipped", "events",
           "rss_mb", "pos_ring_rows", "pos_ring_total")


def rss_mb() -> float:
    """Resident set size of this process (MB), from /proc (Linux)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def _spin(app, seconds: float) -> None:
    from app.pacing import run_events
    run_events(seconds)


def run(out: Path, minutes: float, every_s: float, rig: str | None = None) -> list[dict]:
    from PySide6.QtWidgets import QApplication

    from app.main import MainWindow
    out.mkdir(parents=True, exist_ok=True)
    app = QApplication.instance() or QApplication(sys.argv[:1])
    w = MainWindow(rig)
    w.resize(1400, 860)
    w.show()
    w.start()
    rows: list[dict] = []
    t0 = time.time()
    k = 0
    try:
        while True:
            k += 1
            target = t0 + k * every_s
            _spin(app, max(0.0, target - time.time()))
            w._poll_stats()
            el = time.time() - t0
            rows.append({"t_s": round(el, 1), "dashboard_samples": w.dashboard.samples,
                         "frames": w.frames_delivered, "drops": w.frames_dropped,
                         "pipeline_skipped": w.pipeline_dropped, "events": w.n_events,
                         "rss_mb": round(rss_mb(), 1), "pos_ring_rows": w.dashboard.pos.n,
                         "pos_ring_total": w.dashboard.pos.total})
            w.dashboard.grab().save(str(out / f"run_{int(el) // 60:02d}{int(el) % 60:02d}.png"))
            print(" ".join(f"{c}={rows[-1][c]}" for c in COLUMNS), flush=True)
            if el >= minutes * 60 - 0.5:
                break
    finally:
        w.stop()
        w.shutdown()
    with open(out / "run.csv", "w") as f:
        f.write(",".join(COLUMNS) + "\n")
        for r in rows:
            f.write(",".join(str(r[c]) for c in COLUMNS) + "\n")
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m app.longrun", description=__doc__.split("\n")[0])
    ap.add_argument("out", help="folder for the screenshots and run.csv")
    ap.add_argument("-m", "--minutes", type=float, default=10.0)
    ap.add_argument("--every", type=float, default=60.0, help="seconds between screenshots")
    ap.add_argument("--rig", default=None, help="rig file (default: the simulated rig)")
    a = ap.parse_args(argv)
    if a.minutes <= 0 or a.every <= 0:
        ap.error("--minutes and --every must be positive")
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    run(Path(a.out), a.minutes, a.every, a.rig)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
