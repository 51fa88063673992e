"""The release build: a PyInstaller one-folder bundle, its tarball and SHA-256.

    python packaging/bundle.py [--dist DIR] [--work DIR]    # build (default dist/, build/)
    python packaging/bundle.py measure [DIR] [--runs N] [--cold] [--exe P]   # size, start-up

``python3 packaging/bootstrap.py bundle`` (``make bundle``) installs the ``bundle`` extra
(PyInstaller) into ``.venv`` and runs :func:`build` there.  It writes

* ``DIST/posemeter/`` — the folder a lab PC runs without Python: the ``posemeter``
  executable (every command, ``posemeter gui`` included), ``_internal/`` (Python, the
  libraries, the default rig files and icons under ``_internal/resources``), and at the
  top ``posemeter.desktop``, ``posemeter.png`` and ``install-desktop-entry.sh``;
* ``DIST/posemeter-<version>-linux-<arch>.tar.gz`` and ``….tar.gz.sha256``
  (``sha256sum -c`` format).

The PyInstaller spec (``packaging/posemeter.spec``) also covers Windows and macOS
(``docs/packaging.md``); the tarball step is for Linux.  Uses only the standard library
(PyInstaller runs as a subprocess of this interpreter).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tarfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "packaging" / "posemeter.spec"
NAME = "posemeter"
#: Qt plugin kinds the bundle may hold (the spec's QT_PLUGINS)
QT_PLUGIN_KINDS = {"platforms", "imageformats"}

DESKTOP_INSTALLER = """#!/bin/sh
# Add posemeter to the desktop menu of the current user (no root needed).
# Writes ~/.local/share/applications/posemeter.desktop pointing at this folder and the
# icon in the hicolor theme; re-run after moving the folder.  Remove with --remove.
set -e
here=$(cd "$(dirname "$0")" && pwd)
data=${XDG_DATA_HOME:-$HOME/.local/share}
if [ "$1" = "--remove" ]; then
    rm -f "$data/applications/posemeter.desktop"
    for s in SIZES; do rm -f "$data/icons/hicolor/${s}x${s}/apps/posemeter.png"; done
    exit 0
fi
mkdir -p "$data/applications"
for s in SIZES; do
    mkdir -p "$data/icons/hicolor/${s}x${s}/apps"
    cp "$here/_internal/resources/icons/posemeter-$s.png" "$data/icons/hicolor/${s}x${s}/apps/posemeter.png"
done
sed -e "s|^Exec=posemeter|Exec=\\"$here/posemeter\\"|" -e "s|^TryExec=.*|TryExec=$here/posemeter|" \\
    "$here/posemeter.desktop" > "$data/applications/posemeter.desktop"
command -v update-desktop-database >/dev/null && update-desktop-database -q "$data/applications" || true
echo "posemeter added to the desktop menu ($data/applications/posemeter.desktop)"
"""
ICON_SIZES = (16, 24, 32, 48, 64, 128, 256, 512)


@dataclass(frozen=True)
class Bundle:
    folder: Path            #: DIST/posemeter
    executable: Path        #: DIST/posemeter/posemeter
    tarball: Path
    sha256_file: Path
    size_bytes: int         #: the folder, unpacked
    tarball_bytes: int
    build_s: float


def version() -> str:
    text = (ROOT / "core" / "__init__.py").read_text(encoding="utf-8")
    return re.search(r'__version__\s*=\s*"([^"]+)"', text).group(1)


def folder_size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file() and not p.is_symlink())


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def check_contents(folder: Path) -> list[str]:
    """What must not be in the bundle: Qt plugins beyond platforms/image formats, test
    or benchmark code.  Returns the offending paths (empty: clean)."""
    bad = []
    for p in folder.rglob("*"):
        rel = p.relative_to(folder)
        parts = rel.parts
        if "plugins" in parts and "PySide6" in parts and p.is_dir():
            i = parts.index("plugins")
            if len(parts) == i + 2 and parts[i + 1] not in QT_PLUGIN_KINDS:
                bad.append(str(rel))
        if p.is_dir() and p.name in ("tests", "benchmarks") and "numpy" not in parts[:2]:
            bad.append(str(rel))
        if p.name in ("conftest.py", "pytest", "_pytest", "hypothesis"):
            bad.append(str(rel))
    return bad


def build(dist: Path | str = ROOT / "dist", work: Path | str = ROOT / "build" / "pyinstaller",
          quiet: bool = False) -> Bundle:
    """Run PyInstaller on the spec, add the desktop files, pack and checksum the folder."""
    dist, work = Path(dist).resolve(), Path(work).resolve()
    t0 = time.perf_counter()
    cmd = [sys.executable, "-m", "PyInstaller", "--noconfirm", "--clean",
           "--distpath", str(dist), "--workpath", str(work),
           "--log-level", "WARN" if quiet else "INFO", str(SPEC)]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    subprocess.run(cmd, cwd=ROOT, env=env, check=True)
    folder = dist / NAME
    exe = folder / NAME
    if not exe.is_file():
        raise SystemExit(f"bundle: PyInstaller made no {exe}")
    shutil.copy2(ROOT / "resources" / "posemeter.desktop", folder / "posemeter.desktop")
    shutil.copy2(ROOT / "resources" / "icons" / "posemeter-256.png", folder / "posemeter.png")
    inst = folder / "install-desktop-entry.sh"
    inst.write_text(DESKTOP_INSTALLER.replace("SIZES", " ".join(map(str, ICON_SIZES))))
    inst.chmod(0o755)
    bad = check_contents(folder)
    if bad:
        raise SystemExit("bundle: unexpected content:\n  " + "\n  ".join(bad[:40]))

    arch = platform.machine().lower() or "unknown"
    tarball = dist / f"{NAME}-{version()}-{sys.platform}-{arch}.tar.gz"
    tmp = tarball.with_name(tarball.name + ".part")
    with tarfile.open(tmp, "w:gz", compresslevel=6) as tf:
        tf.add(folder, arcname=NAME)
    tmp.replace(tarball)
    sha_file = tarball.with_name(tarball.name + ".sha256")
    sha_file.write_text(f"{sha256(tarball)}  {tarball.name}\n")
    return Bundle(folder, exe, tarball, sha_file, folder_size(folder), tarball.stat().st_size,
                  time.perf_counter() - t0)


def clean_env(home: Path) -> dict[str, str]:
    """An environment with no Python of ours: no .venv on PATH, no PYTHONPATH."""
    env = {"PATH": "/usr/local/bin:/usr/bin:/bin", "HOME": str(home),
           "XDG_DATA_HOME": str(home / ".local" / "share"), "LANG": "C.UTF-8",
           "QT_QPA_PLATFORM": "offscreen"}
    for k in ("DISPLAY", "XAUTHORITY", "TMPDIR"):
        if k in os.environ:
            env[k] = os.environ[k]
    return env


HIDE_SCRIPT = """set -e
for d in "$@"; do
  [ "$d" = -- ] && break
  if [ -d "$d" ]; then mount -t tmpfs -o ro,size=1k none "$d"
  elif [ -e "$d" ]; then mount --bind /dev/null "$d"; fi
done
while [ "$1" != -- ]; do shift; done
shift
exec "$@"
"""


def python_places() -> list[Path]:
    """What a bundle must not need: every Python interpreter on PATH (the caller's and the
    clean one), this interpreter and its venv, their standard libraries, the source tree."""
    import shutil as _sh
    ver = f"python{sys.version_info.major}.{sys.version_info.minor}"
    places = {ROOT}
    for prefix in {sys.prefix, sys.base_prefix, sys.exec_prefix, "/usr", "/usr/local"}:
        places |= {Path(prefix) / "lib" / ver, Path(prefix) / "lib" / "python3"}
    if sys.prefix != sys.base_prefix:
        places.add(Path(sys.prefix))                    # the venv (.venv) itself
    paths = os.environ.get("PATH", "").split(os.pathsep) + ["/usr/local/bin", "/usr/bin", "/bin"]
    for d in paths:
        for name in ("python", "python3", ver):
            found = _sh.which(name, path=d) if d else None
            if found:
                places.add(Path(found))
    for exe in (sys.executable, getattr(sys, "_base_executable", "")):
        if exe:
            places |= {Path(exe), Path(exe).resolve()}
    # a tmpfs on a folder hides what is below it: keep only the outermost of nested places
    keep = sorted(p for p in places if p.exists())
    return [p for p in keep
            if not any(q != p and q.is_dir() and p.is_relative_to(q) for q in keep)]


def without_python() -> list[str] | None:
    """A command prefix that runs a program in a private mount namespace where
    :func:`python_places` are empty (folders: an empty tmpfs; files: /dev/null), so a
    bundle that still reached for a Python of the machine fails.  Only the new
    namespace sees this (other programs are untouched).  ``None`` when that cannot be
    done here (not root, or no ``unshare``)."""
    import shutil as _sh
    if not hasattr(os, "geteuid") or os.geteuid() != 0 or _sh.which("unshare") is None:
        return None
    probe = subprocess.run(["unshare", "-m", "--propagation", "private", "true"],
                           capture_output=True)
    if probe.returncode != 0:
        return None
    return ["unshare", "-m", "--propagation", "private", "sh", "-c", HIDE_SCRIPT, "sh",
            *map(str, python_places()), "--"]


def _children_cpu() -> float:
    import resource
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def time_version(exe: Path, env: dict[str, str]) -> tuple[float, float]:
    """(wall, CPU seconds) of ``posemeter --version``."""
    c0, t0 = _children_cpu(), time.perf_counter()
    subprocess.run([str(exe), "--version"], env=env, check=True, capture_output=True)
    return time.perf_counter() - t0, _children_cpu() - c0


def time_window(exe: Path, env: dict[str, str], timeout: float = 180
                ) -> tuple[float, float, float]:
    """(seconds until the window is shown, total seconds until exit 0, CPU seconds of
    the process up to its exit) of ``posemeter gui`` with ``POSEMETER_QUIT_AFTER=0``."""
    env = dict(env, POSEMETER_QUIT_AFTER="0")
    c0, t0 = _children_cpu(), time.perf_counter()
    p = subprocess.Popen([str(exe), "gui"], env=env, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True)
    shown = None
    assert p.stderr is not None
    for line in p.stderr:
        if shown is None and "window shown" in line:
            shown = time.perf_counter() - t0
    code = p.wait(timeout=timeout)
    total = time.perf_counter() - t0
    if code != 0 or shown is None:
        raise SystemExit(f"bundle: posemeter gui exited {code}, window shown: {shown}")
    return shown, total, _children_cpu() - c0


def drop_caches() -> bool:
    """Empty the page cache (root only) so the next start is truly cold."""
    try:
        subprocess.run(["sync"], check=False)
        Path("/proc/sys/vm/drop_caches").write_text("3\n")
        return True
    except OSError:
        return False


def measure(folder: Path, runs: int = 5, cold: bool = False,
            exe: Path | None = None) -> dict[str, object]:
    """Size, and start-up times in a clean environment: the first run (after emptying the
    page cache when ``cold``; root only, it slows every other program for a while) and
    the median of ``runs`` warm runs, wall and CPU.  ``exe`` another ``posemeter`` to
    time the same way (e.g. ``.venv/bin/posemeter``, for comparison)."""
    exe = Path(exe) if exe else folder / NAME
    home = Path(os.environ.get("TMPDIR", "/tmp")) / f"posemeter-measure-{os.getpid()}"
    home.mkdir(parents=True, exist_ok=True)
    env = clean_env(home)
    cold = cold and drop_caches()
    v_first = time_version(exe, env)
    cold_w = cold and drop_caches()
    w_first = time_window(exe, env)
    v_warm = [time_version(exe, env) for _ in range(runs)]
    w_warm = [time_window(exe, env) for _ in range(runs)]
    shutil.rmtree(home, ignore_errors=True)
    med = statistics.median
    return {"executable": str(exe),
            "size_mb": folder_size(folder) / 1e6 if exe == folder / NAME else float("nan"),
            "page_cache_dropped": cold and cold_w,
            "version_first_s": v_first[0], "version_first_cpu_s": v_first[1],
            "version_warm_median_s": med(v[0] for v in v_warm),
            "version_warm_cpu_median_s": med(v[1] for v in v_warm),
            "window_first_s": w_first[0], "window_first_exit_s": w_first[1],
            "window_first_cpu_s": w_first[2],
            "window_warm_median_s": med(w[0] for w in w_warm),
            "window_warm_exit_median_s": med(w[1] for w in w_warm),
            "window_warm_cpu_median_s": med(w[2] for w in w_warm),
            "runs": runs, "load_average": " ".join(f"{x:.1f}" for x in os.getloadavg())}


def main(argv: list[str]) -> int:
    if argv and argv[0] == "measure":
        ap = argparse.ArgumentParser(prog="bundle.py measure")
        ap.add_argument("folder", nargs="?", default=str(ROOT / "dist" / NAME))
        ap.add_argument("--runs", type=int, default=5)
        ap.add_argument("--cold", action="store_true",
                        help="empty the page cache before the first runs (root)")
        ap.add_argument("--exe", help="time this posemeter instead (e.g. .venv/bin/posemeter)")
        a = ap.parse_args(argv[1:])
        for k, v in measure(Path(a.folder), a.runs, a.cold, a.exe).items():
            print(f"{k:28s} {v:.2f}" if isinstance(v, float) else f"{k:28s} {v}")
        return 0
    ap = argparse.ArgumentParser(prog="bundle.py", description=__doc__.splitlines()[0])
    ap.add_argument("--dist", default=str(ROOT / "dist"))
    ap.add_argument("--work", default=str(ROOT / "build" / "pyinstaller"))
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    b = build(a.dist, a.work, quiet=a.quiet)
    print(f"bundle: {b.folder} ({b.size_bytes / 1e6:.0f} MB), {b.tarball.name} "
          f"({b.tarball_bytes / 1e6:.0f} MB), {b.sha256_file.name}; built in {b.build_s:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
