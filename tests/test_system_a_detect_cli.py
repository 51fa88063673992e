"""``posemeter detect spots`` as a script calls it (INTERFACES.md), on rendered wall frames
with known truth, and its output fed to ``measure beams`` unchanged."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from core.cli.main import main
from core.geometry.rotation import angle_between, euler_to_matrix
from core.io.fileio import read_table
from core.system_a.render import WallLook, WallRenderer, beam_spots, wall_marks
from core.system_a.sim import BeamsRigConfig, simulate_beams
from core.system_a.wallimages import write_wall_images

N = 40


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def simdir(tmp_path_factory):
    """``simulate beams --images N``, both walls calibrated from their nine points."""
    d = tmp_path_factory.mktemp("spots")
    assert main(["simulate", "beams", "-o", str(d), "--images", str(N), "--no-session"]) == 0
    for w in ("wall1", "wall2"):
        assert main(["calibrate", "plane", str(d / f"{w}_features.csv"), "--image-size", "1280",
                     "1024", "-o", str(d / f"{w}_camera.json")]) == 0
    return d


def _images(simdir):
    return [simdir / "wall1_images.h5", simdir / "wall2_images.h5"]


def test_detect_then_measure_against_the_truth(simdir, capsys, tmp_path):
    out = tmp_path / "spots.csv"
    code, o, err = run(["detect", "spots", simdir / "rig.json", *_images(simdir), "-o", out], capsys)
    assert code == 0, err
    assert err == ""                                     # nothing left out, no warning
    det = read_table(out, ["t", "spot", "u", "v", "amplitude", "saturated"])
    truth = read_table(simdir / "truth" / "spots_images.csv", ["t", "spot", "u", "v"])
    assert len(det) == 4 * N
    assert np.array_equal(det["t"], truth["t"]) and np.array_equal(det["spot"], truth["spot"])
    e = np.c_[det["u"] - truth["u"], det["v"] - truth["v"]]
    for k in range(1, 5):
        rms = np.sqrt(np.mean(e[det["spot"] == k] ** 2, axis=0))
        assert np.all(rms <= 0.08), (k, rms)
    assert det["saturated"][det["spot"] == 1].min() > 0     # beam line 1 saturates
    # the output feeds measure beams unchanged
    att = tmp_path / "att.csv"
    code, _, err = run(["measure", "beams", simdir / "rig.json", out, "-o", att], capsys)
    assert code == 0, err
    a = read_table(att, ["t", "pitch", "yaw", "roll"])
    tr = read_table(simdir / "truth" / "attitude.csv", ["t", "pitch", "yaw", "roll"])
    assert len(a) == N

    def R(tab):
        return euler_to_matrix(np.deg2rad(np.c_[tab["pitch"], tab["yaw"], tab["roll"]]))
    err_arcmin = np.rad2deg(angle_between(R(a), R(tr)[:N])) * 60
    assert np.max(err_arcmin) < 1.0


def _write(path, frames, t, camera, dtype=None):
    write_wall_images(path, frames if dtype is None else frames.astype(dtype), t, camera,
                      compression=None)


@pytest.fixture(scope="module")
def blocked(tmp_path_factory):
    """Own frames: beam 1 blocked on wall 2 (spot 3) in samples 10–14; 12-bit wall 2."""
    d = tmp_path_factory.mktemp("blocked")
    sim = simulate_beams(1, BeamsRigConfig(n_samples=200))
    idx = np.arange(0, 200, 5)
    start = {}
    for wi, w in enumerate(sim.walls):
        look = WallLook(bits=8 if wi == 0 else 12)
        r = WallRenderer(w.camera, wall_marks(w), look, seed=wi)
        tr = beam_spots(sim, wi, samples=idx)
        pk = tr.peak.copy()
        if wi == 1:
            pk[10:15, 0] = np.nan
        frames = r.render_sequence(tr.uv, tr.cov, pk)
        _write(d / f"{w.name}.h5", frames, sim.t_s[idx], w.name)
        for j, k in enumerate(tr.spots):
            start[str(k)] = (tr.uv[0, j] + [-20.0, 25.0]).tolist()
    rig = {"cameras": {w.name: {"calibration": f"{w.name}_camera.json",
                                "plane_to_world": {"R": w.R_pw.tolist(), "t": w.t_pw.tolist()}}
                       for w in sim.walls},
           "spots": {"1": "wall1", "2": "wall1", "3": "wall2", "4": "wall2"},
           "beams": sim.beams_body.tolist(), "spot_start": start}
    (d / "rig.json").write_text(json.dumps(rig))
    return d, sim.t_s[idx]


def test_blocked_beam_leaves_its_samples_out_with_one_warning(blocked, capsys, tmp_path):
    d, t = blocked
    out = tmp_path / "s.csv"
    code, _, err = run(["detect", "spots", d / "rig.json", d / "wall1.h5", d / "wall2.h5",
                        "-o", out], capsys)
    assert code == 0
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("posemeter: warning: 5 of 40 samples left out")
    assert "spot 3 in 5" in lines[0]
    det = read_table(out, ["t", "spot", "u", "v"])
    kept = np.unique(det["t"])
    assert len(kept) == 35 and not np.any(np.isin(t[10:15], kept))
    assert len(det) == 4 * 35


@pytest.mark.parametrize("kind", ["uint8", "uint16-12bit", "float32"])
def test_data_types(blocked, capsys, tmp_path, kind):
    """The same frames as 8-bit, 12-bit (in uint16) and float data give the same spots."""
    d, t = blocked
    ref = tmp_path / "ref.csv"
    assert run(["detect", "spots", d / "rig.json", d / "wall1.h5", d / "wall2.h5", "-o", ref],
               capsys)[0] == 0
    with h5py.File(d / "wall1.h5") as f:
        frames = f["images"][()]
    conv = {"uint8": lambda a: a, "uint16-12bit": lambda a: a.astype(np.uint16) * 16,
            "float32": lambda a: a.astype(np.float32) / 255}[kind]
    p = tmp_path / "w1.h5"
    _write(p, conv(frames), t, "wall1")
    out = tmp_path / "s.csv"
    code, _, err = run(["detect", "spots", d / "rig.json", p, d / "wall2.h5", "-o", out], capsys)
    assert code == 0, err
    a, b = read_table(ref, ["u", "v"]), read_table(out, ["u", "v"])
    assert np.allclose(a["u"], b["u"], atol=1e-4) and np.allclose(a["v"], b["v"], atol=1e-4)


def _bad(capsys, argv, out):
    code, o, err = run(argv, capsys)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and err.startswith("posemeter: error: ")
    assert "Traceback" not in err and not out.exists()
    return err


def test_bad_inputs(blocked, capsys, tmp_path):
    d, t = blocked
    out = tmp_path / "s.csv"
    rig, w1, w2 = d / "rig.json", d / "wall1.h5", d / "wall2.h5"
    with h5py.File(w1) as f:
        frames = f["images"][:3]
    # wrong camera attribute
    p = tmp_path / "wrong.h5"
    _write(p, frames, t[:3], "wall9")
    err = _bad(capsys, ["detect", "spots", rig, p, w2, "-o", out], out)
    assert "wall9" in err and str(p) in err
    # no attribute at all
    q = tmp_path / "noattr.h5"
    with h5py.File(q, "w") as f:
        f["images"] = frames
        f["t"] = t[:3]
    assert "attribute 'camera'" in _bad(capsys, ["detect", "spots", rig, q, w2, "-o", out], out)
    # unequal t (one frame 2 µs late)
    tt = t.copy()
    tt[7] += 2e-6
    with h5py.File(w1) as f:
        all1 = f["images"][()]
    u = tmp_path / "late.h5"
    _write(u, all1, tt, "wall1")
    err = _bad(capsys, ["detect", "spots", rig, u, w2, "-o", out], out)
    assert "frame 7" in err and "1 us" in err
    # a different number of frames
    _write(u, all1[:-1], t[:-1], "wall1")
    assert "frames" in _bad(capsys, ["detect", "spots", rig, u, w2, "-o", out], out)
    # missing camera
    err = _bad(capsys, ["detect", "spots", rig, w1, "-o", out], out)
    assert "wall2" in err and str(rig) in err
    # one camera twice
    assert "one file per wall camera" in _bad(capsys, ["detect", "spots", rig, w1, w1, w2,
                                                       "-o", out], out)
    # the rig without spot_start
    r2 = tmp_path / "rig.json"
    obj = json.loads(rig.read_text())
    obj.pop("spot_start")
    r2.write_text(json.dumps(obj))
    assert "spot_start" in _bad(capsys, ["detect", "spots", r2, w1, w2, "-o", out], out)
    # spot_start outside the image
    obj["spot_start"] = {"1": [5000, 10], "2": [1, 1], "3": [1, 1], "4": [1, 1]}
    r2.write_text(json.dumps(obj))
    assert "outside" in _bad(capsys, ["detect", "spots", r2, w1, w2, "-o", out], out)
    # not an HDF5 file; no 'images'; NaN in float images
    txt = tmp_path / "x.h5"
    txt.write_text("hello")
    assert "HDF5" in _bad(capsys, ["detect", "spots", rig, txt, w2, "-o", out], out)
    with h5py.File(q, "w") as f:
        f.attrs["camera"] = "wall1"
        f["t"] = t[:3]
    assert "'images'" in _bad(capsys, ["detect", "spots", rig, q, w2, "-o", out], out)
    fl = all1.astype(np.float32)
    fl[3, 5, 5] = np.nan
    _write(q, fl, t, "wall1")
    assert "NaN" in _bad(capsys, ["detect", "spots", rig, q, w2, "-o", out], out)


def test_no_spot_anywhere_is_bad_input(blocked, capsys, tmp_path):
    """Frames of the bare wall (every beam blocked): nothing at all can be found."""
    d, t = blocked
    sim = simulate_beams(1, BeamsRigConfig(n_samples=10))
    w = sim.walls[0]
    r = WallRenderer(w.camera, wall_marks(w), WallLook(), seed=0)
    p = tmp_path / "bare.h5"
    _write(p, np.stack([r.bank[i % r.look.n_noise] for i in range(len(t))]), t, "wall1")
    out = tmp_path / "s.csv"
    err = _bad(capsys, ["detect", "spots", d / "rig.json", p, d / "wall2.h5", "-o", out], out)
    assert "no sample has all four spots" in err
