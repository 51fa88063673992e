"""``pip install`` from the sdist and the wheel works without the source tree.

Offline and fast: the sdist is built from a copy of the package sources, the wheel from
the unpacked sdist (so the sdist is proven complete), both with setuptools' PEP 517
hooks and no build isolation (the ``test`` extra brings setuptools>=77 and wheel).  In an
environment made before that extra existed (setuptools < 77, which cannot read the SPDX
licence string, or without ``bdist_wheel``), both are built with the build requirements
of ``pyproject.toml`` installed into a scratch directory from the package registry
(what pip's build isolation does).  The wheel goes into a fresh venv with ``--no-deps``; the
heavy dependencies (numpy, PySide6, …) are made visible from this interpreter's
site-packages by a ``.pth`` file (a path in a ``.pth`` file does not run that directory's
own ``.pth`` files, so the editable install of the source tree stays invisible).
``PYTHONPATH`` is removed and the commands run from an unrelated directory.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import site
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SOURCES = ("pyproject.toml", "README.md", "core", "devices", "app", "resources")
IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")


def _hook(src: Path, call: str, backend: Path | None = None) -> str:
    """Run ``setuptools.build_meta.<call>`` in ``src`` (with the setuptools installed in
    ``backend`` when given); returns the file name it made.  A warning of the backend
    (a deprecated ``pyproject.toml`` form) fails the build."""
    code = ("import warnings; warnings.simplefilter('error'); "
            f"from setuptools import build_meta as b; print(b.{call})")
    env = _clean_env(**({"PYTHONPATH": str(backend)} if backend else {}))
    r = subprocess.run([sys.executable, "-c", code], cwd=src, capture_output=True,
                       text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout.strip().splitlines()[-1]


def _can_build_offline() -> bool:
    """setuptools here reads the SPDX licence string (>= 77) and has ``bdist_wheel``
    (>= 70.1 has its own; older ones need wheel)."""
    import setuptools
    major = int(setuptools.__version__.split(".")[0])
    return major >= 77 and (importlib.util.find_spec("setuptools.command.bdist_wheel")
                            is not None or importlib.util.find_spec("wheel") is not None)


def _build_backend(tmp: Path) -> Path | None:
    """None when this environment builds; else a directory holding ``pyproject.toml``'s
    build requirements, installed from the package registry."""
    if _can_build_offline():
        return None
    import tomllib
    req = tomllib.loads((ROOT / "pyproject.toml").read_text())["build-system"]["requires"]
    target = tmp / "backend"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--target",
                        str(target), *req], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return target


def _clean_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env.update(QT_QPA_PLATFORM="offscreen", **extra)
    return env


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in SOURCES:
        p = ROOT / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=IGNORE)
        else:
            shutil.copy2(p, src / name)
    dist = tmp / "dist"
    backend = _build_backend(tmp)
    sdist = dist / _hook(src, f"build_sdist({str(dist)!r})", backend)
    with tarfile.open(sdist) as tf:
        tf.extractall(tmp / "unpacked", filter="data")
    (unpacked,) = (tmp / "unpacked").iterdir()
    wheel = dist / _hook(unpacked, f"build_wheel({str(dist)!r})", backend)
    assert wheel.suffix == ".whl"

    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    # without PYTHONPATH: a source tree on it that holds posemeter.egg-info (left by an
    # in-tree `pip install .`) makes pip take the wheel as installed and skip it
    r = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q",
                        "--no-deps", "--no-index", str(wheel)],
                       capture_output=True, text=True, timeout=300, env=_clean_env())
    assert r.returncode == 0, r.stderr[-3000:]
    purelib = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                             capture_output=True, text=True, check=True).stdout.strip()
    deps = [p for p in site.getsitepackages() if Path(p).is_dir()]
    (Path(purelib) / "_posemeter_test_deps.pth").write_text("\n".join(deps) + "\n")
    work = tmp / "work"
    work.mkdir()
    return {"venv": venv, "py": py, "exe": venv / "bin" / "posemeter", "work": work,
            "purelib": Path(purelib), "sdist": sdist, "wheel": wheel}


def _run(cmd, cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([str(c) for c in cmd], cwd=cwd, env=_clean_env(),
                          capture_output=True, text=True, timeout=timeout)


def test_sdist_and_wheel_carry_the_resources(installed):
    with tarfile.open(installed["sdist"]) as tf:
        names = {n.split("/", 1)[1] for n in tf.getnames() if "/" in n}
    import zipfile
    with zipfile.ZipFile(installed["wheel"]) as zf:
        in_wheel = set(zf.namelist())
    for f in ("resources/rig_simulated.json", "resources/app_rig_near.json",
              "resources/rig_system_a.json", "resources/system_a/wall1_camera.json",
              "resources/posemeter.desktop", "resources/icons/posemeter.svg",
              "resources/icons/posemeter-256.png", "resources/icons/posemeter.ico",
              "resources/icons/posemeter.icns"):
        assert f in names, f"{f} missing from the sdist"
        assert f in in_wheel, f"{f} missing from the wheel"
    assert not any(n.startswith(("tests/", "benchmarks/", "tools/")) for n in in_wheel)


def test_installed_package_runs_from_the_venv_not_the_tree(installed):
    code = ("import core, devices.rigconfig as r, app.about as a; "
            "cfg = r.load_rig(None); "
            "print(core.__file__); print(r.DEFAULT_RIG); print(cfg.name); "
            "print(len(list(a.ICON_DIR.glob('posemeter-*.png')))); print(a.licence())")
    r = _run([installed["py"], "-c", code], installed["work"])
    assert r.returncode == 0, r.stderr[-3000:]
    core_file, rig, rig_name, n_png, lic = r.stdout.strip().splitlines()
    purelib = installed["purelib"].resolve()
    assert Path(core_file).resolve().is_relative_to(purelib)
    assert Path(rig).resolve() == purelib / "resources" / "rig_simulated.json"
    assert not Path(core_file).resolve().is_relative_to(ROOT)
    assert rig_name
    assert int(n_png) >= 6
    assert lic


def test_wheel_cli_simulate_and_report(installed):
    exe, work = installed["exe"], installed["work"]
    r = _run([exe, "--version"], work)
    assert r.returncode == 0, r.stderr
    import core
    assert core.__version__ in r.stdout
    out = work / "beams"
    r = _run([exe, "simulate", "beams", "-o", out], work)
    assert r.returncode == 0, r.stderr[-3000:]
    assert (out / "session.h5").is_file()
    r = _run([exe, "report", out / "session.h5"], work)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "posemeter session report" in r.stdout
    assert "beams" in r.stdout
