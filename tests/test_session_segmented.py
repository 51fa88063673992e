"""System B segmented sessions: record, read back bit for bit, replay, perturbed replay."""

from __future__ import annotations

import json

import numpy as np
import pytest

from core.cli.main import main
from core.geometry.rotation import ARCMIN
from core.io.fileio import write_json
from core.segmented.sim import simulate_segmented
from core.session import read_session, replay
from core.session.pipeline_segmented import record_segmented_simulation, segmented_pipeline


@pytest.fixture(scope="module")
def seg(tmp_path_factory):
    d = tmp_path_factory.mktemp("seg")
    sim = simulate_segmented(2, duration_s=30.0)
    p = d / "session.h5"
    uid = record_segmented_simulation(p, sim)
    return p, sim, uid


def test_segmented_round_trip_bit_for_bit(seg):
    p, sim, uid = seg
    s = read_session(p)
    assert s.kind == "segmented" and s.uuid == uid and s.complete
    assert np.array_equal(s.streams["line_peaks"]["u"], sim.line_u, equal_nan=True)
    assert np.array_equal(s.streams["area_camera"]["v"], sim.near_uv[..., 1], equal_nan=True)
    assert np.array_equal(s.streams["tilt"]["roll"], sim.tilt[:, 1])
    assert np.array_equal(s.reference["pose"]["Z"], sim.t_mm[:, 2])
    again = segmented_pipeline(s.streams, s.calibrations, s.config)["pose"]
    for k, v in again.items():
        assert np.array_equal(v, s.results["pose"][k], equal_nan=v.dtype.kind == "f"), k
    segs = set(s.results["pose"]["segment"].tolist())
    assert segs == {"far", "near"}          # the approach crosses the hand-over


def test_segmented_statistics_per_segment(seg):
    p, _, _ = seg
    st = read_session(p).statistics["groups"]
    far = st["pose"]["segments"]["far"]["position"]
    near = st["pose"]["segments"]["near"]
    assert far["delta_max"] < 0.005                          # seed 001: < 0.5 %
    # near segment: roll and pitch within ±1° of the tilt sensor after zero alignment
    tilt = st["pose_tilt"]["segments"]["near"]["attitude"]["aligned"]
    assert tilt["pitch"]["max_abs"] < 60 and tilt["roll"]["max_abs"] < 60
    assert near["attitude"]["aligned"]["roll"]["std"] < 5


def test_segmented_replay_same_and_perturbed(seg, tmp_path, capsys):
    p, _, uid = seg
    r = replay(p, tmp_path / "same.h5")
    a, b = read_session(p), read_session(tmp_path / "same.h5")
    for k, v in a.results["pose"].items():
        assert np.array_equal(v, b.results["pose"][k], equal_nan=v.dtype.kind == "f"), k
    assert r.speedup > 1
    # a camera calibration with a 0.5 % longer focal length changes the near range
    cam = json.loads(json.dumps(a.calibrations["camera"]))
    cam["K"][0][0] *= 1.005
    cam["K"][1][1] *= 1.005
    f = tmp_path / "camera.json"
    write_json(f, cam)
    out = tmp_path / "pert.h5"
    assert main(["replay", str(p), "-o", str(out), "--calibration", f"camera={f}"]) == 0
    c = read_session(out)
    near = a.results["pose"]["segment"] == "near"
    dz = c.results["pose"]["Z"][near] - a.results["pose"]["Z"][near]
    assert np.nanmedian(np.abs(dz)) > 1.0                    # mm
    assert c.provenance["derived_from_uuid"] == uid
    assert json.loads(c.provenance["replaced_calibrations"]) == ["camera"]
    d_roll = (c.results["pose"]["roll"] - a.results["pose"]["roll"]) * ARCMIN
    assert np.all(np.isfinite(d_roll[near]))


# --------------------------------------------------------------------------- near-only sessions
def test_near_session_round_trip_replay_and_report(tmp_path, capsys):
    from core.near.sim import simulate_near
    from core.session.pipeline_near import near_pipeline, record_near_simulation

    sim = simulate_near(5, frames_per_distance=100, n_images=2)
    p = tmp_path / "near.h5"
    uid = record_near_simulation(p, sim)
    s = read_session(p)
    assert s.kind == "near" and s.uuid == uid
    assert np.array_equal(s.streams["images"]["image"], sim.images)       # raw frames kept
    assert np.array_equal(s.streams["area_camera"]["u"], sim.uv[..., 0], equal_nan=True)
    again = near_pipeline(s.streams, s.calibrations, s.config)["pose"]
    for k, v in again.items():
        assert np.array_equal(v, s.results["pose"][k], equal_nan=v.dtype.kind == "f"), k
    tilt = s.statistics["groups"]["pose_tilt"]["segments"]
    assert set(tilt) == {"1 m", "3 m"}                        # one table per station
    assert tilt["1 m"]["attitude"]["aligned"]["roll"]["max_abs"] < 60   # within ±1°
    out = tmp_path / "r.h5"
    assert main(["replay", str(p), "-o", str(out)]) == 0
    assert np.array_equal(read_session(out).results["pose"]["Z"], s.results["pose"]["Z"],
                          equal_nan=True)
    assert main(["report", str(p)]) == 0
    assert "results/pose vs reference/pose_tilt" in capsys.readouterr().out


# --------------------------------------------------------------------------- far-only sessions
def test_far_session_round_trip_replay_and_perturbed(tmp_path, capsys):
    from core.far.sim import simulate_far
    from core.session.pipeline_far import far_pipeline, record_far_simulation

    sim = simulate_far(1)
    p = tmp_path / "far.h5"
    uid = record_far_simulation(p, sim)
    s = read_session(p)
    assert s.kind == "far" and s.uuid == uid
    for c, name in enumerate(sim.rig.names):                   # raw lines bit for bit
        assert np.array_equal(s.streams[f"line_{name}"]["signal"], sim.signals[c])
    again = far_pipeline(s.streams, s.calibrations, s.config)["position"]
    for k, v in again.items():
        assert np.array_equal(v, s.results["position"][k], equal_nan=v.dtype.kind == "f"), k
    pos = s.statistics["groups"]["position"]["position"]
    assert pos["delta_max"] < 0.005 and pos["rmse_mm"]["Z"] < 40   # seed 001 goals
    assert len(s.residuals["calibration_points"]["dZ"]) == 109
    # a rig whose camera 1L is turned by 0.01° about its y axis moves the located LEDs
    rig = json.loads(json.dumps(s.calibrations["rig"]))
    from core.geometry.rotation import rotvec_to_matrix
    R = np.asarray(rig["cameras"]["1L"]["R"])
    rig["cameras"]["1L"]["R"] = (rotvec_to_matrix([0, np.radians(0.01), 0]) @ R).tolist()
    f = tmp_path / "rig.json"
    write_json(f, rig)
    out = tmp_path / "pert.h5"
    assert main(["replay", str(p), "-o", str(out), "--calibration", f"rig={f}"]) == 0
    c = read_session(out)
    dX = c.results["position"]["X"] - s.results["position"]["X"]
    assert np.nanmedian(np.abs(dX)) > 0.5                        # mm
    assert c.provenance["derived_from_uuid"] == uid and c.residuals == {}


def test_report_shows_raw_lines_and_images(tmp_path):
    from core.far.sim import FarConfig, simulate_far
    from core.near.sim import simulate_near
    from core.session.pipeline_far import record_far_simulation
    from core.session.pipeline_near import record_near_simulation
    from core.session.report.figures import _raw_figures

    record_far_simulation(tmp_path / "far.h5", simulate_far(0, FarConfig(track_cycles=20)))
    record_near_simulation(tmp_path / "near.h5", simulate_near(0, frames_per_distance=20,
                                                                n_images=1))
    far = [f.name for f in _raw_figures(read_session(tmp_path / "far.h5", streams="1d"))]
    near = [f.name for f in _raw_figures(read_session(tmp_path / "near.h5", streams="1d"))]
    assert far == ["raw_line_1L", "raw_line_1R", "raw_line_2L", "raw_line_2R"]
    assert near == ["raw_area_camera", "raw_images"]
