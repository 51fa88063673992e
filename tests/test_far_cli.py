"""End-to-end: posemeter simulate far / calibrate linecams / points / locate / detect peaks."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from core.cli.main import main
from core.io.fileio import read_table

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")


@pytest.fixture(scope="module")
def simdir(tmp_path_factory):
    d = tmp_path_factory.mktemp("far") / "sim"
    assert main(["simulate", "far", "-o", str(d), "--seed", "3"]) == 0
    return d


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_bad(capsys, out_file, *argv):
    code, out, err = run(capsys, *argv)
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("posemeter: error: "), err
    assert "Traceback" not in err
    assert not out_file.exists()
    return lines[0]


def test_simulate_writes_the_input_set_and_truth(simdir):
    for name in ("points.csv", "points.gsi", "OBS.csv", "INTRINSICS.json", "verify_points.csv",
                 "verify_obs.csv", "signals_1L.npy", "signals_1R.npy", "signals_2L.npy",
                 "signals_2R.npy", "truth/RIG.json", "truth/points.csv", "truth/track.csv",
                 "truth/config.json", "session.h5"):
        assert (simdir / name).is_file(), name
    obs = read_table(simdir / "OBS.csv", ["id", "camera", "u"], numeric=["u"])
    assert len(obs) == 4 * 109
    sig = np.load(simdir / "signals_1L.npy")
    assert sig.ndim == 2 and sig.shape[1] == 2048


@pytest.mark.parametrize("points,fmt", [("points.csv", []), ("points.gsi", ["--points-format", "gsi"])])
def test_calibrate_prints_table1_and_writes_the_rig(simdir, tmp_path, capsys, points, fmt):
    rig = tmp_path / "RIG.json"
    code, out, err = run(capsys, "calibrate", "linecams", simdir / points, simdir / "OBS.csv",
                         "--intrinsics", simdir / "INTRINSICS.json", "-o", rig, *fmt)
    assert code == 0, err
    assert "Table 1" in out and "RMSE Z/mm" in out
    d = json.loads(rig.read_text())
    assert d["kind"] == "line-camera-rig" and set(d["cameras"]) == {"1L", "1R", "2L", "2R"}
    for cam in d["cameras"].values():
        assert {"f_px", "u0", "k1", "k2", "pixels", "R", "t1", "t3"} <= set(cam)
    t1 = d["table1"]
    assert t1["relative_error_max_percent"] < 0.5 and t1["rmse_z_mm"] < 40
    # what stdout says is what the file says
    assert f"{t1['rmse_z_mm']:.2f}" in out


def test_locate_verification_points_prints_table2(simdir, tmp_path, capsys):
    rig = tmp_path / "RIG.json"
    assert run(capsys, "calibrate", "linecams", simdir / "points.csv", simdir / "OBS.csv",
               "--intrinsics", simdir / "INTRINSICS.json", "-o", rig)[0] == 0
    out_csv = tmp_path / "ver.csv"
    code, out, err = run(capsys, "locate", rig, simdir / "verify_obs.csv", "-o", out_csv,
                         "--truth", simdir / "verify_points.csv")
    assert code == 0, err
    assert err == ""
    t = read_table(out_csv, ["id", "X", "Y", "Z"], numeric=["X", "Y", "Z"])
    assert list(t["id"][:3]) == ["V01", "V02", "V03"]
    truth = read_table(simdir / "truth" / "points.csv", ["id", "X", "Y", "Z"], numeric=["X", "Y", "Z"])
    tz = dict(zip(truth["id"], truth["Z"]))
    assert abs(t["Z"][1] - tz["V02"]) < 0.005 * 30250
    assert "Table 2" in out and out.count("V0") >= 3


def test_locate_leaves_out_ill_posed_points_with_one_warning(simdir, tmp_path, capsys):
    rig = simdir / "truth" / "RIG.json"
    obs = read_table(simdir / "verify_obs.csv", ["id", "camera", "u"], numeric=["u"])
    # V01: drop 2L (one horizontal camera left) -> refused; V02: drop 1R -> 3 good cameras
    keep = ~(((obs["id"] == "V01") & (obs["camera"] == "2L"))
             | ((obs["id"] == "V02") & (obs["camera"] == "1R")))
    lines = ["id,camera,u"] + [f"{i},{c},{float(u)!r}" for i, c, u in
                               zip(obs["id"][keep], obs["camera"][keep], obs["u"][keep])]
    p = tmp_path / "obs.csv"
    p.write_text("\n".join(lines) + "\n")
    out_csv = tmp_path / "out.csv"
    code, out, err = run(capsys, "locate", rig, p, "-o", out_csv)
    assert code == 0
    warn = err.strip().splitlines()
    assert len(warn) == 1 and warn[0].startswith("posemeter: warning: 1 of 10 points left out")
    assert "fix all three" in warn[0]
    t = read_table(out_csv, ["id", "X", "Y", "Z", "n_cams"], numeric=["X", "Y", "Z", "n_cams"])
    assert "V01" not in list(t["id"]) and len(t) == 9
    assert t["n_cams"][list(t["id"]).index("V02")] == 3
    # nothing solvable at all: exit 2
    only = "id,camera,u\n" + "\n".join(lines[1:][:2]) + "\n"
    q = tmp_path / "two.csv"
    q.write_text(only)
    msg = assert_bad(capsys, tmp_path / "none.csv", "locate", rig, q, "-o", tmp_path / "none.csv")
    assert "no point could be located" in msg


def test_detect_peaks_on_the_strobed_signals(simdir, tmp_path, capsys):
    out_csv = tmp_path / "pk.csv"
    code, out, err = run(capsys, "detect", "peaks", simdir / "signals_2L.npy", "-o", out_csv)
    assert code == 0, err
    t = read_table(out_csv, ["frame", "u", "amplitude"], integer=["frame"])
    track = read_table(simdir / "truth" / "track.csv", ["frame", "led", "u_2L"],
                       numeric=["frame", "led"])
    lit = np.flatnonzero(track["led"] >= 0)
    u_true = np.array([float(x) if x not in ("nan", "") else np.nan for x in track["u_2L"]])
    lit = lit[np.isfinite(u_true[lit])]
    assert np.array_equal(t["frame"].astype(int), lit)     # dark and occluded frames: no row
    assert np.sqrt(np.mean((t["u"] - u_true[lit]) ** 2)) < 0.05
    # the same signals in HDF5
    import h5py
    h5 = tmp_path / "s.h5"
    with h5py.File(h5, "w") as f:
        f["signals"] = np.load(simdir / "signals_2L.npy")
    assert run(capsys, "detect", "peaks", h5, "-o", tmp_path / "pk2.csv")[0] == 0
    t2 = read_table(tmp_path / "pk2.csv", ["frame", "u"])
    assert np.allclose(t2["u"], t["u"])


def test_points_command(simdir, tmp_path, capsys):
    out_csv = tmp_path / "p.csv"
    code, out, err = run(capsys, "points", simdir / "points.gsi", "-o", out_csv)
    assert code == 0
    assert "read 109 points" in err and "skipped 109 blocks" in err
    a = read_table(out_csv, ["id", "X", "Y", "Z"], numeric=["X", "Y", "Z"])
    b = read_table(simdir / "points.csv", ["id", "X", "Y", "Z"], numeric=["X", "Y", "Z"])
    assert list(a["id"]) == list(b["id"])
    assert np.max(np.abs(a["Z"] - b["Z"])) <= 0.005 + 1e-9


# --------------------------------------------------------------------------- bad input


@pytest.fixture()
def work(simdir, tmp_path):
    for n in ("points.csv", "OBS.csv", "INTRINSICS.json", "points.gsi"):
        shutil.copy(simdir / n, tmp_path / n)
    return tmp_path


def calibrate(capsys, work, points="points.csv", obs="OBS.csv", *extra):
    out = work / "RIG.json"
    return assert_bad(capsys, out, "calibrate", "linecams", work / points, work / obs,
                      "--intrinsics", work / "INTRINSICS.json", "-o", out, *extra)


def test_bad_unknown_camera(capsys, work):
    text = (work / "OBS.csv").read_text().replace(",2R,", ",3X,", 1)
    (work / "OBS.csv").write_text(text)
    assert "unknown camera '3X'" in calibrate(capsys, work)


def test_bad_nan_observation(capsys, work):
    lines = (work / "OBS.csv").read_text().splitlines()
    lines[5] = ",".join(lines[5].split(",")[:2] + ["nan"])
    (work / "OBS.csv").write_text("\n".join(lines) + "\n")
    msg = calibrate(capsys, work)
    assert "OBS.csv:6:" in msg and "finite" in msg


def test_bad_too_few_points(capsys, work):
    lines = (work / "points.csv").read_text().splitlines()
    head = [x for x in lines if x.startswith("#") or x.startswith("id")]
    body = [x for x in lines if x not in head]
    (work / "points.csv").write_text("\n".join(head + body[:6]) + "\n")
    msg = calibrate(capsys, work)
    assert "at least 7" in msg


def test_bad_coplanar_points(capsys, work):
    t = read_table(work / "points.csv", ["id", "X", "Y", "Z"], numeric=["X", "Y", "Z"])
    rows = [f"{i},{x},{1000.0},{z}" for i, x, z in zip(t["id"], t["X"], t["Z"])]
    (work / "points.csv").write_text("id,X,Y,Z\n" + "\n".join(rows) + "\n")
    assert "coplanar" in calibrate(capsys, work)


def test_bad_gsi_word(capsys, work):
    lines = (work / "points.gsi").read_text().splitlines()
    lines[3] = lines[3].replace("81..08", "81..0x")[:-3]
    (work / "points.gsi").write_text("\n".join(lines) + "\n")
    msg = calibrate(capsys, work, "points.gsi", "OBS.csv", "--points-format", "gsi")
    assert "points.gsi:4:" in msg and "GSI word" in msg


def test_bad_intrinsics_and_files(capsys, work, tmp_path):
    (work / "INTRINSICS.json").write_text('{"cameras": {"1L": {"f_px": -1, "u0": 3}}}')
    assert "f_px" in calibrate(capsys, work)
    out = tmp_path / "x.csv"
    assert "file not found" in assert_bad(capsys, out, "locate", tmp_path / "nope.json",
                                          work / "OBS.csv", "-o", out)
    assert "line-camera-rig" in assert_bad(capsys, out, "locate", work / "INTRINSICS.json",
                                           work / "OBS.csv", "-o", out)


def test_bad_signals(capsys, tmp_path):
    out = tmp_path / "pk.csv"
    a = np.zeros((3, 100))
    a[1, 5] = np.nan
    np.save(tmp_path / "nan.npy", a)
    assert "frame 1" in assert_bad(capsys, out, "detect", "peaks", tmp_path / "nan.npy", "-o", out)
    np.save(tmp_path / "3d.npy", np.zeros((2, 3, 4)))
    assert "shape" in assert_bad(capsys, out, "detect", "peaks", tmp_path / "3d.npy", "-o", out)
    (tmp_path / "text.npy").write_text("hello")
    assert "neither" in assert_bad(capsys, out, "detect", "peaks", tmp_path / "text.npy", "-o", out)
    import h5py
    with h5py.File(tmp_path / "x.h5", "w") as f:
        f["other"] = np.zeros((2, 10))
    assert "'signals'" in assert_bad(capsys, out, "detect", "peaks", tmp_path / "x.h5", "-o", out)


def test_wrong_arguments_give_usage_and_exit_2(capsys, tmp_path):
    with pytest.raises(SystemExit) as e:
        main(["calibrate", "linecams", "a.csv", "b.csv", "-o", str(tmp_path / "r.json")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "usage:" in err and "--intrinsics" in err
    assert not (tmp_path / "r.json").exists()
