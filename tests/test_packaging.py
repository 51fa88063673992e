"""The release build's pieces that need no PyInstaller run (normal suite, fast).

The bundle itself is built and run by ``tests/test_bundle.py`` (marked slow: ``make
bundle-test``, and ``.ci/run`` after the README test command).  Here: the content check
that refuses a bundle with stray Qt plugins or test code, the desktop-entry installer
shipped in the bundle, the desktop entry and icons, and that PyInstaller stays a build
tool (the ``bundle`` extra), never a dependency of the installed program.
"""

from __future__ import annotations

import configparser
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "packaging"))
import bundle as bundle_build  # noqa: E402  (packaging/bundle.py)


def _fake_bundle(folder: Path) -> Path:
    """A folder shaped like DIST/posemeter with the files the installer reads."""
    internal = folder / "_internal"
    (internal / "resources" / "icons").mkdir(parents=True)
    for s in bundle_build.ICON_SIZES:
        shutil.copy2(ROOT / "resources" / "icons" / f"posemeter-{s}.png",
                     internal / "resources" / "icons" / f"posemeter-{s}.png")
    shutil.copy2(ROOT / "resources" / "posemeter.desktop", folder / "posemeter.desktop")
    exe = folder / "posemeter"
    exe.write_text("#!/bin/sh\nexit 0\n")
    exe.chmod(0o755)
    (internal / "PySide6" / "Qt" / "plugins" / "platforms").mkdir(parents=True)
    (internal / "PySide6" / "Qt" / "plugins" / "imageformats").mkdir(parents=True)
    return folder


def test_content_check_accepts_a_clean_bundle_and_names_each_stray(tmp_path):
    folder = _fake_bundle(tmp_path / "posemeter")
    assert bundle_build.check_contents(folder) == []
    plugins = folder / "_internal" / "PySide6" / "Qt" / "plugins"
    (plugins / "wayland-shell-integration").mkdir()
    (folder / "_internal" / "app" / "tests").mkdir(parents=True)
    (folder / "_internal" / "benchmarks").mkdir()
    (folder / "_internal" / "conftest.py").write_text("")
    (folder / "_internal" / "_pytest").mkdir()
    bad = set(bundle_build.check_contents(folder))
    assert bad == {"_internal/PySide6/Qt/plugins/wayland-shell-integration",
                   "_internal/app/tests", "_internal/benchmarks", "_internal/conftest.py",
                   "_internal/_pytest"}


def test_desktop_installer_points_the_entry_at_the_folder_and_removes_it(tmp_path):
    folder = _fake_bundle(tmp_path / "opt dir" / "posemeter")   # a space in the path
    inst = folder / "install-desktop-entry.sh"
    inst.write_text(bundle_build.DESKTOP_INSTALLER.replace(
        "SIZES", " ".join(map(str, bundle_build.ICON_SIZES))))
    inst.chmod(0o755)
    data = tmp_path / "xdg"
    env = dict(os.environ, XDG_DATA_HOME=str(data))
    r = subprocess.run([str(inst)], env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    entry = data / "applications" / "posemeter.desktop"
    cp = configparser.ConfigParser(interpolation=None)
    cp.optionxform = str
    cp.read(entry)
    d = cp["Desktop Entry"]
    assert d["Exec"] == f'"{folder / "posemeter"}" gui'
    assert d["TryExec"] == str(folder / "posemeter")
    assert d["Icon"] == "posemeter"
    for s in bundle_build.ICON_SIZES:
        icon = data / "icons" / "hicolor" / f"{s}x{s}" / "apps" / "posemeter.png"
        assert icon.read_bytes() == (ROOT / "resources" / "icons" /
                                     f"posemeter-{s}.png").read_bytes()
    if shutil.which("desktop-file-validate"):
        v = subprocess.run(["desktop-file-validate", str(entry)], capture_output=True,
                           text=True)
        assert v.returncode == 0, v.stdout + v.stderr
    r = subprocess.run([str(inst), "--remove"], env=env, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    assert not entry.exists()
    assert not list((data / "icons").rglob("posemeter.png"))


def test_desktop_entry_matches_the_application():
    cp = configparser.ConfigParser(interpolation=None)
    cp.optionxform = str
    cp.read(ROOT / "resources" / "posemeter.desktop")
    d = cp["Desktop Entry"]
    assert d["Type"] == "Application"
    assert d["Exec"] == "posemeter gui"
    assert d["Icon"] == "posemeter"
    # 1.0–1.4 are what every validator in use knows (Debian 12's rejects 1.5)
    assert d["Version"] in {"1.0", "1.1", "1.2", "1.3", "1.4"}
    assert d["Terminal"] == "false"
    # app/desktop.py sets desktopFileName "posemeter": the window groups under this entry
    assert 'setDesktopFileName("posemeter")' in (ROOT / "app" / "desktop.py").read_text()
    for s in bundle_build.ICON_SIZES:
        png = (ROOT / "resources" / "icons" / f"posemeter-{s}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        w, h = int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")
        assert (w, h) == (s, s)


def test_pyinstaller_is_a_build_tool_not_a_dependency():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    names = [d.split(">")[0].split("=")[0].split("[")[0].strip().lower()
             for d in project["dependencies"]]
    assert "pyinstaller" not in names
    assert any(d.lower().startswith("pyinstaller") for d in
               project["optional-dependencies"]["bundle"])
    assert not any(d.lower().startswith("pyinstaller") for d in
                   project["optional-dependencies"]["test"])


@pytest.mark.parametrize("module", ["core", "devices", "app"])
def test_no_runtime_module_imports_pyinstaller(module):
    imports = re.compile(r"^\s*(import|from)\s+PyInstaller\b", re.M)
    hits = [p for p in (ROOT / module).rglob("*.py") if imports.search(p.read_text())]
    assert hits == []
