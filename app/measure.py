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
records a session meanwhile (Stop is pressed before the window closes, so that it
ends as ``success``) and reports its rows.

The last line is, for scripts::

    measure: skipped N, latency median X ms, p99 Y ms, display Z fps, stalls K
"""

from __future__ import annotations

import argparse
import os
import resource
import time

import numpy as np

STALL_MS = 50.0
TICK_MS = 10


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


class EventTimes:
    """Every top-level event the GUI thread handles, timed (``--stalls``): what ran
    while the measure's 10 ms timer was late.  Timers are named (:meth:`name`), bridge
    deliveries by the kind delivered (:meth:`wrap_bridge`), Python's garbage collector
    by its generation (:meth:`watch_gc`)."""

    def __init__(self):
        self.events: list[tuple[float, float, str]] = []     # (start, end, label) monotonic
        self.cpu: list[float] = []                            # the GUI thread's CPU in each
        self.names: dict[int, str] = {}
        self.depth = 0
        self.kind: str | None = None           # the bridge kind being delivered
        self.gc: list[tuple[float, float, str]] = []
        self._gc_t0 = 0.0

    def name(self, obj, label: str) -> None:
        self.names[id(obj)] = label

    def label(self, obj, ev) -> str:
        n = self.names.get(id(obj))
        if n is not None:
            return n
        t = ev.type()
        tname = getattr(t, "name", str(t))
        if self.kind is not None:
            return f"bridge: {self.kind}"
        return f"{tname} → {type(obj).__name__}"

    def wrap_bridge(self, bridge) -> None:
        for kind, lst in bridge._handlers.items():
            lst[:] = [(tag, self._timed(kind, fn)) for tag, fn in lst]

    def _timed(self, kind, fn):
        def call(payload):
            self.kind = kind
            try:
                fn(payload)
            finally:
                self.kind = kind          # the event's label: the last kind it delivered
        return call

    def watch_gc(self) -> None:
        import gc
        gc.callbacks.append(self._gc_cb)

    def unwatch_gc(self) -> None:
        import gc
        if self._gc_cb in gc.callbacks:
            gc.callbacks.remove(self._gc_cb)

    def _gc_cb(self, phase, info) -> None:
        now = time.monotonic()
        if phase == "start":
            self._gc_t0 = now
        else:
            self.gc.append((self._gc_t0, now, f"gc generation {info.get('generation')}"))

    def report(self, ticks, tick_s: float, stall_s: float) -> str:
        """Per stall (a tick later than ``stall_s``), the longest event in it, else
        "nothing ran" (the thread was not scheduled or another thread held the GIL)."""
        if len(ticks) < 2:
            return "stalls: no ticks"
        ev = np.array([(a, b) for a, b, _ in self.events]) if self.events else np.zeros((0, 2))
        labels = [lab for _, _, lab in self.events]
        by: dict[str, list[float]] = {}
        at: dict[str, list[float]] = {}
        gaps = np.diff(ticks) - tick_s
        busy_total = 0.0
        for k in np.flatnonzero(gaps > stall_s):
            a, b = ticks[k], ticks[k + 1]
            inside = np.flatnonzero((ev[:, 1] > a) & (ev[:, 0] < b)) if len(ev) else []
            best, best_d, busy = "nothing ran (thread not scheduled, or GIL elsewhere)", 0.0, 0.0
            for i in inside:
                d = min(ev[i, 1], b) - max(ev[i, 0], a)
                busy += d
                if d > best_d:
                    best, best_d = labels[i], d
            for g0, g1, lab in self.gc:
                d = min(g1, b) - max(g0, a)
                if d > best_d:
                    best, best_d = lab, d
            if best_d < 0.5 * (b - a) and busy < 0.5 * (b - a):
                best = f"mostly waiting ({best} the longest)" if best_d > 0 else best
            busy_total += busy
            by.setdefault(best, []).append((b - a) * 1e3)
            at.setdefault(best, []).append(a - ticks[0])
        lines = ["stalls by what ran in them (count, longest ms; when, s after Start):"]
        for lab, v in sorted(by.items(), key=lambda kv: -len(kv[1])):
            when = " ".join(f"{x:.1f}" for x in at[lab][:8])
            lines.append(f"  {len(v):4d}  {max(v):6.0f}  {lab}  (at {when})")
        dur: dict[str, list[float]] = {}
        cpu: dict[str, float] = {}
        for (a, b, lab), c in zip(self.events, self.cpu):
            dur.setdefault(lab, []).append((b - a) * 1e3)
            cpu[lab] = cpu.get(lab, 0.0) + c * 1e3
        lines.append("events over 2 ms by total time (count, total ms, of it CPU ms, longest ms):")
        for lab, v in sorted(dur.items(), key=lambda kv: -sum(kv[1]))[:12]:
            lines.append(f"  {len(v):6d}  {sum(v):8.0f}  {cpu[lab]:8.0f}  {max(v):6.1f}  {lab}")
        gcd = [(b - a) * 1e3 for a, b, _ in self.gc]
        if gcd:
            lines.append(f"garbage collector: {len(gcd)} runs, {sum(gcd):.0f} ms in all, "
                         f"longest {max(gcd):.1f} ms")
        return "\n".join(lines)


def _timed_app(times: EventTimes):
    from PySide6.QtWidgets import QApplication

    class TimedApplication(QApplication):
        def notify(self, obj, ev):                  # noqa: N802 - Qt's name
            if times.depth:
                return super().notify(obj, ev)
            times.depth += 1
            times.kind = None
            t0, c0 = time.monotonic(), time.thread_time()
            try:
                return super().notify(obj, ev)
            finally:
                t1 = time.monotonic()
                times.depth -= 1
                if t1 - t0 > 0.002:
                    times.events.append((t0, t1, times.label(obj, ev)))
                    times.cpu.append(time.thread_time() - c0)

    return TimedApplication([])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m app.measure")
    ap.add_argument("rig", nargs="?", default=None)
    ap.add_argument("--seconds", type=float, default=12.0)
    ap.add_argument("--inprocess", action="store_true",
                    help="acquisition in the GUI process (the application before issue 13)")
    ap.add_argument("--profile", default=None, help="write cProfile stats of every thread")
    ap.add_argument("--record", default=None, help="record a session meanwhile")
    ap.add_argument("--top", type=int, default=20, help="profile entries printed")
    ap.add_argument("--stalls", action="store_true",
                    help="say what ran during each GUI-thread stall (every event timed)")
    args = ap.parse_args(argv)
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    from PySide6.QtCore import QEvent, QObject, QTimer
    from PySide6.QtWidgets import QApplication

    from app import profiling
    from app.main import MainWindow, settle_gc
    watch_events = None
    if args.stalls and QApplication.instance() is None:
        watch_events = EventTimes()
        _app = _timed_app(watch_events)          # kept alive: the application
    else:
        _app = QApplication.instance() or QApplication([])
    load0 = os.getloadavg()
    if args.profile:
        profiling.start()

    from app.pacing import run_events as spin

    t0 = time.time()
    kw = {"worker": False} if args.inprocess else {
        "worker_options": {"profile": args.profile + ".worker", "close_timeout_s": 30.0}
        if args.profile else {}}
    w = MainWindow(args.rig, **kw)
    w.show()
    spin(0.2)
    settle_gc()                                # as app.main.main does
    print(f"window open (twins started): {time.time() - t0:.2f} s"
          f"   [{'in-process' if args.inprocess else 'worker process'}]")

    # ---------------------------------------------------------------- instrumentation
    received: list[np.ndarray] = []       # sample times delivered, not yet refreshed
    drawn: list[np.ndarray] = []          # refreshed, not yet painted
    lat: list[np.ndarray] = []
    lat_at: list[float] = []                   # when each of them was painted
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

    def refresh(*a, **kw) -> None:
        orig_refresh(*a, **kw)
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
                    lat_at.append(now)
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
    th0 = None
    if watch_events is not None:
        watch_events.name(w.display_timer, "display timer (refresh)")
        watch_events.name(w.stats_timer, "stats timer (counters)")
        watch_events.name(tick, "measure's tick")
        watch_events.wrap_bridge(w.bridge)
        watch_events.watch_gc()
    if args.profile:
        profiling.reset()                      # the GUI's profile: from Start on
    t0 = time.time()
    tick.start()                               # before Start: a Start that blocks is a stall
    w.start()
    first = None
    while time.time() - t0 < args.seconds:
        spin(0.05)
        if first is None and dash.samples:
            first = time.time() - t0
        if th0 is None and time.time() - t0 > 1.0:      # the worker's threads, after Start
            th0 = dict((getattr(w.acq, "_worker_stats", None) or {}).get("threads_cpu_s")
                       or {}) or None
    run_s = time.time() - t0
    tick.stop()
    cpu = _cpu_s() - cpu0
    tcpu = twin_cpu() - tcpu0
    wcpu = (w.acq.worker_cpu_s() - wcpu0) if wcpu0 is not None else None
    w._poll_stats()
    # the recording's writer process lives from Record to Stop: all its CPU is this run's
    rcpu = w.acq.recorder_cpu_s() if hasattr(w.acq, "recorder_cpu_s") else 0.0
    # ... and the pipelines' own processes live from Start to Stop
    pcpu = w.acq.pipeline_cpu_s() if hasattr(w.acq, "pipeline_cpu_s") else 0.0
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
    parts = [f"{k} {np.median(np.concatenate(v)) * 1e3:.0f} / "
             f"{np.percentile(np.concatenate(v), 99) * 1e3:.0f}" for k, v in stage.items() if v]
    print("latency by stage (median / p99 ms from device time): " + ", ".join(parts)
          + f", painted {med:.0f} / {p99:.0f}")
    if lat:
        # where in the run the tail is (the simulated rig's motion differs from run to run)
        win = np.floor((np.repeat(lat_at, [len(x) for x in lat]) - t0) / 10.0)
        print("latency p99 by 10 s of the run (ms): " + " ".join(
            f"{np.percentile(a[win == k], 99):.0f}" for k in np.unique(win)))
    pt = np.array(paints)
    pt = pt[pt >= t0 + 1.0]                     # after the first second
    fps = (len(pt) - 1) / (pt[-1] - pt[0]) if len(pt) > 1 else 0.0
    gaps = np.diff(ticks) * 1e3 - TICK_MS if len(ticks) > 1 else np.zeros(1)
    stalls = int(np.sum(gaps > STALL_MS))
    print(f"display: {fps:.1f} paints/s of the position plot; GUI-thread stalls > "
          f"{STALL_MS:.0f} ms: {stalls} (longest {float(gaps.max()):.0f} ms)")
    if watch_events is not None:
        watch_events.unwatch_gc()
        print(watch_events.report(np.array(ticks), TICK_MS / 1e3, STALL_MS / 1e3))
    print(f"pipeline batches skipped: {skipped_b} ({skipped_i} items)")
    print(f"CPU: GUI process {cpu:.1f} s ({100 * cpu / run_s:.0f} % of one core)"
          + ("" if wcpu is None else
             f", worker process {wcpu:.1f} s ({100 * wcpu / run_s:.0f} % of one core)")
          + (f", twins' process {tcpu:.1f} s ({100 * tcpu / run_s:.0f} % of one core)"
             if tcpu > 0 else "")
          + (f", near pipeline's process {pcpu:.1f} s ({100 * pcpu / run_s:.0f} % of one core)"
             if pcpu > 0 else "")
          + (f", recorder's process {rcpu:.1f} s ({100 * rcpu / run_s:.0f} % of one core)"
             if rcpu > 0 else ""))
    wst = getattr(w.acq, "_worker_stats", None) or {}
    th1 = wst.get("threads_cpu_s") or {}
    if th1 and th0 is not None:
        per = sorted(((th1[k] - th0.get(k, 0.0), k) for k in th1), reverse=True)
        print("worker threads, CPU s over the run: " + ", ".join(
            f"{k} {v:.1f}" for v, k in per if v >= 0.5))
    render = sum(float(c.get("twin_render_s", 0) or 0) for k, c in st.items()
                 if k != "engine" and isinstance(c, dict))
    print(f"simulated twins: own process {tcpu:.1f} s ({100 * tcpu / run_s:.0f} % of one core);"
          f" camera twins rendering in the acquisition's process {render:.1f} s "
          f"({100 * render / run_s:.0f} % of one core, wall time)")
    print(w.status.text())
    print("bridge:", dict(w.bridge.stats))
    if args.record:
        w.stop()          # a recorded run ends as an operator ends it: Stop, then close
    t1 = time.time()
    w.close()
    print(f"close: engine shutdown {w.close_stop_s:.3f} s, whole close {time.time() - t1:.3f} s")
    load1 = os.getloadavg()
    print("load average (1/5/15 min): " + " ".join(f"{x:.2f}" for x in load0) + " -> "
          + " ".join(f"{x:.2f}" for x in load1))
    if args.record:
        from core.session import read_session
        path = getattr(w, "last_recording", None) or args.record
        from core.session.report.analysis import stream_rows
        s = read_session(path, streams="1d")
        print(f"recording {path}: status {s.status}, "
              + ", ".join(f"{k} {v}" for k, v in sorted(s.n_samples.items())))
        rows = stream_rows(s)
        missing = sum(int(r["missing_frames"] or 0) for r in rows)
        thinned = [f"{r['group']} every {r['every']}" for r in rows if r["every"] > 1]
        print(f"recording: {len(rows)} raw streams, {missing} frames missing"
              + (f"; thinned by design: {', '.join(thinned)}" if thinned else ""))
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
