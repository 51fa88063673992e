"""End-to-end: simulate segmented --survey-frame / --recorded → calibrate frames → track."""

import json
import shutil

import numpy as np
import pytest

from app.cli import main


def run(args, capsys):
    try:
        code = main([str(a) for a in args])
    except SystemExit as e:                  # argparse: a bad option value
        code = e.code
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def surveyed(tmp_path_factory):
    d = tmp_path_factory.mktemp("survey")
    assert main(["simulate", "segmented", "-o", str(d), "--seed", "4", "--duration", "40",
                 "--survey-frame", "--no-session"]) == 0
    return d


def test_calibrate_frames_then_track(surveyed, capsys):
    assert not (surveyed / "survey_to_camera.json").exists()
    code, out, err = run(["track", surveyed, "-o", surveyed / "t0.csv"], capsys)
    assert code == 0 and "no survey_to_camera.json" in err and "calibrate frames" in err
    code, out, err = run(["calibrate", "frames", surveyed, "-o",
                          surveyed / "survey_to_camera.json"], capsys)
    assert code == 0, err
    assert "1 sigma: rotation" in out and "residual RMS" in out
    est = json.loads((surveyed / "survey_to_camera.json").read_text())
    true = json.loads((surveyed / "survey_to_camera_true.json").read_text())
    assert est["kind"] == "survey-to-camera" and len(est["cov"]) == 6
    assert np.max(np.abs(np.subtract(est["t"], true["t"]))) < 5 * max(est["sd_t_mm"])
    code, out, err = run(["track", surveyed, "-o", surveyed / "t.csv", "--truth",
                          surveyed / "truth.csv"], capsys)
    assert code == 0, err
    far = [ln for ln in out.splitlines() if ln.startswith("far:")][0]
    assert float(far.split("max ")[1].split(" %")[0]) < 0.5


def test_a_target_without_led_identity_is_refused(surveyed, tmp_path, capsys):
    d = tmp_path / "d"
    shutil.copytree(surveyed, d)
    obj = json.loads((d / "outer.json").read_text())
    del obj["strobe"]
    (d / "outer.json").write_text(json.dumps(obj))
    out = tmp_path / "t.csv"
    code, _, err = run(["track", d, "-o", out], capsys)
    assert code == 2 and err.count("\n") == 1 and 'add "strobe"' in err and not out.exists()
    code, _, err = run(["track", d, "-o", out, "--sigma", "-1"], capsys)
    assert code == 2 and "--sigma" in err


def test_recorded_variant_tracks_every_epoch(tmp_path, capsys):
    d = tmp_path / "rec"
    assert main(["simulate", "segmented", "-o", str(d), "--seed", "1", "--duration", "40",
                 "--recorded"]) == 0
    assert (d / "near_frames.csv").exists()
    for src, extra in ((d, ["--recorded"]), (d / "session.h5", [])):
        code, out, err = run(["track", src, "-o", tmp_path / "t.csv", *extra], capsys)
        assert code == 0, err
        assert "near segment: solved" in out and "likely cause" not in err
        rows = (tmp_path / "t.csv").read_text().splitlines()[1:]
        quality = [r.split(",")[12] for r in rows]
        assert len(rows) > 1500 and quality.count("ok") >= 0.99 * len(rows)
