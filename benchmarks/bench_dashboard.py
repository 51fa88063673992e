"""The dashboard's display frame: GUI-thread CPU per frame, paints, and how long one frame
holds the event loop (issue 13).

A System B dashboard (1400 × 860, offscreen) holds 20 s of near-segment samples (50 per
second, position, attitude and their errors, tilt sensor) and gets one new sample per
frame, 50 frames a second of device time, as in the window.  Measured per frame: the GUI
thread's CPU (refresh + every paint it caused, ``time.thread_time``), the plots' paint
events, and the longest stretch the event loop was held without handling a 1 ms probe
timer.  Frames where the time axis stepped (about every 1/25 of the span) are counted
apart: they redraw every axis.

Compared in the same run: the same five plots made the obvious pyqtgraph way
(``PlotWidget.plot`` data items, auto range, the whole ring handed to ``setData`` at
every frame, x-linked).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

RATE = 50.0        # samples per second of device time (one per frame)
FPS = 50.0         # display frames per second of device time
PREFILL_S = 20.0
SIZE = (1400, 860)


def _samples(t, t0, rng):
    k, r = len(t), t - t0
    pos = np.column_stack([np.sin(r) * 100, np.cos(r) * 50, 3000 + 10 * r])
    att = np.column_stack([np.sin(r), np.cos(r), r * 0]) * 0.01
    return {"segment": "near", "t": t, "pos": pos + rng.normal(0, .1, (k, 3)), "att": att,
            "pos_err": rng.normal(0, .1, (k, 3)), "att_err_tilt": rng.normal(0, 1e-4, (k, 3)),
            "att_err_truth": rng.normal(0, 1e-4, (k, 3))}


class _Probe:
    """A 1 ms timer: the longest gap between its ticks is the longest the loop was held."""

    def __init__(self):
        from PySide6.QtCore import Qt, QTimer
        self.last = None
        self.worst = 0.0
        self.timer = QTimer()
        self.timer.setTimerType(Qt.PreciseTimer)
        self.timer.setInterval(1)
        self.timer.timeout.connect(self._tick)

    def _tick(self):
        now = time.perf_counter()
        if self.last is not None:
            self.worst = max(self.worst, now - self.last)
        self.last = now

    def start(self):
        self.last, self.worst = None, 0.0
        self.timer.start()

    def stop(self) -> float:
        self.timer.stop()
        return self.worst


def _run_frames(app, frame, n_frames: int, paints, split: bool = True) -> dict:
    """Per frame: CPU, paints, longest hold of the loop; split by time step or not."""
    from app.pacing import run_events
    probe = _Probe()
    rows = []
    for _ in range(n_frames):
        paints[0] = 0
        probe.start()
        run_events(0.003)                        # the probe ticking before the frame
        c0 = time.thread_time()
        step = frame()
        run_events(0.030)                        # the frame's paints (and pieces) run
        cpu = time.thread_time() - c0
        rows.append((cpu, paints[0], probe.stop(), step))
    r = np.array(rows, float)
    out = {}
    kinds = (("other", r[:, 3] == 0), ("time step", r[:, 3] > 0)) if split else \
        (("all", r[:, 3] == r[:, 3]),)
    for name, sel in kinds:
        x = r[sel]
        if len(x):
            out[name] = {"n": len(x), "cpu_med": 1e3 * np.median(x[:, 0]),
                         "cpu_max": 1e3 * x[:, 0].max(), "paints": x[:, 1].mean(),
                         "hold_med": 1e3 * np.median(x[:, 2]), "hold_max": 1e3 * x[:, 2].max()}
    return out


def _paint_counter(views):
    from PySide6.QtCore import QEvent, QObject
    count = [0]

    class Watch(QObject):
        def eventFilter(self, obj, ev):            # noqa: N802 - Qt's name
            if ev.type() == QEvent.Paint:
                count[0] += 1
            return False

    w = Watch()
    for v in views:
        v.viewport().installEventFilter(w)
    return count, w


def _posemeter(app, n_frames: int, sliced: bool) -> dict:
    import app.plotstyle as ps
    from app.dashboard import Dashboard
    from app.qtbridge import Bridge
    t0 = time.time()
    rng = np.random.default_rng(1)
    d = Dashboard(Bridge(), simulated=True)
    d.resize(*SIZE)
    d.show()
    d.clear(t_start=t0)
    d.running = True
    n = int(PREFILL_S * RATE)
    t = t0 + np.arange(n) / RATE
    d.add_sample(_samples(t, t0, rng))
    d.add_tilt({"t": t, "pitch": np.zeros(n), "roll": np.zeros(n)})
    plots = (d.w_pos, d.w_perr, d.w_perr_z, d.w_att, d.w_aerr)
    paints, _w = _paint_counter(plots)
    moved = [False]
    orig = ps.LiveCurves.follow

    def follow(self, lo, hi, **kw):
        r = orig(self, lo, hi, **kw)
        moved[0] |= r
        return r

    ps.LiveCurves.follow = follow
    clock = [n / RATE]

    def frame():
        nonlocal n
        moved[0] = False
        clock[0] += 1.0 / FPS
        k = int(clock[0] * RATE) - n
        if k > 0:
            tt = t0 + (n + np.arange(k)) / RATE
            n += k
            d.add_sample(_samples(tt, t0, rng))
            d.add_tilt({"t": tt, "pitch": np.zeros(k), "roll": np.zeros(k)})
        d.refresh(sliced=sliced)
        return moved[0]

    for _ in range(10):
        frame()
        app.processEvents()
    try:
        return _run_frames(app, frame, n_frames, paints)
    finally:
        ps.LiveCurves.follow = orig
        d.close()
        d.deleteLater()


def _pyqtgraph_default(app, n_frames: int) -> dict:
    """Five x-linked PlotWidgets with ``plot()`` items and auto range, the whole ring
    (20 s and growing, as the dashboard's rings) handed over at every frame."""
    import pyqtgraph as pg
    from PySide6.QtWidgets import QGridLayout, QWidget
    rng = np.random.default_rng(1)
    t0 = time.time()
    top = QWidget()
    grid = QGridLayout(top)
    plots = [pg.PlotWidget() for _ in range(5)]
    for i, w in enumerate(plots):
        w.setBackground("w")
        w.showGrid(x=True, y=True, alpha=0.25)
        grid.addWidget(w, i // 2, i % 2)
        if i:
            w.setXLink(plots[0])
    ncurves = (3, 2, 1, 5, 3)
    colors = ("#d62728", "#2ca02c", "#1f77b4", "#d62728", "#1f77b4")
    curves = [[w.plot(pen=pg.mkPen(colors[j], width=1)) for j in range(k)]
              for w, k in zip(plots, ncurves)]
    top.resize(*SIZE)
    top.show()
    n = int(PREFILL_S * RATE)
    rows = [np.column_stack([(np.arange(n) / RATE)] + [rng.normal(0, 1, n)] * 6)]
    paints, _w = _paint_counter(plots)
    clock = [n / RATE]

    def frame():
        nonlocal n
        clock[0] += 1.0 / FPS
        k = int(clock[0] * RATE) - n
        if k > 0:
            s = _samples(t0 + (n + np.arange(k)) / RATE, t0, rng)
            rows.append(np.column_stack([(n + np.arange(k)) / RATE, s["pos"][:, :2],
                                         s["pos_err"], s["att"][:, :1]]))
            n += k
        data = np.concatenate(rows)
        x = data[:, 0]
        for cs in curves:
            for j, c in enumerate(cs):
                c.setData(x, data[:, 1 + j % 6])
        return False                     # its axes move at every frame: no time steps

    for _ in range(10):
        frame()
        app.processEvents()
    try:
        return _run_frames(app, frame, n_frames, paints, split=False)
    finally:
        top.close()
        top.deleteLater()


def run(n_frames: int = 400) -> str:
    from PySide6.QtWidgets import QApplication
    app = QApplication.instance() or QApplication([])
    load0 = os.getloadavg()[0]
    res = [("posemeter dashboard, frame drawn at once (`refresh()`)", _posemeter(app, n_frames, False)),
           ("posemeter dashboard, one plot per turn of the loop (`refresh(sliced=True)`, the window's)",
            _posemeter(app, n_frames, True)),
           ("pyqtgraph defaults (plot items, auto range, whole ring per frame)",
            _pyqtgraph_default(app, n_frames))]
    load1 = os.getloadavg()[0]
    lines = ["## Dashboard display frame (`benchmarks/bench_dashboard.py`)", "",
             f"{__doc__.split(chr(10) + chr(10))[1]}", "",
             f"{n_frames} frames per variant; load average {load0:.1f} → {load1:.1f}. "
             "CPU: the GUI thread's per frame (ms); hold: the longest time the event loop "
             "handled nothing else during the frame (ms).", "",
             "| variant | frames | CPU median / max (ms) | paints per frame | hold median / max (ms) |",
             "|---|---|---:|---:|---:|"]
    base = res[2][1].get("all", {}).get("cpu_med")
    for name, r in res:
        for kind in ("other", "time step", "all"):
            x = r.get(kind)
            if not x:
                continue
            lines.append(f"| {name}, {kind} frames | {x['n']} | {x['cpu_med']:.1f} / "
                         f"{x['cpu_max']:.1f} | {x['paints']:.1f} | {x['hold_med']:.1f} / "
                         f"{x['hold_max']:.1f} |")
    ours = res[1][1].get("other", {}).get("cpu_med")
    if base and ours:
        lines += ["", f"CPU per ordinary frame, pyqtgraph defaults / posemeter: "
                      f"{base / ours:.1f}×."]
    return "\n".join(lines)


if __name__ == "__main__":
    print(run(int(sys.argv[1]) if len(sys.argv) > 1 else 400))
