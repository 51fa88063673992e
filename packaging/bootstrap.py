#!/usr/bin/env python3
"""Set up posemeter on a fresh machine (only Python 3.11 and pip needed) and run it.

    python3 packaging/bootstrap.py run    # install, then the main job on the simulated rigs
    python3 packaging/bootstrap.py test   # install with test extras, then the test suite
    python3 packaging/bootstrap.py gui    # install, then the application in a window
    python3 packaging/bootstrap.py bench  # install, then the benchmarks
    python3 packaging/bootstrap.py bundle # install PyInstaller, build dist/posemeter + tarball
    python3 packaging/bootstrap.py bundle-test  # build the bundle in a temporary folder, run it

``test`` runs the suite without the tests marked ``slow`` (the bundle build:
pyproject's pytest ``addopts`` deselect them); ``bundle-test`` runs only those.

What it does, in order:
1. installs the system libraries Qt needs when they are missing (Debian/Ubuntu,
   ``apt-get update`` first; skipped with a warning when not root or no apt-get);
2. creates ``.venv`` beside the project (reused when it exists) and installs the
   project into it (editable, with the extras the step needs);
3. runs the step inside that environment.
Uses only the standard library, so it runs before anything is installed.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VENV = ROOT / ".venv"

#: shared library → Debian package; what Qt needs for the offscreen platform
QT_LIBS = {
    "libEGL.so.1": "libegl1",
    "libGL.so.1": "libgl1",
    "libxkbcommon.so.0": "libxkbcommon0",
    "libfontconfig.so.1": "libfontconfig1",
    "libfreetype.so.6": "libfreetype6",
    "libglib-2.0.so.0": "libglib2.0-0",
    "libdbus-1.so.3": "libdbus-1-3",
}
#: and for a real window (xcb platform), e.g. under Xvfb
XCB_LIBS = {
    "libxcb-cursor.so.0": "libxcb-cursor0",
    "libxkbcommon-x11.so.0": "libxkbcommon-x11-0",
    "libxcb-icccm.so.4": "libxcb-icccm4",
    "libxcb-keysyms.so.1": "libxcb-keysyms1",
    "libxcb-image.so.0": "libxcb-image0",
    "libxcb-render-util.so.0": "libxcb-render-util0",
    "libxcb-shape.so.0": "libxcb-shape0",
    "libxcb-xinerama.so.0": "libxcb-xinerama0",
    "libX11-xcb.so.1": "libx11-xcb1",
}
#: program → Debian package; what PyInstaller runs on Linux (the bundle steps only)
BUILD_TOOLS = {"objdump": "binutils", "objcopy": "binutils", "ldd": "libc-bin"}


def log(msg: str) -> None:
    print(f"[bootstrap] {msg}", flush=True)


def missing_libs(libs: dict[str, str]) -> list[str]:
    try:
        out = subprocess.run(["ldconfig", "-p"], capture_output=True, text=True).stdout
    except OSError:
        return []
    return sorted({pkg for lib, pkg in libs.items() if lib not in out})


def missing_tools(tools: dict[str, str]) -> list[str]:
    return sorted({pkg for exe, pkg in tools.items() if shutil.which(exe) is None})


def ensure_system_libs(libs: dict[str, str], tools: dict[str, str] | None = None) -> None:
    pkgs = sorted(set(missing_libs(libs)) | set(missing_tools(tools or {})))
    if not pkgs:
        return
    if not shutil.which("apt-get") or os.geteuid() != 0:
        log(f"warning: missing system packages {' '.join(pkgs)}; install them as root "
            "(Qt may not start without them)")
        return
    log(f"installing system packages: {' '.join(pkgs)}")
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    subprocess.run(["apt-get", "update", "-qq"], check=True, env=env)
    subprocess.run(["apt-get", "install", "-y", "-qq", "--no-install-recommends", *pkgs],
                   check=True, env=env)


def venv_python() -> Path:
    return VENV / "bin" / "python"


def ensure_venv(extras: str) -> None:
    if not venv_python().exists():
        log(f"creating {VENV}")
        venv.EnvBuilder(with_pip=True, clear=False).create(VENV)
    py = str(venv_python())
    stamp = VENV / f".installed-{extras or 'base'}"
    pyproject = ROOT / "pyproject.toml"
    if stamp.exists() and stamp.stat().st_mtime >= pyproject.stat().st_mtime:
        log("environment up to date")
        return
    log(f"installing posemeter[{extras}] into {VENV}")
    subprocess.run([py, "-m", "pip", "install", "-q", "--upgrade", "pip"], check=True)
    target = f".[{extras}]" if extras else "."
    subprocess.run([py, "-m", "pip", "install", "-q", "-e", target], check=True, cwd=ROOT)
    stamp.touch()


def run(cmd: list[str], env: dict[str, str] | None = None) -> int:
    log("running: " + " ".join(cmd))
    return subprocess.run(cmd, cwd=ROOT, env=env).returncode


def main(argv: list[str]) -> int:
    step = argv[0] if argv else "run"
    rest = argv[1:]
    bindir = VENV / "bin"
    if step == "run":
        ensure_system_libs(QT_LIBS)
        ensure_venv("report")
        pm = str(bindir / "posemeter")
        # System A end to end (calibrate both walls, 1000-sample sweep, the paper's tables)
        code = run([pm, "demo", "beams", "-o", "out/beams", *rest])
        if code:
            return code
        # System B live: the simulated devices through the acquisition engine, recorded
        code = run([pm, "acquire", "--seconds", "10", "-o", "out/acquire"])
        if code:
            return code
        code = run([pm, "report", "out/acquire/session.h5"])
        if code:
            return code
        # System A live: wall cameras + turntable twins through the engine, recorded, and
        # the paper's Table 2 from the recorded session
        code = run([pm, "acquire", "resources/rig_system_a.json", "--seconds", "8",
                    "-o", "out/acquire_system_a"])
        if code:
            return code
        return run([pm, "report", "out/acquire_system_a/session.h5"])
    if step == "test":
        ensure_system_libs(QT_LIBS)
        ensure_venv("test,report")
        env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
        # tests marked slow (the bundle build) are deselected by pyproject's addopts
        return run([str(venv_python()), "-m", "pytest", *rest], env=env)
    if step == "bundle":
        ensure_system_libs(QT_LIBS, BUILD_TOOLS)
        ensure_venv("bundle,report")
        # the build itself: packaging/bundle.py build() (also used by tests/test_bundle.py)
        return run([str(venv_python()), "packaging/bundle.py", *rest])
    if step == "bundle-test":
        ensure_system_libs(QT_LIBS, BUILD_TOOLS)
        ensure_venv("test,report,bundle")
        env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
        return run([str(venv_python()), "-m", "pytest", "-m", "slow", "tests/test_bundle.py",
                    *rest], env=env)
    if step == "gui":
        ensure_system_libs({**QT_LIBS, **XCB_LIBS})
        ensure_venv("report")
        return run([str(bindir / "posemeter"), "gui", *rest])
    if step == "bench":
        ensure_system_libs(QT_LIBS)
        ensure_venv("test,report")
        return run([str(venv_python()), "benchmarks/run.py", *rest])
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
