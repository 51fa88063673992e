"""Rig configuration files and the ``posemeter acquire`` command, end to end."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from core.io.errors import InputError
from devices.rigconfig import DEFAULT_RIG, Rig, load_rig

ROOT = Path(__file__).resolve().parent.parent

TOML = """
kind = "posemeter-rig"
name = "two boards"

[engine]
sync = ["A", "B"]
buffer_frames = 1000

[devices.A]
type = "linecam"
url = "sim"
camera_id = 0
mode = "peaks"
line_rate_hz = 5000

[devices.B]
type = "linecam"
url = "sim"
camera_id = 1
mode = "peaks"
line_rate_hz = 5000
"""


def test_default_rig_is_the_simulated_one():
    cfg = load_rig()
    assert cfg.path == str(DEFAULT_RIG)
    assert [d.name for d in cfg.devices] == ["1L", "1R", "2L", "2R", "tilt", "area"]
    assert all(d.sim for d in cfg.devices)
    assert cfg.engine["sync"] == ["1L", "1R", "2L", "2R"]


def test_toml_rig_runs(tmp_path):
    p = tmp_path / "rig.toml"
    p.write_text(TOML)
    cfg = load_rig(p)
    with Rig(cfg) as rig:
        assert [d.params["url"].startswith("socket://127.0.0.1:") for d in rig.devices] == [True, True]
        eng = rig.engine()
        sets = []
        eng.subscribe(sets.extend, "aligned")
        eng.start()
        end = time.monotonic() + 15.0
        while sum(s.complete for s in sets) < 1000 and time.monotonic() < end:
            time.sleep(0.02)
        eng.stop()
    st = eng.stats()
    assert st["A"]["delivered"] > 1000 and st["A"].get("missing", 0) == 0
    assert st["engine"]["complete_sets"] >= 1000


def _write(tmp_path, obj, name="rig.json"):
    p = tmp_path / name
    p.write_text(json.dumps(obj))
    return p


def _rig(**devices):
    return {"kind": "posemeter-rig", "devices": devices}


@pytest.mark.parametrize("obj, message", [
    ({"kind": "other", "devices": {}}, "posemeter-rig"),
    (_rig(), "at least one device"),
    (_rig(a={"type": "laser"}), "devices.a.type"),
    (_rig(a={"type": "linecam", "url": "sim", "line_rate_hz": 0}),
     "a.line_rate_hz = 0 Hz is out of range"),
    (_rig(a={"type": "linecam", "url": "sim", "mode": "fast"}), "a.mode = 'fast' is not allowed"),
    (_rig(a={"type": "tilt", "url": "sim", "speed": 3}), "unknown parameter 'speed'"),
    ({**_rig(a={"type": "linecam", "url": "sim"}), "engine": {"sync": ["a", "b"]}},
     "engine.sync must list device names"),
    ({**_rig(a={"type": "linecam", "url": "sim"}), "calibrations": {"linecams": "nope.json"}},
     "calibrations.linecams: nope.json does not exist"),
])
def test_bad_rig_files_name_the_problem(tmp_path, obj, message):
    p = _write(tmp_path, obj)
    with pytest.raises(InputError) as e:
        load_rig(p)
    assert e.value.file == str(p)
    assert message in e.value.message


def test_bad_toml_is_input_error(tmp_path):
    p = tmp_path / "rig.toml"
    p.write_text("kind = \n")
    with pytest.raises(InputError, match="invalid TOML"):
        load_rig(p)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def test_acquire_on_the_simulated_rig_records_a_session(tmp_path):
    out = tmp_path / "run"
    r = _cli("acquire", "--seconds", "2", "-o", str(out), "--line-every", "20")
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "acquisition.json").read_text())
    devs = summary["devices"]
    for name in ("1L", "1R", "2L", "2R"):          # nominal 4000 lines, 40 tilt, 120 images
        assert devs[name]["delivered"] > 1000
        assert devs[name]["ring_dropped"] == 0 and devs[name].get("missing", 0) == 0
    assert devs["tilt"]["delivered"] >= 5 and devs["area"]["delivered"] >= 30
    assert devs["engine"]["shutdown_s"] < 1.0
    assert summary["far"]["located"] > 500 and summary["far"]["rel_error_max"] < 0.005
    assert summary["latency"]["median_ms"] > 0
    from core.session import read_session
    s = read_session(out / "session.h5")
    assert s.complete
    # the models the pipelines used are in the session as full records
    assert s.calibrations["linecams"]["kind"] == "line-camera-rig"
    assert set(s.calibrations["linecams"]["cameras"]) == {"1L", "1R", "2L", "2R"}
    assert s.calibrations["area_camera"]["kind"] == "pinhole"
    assert not list(out.glob(".*partial"))
    assert "1L: " in r.stderr


def test_acquire_with_a_bad_rig_exits_2_and_leaves_nothing(tmp_path, capsys):
    from app.cli import main
    p = _write(tmp_path, _rig(a={"type": "linecam", "url": "sim", "exposure_us": -1}))
    out = tmp_path / "run"
    assert main(["acquire", str(p), "--seconds", "1", "-o", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("posemeter: error: ")
    assert str(p) in lines[0] and "exposure_us" in lines[0]
    assert not out.exists()


def test_acquire_rejects_bad_seconds(tmp_path, capsys):
    from app.cli import main
    # an option value is checked while parsing (core/cli/argtypes.py): usage + error, exit 2
    with pytest.raises(SystemExit) as e:
        main(["acquire", "--seconds", "0", "-o", str(tmp_path / "x")])
    assert e.value.code == 2
    assert "error: argument --seconds: must be a positive number" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
