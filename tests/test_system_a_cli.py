"""System A through the command line, as a script would call it (INTERFACES.md)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import run

from core.cli.main import main
from core.io.fileio import read_table

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def simdir(tmp_path_factory):
    d = tmp_path_factory.mktemp("beams")
    assert main(["simulate", "beams", "-o", str(d), "--seed", "3"]) == 0
    for w in ("wall1", "wall2"):
        assert main(["calibrate", "plane", str(d / f"{w}_features.csv"), "--image-size", "1280",
                     "1024", "-o", str(d / f"{w}_camera.json"), "--repeats",
                     str(d / f"{w}_repeats.csv"), "--check", str(d / f"{w}_check.csv")]) == 0
    return d


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.startswith("posemeter ")


def test_simulate_writes_the_contract_files(simdir):
    for f in ("wall1_features.csv", "wall2_features.csv", "wall1_check.csv", "rig.json",
              "beams.json", "spots_pixels.csv", "spots_world.csv", "reference.csv",
              "truth/attitude.csv"):
        assert (simdir / f).is_file(), f
    feats = read_table(simdir / "wall1_features.csv", ["id", "u", "v", "X", "Y"],
                       numeric=["u", "v", "X", "Y"], optional=["lines"])
    assert len(feats) == 9
    assert len(read_table(simdir / "wall1_check.csv", ["id", "u", "v", "X", "Y"],
                          numeric=["u", "v", "X", "Y"])) == 95


def test_camera_json_holds_the_contract_keys(simdir):
    rec = json.loads((simdir / "wall1_camera.json").read_text())
    for k in ("kind", "image_size", "k1", "distortion_center", "homography", "tsai", "methods",
              "mapping", "sigma_px"):
        assert k in rec, k
    assert rec["kind"] == "plane-camera"
    assert rec["distortion_center"] == [639.5, 511.5]
    assert rec["methods"][rec["mapping"]]["check"]["max_mm"] < 1.5
    # every parameter's residuals are kept per point
    for m in rec["methods"].values():
        assert np.asarray(m["features_residuals_px"]).shape == (9, 2)
        assert len(m["check"]["errors_mm"]) == 95
        assert max(m["check"]["errors_mm"]) == pytest.approx(m["check"]["max_mm"])


def test_map_plane_reconstructs_check_points(simdir, tmp_path, capsys):
    chk = read_table(simdir / "wall1_check.csv", ["id", "u", "v", "X", "Y"],
                     numeric=["u", "v", "X", "Y"])
    pts = tmp_path / "pts.csv"
    pts.write_text("# spots to map\nid,v,u,extra\n" + "".join(
        f"{i},{float(v)!r},{float(u)!r},x\n" for i, u, v in zip(chk["id"], chk["u"], chk["v"])))
    out = tmp_path / "out.csv"
    code, _, err = run(["map", "plane", simdir / "wall1_camera.json", pts, "-o", out], capsys)
    assert code == 0, err
    res = read_table(out, ["id", "X", "Y"], numeric=["X", "Y"])
    assert list(res["id"]) == list(chk["id"])
    e = np.hypot(res["X"] - chk["X"], res["Y"] - chk["Y"])
    assert e.max() < 1.5
    for method in ("tsai", "homography", "joint", "opencv"):
        code, _, err = run(["map", "plane", simdir / "wall1_camera.json", pts, "-o", out,
                            "--method", method], capsys)
        assert code == 0, err


def test_measure_beams_reaches_the_paper(simdir, tmp_path, capsys):
    out = tmp_path / "att.csv"
    code, stdout, err = run(["measure", "beams", simdir / "rig.json",
                             simdir / "spots_pixels.csv", "-o", out, "--reference",
                             simdir / "reference.csv"], capsys)
    assert code == 0, err
    assert "misalignment removed" in stdout
    res = read_table(out, ["t", "pitch", "yaw", "roll"])
    truth = read_table(simdir / "truth" / "attitude.csv", ["t", "pitch", "yaw", "roll"])
    assert len(res) == 1000
    assert np.allclose(res["t"], truth["t"])
    for ax, lim in (("pitch", 3.0), ("yaw", 1.5), ("roll", 1.5)):
        e = (res[ax] - truth[ax]) * 60
        assert np.std(e) < 1.0 and np.max(np.abs(e)) < lim, ax
    # nine significant digits at least in every output number
    line = out.read_text().splitlines()[1]
    assert all(len(x.replace("-", "").replace(".", "").lstrip("0")) >= 9 or float(x) == 0
               for x in line.split(",")[1:])


def test_attitude_on_world_spots(simdir, tmp_path, capsys):
    out = tmp_path / "att.csv"
    for method in ("optimal", "paper"):
        code, _, err = run(["attitude", simdir / "beams.json", simdir / "spots_world.csv", "-o",
                            out, "--method", method], capsys)
        assert code == 0, err
        res = read_table(out, ["t", "pitch", "yaw", "roll"])
        truth = read_table(simdir / "truth" / "attitude.csv", ["t", "pitch", "yaw", "roll"])
        assert np.std((res["pitch"] - truth["pitch"]) * 60) < 1.0


def test_exact_simulation_exact_through_the_cli(tmp_path, capsys):
    d = tmp_path / "exact"
    assert main(["simulate", "beams", "-o", str(d), "--exact"]) == 0
    out = tmp_path / "att.csv"
    code, _, err = run(["attitude", d / "beams.json", d / "truth" / "spots_world.csv", "-o", out],
                       capsys)
    assert code == 0, err
    res = read_table(out, ["t", "pitch", "yaw", "roll"])
    truth = read_table(d / "truth" / "attitude.csv", ["t", "pitch", "yaw", "roll"])
    for ax in ("pitch", "yaw", "roll"):
        assert np.max(np.abs(res[ax] - truth[ax])) < 1e-9


def test_missing_spots_are_left_out_with_one_warning(tmp_path, capsys):
    d = tmp_path / "drop"
    assert main(["simulate", "beams", "-o", str(d), "--dropout", "0.01", "--seed", "1"]) == 0
    for w in ("wall1", "wall2"):
        assert main(["calibrate", "plane", str(d / f"{w}_features.csv"), "--image-size", "1280",
                     "1024", "-o", str(d / f"{w}_camera.json")]) == 0
    capsys.readouterr()
    out = tmp_path / "att.csv"
    code, _, err = run(["measure", "beams", d / "rig.json", d / "spots_pixels.csv", "-o", out],
                       capsys)
    assert code == 0
    warnings = [ln for ln in err.splitlines() if ln]
    assert len(warnings) == 1 and warnings[0].startswith("posemeter: warning: ")
    n_left = int(warnings[0].split()[2])
    assert 0 < n_left < 100
    assert len(read_table(out, ["t", "pitch", "yaw", "roll"])) == 1000 - n_left


# --------------------------------------------------------------------------- bad input
def _features(simdir, tmp_path, edit):
    lines = (simdir / "wall1_features.csv").read_text().splitlines()
    p = tmp_path / f"features{len(list(tmp_path.glob('features*')))}.csv"
    p.write_text("\n".join(edit(lines)) + "\n")
    return p


def _bad_cases(simdir, tmp_path):
    feat = lambda edit: _features(simdir, tmp_path, edit)  # noqa: E731
    rig = json.loads((simdir / "rig.json").read_text())

    def rig_with(change):
        r = json.loads(json.dumps(rig))
        change(r)
        for name in r["cameras"]:
            r["cameras"][name]["calibration"] = str(simdir / f"{name}_camera.json")
        p = tmp_path / f"rig{len(list(tmp_path.glob('rig*')))}.json"
        p.write_text(json.dumps(r))
        return p

    def hdr(lines, i):
        return [j for j, ln in enumerate(lines) if not ln.startswith("#")][i]

    def drop_x(lines):
        h = hdr(lines, 0)
        return [ln.replace(",X,", ",Q,") if j == h else ln for j, ln in enumerate(lines)]

    def nan_u(lines):
        r = hdr(lines, 2)
        parts = lines[r].split(",")
        parts[1] = "nan"
        return [",".join(parts) if j == r else ln for j, ln in enumerate(lines)]

    def dup_id(lines):
        r1, r2 = hdr(lines, 1), hdr(lines, 3)
        p2 = lines[r2].split(",")
        p2[0] = lines[r1].split(",")[0]
        return [",".join(p2) if j == r2 else ln for j, ln in enumerate(lines)]

    def shared_pixel(lines):        # F2 given F1's pixels (one mark clicked twice)
        r1, r2 = hdr(lines, 1), hdr(lines, 2)
        p1, p2 = lines[r1].split(","), lines[r2].split(",")
        p2[1:3] = p1[1:3]
        return [",".join(p2) if j == r2 else ln for j, ln in enumerate(lines)]

    spots_bad = tmp_path / "spots_bad.csv"
    spots_bad.write_text("t,spot,u,v\n0,1,10,10\n0,5,20,20\n")
    spots_dup = tmp_path / "spots_dup.csv"
    spots_dup.write_text("t,spot,u,v\n0,1,10,10\n0,1,20,20\n")
    coincident = tmp_path / "coincident.csv"
    coincident.write_text("t," + ",".join(f"{a}{k}" for k in range(1, 5) for a in "xyz") + "\n"
                          + "0," + ",".join(["1"] * 12) + "\n")
    no_z4 = tmp_path / "no_z4.csv"
    no_z4.write_text("t," + ",".join(f"{a}{k}" for k in range(1, 5) for a in "xyz"
                                     if f"{a}{k}" != "z4") + "\n0" + ",1" * 11 + "\n")
    parallel = tmp_path / "parallel.json"
    parallel.write_text('{"beams": [[1, 0, 0], [3, 0, 0]]}')
    badjson = tmp_path / "bad.json"
    badjson.write_text('{"kind": "plane-camera",\n "k1": }')
    notcam = tmp_path / "notcam.json"
    notcam.write_text('{"kind": "pinhole"}')
    pts = tmp_path / "pts.csv"
    pts.write_text("id,u,v\na,1,2\n")
    W, H = "1280", "1024"
    return {
        "missing file": (["calibrate", "plane", tmp_path / "nope.csv", "--image-size", W, H],
                         "file not found"),
        "missing column": (["calibrate", "plane", feat(drop_x), "--image-size", W, H], "missing column X"),
        "NaN": (["calibrate", "plane", feat(nan_u), "--image-size", W, H], "finite number"),
        "duplicate id": (["calibrate", "plane", feat(dup_id), "--image-size", W, H], "duplicate point id"),
        "shared pixel": (["calibrate", "plane", feat(shared_pixel), "--image-size", W, H],
                         "wall1-F1 and wall1-F2 are at the same pixel"),
        "too few points": (["calibrate", "plane", feat(lambda ls: ls[:hdr(ls, 0) + 4]),
                            "--image-size", W, H], "at least"),
        "collinear features": (["calibrate", "plane", feat(lambda ls: [ls[hdr(ls, 0)]] + [
            f"p{i},{100 + 50 * i},{200 + 40 * i},{10.0 * i},{8.0 * i},L" for i in range(9)]),
            "--image-size", W, H], "collinear"),
        "no collinear set": (["calibrate", "plane", feat(lambda ls: [ln.rsplit(",", 1)[0] + ","
                                                                     for ln in ls]),
                              "--image-size", W, H], "collinear set"),
        "outside image": (["calibrate", "plane", simdir / "wall1_features.csv", "--image-size",
                           "640", "480"], "outside"),
        "negative sigma": (["calibrate", "plane", simdir / "wall1_features.csv", "--image-size",
                            W, H, "--sigma", "-1"], "sigma"),
        "invalid json": (["map", "plane", badjson, pts], "invalid JSON"),
        "not a plane camera": (["map", "plane", notcam, pts], "not a plane-camera"),
        "parallel beams": (["attitude", parallel, simdir / "spots_world.csv"], "parallel"),
        "missing z4": (["attitude", simdir / "beams.json", no_z4], "missing column z4"),
        "no solvable sample": (["attitude", simdir / "beams.json", coincident], "no sample"),
        "spot out of range": (["measure", "beams", simdir / "rig.json", spots_bad], "not 1-4"),
        "duplicate spot": (["measure", "beams", simdir / "rig.json", spots_dup], "appears twice"),
        "unknown camera": (["measure", "beams", rig_with(lambda r: r["spots"].update({"3": "wall9"})),
                            simdir / "spots_pixels.csv"], "wall9"),
        "not a rotation": (["measure", "beams", rig_with(
            lambda r: r["cameras"]["wall1"]["plane_to_world"].update({"R": [[1, 0, 0], [0, 1, 0], [0, 0, 2]]})),
            simdir / "spots_pixels.csv"], "not a rotation"),
    }


# "negative sigma" is refused while parsing (usage + error line): tests/test_cli_options.py
CASES = ["missing file", "missing column", "NaN", "duplicate id", "shared pixel", "too few points",
         "collinear features", "no collinear set", "outside image",
         "invalid json", "not a plane camera", "parallel beams", "missing z4",
         "no solvable sample", "spot out of range", "duplicate spot", "unknown camera",
         "not a rotation"]


@pytest.mark.parametrize("case", CASES)
def test_bad_input_exit_2_one_line_no_output(case, simdir, tmp_path, capsys):
    argv, needle = _bad_cases(simdir, tmp_path)[case]
    out = tmp_path / "out.file"
    code, stdout, err = run(list(argv) + ["-o", out], capsys)
    lines = err.strip().splitlines()
    assert code == 2, (case, err)
    assert len(lines) == 1 and lines[0].startswith("posemeter: error: "), err
    assert needle in lines[0], lines[0]
    assert not out.exists()
    assert not list(tmp_path.glob(".out.file.*"))     # no temporary left either


def test_bad_input_through_the_installed_entry_point(simdir, tmp_path):
    """The real process: exit 2, one line, no traceback, no file."""
    out = tmp_path / "cam.json"
    exe = shutil.which("posemeter") or str(Path(sys.executable).parent / "posemeter")
    cmd = [exe] if Path(exe).exists() else [sys.executable, "-m", "app.cli"]
    p = subprocess.run(cmd + ["calibrate", "plane", str(tmp_path / "none.csv"), "--image-size",
                              "1280", "1024", "-o", str(out)], capture_output=True, text=True)
    assert p.returncode == 2
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr
    assert p.stderr.startswith("posemeter: error: ")
    assert not out.exists()
    p = subprocess.run(cmd + ["calibrate", "plane"], capture_output=True, text=True)
    assert p.returncode == 2 and "usage:" in p.stderr


def test_output_into_a_missing_directory_is_bad_input(simdir, tmp_path, capsys):
    code, _, err = run(["map", "plane", simdir / "wall1_camera.json",
                        simdir / "wall1_check.csv", "-o", tmp_path / "no" / "out.csv"], capsys)
    assert code == 2 and "does not exist" in err


def test_extra_collinear_sets_are_used(simdir, tmp_path, capsys):
    out = tmp_path / "cam.json"
    code, _, err = run(["calibrate", "plane", simdir / "wall1_features.csv", "--image-size",
                        "1280", "1024", "-o", out, "--collinear", simdir / "wall1_collinear.csv",
                        "--check", simdir / "wall1_check.csv"], capsys)
    assert code == 0, err
    rec = json.loads(out.read_text())
    assert rec["crossratio"]["n_sets"] == 5
    assert set(rec["features"]["collinear_sets"]) >= {"plumb", "string"}
    assert rec["methods"][rec["mapping"]]["check"]["max_mm"] < 1.5
    bad = tmp_path / "col.csv"
    bad.write_text("set,u,v,X,Y\na,1,1,0,0\na,2,2,1,1\na,3,3,2,2\n")
    code, _, err = run(["calibrate", "plane", simdir / "wall1_features.csv", "--image-size",
                        "1280", "1024", "-o", tmp_path / "c2.json", "--collinear", bad], capsys)
    assert code == 2 and "col.csv:2" in err and "at least 4" in err
    assert not (tmp_path / "c2.json").exists()


def test_simulate_records_a_session_that_report_reads(simdir, capsys):
    assert (simdir / "session.h5").is_file()
    code, out, err = run(["report", simdir / "session.h5"], capsys)
    assert code == 0, err
    assert "kind         beams" in out and "alignment removed" in out


def test_outputs_get_the_usual_file_mode(simdir, tmp_path, capsys):
    import os
    out = tmp_path / "pts.csv"
    code, _, _ = run(["map", "plane", simdir / "wall1_camera.json", simdir / "wall1_check.csv",
                      "-o", out], capsys)
    um = os.umask(0)
    os.umask(um)
    assert code == 0 and (out.stat().st_mode & 0o777) == (0o666 & ~um)


def test_a_closed_pipe_is_not_a_traceback(simdir):
    p = subprocess.run(f"'{sys.executable}' -m core.cli.main report '{simdir / 'session.h5'}' "
                       "| head -1", shell=True, capture_output=True, text=True, cwd=ROOT)
    assert "Traceback" not in p.stderr and "BrokenPipe" not in p.stderr
    assert p.stdout.startswith("posemeter session report")
