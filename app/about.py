"""Help ▸ About: what is running and where its files are (for a support request).

The dialog shows the version, the licence, Python/Qt/OS, and the paths of the rig
file in use and of the application log (``app.applog``), with buttons to copy all of
it to the clipboard and to open the log folder.
"""

from __future__ import annotations

import sys
import tomllib
from pathlib import Path

from PySide6.QtCore import Qt, QUrl
from PySide6.QtGui import QDesktopServices, QGuiApplication, QIcon
from PySide6.QtWidgets import (
    QDialog,
    QDialogButtonBox,
    QFormLayout,
    QLabel,
    QPushButton,
    QVBoxLayout,
    QWidget,
)

import core
from app import applog
from devices.rigconfig import DEFAULT_RIG, RESOURCES

ICON_DIR = RESOURCES / "icons"


def app_icon() -> QIcon:
    """The application icon, every PNG size (no SVG plugin needed)."""
    icon = QIcon()
    for png in sorted(ICON_DIR.glob("posemeter-*.png")):
        icon.addFile(str(png))
    return icon


def licence() -> str:
    """The licence the package declares (installed metadata, else ``pyproject.toml``)."""
    from importlib import metadata
    try:
        md = metadata.metadata("posemeter")
        text = md.get("License-Expression") or md.get("License")
        if text:
            return text
    except metadata.PackageNotFoundError:
        pass
    pyproject = Path(core.__file__).resolve().parent.parent / "pyproject.toml"
    try:
        lic = tomllib.loads(pyproject.read_text(encoding="utf-8"))["project"]["license"]
    except (OSError, KeyError, tomllib.TOMLDecodeError):
        return "see the distribution's licence file"
    return lic.get("text", "") if isinstance(lic, dict) else str(lic)


def rig_path(rig: str | Path | None) -> Path:
    """The rig file the window runs on (``None``: the default simulated rig)."""
    return Path(rig).resolve() if rig else DEFAULT_RIG


def info(rig: str | Path | None) -> list[tuple[str, str]]:
    """The rows of the dialog, (label, value)."""
    from PySide6.QtCore import qVersion
    return [
        ("Version", f"posemeter {core.__version__}"
                    + (" (bundle)" if getattr(sys, "frozen", False) else "")),
        ("Licence", licence()),
        ("Runtime", f"Python {sys.version.split()[0]}, Qt {qVersion()}"),
        ("Rig file", str(rig_path(rig))),
        ("Log file", str(applog.log_path())),
        ("Resources", str(RESOURCES)),
    ]


class AboutDialog(QDialog):
    def __init__(self, rig: str | Path | None = None, parent: QWidget | None = None):
        super().__init__(parent)
        self.setWindowTitle("About posemeter")
        self.rows = info(rig)
        lay = QVBoxLayout(self)
        head = QLabel("<b>posemeter</b> — pose metrology with cameras and cooperative targets")
        icon = QLabel()
        icon.setPixmap(app_icon().pixmap(64, 64))
        lay.addWidget(icon, alignment=Qt.AlignHCenter)
        lay.addWidget(head)
        form = QFormLayout()
        self.labels: dict[str, QLabel] = {}
        for name, value in self.rows:
            lab = QLabel(value)
            lab.setTextInteractionFlags(Qt.TextSelectableByMouse)
            form.addRow(name + ":", lab)
            self.labels[name] = lab
        lay.addLayout(form)
        buttons = QDialogButtonBox(QDialogButtonBox.Close)
        self.copy_button = QPushButton("Copy for a support request")
        self.copy_button.clicked.connect(self.copy)
        self.folder_button = QPushButton("Open log folder")
        self.folder_button.clicked.connect(self.open_log_folder)
        buttons.addButton(self.copy_button, QDialogButtonBox.ActionRole)
        buttons.addButton(self.folder_button, QDialogButtonBox.ActionRole)
        buttons.rejected.connect(self.reject)
        lay.addWidget(buttons)

    def text(self) -> str:
        return "\n".join(f"{k}: {v}" for k, v in self.rows)

    def copy(self) -> None:
        QGuiApplication.clipboard().setText(self.text())

    def open_log_folder(self) -> None:
        QDesktopServices.openUrl(QUrl.fromLocalFile(str(applog.log_path().parent)))
