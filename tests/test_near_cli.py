"""End-to-end: pose, detect blobs, simulate near — results and bad input through the CLI."""

import json
import subprocess
import sys

import cv2
import h5py
import numpy as np
import pytest
from helpers import run

from core.cli.main import main
from core.geometry.camera import camera_from_fov, project
from core.geometry.rotation import euler_to_matrix
from core.io.fileio import read_table
from core.near.pnp import ring_target

NAMES = ("I1", "I2", "I3", "I4")


@pytest.fixture(scope="module")
def simdir(tmp_path_factory):
    d = tmp_path_factory.mktemp("near")
    assert main(["simulate", "near", "-o", str(d), "--seed", "3", "--frames", "200",
                 "--images", "6"]) == 0
    return d


def assert_bad(args, capsys, output, needle):
    code, out, err = run(args, capsys)
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("posemeter: error: "), err
    assert needle in lines[0], lines[0]
    assert "Traceback" not in err
    assert not output.exists()


def test_simulate_then_pose_recovers_the_truth_and_meets_the_tilt_sensor(simdir, capsys):
    out = simdir / "pose.csv"
    code, stdout, err = run(["pose", simdir / "camera.json", simdir / "target.json",
                             simdir / "obs.csv", "-o", out, "--reference", simdir / "tilt.csv",
                             "--details"],
                            capsys)
    assert code == 0, err
    assert "pitch" in stdout and "roll" in stdout
    p = read_table(out, ["frame", "X", "Y", "Z", "pitch", "yaw", "roll", "rms_px", "ambiguous",
                         "linear_pitch"], numeric=["frame", "X", "Y", "Z", "pitch", "yaw", "roll"])
    truth = read_table(simdir / "truth.csv", ["frame", "X", "Y", "Z", "pitch", "yaw", "roll",
                                              "distance"])
    assert len(p) == len(truth) == 400
    np.testing.assert_array_equal(p["frame"], truth["frame"])
    near = truth["distance"] == 1000
    for k in ("pitch", "roll"):
        assert np.max(np.abs(p[k][near] - truth[k][near])) < 1.0
    assert np.max(np.abs(p["Z"] - truth["Z"])) < 30


def test_detect_blobs_then_pose_from_the_images(simdir, capsys, tmp_path):
    out = tmp_path / "blobs.csv"
    code, _, err = run(["detect", "blobs", simdir / "images.h5", "-o", out], capsys)
    assert code == 0, err
    b = read_table(out, ["frame", "u", "v", "area", "intensity"])
    assert len(b) == 24 and set(b["frame"].astype(int)) == set(range(6))
    obs = tmp_path / "obs.csv"
    assert run(["detect", "blobs", simdir / "images.h5", "-o", obs, "--identify",
                ",".join(NAMES)], capsys)[0] == 0
    truth = read_table(simdir / "images_truth.csv", ["frame", "point", "u", "v"],
                       numeric=["frame", "u", "v"])
    o = read_table(obs, ["frame", "point", "u", "v"], numeric=["frame", "u", "v"])
    def key(t):
        return {(int(f), n): (u, v) for f, n, u, v in
                         zip(t["frame"], t["point"], t["u"], t["v"])}
    kt, ko = key(truth), key(o)
    assert kt.keys() == ko.keys()
    err = np.array([np.subtract(ko[k], kt[k]) for k in kt])
    assert np.sqrt(np.mean(err ** 2)) < 0.05
    assert run(["pose", simdir / "camera.json", simdir / "target.json", obs, "-o",
                tmp_path / "p.csv"], capsys)[0] == 0


def test_detect_blobs_reads_png_files(tmp_path, capsys):
    from core.near.sim import render_spots
    files = []
    for k in range(2):
        img = render_spots((120, 160), np.array([[40.3 + k, 60.6]]), np.array([1.5]),
                           np.array([180.0]), rng=np.random.default_rng(k))
        files.append(tmp_path / f"f{k}.png")
        cv2.imwrite(str(files[-1]), img)
    out = tmp_path / "b.csv"
    assert run(["detect", "blobs", *files, "-o", out], capsys)[0] == 0
    b = read_table(out, ["frame", "u", "v"])
    np.testing.assert_allclose(b["u"], [40.3, 41.3], atol=0.05)


# ------------------------------------------------------------------ bad input
@pytest.fixture()
def rig(tmp_path):
    cam = camera_from_fov(1280, 720, 50)
    (tmp_path / "cam.json").write_text(json.dumps(cam.as_json()))
    tgt = ring_target(280.0, NAMES)
    (tmp_path / "tgt.json").write_text(json.dumps(
        {"points": {n: p.tolist() for n, p in zip(tgt.names, tgt.points)}}))
    R = euler_to_matrix(np.radians([[10.0, -5.0, 3.0]]))
    uv = project(cam, R, np.array([[20.0, 10.0, 2000.0]]), tgt.points)[0]
    return tmp_path, cam, uv


def write_obs(path, rows):
    path.write_text("frame,point,u,v\n" + "".join(f"{f},{n},{u},{v}\n" for f, n, u, v in rows))
    return path


def pose_args(d, obs):
    return ["pose", d / "cam.json", d / "tgt.json", obs, "-o", d / "out.csv"]


def test_pose_fewer_than_four_points(rig, capsys):
    d, cam, uv = rig
    obs = write_obs(d / "obs.csv", [(0, n, *uv[k]) for k, n in enumerate(NAMES[:3])])
    assert_bad(pose_args(d, obs), capsys, d / "out.csv", "fewer than four points")


def test_pose_collinear_points(rig, capsys):
    d, cam, uv = rig
    line = uv[0] + np.linspace(0, 1, 4)[:, None] * (uv[2] - uv[0])
    obs = write_obs(d / "obs.csv", [(0, n, *line[k]) for k, n in enumerate(NAMES)])
    assert_bad(pose_args(d, obs), capsys, d / "out.csv", "collinear")


def test_pose_collinear_target(rig, capsys):
    d, cam, uv = rig
    (d / "tgt.json").write_text(json.dumps({"points": {n: [10.0 * k, 5.0 * k, 0.0] for k, n in
                                                       enumerate(NAMES)}}))
    obs = write_obs(d / "obs.csv", [(0, n, *uv[k]) for k, n in enumerate(NAMES)])
    assert_bad(pose_args(d, obs), capsys, d / "out.csv", "collinear")


def test_pose_points_behind_the_camera(rig, capsys):
    d, cam, _ = rig
    # the ring at yaw 80°, 60 mm away: one LED has negative depth, imaged by the pinhole
    xc = ring_target(280.0).points @ euler_to_matrix(np.radians([0.0, 80.0, 0.0])).T
    xc += [0.0, 0.0, 60.0]
    uv = (xc[:, :2] / xc[:, 2:]) @ cam.K[:2, :2].T + cam.K[:2, 2]
    obs = write_obs(d / "obs.csv", [(0, n, *uv[k]) for k, n in enumerate(NAMES)])
    assert_bad(pose_args(d, obs), capsys, d / "out.csv", "behind the camera")


def test_pose_unknown_led_name(rig, capsys):
    d, cam, uv = rig
    obs = write_obs(d / "obs.csv", [(0, n, *uv[k]) for k, n in enumerate(("I1", "I2", "O3", "I4"))])
    assert_bad(pose_args(d, obs), capsys, d / "out.csv", "obs.csv:4: point 'O3' is not a point")


def test_pose_nan(rig, capsys):
    d, cam, uv = rig
    rows = [(0, n, *uv[k]) for k, n in enumerate(NAMES)]
    rows[1] = (0, "I2", "nan", rows[1][3])
    obs = write_obs(d / "obs.csv", rows)
    assert_bad(pose_args(d, obs), capsys, d / "out.csv", "obs.csv:3: column u is nan")


def test_pose_duplicate_and_missing_columns(rig, capsys):
    d, cam, uv = rig
    rows = [(0, n, *uv[k]) for k, n in enumerate(NAMES)] + [(0, "I1", *uv[0])]
    assert_bad(pose_args(d, write_obs(d / "obs.csv", rows)), capsys, d / "out.csv", "twice")
    (d / "obs.csv").write_text("frame,point,u\n0,I1,3\n")
    assert_bad(pose_args(d, d / "obs.csv"), capsys, d / "out.csv", "missing column v")


def test_pose_partly_solvable_warns_and_writes_the_rest(rig, capsys):
    d, cam, uv = rig
    rows = [(0, n, *uv[k]) for k, n in enumerate(NAMES)] + [(1, "I1", *uv[0])]
    code, out, err = run(pose_args(d, write_obs(d / "obs.csv", rows)), capsys)
    assert code == 0
    assert err.count("\n") == 1 and "warning" in err and "1 fewer than four points" in err
    assert len(read_table(d / "out.csv", ["frame"])) == 1


def test_pose_bad_camera_file(rig, capsys):
    d, cam, uv = rig
    (d / "cam.json").write_text('{"kind": "pinhole", "K": [[1,0,0],[0,1,0],[0,0,1]], "dist": [0,0,0,0,0]}')
    obs = write_obs(d / "obs.csv", [(0, n, *uv[k]) for k, n in enumerate(NAMES)])
    assert_bad(pose_args(d, obs), capsys, d / "out.csv", "image_size")


def test_detect_blobs_bad_input(tmp_path, capsys):
    out = tmp_path / "b.csv"
    with h5py.File(tmp_path / "x.h5", "w") as f:
        f["frames"] = np.zeros((2, 3, 3))
    assert_bad(["detect", "blobs", tmp_path / "x.h5", "-o", out], capsys, out, "no dataset 'images'")
    with h5py.File(tmp_path / "y.h5", "w") as f:
        f["images"] = np.zeros((3, 3))
    assert_bad(["detect", "blobs", tmp_path / "y.h5", "-o", out], capsys, out, "(frames, H, W)")
    with h5py.File(tmp_path / "z.h5", "w") as f:
        f["images"] = np.full((1, 8, 8), np.nan)
    assert_bad(["detect", "blobs", tmp_path / "z.h5", "-o", out], capsys, out, "NaN")
    (tmp_path / "n.png").write_text("not a png")
    assert_bad(["detect", "blobs", tmp_path / "n.png", "-o", out], capsys, out, "not a readable image")
    with h5py.File(tmp_path / "e.h5", "w") as f:
        f["images"] = np.zeros((2, 30, 30), np.uint8)
    assert_bad(["detect", "blobs", tmp_path / "e.h5", "-o", out], capsys, out, "no blob")


def test_console_entry_point_prints_one_line_and_exits_2(tmp_path):
    r = subprocess.run([sys.executable, "-m", "core.cli.main", "pose", str(tmp_path / "nope.json"),
                        str(tmp_path / "t.json"), str(tmp_path / "o.csv"), "-o",
                        str(tmp_path / "out.csv")], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("posemeter: error: ")
