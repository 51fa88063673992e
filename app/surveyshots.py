"""Screenshots of the total-station page for docs/app.md:
``python -m app.surveyshots DIR`` (also run by ``python -m app.screenshots``).

The page in the main window at 1024×640 on a simulated survey (``core.far.sim``, seed 1:
109 points, four line cameras): a wrong file refused, the match, the residuals, the
projections; writes ``app_survey_*.png`` into DIR.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path


def _spin(app, seconds: float) -> None:
    from app.pacing import run_events
    run_events(seconds)


def shots(app, out_dir: Path) -> list[Path]:
    from PySide6.QtCore import Qt
    from PySide6.QtGui import QImage

    from app.main import MainWindow
    from core.far.sim import simulate_far, write_far_simulation
    written = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        write_far_simulation(simulate_far(seed=1), d)
        w = MainWindow()
        w.resize(1024, 640)
        w.show()
        page = w.survey
        page.confirm = lambda *a: True
        w.tabs.setCurrentWidget(page)
        page.load(str(d / "points.gsi"))
        page.go(1)
        page.load_obs(str(d / "points.gsi"))          # the survey given as observations
        _spin(app, 0.5)

        def save(name):
            p = out_dir / f"app_survey_{name}.png"
            # 256 colours: text and plots stay sharp, the file small
            w.grab().toImage().convertToFormat(QImage.Format_Indexed8, Qt.ThresholdDither | Qt.AvoidDither).save(str(p))
            written.append(p)
            print(f"{p}: {p.stat().st_size // 1024} kB")
        save("wrong_file")
        page.load_obs(str(d / "OBS.csv"))
        page.load_intrinsics(str(d / "INTRINSICS.json"))
        _spin(app, 0.5)
        save("match")
        page.calibrate()
        t0 = time.time()
        while page.busy and time.time() - t0 < 60:
            _spin(app, 0.1)
        page.go(3)
        _spin(app, 0.5)
        save("residuals")
        page.residual_table.selectRow(0)             # the worst point, marked in the view
        page.go(4)
        _spin(app, 0.5)
        save("view")
        page.b_zoom.setChecked(True)
        _spin(app, 0.5)
        save("view_cameras")
        w.close()
    return written


def main(out: str) -> int:
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    from PySide6.QtWidgets import QApplication
    app = QApplication.instance() or QApplication(sys.argv[:1])
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    shots(app, out_dir)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1] if len(sys.argv) > 1 else "docs/img"))
