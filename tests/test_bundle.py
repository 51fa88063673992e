"""The PyInstaller bundle, built in a temporary folder and run from a clean environment.

Marked ``slow`` (a build takes minutes of CPU): deselected by the normal test command,
run by ``make bundle-test`` (``pytest -m slow tests/test_bundle.py``).  With
``POSEMETER_BUNDLE=DIR/posemeter`` the tests check an existing bundle folder instead of
building one (its tarball is then not checked).

The clean environment: ``PATH=/usr/local/bin:/usr/bin:/bin`` (no ``.venv``), no
``PYTHONPATH``, ``HOME`` and ``XDG_DATA_HOME`` in the temporary folder, the working
directory outside the source tree.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "packaging"))
import bundle as bundle_build  # noqa: E402  (packaging/bundle.py)

pytestmark = pytest.mark.slow
GUI_QUIT_S = 2


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bundle")
    given = os.environ.get("POSEMETER_BUNDLE")
    if given:
        folder, tarball = Path(given).resolve(), None
    else:
        b = bundle_build.build(tmp / "dist", tmp / "work", quiet=True)
        folder, tarball = b.folder, b.tarball
    home = tmp / "home"
    home.mkdir()
    env = bundle_build.clean_env(home)
    return {"folder": folder, "exe": folder / "posemeter", "tarball": tarball,
            "env": env, "home": home, "work": tmp}


def _run(built, *args, timeout=600, **env):
    return subprocess.run([str(built["exe"]), *map(str, args)], cwd=built["home"],
                          env=dict(built["env"], **env), capture_output=True, text=True,
                          timeout=timeout)


def test_clean_environment_has_no_python_of_ours(built):
    env = built["env"]
    assert "PYTHONPATH" not in env
    assert ".venv" not in env["PATH"]
    assert not Path(built["exe"]).resolve().is_relative_to(ROOT / ".venv")


def test_contents_and_tarball(built):
    folder = built["folder"]
    assert bundle_build.check_contents(folder) == []
    internal = folder / "_internal"
    kinds = {p.name for p in (internal / "PySide6" / "Qt" / "plugins").iterdir()}
    assert kinds <= {"platforms", "imageformats"}
    for f in ("resources/rig_simulated.json", "resources/app_rig_near.json",
              "resources/rig_system_a.json", "resources/system_a/wall1_camera.json",
              "resources/icons/posemeter-256.png", "resources/posemeter.desktop"):
        assert (internal / f).is_file(), f
    for f in ("posemeter.desktop", "posemeter.png", "install-desktop-entry.sh"):
        assert (folder / f).is_file(), f
    assert not list(internal.rglob("test_*.py"))
    tarball = built["tarball"]
    if tarball is None:
        pytest.skip("POSEMETER_BUNDLE given: no tarball built here")
    line = Path(str(tarball) + ".sha256").read_text().split()
    assert line[1] == tarball.name
    assert line[0] == hashlib.sha256(tarball.read_bytes()).hexdigest()
    with tarfile.open(tarball) as tf:
        names = tf.getnames()
    assert "posemeter/posemeter" in names
    assert "posemeter/_internal/resources/rig_simulated.json" in names


def test_version(built):
    r = _run(built, "--version", timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"posemeter {bundle_build.version()}"


def test_demo_beams_and_report(built):
    out = built["home"] / "beams"
    r = _run(built, "demo", "beams", "-o", out)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "PASS" in r.stdout
    session = out / "session.h5"
    import h5py
    with h5py.File(session, "r") as f:        # readable, and a posemeter session
        assert len(f.keys()) > 0
    r = _run(built, "report", session)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "posemeter session report" in r.stdout
    r = _run(built, "report", out / "attitude.csv")   # not a session: the contract's exit 2
    assert r.returncode == 2
    assert r.stderr.startswith("posemeter: error: ")


def test_gui_opens_and_quits_by_itself(built):
    r = _run(built, "gui", timeout=180, POSEMETER_QUIT_AFTER=str(GUI_QUIT_S))
    assert r.returncode == 0, r.stderr[-3000:]
    assert "window shown after" in r.stderr
    log = built["home"] / ".local" / "share" / "posemeter" / "posemeter.log"
    text = log.read_text()
    assert "(bundle)" in text and "start: posemeter" in text
    assert "window shown" in text and "exit" in text
