"""Timing of the application on a rig: ``python -m app.measure [RIG] [--seconds N]``.

Opens the main window offscreen, presses Start and, for ``--seconds`` (default 12),
measures what an operator sees:

* **latency**: for every dashboard sample, from its device time stamp to the moment
  the dashboard's position plot (System A: its attitude plot) was *painted* with it (a paint-event filter on the
  plot's viewport: the first paint after the display refresh that drew the sample);
  median and p99 over every sample;
* **display**: paints of the position plot per second;
* **stalls**: event-loop stalls of the GUI thread over 50 ms (a 10 ms timer whose
  ticks come more than 50 ms late), and the longest one;
* **skipped**: measurement batches the pipelines skipped because they fell behind
  (``subscriber.*.dropped_batches``, and the items in them);
* CPU seconds of the GUI process and, with the worker, of the worker process.

``--inprocess`` runs the acquisition in the GUI's interpreter (the application before
issue 13), for the before/after table in docs/benchmarks.md.  ``--profile FILE``
profiles every thread (``app.profiling``) of the GUI process into ``FILE`` and of the
worker into ``FILE.worker`` and prints the top entries of each.  ``--record FILE``
records a session meanwhile and reports its rows.

The last line is, for scripts::

    measure: skipped N, latency median X ms, p99 Y ms, display Z fps, stalls K
"""

from __future__ import annotations

import argparse
import os
import resource
import time

STALL_MS = 50.0
TICK_MS = 10


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m app.measure")
    ap.add_argument("rig", nargs="?", default=None)
    ap.add_argument("--seconds", type=float, default=12.0)
    ap.add_argument("--inprocess", action="store_true",
                    help="acquisition in the GUI process (the application before issue 13)")
    ap.add_argument("--profile", default=None, help="write cProfile stats of every thread")
    ap.add_argument("--record", default=None, help="record a session meanwhile")
    ap.add_argument("--top", type=int, default=20, help="profile entries printed")
    args = ap.parse_args(argv)
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    import numpy as np
    from PySide6.QtCore import QEvent, QEventLoop, QObject, QTimer
    from PySide6.QtWidgets import QApplication

    from app import profiling
    from app.main import MainWindow
    app = QApplication.instance() or QApplication([])
    load0 = os.getloadavg()
    if args.profile:
        profiling.start()

    def spin(s: float) -> None:
        end = time.time() + s
        while time.time() < end:
            app.processEvents(QEventLoop.AllEvents, 50)

    t0 = time.time()
    kw = {"worker": False} if args.inprocess else {
        "worker_options": {"profile": args.profile + ".worker", "close_timeout_s": 30.0}
        if args.profile else {}}
    w = MainWindow(args.rig, **kw)
    w.show()
    spin(0.2)
    print(f"window open (twins started): {time.time() - t0:.2f} s"
          f"   [{'in-process' if args.inprocess else 'worker process'}]")

    # ---------------------------------------------------------------- instrumentation
    received: list[np.ndarray] = []       # sample times delivered, not yet refreshed
    drawn: list[np.ndarray] = []          # refreshed, not yet painted
    lat: list[np.ndarray] = []
    paints: list[float] = []
    # System B: the dashboard's samples and position plot; System A: its dashboard's
    # attitude samples ("beams") and attitude plot
    sysa = getattr(w, "system_a", None)
    dash = sysa if sysa is not None else w.dashboard
    plot = sysa.att_plot if sysa is not None else dash.w_pos
    kind = "beams" if sysa is not None else "sample"
    # the stages of the latency: in the GUI process (the worker's reader thread), on the
    # GUI thread (bridge delivery), handed to the curves (refresh), painted
    stage: dict[str, list] = {"GUI process": [], "GUI thread": [], "refresh": []}

    def on_sample(s) -> None:
        t = np.asarray(s["t"], float).ravel()
        received.append(t)
        stage["GUI thread"].append(time.time() - t)

    w.bridge.on(kind, on_sample)
    if hasattr(w.acq, "post"):
        orig_post = w.acq.post

        def post(k, payload, *a, **kw):
            if k == kind:
                stage["GUI process"].append(time.time() - np.asarray(payload["t"], float))
            orig_post(k, payload, *a, **kw)

        w.acq.post = post
    orig_refresh = dash.refresh

    def refresh() -> None:
        orig_refresh()
        if received:
            now = time.time()
            stage["refresh"].extend(now - r for r in received)
            drawn.extend(received)
            received.clear()

    dash.refresh = refresh                     # the window's timer calls it by attribute

    class PaintWatch(QObject):
        def eventFilter(self, obj, ev):        # noqa: N802 - Qt's name
            if ev.type() == QEvent.Paint:
                now = time.time()
                paints.append(now)
                if drawn:
                    lat.append(now - np.concatenate(drawn))
                    drawn.clear()
            return False

    watch = PaintWatch()
    plot.viewport().installEventFilter(watch)
    ticks: list[float] = []
    tick = QTimer()
    tick.setInterval(TICK_MS)
    tick.timeout.connect(lambda: ticks.append(time.monotonic()))

    if args.record:
        w.record_path.setText(args.record)
        w.record_box.setChecked(True)
    from app.worker import _proc_cpu_s
    if hasattr(w.acq, "twin_cpu_s"):
        twin_cpu = w.acq.twin_cpu_s
    else:
        srv = getattr(w.acq.rig, "_server", None)
        twin_cpu = (lambda: _proc_cpu_s(srv.proc.pid)) if srv is not None else (lambda: 0.0)
    cpu0 = _cpu_s()
    tcpu0 = twin_cpu()
    wcpu0 = w.acq.worker_cpu_s() if hasattr(w.acq, "worker_cpu_s") else None
    if args.profile:
        profiling.reset()                      # the GUI's profile: from Start on
    t0 = time.time()
    w.start()
    tick.start()
    first = None
    while time.time() - t0 < args.seconds:
        spin(0.05)
        if first is None and dash.samples:
            first = time.time() - t0
    run_s = time.time() - t0
    tick.stop()
    cpu = _cpu_s() - cpu0
    tcpu = twin_cpu() - tcpu0
    wcpu = (w.acq.worker_cpu_s() - wcpu0) if wcpu0 is not None else None
    w._poll_stats()
    st = w.acq.stats()
    eng = st.get("engine", {})
    skipped_b = sum(int(v) for k, v in eng.items()
                    if k.startswith("subscriber.") and k.endswith(".dropped_batches"))
    skipped_i = sum(int(v) for k, v in eng.items()
                    if k.startswith("subscriber.") and k.endswith(".dropped_items"))
    print(f"first dashboard sample after {first if first is not None else float('nan'):.2f} s;"
          f" {dash.samples} samples in {run_s:.1f} s")
    a = np.concatenate(lat) * 1e3 if lat else np.array([np.nan])
    med, p90, p99 = (float(np.percentile(a, q)) for q in (50, 90, 99))
    print(f"latency device time -> painted: median {med:.0f} ms, p90 {p90:.0f} ms, "
          f"p99 {p99:.0f} ms, max {float(np.max(a)):.0f} ms ({len(a)} samples)")
    parts = [f"{k} {np.median(np.concatenate(v)) * 1e3:.0f}" for k, v in stage.items() if v]
    print("latency by stage (median ms from device time): " + ", ".join(parts)
          + f", painted {med:.0f}")
    pt = np.array(paints)
    pt = pt[pt >= t0 + 1.0]                     # after the first second
    fps = (len(pt) - 1) / (pt[-1] - pt[0]) if len(pt) > 1 else 0.0
    gaps = np.diff(ticks) * 1e3 - TICK_MS if len(ticks) > 1 else np.zeros(1)
    stalls = int(np.sum(gaps > STALL_MS))
    print(f"display: {fps:.1f} paints/s of the position plot; GUI-thread stalls > "
          f"{STALL_MS:.0f} ms: {stalls} (longest {float(gaps.max()):.0f} ms)")
    print(f"pipeline batches skipped: {skipped_b} ({skipped_i} items)")
    print(f"CPU: GUI process {cpu:.1f} s ({100 * cpu / run_s:.0f} % of one core)"
          + ("" if wcpu is None else
             f", worker process {wcpu:.1f} s ({100 * wcpu / run_s:.0f} % of one core)")
          + (f", twins' process {tcpu:.1f} s ({100 * tcpu / run_s:.0f} % of one core)"
             if tcpu > 0 else ""))
    render = sum(float(c.get("twin_render_s", 0) or 0) for k, c in st.items()
                 if k != "engine" and isinstance(c, dict))
    print(f"simulated twins: own process {tcpu:.1f} s ({100 * tcpu / run_s:.0f} % of one core);"
          f" camera twins rendering in the acquisition's process {render:.1f} s "
          f"({100 * render / run_s:.0f} % of one core, wall time)")
    print(w.status.text())
    print("bridge:", dict(w.bridge.stats))
    t1 = time.time()
    w.close()
    print(f"close: engine shutdown {w.close_stop_s:.3f} s, whole close {time.time() - t1:.3f} s")
    load1 = os.getloadavg()
    print("load average (1/5/15 min): " + " ".join(f"{x:.2f}" for x in load0) + " -> "
          + " ".join(f"{x:.2f}" for x in load1))
    if args.record:
        from core.session import read_session
        path = getattr(w, "last_recording", None) or args.record
        s = read_session(path, streams="1d")
        print(f"recording {path}: status {s.status}, "
              + ", ".join(f"{k} {v}" for k, v in sorted(s.n_samples.items())))
    if args.profile:
        pst = profiling.stop(args.profile)
        if pst is not None:
            print("\nprofile, GUI process (own time):")
            print(profiling.top(pst, args.top))
        wp = args.profile + ".worker"
        if not args.inprocess and os.path.exists(wp):
            import pstats
            print("profile, worker process (own time):")
            print(profiling.top(pstats.Stats(wp), args.top))
    print(f"measure: skipped {skipped_b}, latency median {med:.0f} ms, p99 {p99:.0f} ms, "
          f"display {fps:.0f} fps, stalls {stalls}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
