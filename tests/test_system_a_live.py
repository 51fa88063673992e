"""System A live, end to end: the simulated rig (two wall-camera twins on one trigger, the
turntable twin on a pty) → engine → spots → attitude → session → report → replay."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from core.io.errors import InputError
from core.session import read_session
from devices.rigconfig import SYSTEM_A_RIG, Rig, load_rig

ROOT = Path(__file__).resolve().parent.parent


def _cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    out = tmp_path_factory.mktemp("system_a") / "run"
    r = _cli("acquire", str(SYSTEM_A_RIG), "--seconds", "6", "-o", str(out))
    assert r.returncode == 0, r.stderr
    return out, r


def test_live_session_attitude_within_a_minute_of_the_turntable(live):
    out, r = live
    s = read_session(out / "session.h5")
    assert s.complete and s.kind == "beams"
    assert set(s.calibrations) >= {"wall1", "wall2"}
    assert s.calibrations["wall1"]["kind"] == "plane-camera"
    n = len(s.results["attitude"]["t"])
    assert n >= 150                                   # 100 fps nominal, a loaded machine
    assert len(s.reference["attitude"]["t"]) >= 200   # the turntable at 200 Hz
    st = s.statistics["groups"]["attitude"]["attitude"]
    for axis in ("pitch", "yaw", "roll"):
        assert st["aligned"][axis]["n"] >= 100
        assert st["aligned"][axis]["std"] < 1.0, (axis, st["aligned"][axis])   # seed 000: < 1′
    # the estimated misalignment is the twin's (1.5, -2, 1)′ world → table rotation
    est = np.array(st["alignment"]["euler_deg"]) * 60
    assert np.all(np.abs(est - np.array([-1.5, 2.0, -1.0])) < 0.5), est
    # frame pairs: the two cameras share counters and trigger times
    assert np.all(np.diff(s.streams["spots"]["frame"]) >= 1)
    summary = json.loads((out / "acquisition.json").read_text())
    assert summary["beams"]["solved"] == int(np.sum(s.results["attitude"]["valid"])) >= 0.95 * n, \
        (summary["beams"], {k: summary["devices"][k].get("missing") for k in ("wall1", "wall2")})
    assert summary["devices"]["turntable"].get("checksum_error", 0) == 0


def test_report_prints_table_2(live):
    out, _ = live
    r = _cli("report", str(out / "session.h5"))
    assert r.returncode == 0, r.stderr
    assert "results/attitude vs reference/attitude" in r.stdout
    assert "Attitude error, alignment removed (arcminutes)" in r.stdout
    for axis in ("pitch", "yaw", "roll"):
        assert axis in r.stdout


def test_replay_with_a_perturbed_wall_calibration_is_different_and_derived(live, tmp_path):
    out, _ = live
    s = read_session(out / "session.h5")
    rec = dict(s.calibrations["wall1"])
    rec.pop("models", None)
    rec.pop("mapping", None)
    H = np.array(rec["homography"], float)
    H[0] += 3.0 * H[2]                                # the wall image shifted by 3 px in u
    rec["homography"] = H.tolist()
    new_cal = tmp_path / "wall1_new.json"
    new_cal.write_text(json.dumps(rec))
    new = tmp_path / "replayed.h5"
    r = _cli("replay", str(out / "session.h5"), "-o", str(new), "--calibration",
             f"wall1={new_cal}")
    assert r.returncode == 0, r.stderr
    d = read_session(new)
    assert d.provenance["derived_from_uuid"] == s.uuid
    assert "wall1" in d.provenance["replaced_calibrations"]
    a0 = np.column_stack([s.results["attitude"][k] for k in ("pitch", "yaw", "roll")])
    a1 = np.column_stack([d.results["attitude"][k] for k in ("pitch", "yaw", "roll")])
    assert a0.shape == a1.shape
    ok = np.all(np.isfinite(a0) & np.isfinite(a1), axis=1)
    dev = np.degrees(np.abs(a1[ok] - a0[ok])) * 60
    assert np.median(dev.max(axis=1)) > 1.0           # arcminutes: a different result
    assert d.calibrations["wall1"]["homography"] == rec["homography"]


def test_rig_engine_pairs_the_cameras_by_trigger_and_attaches_the_turntable():
    cfg = load_rig(SYSTEM_A_RIG)
    sets = []
    with Rig(cfg) as rig:
        eng = rig.engine()
        eng.subscribe(sets.extend, "aligned")
        eng.start()
        try:
            end = time.monotonic() + 60
            while sum(s.complete and "turntable" in s.nearest for s in sets) < 20 \
                    and time.monotonic() < end:
                time.sleep(0.05)
        finally:
            eng.stop()
    full = [s for s in sets if s.complete]
    assert len(full) >= 20
    for s in full:
        f1, f2 = s.frames["wall1"], s.frames["wall2"]
        assert f1.counter == f2.counter and f1.t_device == f2.t_device == s.t
    near = [s for s in full if "turntable" in s.nearest]
    assert near and all(abs(s.dt["turntable"]) <= 0.01 for s in near)


@pytest.mark.parametrize("edit, message", [
    (lambda r: r["beams"].pop("spot_start"), "beams.spot_start is missing"),
    (lambda r: r["beams"]["spots"].__setitem__("3", "wall9"), "beams.spots.3"),
    (lambda r: r["beams"]["cameras"]["wall1"].__setitem__("calibration", "nope.json"),
     "does not exist"),
    (lambda r: r["devices"]["turntable"].__setitem__("rate_hz", 5000), "rate_hz"),
    (lambda r: r["devices"]["wall1"].__setitem__("fps", 0), "fps"),
])
def test_bad_system_a_rig_files_are_named(tmp_path, edit, message):
    raw = json.loads(SYSTEM_A_RIG.read_text())
    for c in raw["beams"]["cameras"].values():
        c["calibration"] = str((SYSTEM_A_RIG.parent / c["calibration"]).resolve())
    edit(raw)
    p = tmp_path / "rig.json"
    p.write_text(json.dumps(raw))
    with pytest.raises(InputError, match=message):
        load_rig(p)
