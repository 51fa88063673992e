"""End-to-end: simulate segmented → track, near-only track vs the tilt sensor, bad input."""

import shutil

import numpy as np
import pytest

from core.cli.main import main
from core.io.fileio import read_table
from core.near.reference import compare, load_reference


def read_track(path):
    """A track CSV (unsolved rows hold nan, which the contract readers refuse)."""
    import csv
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(r for r in fh if not r.startswith("#")))
    out = {}
    for k in rows[0]:
        vals = [r[k] for r in rows]
        try:
            out[k] = np.array([float(v) for v in vals])
        except ValueError:
            out[k] = np.array(vals)
    return out


def run(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def segdir(tmp_path_factory):
    d = tmp_path_factory.mktemp("seg")
    assert main(["simulate", "segmented", "-o", str(d), "--seed", "2"]) == 0
    return d


def test_track_a_simulated_approach(segdir, capsys):
    out = segdir / "track.csv"
    code, stdout, err = run(["track", segdir, "-o", out, "--truth", segdir / "truth.csv"], capsys)
    assert code == 0, err
    assert "inner-on" in stdout and "outer-off" in stdout
    tr = read_track(out)
    truth = read_table(segdir / "truth.csv", ["t", "X", "Y", "Z"])
    # one row per epoch: every strobe cycle while far, every camera frame while near; only
    # the first strobe cycle (before the strobe phase is identified) is unsolved
    assert set(tr["quality"][1:]) == {"ok"}
    assert np.all(np.diff(tr["t"]) > 0) and np.max(np.diff(tr["t"])) < 0.051
    seg = tr["segment"]
    first_near = int(np.flatnonzero(seg == "near")[0])
    assert set(seg[:first_near]) == {"far"} and set(seg[first_near:]) == {"near"}
    far_rows = (tr["epoch"] == "far") & (tr["handover"] == 0)
    assert np.all(tr["cycle"][far_rows] >= 0) and np.all(tr["frame"][far_rows] == -1)
    assert np.all(np.diff(tr["cycle"][far_rows][1:]) == 5)      # no strobe cycle left out
    near_rows = tr["epoch"] == "near"
    frames = tr["frame"][near_rows]
    assert frames[-1] == len(truth["t"]) - 1 and np.all(np.diff(frames) == 1)
    m = slice(1, None)
    P = np.stack([tr["X"], tr["Y"], tr["Z"]], -1)[m]
    T = np.stack([np.interp(tr["t"], truth["t"], truth[c]) for c in ("X", "Y", "Z")], -1)[m]
    rel = np.linalg.norm(P - T, axis=1) / np.linalg.norm(T, axis=1)
    assert rel.max() < 0.005
    assert list(tr["command"][tr["command"] != ""]) == ["inner-on", "outer-off"]
    assert tr["handover"].sum() >= 1


def test_the_approachs_near_observations_feed_pose(segdir, capsys, tmp_path):
    code, _, err = run(["pose", segdir / "camera.json", segdir / "target.json",
                        segdir / "obs.csv", "-o", tmp_path / "p.csv"], capsys)
    assert code == 0, err
    p = read_table(tmp_path / "p.csv", ["frame", "Z"])
    truth = read_table(segdir / "truth.csv", ["frame", "Z"])
    z = truth["Z"][p["frame"].astype(int)]
    near = z < 5000
    assert near.sum() > 300
    assert np.max(np.abs(p["Z"][near] / z[near] - 1)) < 0.005


def test_near_only_track_meets_the_tilt_sensor_at_1_and_3_m(tmp_path, capsys):
    d = tmp_path / "near"
    assert main(["simulate", "near", "-o", str(d), "--seed", "5", "--images", "0"]) == 0
    out = tmp_path / "t.csv"
    code, stdout, err = run(["track", d, "-o", out, "--reference", d / "tilt.csv"], capsys)
    assert code == 0, err
    assert "pitch" in stdout
    tr = read_table(out, ["t", "pitch", "roll", "segment"], numeric=["t", "pitch", "roll"])
    truth = read_table(d / "truth.csv", ["t", "distance"])
    ref = load_reference(d / "tilt.csv")
    for dist in (1000, 3000):
        m = truth["distance"] == dist
        e = np.radians(np.stack([tr["pitch"][m], 0 * tr["t"][m], tr["roll"][m]], -1))
        c = compare(tr["t"][m], e, ref)
        assert c.stats["pitch"].max_abs < 60 and c.stats["roll"].max_abs < 60  # arcmin: 1°


def test_track_bad_input(segdir, tmp_path, capsys):
    d = tmp_path / "bad"
    shutil.copytree(segdir, d)
    out = tmp_path / "o.csv"

    def bad(needle):
        code, o, err = run(["track", d, "-o", out], capsys)
        assert code == 2, (o, err)
        assert err.count("\n") == 1 and err.startswith("posemeter: error: ") and needle in err
        assert not out.exists()

    text = (d / "far_obs.csv").read_text().splitlines()
    (d / "far_obs.csv").write_text("\n".join([text[0], text[1].replace("1L", "3X")] + text[2:]))
    bad("unknown camera '3X'")
    shutil.copy(segdir / "far_obs.csv", d / "far_obs.csv")
    obs = (d / "obs.csv").read_text().splitlines()
    (d / "obs.csv").write_text("\n".join([obs[0], obs[1].replace("I1", "I9", 1)] + obs[2:]))
    bad("point 'I9' is not a point of the target")
    shutil.copy(segdir / "obs.csv", d / "obs.csv")
    (d / "rig.json").unlink()
    bad("rig.json")
    code, o, err = run(["track", tmp_path / "nope", "-o", out], capsys)
    assert code == 2 and "not a directory" in err


def test_simulate_bad_arguments(tmp_path, capsys):
    code, _, err = run(["simulate", "near", "-o", tmp_path / "x", "--distances", "100,3000"],
                       capsys)
    assert code == 2 and "500–6000" in err
    (tmp_path / "f").write_text("")
    code, _, err = run(["simulate", "segmented", "-o", tmp_path / "f"], capsys)
    assert code == 2 and "not a directory" in err


def test_simulate_records_the_run_as_a_session(segdir, tmp_path, capsys):
    assert (segdir / "session.h5").exists()
    code, out, err = run(["report", segdir / "session.h5"], capsys)
    assert code == 0, err
    assert "segmented" in out
    d = tmp_path / "n"
    assert main(["simulate", "near", "-o", str(d), "--frames", "20", "--images", "0",
                 "--no-session"]) == 0
    assert (d / "obs.csv").exists() and not (d / "session.h5").exists()


def test_track_a_recorded_session_file(segdir, tmp_path, capsys):
    out = tmp_path / "t.csv"
    code, stdout, err = run(["track", segdir / "session.h5", "-o", out, "--reference",
                             segdir / "tilt.csv"], capsys)
    assert code == 0, err
    assert "both rings lit" in stdout and "roll" in stdout
    tr = read_track(out)
    assert set(tr["segment"]) == {"far", "near"} and set(tr["quality"][1:]) == {"ok"}
    assert len(tr["t"]) > 5000            # one row per epoch (strobe cycles while far)
    # the directory and the session give the same track (this test makes its own
    # directory track: it does not rely on another test having written one)
    dir_out = tmp_path / "dir_track.csv"
    code, _, err = run(["track", segdir, "-o", dir_out], capsys)
    assert code == 0, err
    ref = read_track(dir_out)
    assert list(tr["segment"]) == list(ref["segment"])
    assert list(tr["quality"]) == list(ref["quality"])
    assert np.array_equal(tr["t"], ref["t"])
    # the directory's CSV inputs hold 12 significant digits, the session full doubles
    for k in ("X", "Y", "Z"):
        assert np.nanmax(np.abs(tr[k] - ref[k])) < 1e-4, k          # mm
    for k in ("pitch", "yaw", "roll"):
        assert np.nanmax(np.abs(tr[k] - ref[k])) < 1e-5, k          # degrees
    code, _, err = run(["track", segdir / "session.h5", "-o", out, "--truth",
                        segdir / "truth.csv"], capsys)
    assert code == 2 and "--truth is for session directories" in err
