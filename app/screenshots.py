"""Screenshots of the application for docs/app.md: ``python -m app.screenshots DIR [PART ...]``.

PART ``system_b`` (default with ``system_a``): the window offscreen on the simulated rigs
(far: ``resources/rig_simulated.json``; near: ``resources/app_rig_near.json``; the far
dashboard also at 1024×640), the wizard on a simulated wall with clicks near the true
feature positions (and one refused click on blank wall), the report page on the session
recorded meanwhile and the total-station page (:mod:`app.surveyshots`).  PART
``system_a``: the System A dashboard (misalignment removed) and a wall-camera panel on the
simulated System A rig (:func:`app.systema_dashboard.screenshots`).  Writes ``app_*.png``
into DIR.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


def _spin(app, seconds: float) -> None:
    from app.pacing import run_events
    run_events(seconds)


def _save(widget, path: Path, limit_kb: int = 290) -> None:
    """PNG of the widget; noisy camera images get a 256-colour palette to stay small."""
    from PySide6.QtGui import QImage
    img = widget.grab().toImage()
    img.save(str(path))
    if path.stat().st_size > limit_kb * 1024:
        img.convertToFormat(QImage.Format_Indexed8).save(str(path))
    print(f"{path}: {path.stat().st_size // 1024} kB")


def main(out: str, parts=("system_b", "system_a")) -> int:
    unknown = set(parts) - {"system_a", "system_b"}
    if unknown:
        print(f"unknown part(s) {sorted(unknown)}; use system_a and/or system_b", file=sys.stderr)
        return 2
    if "system_b" in parts:
        _system_b(out)
    if "system_a" in parts:
        from app.systema_dashboard import screenshots
        screenshots(out)
    return 0


def _system_b(out: str) -> None:
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    from PySide6.QtWidgets import QApplication

    from app.main import MainWindow
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    app = QApplication.instance() or QApplication(sys.argv[:1])
    root = Path(__file__).resolve().parent.parent
    session = out_dir / "_screenshot_session.h5"

    w = MainWindow()
    w.resize(1400, 860)
    w.show()
    w.record_path.setText(str(session))
    w.line_every.setValue(20)
    w.record_box.setChecked(True)
    w.start()
    _spin(app, 8)
    _save(w, out_dir / "app_dashboard_far.png")
    w.resize(1024, 640)
    _spin(app, 3)
    _save(w, out_dir / "app_dashboard_1024.png")
    w.resize(1400, 860)
    w.tabs.setCurrentWidget(w.device_tabs)
    w.device_tabs.setCurrentWidget(w.panels["1L"])
    _spin(app, 1)
    _save(w, out_dir / "app_device_linecam.png")
    w.stop()
    w.tabs.setCurrentWidget(w.report)
    w.report.open_session(str(session))
    _spin(app, 4)
    _save(w, out_dir / "app_report.png")
    w.close()

    w = MainWindow(str(root / "resources" / "app_rig_near.json"))
    w.resize(1400, 860)
    w.show()
    w.start()
    _spin(app, 10)
    _save(w, out_dir / "app_dashboard_near.png")
    w.tabs.setCurrentWidget(w.device_tabs)
    w.device_tabs.setCurrentWidget(w.panels["area"])
    _spin(app, 1)
    _save(w, out_dir / "app_device_camera.png")
    w.device_tabs.setCurrentWidget(w.panels["tilt"])
    _spin(app, 1)
    _save(w, out_dir / "app_device_tilt.png")
    w.stop()

    wiz = w.wizard
    w.tabs.setCurrentWidget(wiz)
    wiz.confirm = lambda *a: True
    wiz.load_simulated(0)
    wiz.go(1)
    _spin(app, 0.5)
    wall = wiz.sim_wall
    for u, v in wall.camera.project(wall.feature_xy_true)[:4]:
        wiz.place(u + 1.3, v - 0.8)
    wiz.place(1017.56, 166.81)                   # blank wall: refused, says why
    _spin(app, 0.5)
    _save(w, out_dir / "app_wizard_refused.png")
    for u, v in wall.camera.project(wall.feature_xy_true)[4:]:
        wiz.place(u + 1.3, v - 0.8)              # an operator's click, a pixel or so off
    wiz.calibrate()
    _spin(app, 6)
    _save(w, out_dir / "app_wizard.png")
    w.close()
    if session.exists():
        session.unlink()
    from app.surveyshots import shots
    shots(app, out_dir)                          # the total-station page


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1] if len(sys.argv) > 1 else "docs/img",
                          tuple(sys.argv[2:]) or ("system_b", "system_a")))
