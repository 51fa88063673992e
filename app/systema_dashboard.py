"""System A dashboard and wall-camera panels (Qt).

:class:`SystemADashboard`: the measured attitude and the turntable against time, the
error per axis in arcminutes against time, a table of the running mean / 1σ / max per
axis (seed 000 Table 2's columns), the estimated fixed turntable misalignment and a
button that removes it from the errors and the statistics.  Data come from the bridge
(kind ``beams``, :mod:`app.systema`); the main window's display timer calls
:meth:`SystemADashboard.refresh`; statistics are recomputed at most twice a second.

:class:`WallCameraPanel`: a :class:`app.devicepanels.CameraPanel` that draws the spots
the pipeline found (kind ``spots``) with their ids, the wall's nine feature marks (where
known: the simulated rig's scene), and has exposure and gain controls; the frame rate
and the losses are shown beside them and in the counters table.
"""

from __future__ import annotations

import time

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt
from PySide6.QtGui import QFont
from PySide6.QtWidgets import (
    QDoubleSpinBox,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QPushButton,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from app.dashboard import ATT_AXES, COLORS, GAP_S, _plot
from app.devicepanels import CameraPanel, DevicePanel
from app.livedata import break_gaps
from app.plotstyle import LiveCurves, live_curve
from app.qtbridge import Bridge
from app.systema import AttitudeErrors

STATS_EVERY_S = 0.5


class SystemADashboard(QWidget):
    def __init__(self, bridge: Bridge, capacity: int = 20000, parent: QWidget | None = None):
        super().__init__(parent)
        self.data = AttitudeErrors(capacity)
        self.remove_misalignment = False
        self.t_origin: float | None = None
        self.samples = 0
        self._dirty = False
        self._last_stats = 0.0
        self.table_values: dict = {}
        self.misalignment_deg: np.ndarray | None = None
        self._build()
        bridge.on("beams", self.add, self)

    def _build(self) -> None:
        top = QHBoxLayout()
        f = QFont()
        f.setPointSize(13)
        f.setBold(True)
        title = QLabel("System A — attitude from two laser-beam lines vs the turntable")
        title.setFont(f)
        top.addWidget(title)
        top.addStretch(1)
        self.mis_label = QLabel("misalignment: —")
        self.mis_label.setToolTip("fixed world → turntable-base rotation estimated from the "
                                  "series (R_meas ≈ R_turntable · Q), as Euler angles")
        top.addWidget(self.mis_label)
        self.remove_btn = QPushButton("Remove misalignment")
        self.remove_btn.setCheckable(True)
        self.remove_btn.toggled.connect(self._toggle)
        top.addWidget(self.remove_btn)
        self.att_plot, self.att_curves = _plot("Attitude (measured, solid; turntable, dashed)",
                                               "angle (°)", ATT_AXES)
        p = self.att_plot.getPlotItem()
        self.ref_curves = [live_curve(p, pg.mkPen(c, width=1, style=Qt.DashLine))
                           for c in COLORS]
        self.err_plot, self.err_curves = _plot("Error against the turntable", "error (′)",
                                               ATT_AXES)
        self.err_plot.setXLink(self.att_plot)
        views = [w.getPlotItem().vb for w in (self.att_plot, self.err_plot)]
        self.live = LiveCurves(views)           # thinned curves, ranges set in steps
        for vb in views:
            self.live.add_view(vb)
        self.table = QTableWidget(3, 5)
        self.table.setHorizontalHeaderLabels(["axis", "mean (′)", "1σ (′)", "max |e| (′)", "n"])
        self.table.verticalHeader().setVisible(False)
        self.table.setEditTriggers(QTableWidget.NoEditTriggers)
        self.table.horizontalHeader().setSectionResizeMode(QHeaderView.Stretch)
        self.table.setMaximumHeight(120)
        for r, a in enumerate(ATT_AXES):
            self.table.setItem(r, 0, QTableWidgetItem(a))
        self.caption = QLabel("raw errors (misalignment included)")
        lay = QVBoxLayout(self)
        lay.addLayout(top)
        lay.addWidget(self.att_plot, 2)
        lay.addWidget(self.err_plot, 2)
        lay.addWidget(self.caption)
        lay.addWidget(self.table)

    # ------------------------------------------------------------------ data
    def add(self, s: dict) -> None:
        t = np.asarray(s["t"], float)
        if not len(t):
            return
        if self.t_origin is None:
            self.t_origin = float(t[0])
        self.data.add(t, s["att"], s["ref"])
        self.samples += len(t)
        self._dirty = True

    def clear(self, t_start: float | None = None) -> None:
        self.data.clear()
        self.t_origin = None
        self.samples = 0
        self._dirty = True

    def _toggle(self, on: bool) -> None:
        self.remove_misalignment = on
        self.caption.setText("errors with the estimated misalignment removed" if on
                             else "raw errors (misalignment included)")
        self._last_stats = 0.0
        self._dirty = True

    # ------------------------------------------------------------------ display
    def refresh(self) -> None:
        """Redraw what changed (nothing while the tab is not on screen: drawn when it
        is), the curves thinned to the plots' width."""
        if len(self.data) == 0 or not self.isVisible() or (
                not self._dirty and self.live.drawn_x == self.live.view_x()):
            return
        self._dirty = False
        d = self.data.series()
        x0 = self.t_origin or 0.0
        g = break_gaps(np.column_stack([d[:, 0] - x0, d[:, 1:]]), GAP_S)
        self.live.follow(g[0, 0], g[-1, 0])
        vb_att, vb_err = self.att_plot.getPlotItem().vb, self.err_plot.getPlotItem().vb
        x = g[:, 0]
        for j in range(3):
            self.live.draw(self.att_curves[j], vb_att, x, np.degrees(g[:, 1 + j]))
            self.live.draw(self.ref_curves[j], vb_att, x, np.degrees(g[:, 4 + j]))
        self.live.fit_y()
        now = time.monotonic()
        if now - self._last_stats < STATS_EVERY_S:
            self._dirty = True              # the statistics follow at the next turn
            return
        self._last_stats = now
        t, e, table, q = self.data.errors(self.remove_misalignment, d)
        ge = break_gaps(np.column_stack([t - x0, e]), GAP_S)
        for j in range(3):
            self.live.draw(self.err_curves[j], vb_err, ge[:, 0], ge[:, 1 + j])
        self.live.fit_y()
        self.table_values = {a: table[a] for a in ATT_AXES}
        for r, a in enumerate(ATT_AXES):
            st = table[a]
            for c, v in enumerate((st.mean, st.std, st.max_abs), start=1):
                it = QTableWidgetItem("—" if not np.isfinite(v) else f"{v:+.3f}" if c == 1
                                      else f"{v:.3f}")
                it.setTextAlignment(Qt.AlignRight | Qt.AlignVCenter)
                self.table.setItem(r, c, it)
            self.table.setItem(r, 4, QTableWidgetItem(str(st.n)))
        self.misalignment_deg = q
        if q is not None:
            m = q * 60
            self.mis_label.setText(f"misalignment: pitch {m[0]:+.2f}′  yaw {m[1]:+.2f}′  "
                                   f"roll {m[2]:+.2f}′")


class WallCameraPanel(CameraPanel):
    """A wall camera: live image, the tracked spots with ids, the feature marks, exposure
    and gain, frame rate and losses."""

    def __init__(self, name: str, bridge: Bridge, device=None, marks_uv=None,
                 parent: QWidget | None = None):
        super().__init__(name, bridge, parent)
        self.device = device
        self.spots = pg.ScatterPlotItem(size=22, pen=pg.mkPen("#00c853", width=2), brush=None,
                                        symbol="o")
        self.vb.addItem(self.spots)
        self.labels: list = []
        self.marks = pg.ScatterPlotItem(size=14, pen=pg.mkPen("#ffab00", width=1.5),
                                        brush=None, symbol="+")
        self.vb.addItem(self.marks)
        uv = np.zeros((0, 2)) if marks_uv is None else np.asarray(marks_uv, float).reshape(-1, 2)
        if len(uv):
            self.marks.setData(uv[:, 0], uv[:, 1])
        self.blobs.setVisible(False)          # the spots come from the System A pipeline
        self.spot_uv: dict = {}
        controls = QHBoxLayout()
        self.exposure = self._spin(controls, "exposure (µs)", "exposure", 1, 1e6)
        self.gain = self._spin(controls, "gain", "gain", 0.1, 64)
        controls.addStretch(1)
        self.rate = QLabel("")
        controls.addWidget(self.rate)
        self.body.addLayout(controls)
        self._last = (None, None)
        bridge.on("spots", self._take_spots, self)

    def _spin(self, lay, label: str, param: str, lo: float, hi: float):
        lay.addWidget(QLabel(label))
        sb = QDoubleSpinBox()
        sb.setRange(lo, hi)
        sb.setDecimals(1)
        if self.device is not None and param in self.device.params:
            v = self.device.params[param]
            sb.setValue(float(v) if v is not None else lo)
            sb.valueChanged.connect(lambda v, p=param: self.device.configure(**{p: float(v)}))
        else:
            sb.setEnabled(False)
        lay.addWidget(sb)
        return sb

    def grab_frame(self) -> tuple[np.ndarray, int] | None:
        """A copy of the newest image and its frame counter (for the nine-point wizard's
        "Grab frame"), or None before the first frame.  (Not ``grab``: that is QWidget's
        screenshot.)"""
        f = self.frame
        return None if f is None else (np.array(f.data), int(f.counter))

    def _take_spots(self, spots: dict) -> None:
        s = spots.get(self.name)
        if s is not None:
            self.spot_uv = dict(zip(s["ids"], s["uv"]))

    def draw(self, f) -> None:
        img = np.asarray(f.data)
        self.image.setImage(img, autoLevels=False, levels=(0, 255))
        ok = {k: uv for k, uv in self.spot_uv.items() if np.all(np.isfinite(uv))}
        pts = np.array(list(ok.values())).reshape(-1, 2)
        self.spots.setData(pts[:, 0], pts[:, 1]) if len(pts) else self.spots.setData([], [])
        for lab in self.labels:
            self.vb.removeItem(lab)
        self.labels = []
        for k, (u, v) in ok.items():
            lab = pg.TextItem(f"spot {k}", color="#00e676", anchor=(0, 1))
            lab.setPos(u + 12, v - 12)
            self.vb.addItem(lab)
            self.labels.append(lab)
        cen = "  ".join(f"{k}: ({u:.2f}, {v:.2f})" for k, (u, v) in ok.items())
        self.info.setText(f"frame {f.counter}   {img.shape[1]}×{img.shape[0]} px   spots {cen}")

    def update_stats(self, c: dict) -> None:
        super().update_stats(c)
        now, n = time.monotonic(), int(c.get("frames", 0))
        t0, n0 = self._last
        if t0 is None or n < n0:
            self._last = (now, n)
        elif now - t0 >= 1.0:       # over ≥ 1 s: counters arrive in bursts (82 fps shown at 50)
            lost = int(c.get("missing", 0)) + int(c.get("ring_dropped", 0))
            self.rate.setText(f"{(n - n0) / (now - t0):.1f} fps   lost {lost}")
            self._last = (now, n)



class TurntablePanel(DevicePanel):
    """The turntable controller: counters, and its newest angles (from the ``beams``
    batches, interpolated at the frame times)."""

    def __init__(self, name: str, bridge: Bridge, parent: QWidget | None = None):
        super().__init__(name, "turntable", parent)
        self.angles = QLabel("angles: —")
        f = QFont("monospace")
        f.setStyleHint(QFont.Monospace)
        f.setPointSize(14)
        self.angles.setFont(f)
        self.body.addWidget(self.angles)
        self.body.addStretch(1)
        bridge.on("beams", self._take_beams, self)

    def _take_beams(self, s: dict) -> None:
        ref = np.asarray(s["ref"], float)
        ok = np.all(np.isfinite(ref), axis=1)
        if ok.any():
            p, y, r = np.degrees(ref[ok][-1])
            self.angles.setText(f"pitch {p:+10.5f}°   yaw {y:+10.5f}°   roll {r:+10.5f}°")


def _markers_on_spots(panel, r: int = 4, level: int = 150) -> bool:
    """Every spot marker of ``panel`` sits on a bright spot of the image shown."""
    f = panel.frame
    if f is None or not panel.spot_uv:
        return False
    img = np.asarray(f.data)
    for u, v in panel.spot_uv.values():
        iu, iv = int(round(u)), int(round(v))
        win = img[max(iv - r, 0):iv + r + 1, max(iu - r, 0):iu + r + 1]
        if not (np.isfinite(u) and win.size and win.max() >= level):
            return False
    return True


def screenshots(out: str, seconds: float = 10.0) -> list[str]:
    """``python -m app.systema_dashboard DIR``: the System A dashboard (misalignment removed)
    and a wall-camera panel on the simulated rig, as ``DIR/app_system_a*.png``."""
    import os
    import time
    from pathlib import Path

    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    from PySide6.QtWidgets import QApplication

    from app.main import MainWindow
    from app.screenshots import _save, _spin
    from devices.rigconfig import SYSTEM_A_RIG

    app = QApplication.instance() or QApplication([])
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    w = MainWindow(str(SYSTEM_A_RIG))
    w.resize(1400, 900)
    w.show()
    w.record_path.setText("sessions/system_a.h5")    # not this machine's paths
    w.start()
    _spin(app, seconds)
    d = w.system_a
    end = time.time() + 60           # on a loaded machine the pipeline may lag: wait for data
    while d.samples < 300 and time.time() < end:
        _spin(app, 0.5)
    print(f"System A dashboard: {d.samples} samples")
    d.remove_btn.setChecked(True)
    _spin(app, 1.0)
    paths = [out_dir / "app_system_a.png", out_dir / "app_system_a_wallcam.png"]
    _save(w, paths[0])
    w.tabs.setCurrentWidget(w.device_tabs)
    panel = w.panels["wall1"]
    w.device_tabs.setCurrentWidget(panel)
    _spin(app, 1.0)
    end = time.time() + 20      # under load the markers trail the image: wait for a frame
    while time.time() < end and not _markers_on_spots(panel):    # whose spots they mark
        _spin(app, 0.2)
    _save(w, paths[1])
    w.shutdown()
    return [str(p) for p in paths]


if __name__ == "__main__":  # pragma: no cover
    import sys
    screenshots(sys.argv[1] if len(sys.argv) > 1 else "docs/img")


def attach_grab_frame(wizard, panels: dict, scene=None) -> None:
    """Give the nine-point wizard (:class:`app.wallcal.WallCalibrationWizard`) a "Grab
    frame" from a connected wall camera, beside its "Open image…": the newest frame of
    the chosen camera's panel (``panels``: name → :class:`WallCameraPanel`; the window
    shows the wall cameras while the wizard is open, so their panels have fresh frames).
    On a simulated camera (``scene``: the simulated rig's
    :class:`devices.scene_beams.BeamsScene`) the survey table and check points of that
    wall are filled too, as the wizard's "Simulated wall" does; on a real one the
    operator imports them."""
    if not panels:
        return
    from PySide6.QtWidgets import QComboBox
    lay = wizard.image_info.parentWidget().layout()
    combo = QComboBox()
    combo.addItems(list(panels))
    btn = QPushButton("Grab frame")
    btn.setToolTip("take the newest image of the chosen wall camera (acquisition running)")
    i = lay.indexOf(wizard.image_info)
    lay.insertWidget(i, btn)
    lay.insertWidget(i + 1, combo)
    wizard.grab_combo, wizard.grab_button = combo, btn

    def grab() -> bool:
        name = combo.currentText()
        panel = panels[name]
        got = panel.grab_frame()
        if got is None:
            wizard.image_info.setText(f"{name}: no frame yet — start the acquisition first")
            return False
        img, counter = got
        sim = getattr(panel.device, "KIND", "") == "sim-wallcam"
        walls = [w.name for w in getattr(getattr(scene, "sim", None), "walls", [])]
        if sim and name in walls:
            # the wizard's own simulated wall: the survey and check points of this wall
            # (seed of the rig's scene); then the live frame replaces its rendered image
            if not wizard.load_simulated(walls.index(name), int(getattr(scene, "seed", 0))):
                return False
        else:
            wizard.sim_wall = None
        wizard.set_image(img, f"{name} (live, frame {counter})", f"{name} frame {counter}")
        return True

    btn.clicked.connect(grab)
    wizard.grab_frame = grab
