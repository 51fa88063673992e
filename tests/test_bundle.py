"""The PyInstaller bundle, built in a temporary folder and run from a clean environment.

Marked ``slow`` (a build takes minutes of CPU): deselected by the normal test command,
run by ``make bundle-test`` (``pytest -m slow tests/test_bundle.py``).  With
``POSEMETER_BUNDLE=DIR/posemeter`` the tests check an existing bundle folder instead of
building one (its tarball is then not checked; it must be built from this tree, or
``test_every_command_answers_help`` finds the commands it lacks).

The clean environment: ``PATH=/usr/local/bin:/usr/bin:/bin`` (no ``.venv``), no
``PYTHONPATH``, ``HOME`` and ``XDG_DATA_HOME`` in the temporary folder, the working
directory outside the source tree.  As root (CI, this machine) every command also runs in
a private mount namespace where no Python exists: the machine's interpreters, their
standard libraries, ``.venv`` and the source tree are hidden (``bundle.without_python``).
The built bundle is run from its unpacked tarball, the file a lab PC receives.
"""

from __future__ import annotations

import hashlib
import os
import re
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "packaging"))
import bundle as bundle_build  # noqa: E402  (packaging/bundle.py)

pytestmark = pytest.mark.slow
GUI_QUIT_S = 5          # long enough for every simulated device to connect, even under load


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bundle")
    given = os.environ.get("POSEMETER_BUNDLE")
    if given:
        folder, tarball, run_from = Path(given).resolve(), None, Path(given).resolve()
    else:
        b = bundle_build.build(tmp / "dist", tmp / "work", quiet=True)
        folder, tarball = b.folder, b.tarball
        with tarfile.open(tarball) as tf:              # what the lab PC gets
            tf.extractall(tmp / "unpacked", filter="tar")
        run_from = tmp / "unpacked" / "posemeter"
    home = tmp / "home"
    home.mkdir()
    env = bundle_build.clean_env(home)
    return {"folder": folder, "exe": run_from / "posemeter", "tarball": tarball,
            "env": env, "home": home, "work": tmp, "prefix": bundle_build.without_python()}


def _run(built, *args, timeout=600, **env):
    return subprocess.run([*(built["prefix"] or []), str(built["exe"]), *map(str, args)],
                          cwd=built["home"], env=dict(built["env"], **env),
                          capture_output=True, text=True, timeout=timeout)


def test_no_python_is_reachable_from_the_bundle(built):
    if built["prefix"] is None:
        pytest.skip("not root or no unshare: only PATH/PYTHONPATH are cleaned")
    for cmd in (["python3", "-c", "0"], [sys.executable, "-c", "0"]):
        r = subprocess.run([*built["prefix"], *cmd], cwd=built["home"], env=built["env"],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode != 0, cmd
    r = subprocess.run([*built["prefix"], "ls", "-A", str(ROOT)], env=built["env"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout == "", "the source tree is still visible"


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


def test_report_plots_export_and_replay(built):
    """The commands that load more at run time: matplotlib (report -o), CSV export,
    the replay pipeline."""
    out = built["home"] / "beams2"
    r = _run(built, "demo", "beams", "-o", out)
    assert r.returncode == 0, r.stderr[-3000:]
    session = out / "session.h5"
    r = _run(built, "report", session, "-o", out / "report.html")
    assert r.returncode == 0, r.stderr[-3000:]
    assert (out / "report.html").read_text().count("data:image/png") >= 3
    r = _run(built, "report", session, "-o", out / "plots")
    assert r.returncode == 0, r.stderr[-3000:]
    assert len(list((out / "plots").glob("*.png"))) >= 3
    r = _run(built, "export", session, "-o", out / "csv")
    assert r.returncode == 0, r.stderr[-3000:]
    assert (out / "csv" / "results_attitude.csv").read_text().count("\n") > 1000
    r = _run(built, "replay", session, "-o", out / "replayed.h5")
    assert r.returncode == 0, r.stderr[-3000:]
    assert (out / "replayed.h5").is_file()


def test_every_command_answers_help(built):
    from app.cli import COMMANDS
    for cmd in COMMANDS:
        r = _run(built, *cmd.path, "--help", timeout=120)
        assert r.returncode == 0, (cmd.path, r.stderr[-2000:])
        assert r.stdout.startswith("usage: posemeter " + " ".join(cmd.path)), cmd.path


def test_acquire_reaches_the_simulated_devices(built):
    """The engine over the simulated twins: child processes started with the bundle's own
    executable (``posemeter -m devices.sim_server``), talked to through pyserial URLs
    (whose handlers pyserial imports by name at run time)."""
    out = built["home"] / "acquire"
    r = _run(built, "acquire", "--seconds", "3", "-o", out)
    assert r.returncode == 0, (r.stdout[-2000:], r.stderr[-3000:])
    assert "not known" not in r.stdout + r.stderr
    r = _run(built, "report", out / "session.h5")
    assert r.returncode == 0, r.stderr[-3000:]
    assert "posemeter session report" in r.stdout


def _device_states(log: str) -> dict[str, list[str]]:
    """device name -> the states it went through, from the log's state lines."""
    states: dict[str, list[str]] = {}
    for m in re.finditer(r"device (\S+) state: (\w+) -> (\w+)", log):
        states.setdefault(m.group(1), [m.group(2)]).append(m.group(3))
    return states


def test_gui_opens_and_quits_by_itself(built):
    r = _run(built, "gui", timeout=180, POSEMETER_QUIT_AFTER=str(GUI_QUIT_S))
    assert r.returncode == 0, r.stderr[-3000:]
    assert "window shown after" in r.stderr
    log = built["home"] / ".local" / "share" / "posemeter" / "posemeter.log"
    text = log.read_text()
    assert "(bundle)" in text and "start: posemeter" in text
    assert "window shown" in text and "exit" in text
    # every device of the default simulated rig connected and streamed (not just retried)
    states = _device_states(text)
    assert len(states) >= 2, text[-3000:]
    for name, seq in states.items():
        assert "streaming" in seq, f"device {name} never streamed: {seq}\n{text[-3000:]}"
    assert "not known" not in text
