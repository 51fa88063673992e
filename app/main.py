"""The posemeter application window (``posemeter gui``).

Tabs: the live dashboard, one panel per device, the nine-point wall calibration
wizard (System A), the total-station import, and session reports.  A toolbar starts
and stops the acquisition and the recording; the status bar shows the engine's
frame and drop counts.

Threads: the engine's threads and the pipelines never touch a widget; everything
they produce reaches the GUI thread through the one :class:`app.qtbridge.Bridge`.
One display pacer (:class:`app.pacing.FramePacer`: a frame as soon as data arrive, at
most 50 a second) redraws the visible plots that changed, the dashboard one plot per
turn of the event loop; a slower timer (2 Hz) polls
the engine's counters.  Closing the window closes the bridge first (nothing more is
delivered), then stops the engine (its pipelines drop their backlog) and the
simulated twins.
"""

from __future__ import annotations

import datetime as _dt
import os
import sys
import time
from pathlib import Path
from typing import Callable

from PySide6.QtCore import QTimer
from PySide6.QtGui import QAction, QColor, QFont
from PySide6.QtWidgets import (
    QApplication,
    QCheckBox,
    QFileDialog,
    QLabel,
    QLineEdit,
    QMainWindow,
    QPlainTextEdit,
    QScrollArea,
    QSizePolicy,
    QSpinBox,
    QTabWidget,
    QToolBar,
    QWidget,
)

from app import desktop
from app.acquisition import Acquisition
from app.dashboard import Dashboard
from app.devicepanels import CameraPanel, LinePanel, TiltPanel
from app.pacing import FramePacer
from app.qtbridge import Bridge

#: display refreshes per second: waiting for the next one is part of the latency (half
#: the period on average); a frame costs the GUI ≈ 8 ms of CPU (app/plotstyle.py)
DISPLAY_HZ = 50
#: without new data the window still redraws this often (s): read-outs, stopped state
IDLE_FRAME_S = 0.25
#: the bridge's kinds that ask for a frame (app.pacing.FramePacer)
DISPLAY_KINDS = ("sample", "tilt", "health", "beams", "spots", "line", "peaks", "image")
STATS_HZ = 2
#: frames lost before the host had them (the drivers' counters) ...
DEVICE_LOSSES = ("missing", "crc_error", "truncated", "bad_header", "timeouts")
#: ... and frames the host had but dropped because the dispatcher fell behind
LOSS_COUNTERS = DEVICE_LOSSES + ("ring_dropped",)

#: the smallest size (px) of the tab pages; a smaller window gets scroll bars (a
#: 1024×640 window leaves them about 1010×520)
MIN_CONTENT = (960, 440)

def default_session_path() -> str:
    stamp = _dt.datetime.now().strftime("%Y%m%d_%H%M%S")
    return str(Path.cwd() / "sessions" / f"session_{stamp}.h5")


class MainWindow(QMainWindow):
    def __init__(self, rig: str | None = None, autostart: bool = False,
                 parent: QWidget | None = None, worker: bool | None = None,
                 worker_options: dict | None = None):
        super().__init__(parent)
        self.bridge = Bridge(self)
        from app.focus import return_focus_after_dialogs
        return_focus_after_dialogs(self)    # no window manager: focus back after a dialog
        if worker is None:
            worker = os.environ.get("POSEMETER_GUI_INPROCESS", "") in ("", "0")
        self.worker = bool(worker)
        self.worker_note: str | None = None
        if self.worker:         # acquisition and measurement in their own process
            from app.worker import WorkerAcquisition, WorkerError
            self.acq = WorkerAcquisition(rig, self.bridge.post, worker_options)
            try:
                self.acq.open()
            except WorkerError as exc:
                # no worker on this installation: the acquisition in this process (it
                # works, at the cost of the display's share of the CPU); said in Events
                self.worker, self.worker_note = False, f"{exc}; acquiring in the GUI process"
                self.acq = Acquisition(rig, self.bridge.post)
        else:
            self.acq = Acquisition(rig, self.bridge.post)
        self.worker_fault: str | None = None
        self.watched: set[str] = set()
        self.last_recording: str | None = None
        self.setWindowTitle(f"posemeter — {self.acq.cfg.name}")
        self.resize(1400, 900)
        self.close_stop_s: float | None = None
        self._closed = False
        self.frames_delivered = self.frames_dropped = self.pipeline_dropped = 0
        self.frames_lost_device = self.frames_ring_dropped = 0
        self.acq.open()

        self.tabs = QTabWidget()
        # usable down to 1024×640; below MIN_CONTENT the pages scroll instead of collapsing
        self.tabs.setMinimumSize(*MIN_CONTENT)
        scroll = QScrollArea()
        scroll.setWidgetResizable(True)
        scroll.setFrameShape(QScrollArea.NoFrame)
        scroll.setWidget(self.tabs)
        self.setCentralWidget(scroll)
        self.dashboard = Dashboard(self.bridge, simulated=self.acq.simulated)
        self.tabs.addTab(self.dashboard, "Dashboard")
        self.system_a = None
        if self.acq.cfg.raw.get("beams"):        # a System A rig: its dashboard first
            from app.systema_dashboard import SystemADashboard
            self.system_a = SystemADashboard(self.bridge)
            self.tabs.insertTab(0, self.system_a, "System A")
            self.tabs.setCurrentIndex(0)
        self.device_tabs = QTabWidget()
        self.panels: dict[str, object] = {}
        for d in self.acq.rig.devices:
            p = self._system_a_panel(d)
            if p is not None:
                pass
            elif d.KIND == "tilt" or d.name in [s.name for s in self.acq.cfg.devices
                                               if s.type == "tilt"]:
                p = TiltPanel(d.name, self.bridge, self.acq.zero_tilt)
            elif any(s.name == d.name and s.type == "linecam" for s in self.acq.cfg.devices):
                p = LinePanel(d.name, self.bridge)
            else:
                p = CameraPanel(d.name, self.bridge)
            self.panels[d.name] = p
            self.device_tabs.addTab(p, d.name)
        self._attach_device_controls()
        self.tabs.addTab(self.device_tabs, "Devices")
        self._add_optional_tabs()
        if self.system_a is not None:           # the wizard grabs frames from the wall cameras
            from app.systema_dashboard import WallCameraPanel, attach_grab_frame
            self.wall_panels = {n: p for n, p in self.panels.items()
                                if isinstance(p, WallCameraPanel)}
            attach_grab_frame(self.wizard, self.wall_panels,
                              self.acq.rig.scene if self.acq.simulated else None)
        self.events = QPlainTextEdit()
        self.events.setReadOnly(True)
        self.events.setMaximumBlockCount(2000)
        mono = QFont("monospace")
        mono.setStyleHint(QFont.Monospace)
        self.events.setFont(mono)
        self.tabs.addTab(self.events, "Events")
        self.n_events = 0
        if self.worker_note:
            self._log_line(time.time(), "app", "warning", self.worker_note)
        self.bridge.on("event", self._on_event, self)
        self.bridge.on("worker", self._on_worker, self)
        # the answers of the acquisition's calls not waited for (Start, Record)
        self.bridge.on("call_done", lambda p: p[0](*p[1:]), self)
        self.tabs.currentChanged.connect(self._view_changed)
        self.device_tabs.currentChanged.connect(self._view_changed)

        self._build_toolbar()
        from app import shortcuts
        shortcuts.install(self)             # Acquisition menu, keys, Help ▸ Keyboard shortcuts
        self.status = QLabel("stopped")
        # the counters line is long: clipped in a narrow window (the tooltip has it all)
        self.status.setSizePolicy(QSizePolicy.Ignored, QSizePolicy.Preferred)
        self.status.setMinimumWidth(200)
        self.statusBar().addWidget(self.status, 1)
        self.rec_status = QLabel("")
        self.statusBar().addPermanentWidget(self.rec_status)

        # a frame as soon as data arrive, at most DISPLAY_HZ a second (app.pacing)
        self.pacer = FramePacer(self._refresh, DISPLAY_HZ, IDLE_FRAME_S, self)
        self.display_timer = self.pacer.timer
        for kind in DISPLAY_KINDS:
            self.bridge.on(kind, self.pacer.request, self)
        self.stats_timer = QTimer(self)
        self.stats_timer.setInterval(int(1000 / STATS_HZ))
        self.stats_timer.timeout.connect(self._poll_stats)
        self.stats_timer.start()
        if autostart:
            self.start()

    @property
    def dashboard_samples(self) -> int:
        """Samples the dashboards drew since Start: System B's and, on a System A rig, the
        System A dashboard's (on that rig System B's stays at 0)."""
        n = self.dashboard.samples
        if self.system_a is not None:
            n += self.system_a.samples
        return n

    def _system_a_panel(self, d):
        """The panel of a System A device (wall camera, turntable), else None."""
        spec = next((s for s in self.acq.cfg.devices if s.name == d.name), None)
        if spec is None or spec.type not in ("wallcam", "turntable"):
            return None
        from app.systema_dashboard import TurntablePanel, WallCameraPanel
        if spec.type == "turntable":
            return TurntablePanel(d.name, self.bridge)
        marks = getattr(self.acq.rig.scene, "feature_uv", None)
        return WallCameraPanel(d.name, self.bridge, device=d,
                               marks_uv=marks(d.name) if marks is not None and spec.sim else None)

    def _attach_device_controls(self) -> None:
        """Connect / Disconnect / Restart and the driver's parameters on every panel;
        the faults the status bar and Events show (app/devicecontrol.py)."""
        from app.devicecontrol import FaultMonitor, attach
        specs = {s.name: s for s in self.acq.cfg.devices}
        self.controls = {}
        for d in self.acq.rig.devices:
            s = specs.get(d.name)
            if s is not None and d.name in self.panels:
                self.controls[d.name] = attach(self.panels[d.name], d, self.acq, s.type, s.sim)
        self.faults = FaultMonitor({n: s.type for n, s in specs.items()})

    def _show_faults(self, st: dict, counts: str = "") -> bool:
        """Alarms into Events, the first fault in red in the status bar (in place of
        "acquiring", the counters after it); True when a fault is shown."""
        for dev, kind, text in self.faults.update(st, self.acq.running):
            self._log_line(time.time(), dev, kind, text)
        msg = self.faults.status_text()
        i = self.tabs.indexOf(self.events)
        self.tabs.setTabText(i, "Events ⚠ ALARM" if msg else "Events")
        self.tabs.tabBar().setTabTextColor(i, QColor("#c62828") if msg else QColor())
        if msg is None:
            self.status.setStyleSheet("")
            return False
        run = "acquiring" if self.acq.running else "stopped"
        self.status.setText(msg + (f"   |   {counts}" if counts else ""))
        self.status.setStyleSheet("color: #c62828; font-weight: bold")
        self.status.setToolTip(f"{run}; faults:\n" + "\n".join(self.faults.faults.values()))
        return True

    def _add_optional_tabs(self) -> None:
        from app.reportview import ReportView
        from app.surveypage import SurveyPage
        from app.wallcal import WallCalibrationWizard
        self.wizard = WallCalibrationWizard(self.bridge)
        self.tabs.addTab(self.wizard, "Wall calibration (System A)")
        self.survey = SurveyPage()
        self.tabs.addTab(self.survey, "Total station")
        self.report = ReportView(self.bridge)
        self.tabs.addTab(self.report, "Report")

    # ------------------------------------------------------------------ toolbar
    def _build_toolbar(self) -> None:
        tb = QToolBar("acquisition")
        tb.setMovable(False)
        self.addToolBar(tb)
        self.act_start = QAction("▶ Start", self)
        self.act_start.triggered.connect(self.start)
        self.act_stop = QAction("■ Stop", self)
        self.act_stop.triggered.connect(self.stop)
        self.act_stop.setEnabled(False)
        tb.addAction(self.act_start)
        tb.addAction(self.act_stop)
        tb.addSeparator()
        self.record_box = QCheckBox("Record to")
        self.record_box.toggled.connect(self._record_toggled)
        tb.addWidget(self.record_box)
        self.record_path = QLineEdit(default_session_path())
        self.record_path.setMinimumWidth(380)
        tb.addWidget(self.record_path)
        act_browse = QAction("…", self)
        act_browse.triggered.connect(self._browse_record)
        tb.addAction(act_browse)
        tb.addWidget(QLabel("  raw lines: every"))
        self.line_every = QSpinBox()
        self.line_every.setRange(1, 1000)
        self.line_every.setValue(1)
        tb.addWidget(self.line_every)
        tb.addWidget(QLabel("th  "))

    def _browse_record(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Session file", self.record_path.text(),
                                              "posemeter session (*.h5)")
        if path:
            self.record_path.setText(path)

    # ------------------------------------------------------------------ actions
    def _view_changed(self, *_a) -> None:
        """Tell the acquisition which devices' display frames the window needs: the
        device panel on screen, and any device a widget asked for (:meth:`watch_device`)."""
        w = self.device_tabs.currentWidget()
        shown = {w.name} if (w is not None and self.tabs.currentWidget() is self.device_tabs
                             and hasattr(w, "name")) else set()
        if self.system_a is not None and self.tabs.currentWidget() is self.wizard:
            shown |= set(self.wall_panels)      # the wizard's "Grab frame" takes their frames
        self.acq.set_view(sorted(shown | self.watched))

    def watch_device(self, name: str, on: bool = True) -> None:
        """Have the display frames (newest line / image) of device ``name`` delivered
        through the bridge while its panel is not on screen (e.g. a wizard grabbing a
        wall image).  With the worker process, only watched or shown devices' frames
        cross to the GUI process."""
        (self.watched.add if on else self.watched.discard)(name)
        self._view_changed()

    def _on_worker(self, d: dict) -> None:
        """The acquisition worker died: say so, keep the window usable (Start restarts)."""
        self.worker_fault = d.get("message", "acquisition worker died")
        rec = d.get("recording")
        if not rec:
            tail = ""
        elif d.get("recording_closed"):
            tail = (f"; the recording {Path(rec).name} was closed by its writer (status "
                    "failed) and is readable")
        else:
            tail = f"; the recording {Path(rec).name} is readable up to its last flush"
        msg = f"FAULT: {self.worker_fault}" + tail
        self._log_line(time.time(), "app", "error", msg + "; press Start to restart")
        self.dashboard.running = False
        self.act_start.setEnabled(True)
        self.act_stop.setEnabled(False)
        self.rec_status.setText("")
        self.status.setText(msg + "   — press Start to restart")
        self.status.setStyleSheet("color: #c62828")
        for p in self.panels.values():
            p.set_state("fault")

    def start(self) -> None:
        if self.acq.running:
            return
        t_start = time.time()
        self.worker_fault = None
        self.status.setStyleSheet("")
        if self.acq.t_stopped is not None:
            gap = t_start - self.acq.t_stopped
            self._log_line(t_start, "app", "info",
                           f"acquisition stopped {gap:.1f} s: frames the devices made "
                           "meanwhile were not asked for (not losses); counters restart at 0")
        self.dashboard.clear(t_start=t_start)
        if self.system_a is not None:
            self.system_a.clear(t_start)
        for p in self.panels.values():
            p.reset(t_start)
        # not waited for: the worker takes 0.1-0.4 s to start (its pipelines' processes),
        # which the window spends drawing; a failure comes back to _started
        try:
            self.acq.start(done=self._later(self._started))
        except Exception as exc:            # no worker could be started (after a fault)
            self._started(None, exc)
            return
        self._view_changed()
        self.dashboard.running = True
        if self.record_box.isChecked():
            self._start_recording()
        self.act_start.setEnabled(False)
        self.act_stop.setEnabled(True)
        self.status.setText("starting…")

    def _later(self, fn: Callable) -> Callable:
        """``done(result, error)`` of an acquisition call that runs ``fn(result, error)``
        on the GUI thread (a worker's reply comes on its reader thread)."""
        return lambda res, err: self.bridge.post("call_done", (fn, res, err))

    def _started(self, _res, err) -> None:
        if err is None:
            if self.acq.running and not self.worker_fault:
                self.status.setText("acquiring…")
            return
        self.worker_fault = f"cannot start: {err}"
        self._log_line(time.time(), "app", "error", self.worker_fault)
        self.dashboard.running = False
        self.act_start.setEnabled(True)
        self.act_stop.setEnabled(False)
        self.status.setText(self.worker_fault)
        self.status.setStyleSheet("color: #c62828")

    def stop(self) -> float:
        t = self.acq.stop()
        self.dashboard.running = False
        self.act_start.setEnabled(True)
        self.act_stop.setEnabled(False)
        self.rec_status.setText("")
        self._poll_stats()
        self.status.setText(self.status.text() + f"   stopped in {t:.2f} s")
        return t

    def _record_toggled(self, on: bool) -> None:
        if not self.acq.running:
            return
        if on:
            self._start_recording()
        else:
            self.acq.stop_recording()
            self.rec_status.setText("recording closed")

    def _start_recording(self) -> None:
        path = self.record_path.text().strip() or default_session_path()
        self.rec_status.setText("opening the recording…")
        self.rec_status.setStyleSheet("")
        try:
            self.acq.start_recording(path, line_every=self.line_every.value(),
                                     done=self._later(self._recording_started))
        except Exception as exc:            # no worker to ask (it died meanwhile)
            self._recording_started(None, exc)

    def _recording_started(self, p, err) -> None:
        if err is not None:
            self.record_box.setChecked(False)     # (its "recording closed" first: replaced)
            self.rec_status.setText(f"cannot record: {err}")
            self.rec_status.setStyleSheet("color: #c62828")
            self._log_line(time.time(), "app", "error", f"cannot record: {err}")
            return
        self.last_recording = p
        if not self.acq.running:            # stopped before the answer came: it is closed
            return
        self.rec_status.setText(f"● recording {Path(p).name}")
        self.rec_status.setStyleSheet("color: #c62828")

    # ------------------------------------------------------------------ timers and events
    def _refresh(self) -> None:
        self.dashboard.refresh(sliced=True)
        if self.system_a is not None:
            self.system_a.refresh()
        w = self.device_tabs.currentWidget()
        if w is not None and self.tabs.currentWidget() is self.device_tabs:
            w.refresh()

    def _poll_stats(self) -> None:
        st = self.acq.stats()
        if not st or self.worker_fault:
            return
        frames = lost = ring = 0
        for name, c in st.items():
            if name == "engine":
                continue
            frames += int(c.get("delivered", 0))
            lost += sum(int(c.get(k, 0) or 0) for k in DEVICE_LOSSES)
            ring += int(c.get("ring_dropped", 0) or 0)
            if name in self.panels:
                self.panels[name].update_stats(c)
        run = "acquiring" if self.acq.running else "stopped"
        self.frames_delivered, self.frames_dropped = frames, lost + ring
        self.frames_lost_device, self.frames_ring_dropped = lost, ring
        eng = st.get("engine", {})
        self.pipeline_dropped = sum(int(v) for k, v in eng.items()
                                    if k.startswith("subscriber.") and k.endswith(".dropped_items"))
        counts = (f"frames delivered {frames}   lost {lost + ring}   "
                  f"not processed {self.pipeline_dropped}   "
                  f"dashboard samples {self.dashboard_samples}   events {self.n_events}")
        if self._show_faults(st, counts):
            return
        self.status.setText(f"{run}   {counts}")
        self.status.setToolTip(
            "Since the last Start.\n"
            f"frames delivered: frames the devices gave the host ({frames})\n"
            f"lost: frames missing from the devices' counter sequences, corrupt or timed "
            f"out ({lost}) plus frames the host dropped when its rings were full ({ring})\n"
            f"not processed: measurement batches the pipelines skipped because the CPU fell "
            f"short ({self.pipeline_dropped}); the raw data are still recorded")

    def _on_event(self, ev) -> None:
        self.n_events += 1
        if ev.kind == "state" and ev.device in self.panels:
            new = ev.data.get("new") if hasattr(ev, "data") else None
            # a panel with device control shows the engine's link state (counters, 2 Hz):
            # one source, so a queued event cannot overwrite a newer report
            if new and getattr(self.panels[ev.device], "control", None) is None:
                self.panels[ev.device].set_state(new)
        if self.faults.quiet(ev):          # a retry of a device whose alarm is shown
            return
        self._log_line(ev.t, ev.device, ev.kind, ev.message)

    def _log_line(self, t: float, device: str, kind: str, message: str) -> None:
        ts = _dt.datetime.fromtimestamp(t).strftime("%H:%M:%S.%f")[:-3]
        line = f"{ts}  {device:<6} {kind:<8} {message}"
        if kind == "ALARM":                # red, as the status bar's fault
            import html
            self.events.appendHtml(f'<span style="color:#c62828; font-weight:bold; '
                                   f'white-space:pre">{html.escape(line)}</span>')
        else:
            self.events.appendPlainText(line)

    # ------------------------------------------------------------------ teardown
    def shutdown(self) -> float:
        """Stop everything (idempotent); returns the engine's stop time (s)."""
        if self._closed:
            return self.close_stop_s or 0.0
        self._closed = True
        self.pacer.stop()
        self.stats_timer.stop()
        self.bridge.close()             # nothing more reaches a widget
        self.close_stop_s = self.acq.close()
        return self.close_stop_s

    def closeEvent(self, event) -> None:
        self.shutdown()
        super().closeEvent(event)


def settle_gc() -> None:
    """Once the window is built: Python's garbage collector leaves every object alive
    now (modules, Qt wrappers, pyqtgraph items: a few hundred thousand, alive as long as
    the window) out of its collections.  A full collection walked them all: 176 ms with
    the GUI thread stopped, measured by ``python -m app.measure --stalls`` (issue 13)."""
    import gc
    gc.collect()
    gc.freeze()


def main(rig: str | None = None, argv: list[str] | None = None) -> int:
    """Run the application; ``rig`` a rig file (``None``: the simulated rig)."""
    app = QApplication.instance() or QApplication(list(argv) if argv else sys.argv[:1])
    desktop.prepare(app, rig)           # icon, log file (app/desktop.py)
    win = MainWindow(rig, autostart=rig is None)
    desktop.attach(win, rig)            # Help ▸ About, POSEMETER_QUIT_AFTER
    win.show()
    settle_gc()
    try:
        return int(app.exec())
    finally:
        win.shutdown()
