"""Session layout, bit-exact round trip, statistics, and replay with a toy pipeline."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core.geometry.rotation import ARCMIN, euler_to_matrix, matrix_to_euler
from core.io.errors import InputError
from core.session import (
    SessionRecorder,
    layout,
    read_session,
    record_session,
    record_simulation,
    register_pipeline,
    replay,
)
from core.session.reader import file_sha256
from core.session.replay import get_pipeline, unregister_pipeline
from core.session.statistics import compute_statistics


# --------------------------------------------------------------------------- a toy system
def toy_pipeline(streams, calibrations, config):
    """Toy: attitude = gain·u + offset per axis, position = v·scale (pure numpy)."""
    c = calibrations["toy"]
    g, o = np.asarray(c["gain"]), np.asarray(c["offset"])
    s = streams["sensor"]
    ang = s["u"] * g + o
    return {"pose": {"t": s["t"], "pitch": ang[:, 0], "yaw": ang[:, 1], "roll": ang[:, 2],
                     "X": s["v"][:, 0] * config["scale"], "Y": s["v"][:, 1] * config["scale"],
                     "Z": s["v"][:, 2] * config["scale"], "segment": s["segment"]}}


def toy_session(path, n=500, seed=1, noise=2e-4):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    truth = np.deg2rad(10) * np.sin(np.outer(t, [1.0, 0.7, 1.3]))
    cal = {"kind": "toy", "gain": [2.0, 2.0, 2.0], "offset": [0.0, 0.0, 0.0], "rmse_mm": 0.42}
    u = (truth + rng.normal(0, noise, (n, 3))) / 2.0
    pos = np.column_stack([1000 + 100 * t, 50 * np.cos(t), 5000 + 3000 * t])
    config = {"scale": 1000.0, "rig": {"walls_mm": 8000}}
    v = (pos + rng.normal(0, 0.5, (n, 3))) / 1000.0
    seg = np.where(t < t[n // 2], "far", "near")
    streams = {"sensor": {"t": t, "frame": np.arange(n, dtype=np.uint32), "u": u, "v": v,
                          "segment": seg,
                          "line": rng.integers(0, 4096, (n, 256), dtype=np.uint16)}}
    results = toy_pipeline(streams, {"toy": cal}, config)
    reference = {"pose": {"t": t, "pitch": truth[:, 0], "yaw": truth[:, 1], "roll": truth[:, 2],
                          "X": pos[:, 0], "Y": pos[:, 1], "Z": pos[:, 2]}}
    residuals = {"wall": {"point": np.arange(9), "du": rng.normal(0, 0.1, 9),
                          "error_mm": rng.normal(0, 0.5, (9, 2))}}
    units = {"sensor/u": "rad", "sensor/v": "m", "sensor/line": "DN", "error_mm": "mm"}
    uid = record_simulation(path, "toy", config, {"toy": cal}, streams, results, reference,
                            provenance={"operator_note": "round trip"}, residuals=residuals,
                            units=units, seed=seed)
    return uid, dict(config=config, cal=cal, streams=streams, results=results,
                     reference=reference, residuals=residuals)


@pytest.fixture
def toy_kind():
    register_pipeline("toy", toy_pipeline)
    yield
    unregister_pipeline("toy")


# --------------------------------------------------------------------------- layout
def test_layout_is_nexus_with_units_on_every_dataset(tmp_path):
    p = tmp_path / "s.h5"
    toy_session(p)
    missing = []
    with h5py.File(p, "r") as f:
        assert f.attrs["NX_class"] == "NXroot" and f.attrs["default"] == "entry"
        assert f.attrs["posemeter_format_version"] == layout.FORMAT_VERSION
        e = f["entry"]
        assert e.attrs["NX_class"] == "NXentry"
        plot = e[e.attrs["default"]]          # the default chain ends on an NXdata
        assert plot.attrs["NX_class"] == "NXdata"
        assert plot.attrs["signal"] in plot and all(a in plot for a in plot.attrs["axes"]
                                                     if a != ".")
        assert set(e["attitude"]) == {"t", "pitch", "yaw", "roll"}
        assert set(e["position"]) == {"t", "X", "Y", "Z"}
        # hard links: the plot shows the results datasets themselves, not copies
        assert e["attitude/pitch"].id == e["results/pose/pitch"].id
        # a stream plots its widest measured quantity (the raw line), not its frame counter
        assert e["streams/sensor"].attrs["signal"] == "line"
        assert list(e["streams/sensor"].attrs["axes"]) == ["t", "."]
        line = e["streams/sensor/line"]
        assert line.chunks is not None and line.maxshape[0] is None
        # integer rows of >= 256 values: the filters every HDF5 reader has
        assert line.compression == "gzip" and line.shuffle
        assert e["streams/sensor/t"].compression is None
        # configs and calibrations are JSON datasets, not attributes
        assert json.loads(e["config"][()])["scale"] == 1000.0
        assert isinstance(e["calibrations/toy"], h5py.Dataset)
        assert list(e)[-2:] == ["end", "end_time"]  # the end marker is written last

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset) and "units" not in obj.attrs:
                missing.append(name)
        f.visititems(visit)
    assert missing == []


def test_compression_only_where_it_pays(tmp_path):
    # "auto": per-sample columns and short rows uncompressed, long integer rows shuffle +
    # deflate (core.session.chunks)
    p = tmp_path / "c.h5"
    rec = SessionRecorder(p, "toy", flush_interval=None)
    rec.append("streams", "a", {"t": np.zeros(3), "short": np.zeros((3, 8), np.uint16),
                                "long": np.zeros((3, 2048), np.uint16),
                                "f": np.zeros((3, 2048))}, units={"short": "DN", "long": "DN",
                                                                  "f": "DN"})
    rec.close()
    with h5py.File(p, "r") as f:
        g = f["entry/streams/a"]
        assert [g[n].compression for n in ("t", "short", "long", "f")] == [None, None, "gzip",
                                                                          None]


# --------------------------------------------------------------------------- round trip
def test_round_trip_is_bit_exact(tmp_path):
    p = tmp_path / "s.h5"
    uid, d = toy_session(p)
    s = read_session(p)
    assert s.uuid == uid and s.kind == "toy" and s.status == "success" and s.complete
    assert s.config == d["config"] and s.calibrations == {"toy": d["cal"]}
    assert s.provenance["operator_note"] == "round trip" and s.provenance["seed"] == "1"
    for section in ("streams", "results", "reference", "residuals"):
        want = d[section]
        got = getattr(s, section)
        assert set(got) == set(want)
        for g in want:
            assert set(got[g]) == set(want[g])
            for name, a in want[g].items():
                b = got[g][name]
                a = np.asarray(a)
                assert b.dtype == a.dtype and b.shape == a.shape, (section, g, name)
                assert np.array_equal(a, b), (section, g, name)
                if a.dtype.kind == "f":
                    assert a.tobytes() == b.tobytes()
    assert s.unit("streams", "sensor", "v") == "m" and s.unit("results", "pose", "X") == "mm"
    assert s.n_samples["streams/sensor"] == 500


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(["<f8", "<f4", "<i2", "<u2", "<i8", "|u1"]), st.integers(1, 40),
       st.integers(0, 3), st.integers(0, 2**32 - 1))
def test_round_trip_any_dtype_and_batching(tmp_path_factory, dtype, n, width, seed):
    rng = np.random.default_rng(seed)
    shape = (n,) if width == 0 else (n, width)
    a = (rng.normal(0, 1e6, shape) if dtype[1] == "f" else rng.integers(0, 200, shape)).astype(dtype)
    p = tmp_path_factory.mktemp("h") / "x.h5"
    rec = SessionRecorder(p, "toy", flush_interval=None, compression="gzip")
    cut = n // 2
    rec.append("streams", "g", {"t": np.arange(cut) * 0.5, "a": a[:cut]}, units={"a": "1"})
    rec.flush()
    rec.append("streams", "g", {"t": np.arange(cut, n) * 0.5, "a": a[cut:]})
    rec.close()
    b = read_session(p).streams["g"]["a"]
    assert b.dtype == a.dtype and np.array_equal(a, b)


def test_recorder_refuses_inconsistent_appends(tmp_path):
    rec = SessionRecorder(tmp_path / "r.h5", "toy", flush_interval=None)
    rec.append("results", "g", {"t": np.zeros(2), "X": np.zeros(2)})
    with pytest.raises(ValueError, match="columns"):
        rec.append("results", "g", {"t": np.zeros(2)})
    with pytest.raises(ValueError, match="differ in length"):
        rec.append("results", "h", {"t": np.zeros(2), "X": np.zeros(3)})
    with pytest.raises(ValueError, match="no units"):
        rec.append("results", "k", {"t": np.zeros(2), "mystery": np.zeros(2)})
    rec.append("results", "k", {"t": np.zeros(2), "mystery": np.zeros(2)},
               units={"mystery": "mm"})       # a refused group left nothing in the way
    with pytest.raises(ValueError, match="section"):
        rec.append("nowhere", "g", {"t": np.zeros(2)})
    with pytest.raises(ValueError, match="status"):
        rec.close("fine")
    rec.close("aborted", note="operator pressed stop")
    s = read_session(tmp_path / "r.h5")
    assert s.status == "aborted" and s.message == "operator pressed stop"


def test_unwritable_header_leaves_no_file(tmp_path):
    with pytest.raises(TypeError):
        SessionRecorder(tmp_path / "x.h5", "toy", config={"camera": object()})
    assert list(tmp_path.iterdir()) == []


def test_record_session_is_atomic(tmp_path):
    with pytest.raises(ValueError):
        record_session(tmp_path / "a.h5", "toy", results={"g": {"t": [0.0], "bad": [1.0]}})
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(InputError, match="does not exist"):
        record_session(tmp_path / "no" / "a.h5", "toy")
    # the same output checks as every other written file (core.io.fileio.output_parent)
    (tmp_path / "d.h5").mkdir()
    with pytest.raises(InputError, match="existing directory"):
        record_session(tmp_path / "d.h5", "toy")
    assert [p.name for p in tmp_path.iterdir()] == ["d.h5"] and not any((tmp_path / "d.h5").iterdir())


# --------------------------------------------------------------------------- statistics
def test_statistics_exact_on_known_errors():
    n = 400
    t = np.arange(n) * 0.01
    ref = np.deg2rad(5) * np.sin(np.outer(t, [1.0, 2.0, 3.0]))
    e = np.zeros((n, 3))
    e[:, 0] = np.where(np.arange(n) % 2, 1.0, -1.0) / ARCMIN   # ±1′, mean 0
    e[:, 1] = 2.0 / ARCMIN                                       # constant 2′
    pos = np.column_stack([np.full(n, 3000.0), np.zeros(n), np.full(n, 4000.0)])
    dpos = np.column_stack([np.full(n, 3.0), np.zeros(n), np.full(n, 4.0)])
    res = {"g": {"t": t, "pitch": ref[:, 0] + e[:, 0], "yaw": ref[:, 1] + e[:, 1],
                 "roll": ref[:, 2], "X": pos[:, 0] + dpos[:, 0], "Y": pos[:, 1],
                 "Z": pos[:, 2] + dpos[:, 2]}}
    refs = {"g": {"t": t, "pitch": ref[:, 0], "yaw": ref[:, 1], "roll": ref[:, 2],
                  "X": pos[:, 0], "Y": pos[:, 1], "Z": pos[:, 2]}}
    units = {f"{s}/g/{a}": "rad" for s in ("results", "reference") for a in layout.ANGLES}
    units.update({f"{s}/g/{a}": "mm" for s in ("results", "reference") for a in layout.POSITION})
    st_ = compute_statistics(res, refs, units)["groups"]["g"]
    raw = st_["attitude"]["raw"]
    assert raw["pitch"]["mean"] == pytest.approx(0, abs=1e-9)
    assert raw["pitch"]["max_abs"] == pytest.approx(1, abs=1e-9)
    assert raw["yaw"]["mean"] == pytest.approx(2, abs=1e-9) and raw["yaw"]["std"] < 1e-9
    assert raw["roll"]["max_abs"] < 1e-9
    p = st_["position"]
    assert p["rmse_mm"]["X"] == pytest.approx(3) and p["rmse_mm"]["Z"] == pytest.approx(4)
    assert p["delta_max"] == pytest.approx(5 / 5000) and p["delta_mean"] == pytest.approx(1e-3)


def test_alignment_removal_recovers_a_fixed_misalignment():
    n = 300
    t = np.arange(n) * 0.01
    ref = np.deg2rad(10) * np.sin(np.outer(t, [1.0, 1.7, 2.3]))
    Q = euler_to_matrix(np.deg2rad([0.05, -0.03, 0.02]))
    meas = matrix_to_euler(euler_to_matrix(ref) @ Q)
    res = {"g": {"t": t, "pitch": meas[:, 0], "yaw": meas[:, 1], "roll": meas[:, 2]}}
    refs = {"g": {"t": t, "pitch": ref[:, 0], "yaw": ref[:, 1], "roll": ref[:, 2]}}
    units = {f"{s}/g/{a}": "rad" for s in ("results", "reference") for a in layout.ANGLES}
    a = compute_statistics(res, refs, units)["groups"]["g"]["attitude"]
    assert max(a["raw"][x]["max_abs"] for x in layout.ANGLES) > 1.0     # several arcmin raw
    assert max(a["aligned"][x]["max_abs"] for x in layout.ANGLES) < 1e-7
    assert np.allclose(a["alignment"]["euler_deg"], [0.05, -0.03, 0.02], atol=1e-9)


def test_tilt_reference_without_yaw_uses_zero_offset_and_interpolates():
    t = np.arange(200) * 0.01
    ref_t = np.arange(0, 2.0, 0.005)      # reference sampled twice as fast
    res = {"g": {"t": t, "pitch": 0.1 * t + 0.001, "roll": 0.2 * t - 0.002, "yaw": t * 0}}
    refs = {"g": {"t": ref_t, "pitch": 0.1 * ref_t, "roll": 0.2 * ref_t}}
    units = {f"{s}/g/{a}": "rad" for s in ("results", "reference") for a in layout.ANGLES}
    a = compute_statistics(res, refs, units)["groups"]["g"]["attitude"]
    assert a["axes"] == ["pitch", "roll"]
    assert a["raw"]["pitch"]["mean"] == pytest.approx(0.001 * ARCMIN, rel=1e-6)
    assert a["aligned"]["roll"]["max_abs"] < 1e-6
    assert "zero offset" in a["alignment"]["method"]


def test_segments_get_their_own_tables(tmp_path):
    p = tmp_path / "s.h5"
    toy_session(p)
    st_ = read_session(p).statistics["groups"]["pose"]
    assert set(st_["segments"]) == {"far", "near"}
    assert st_["segments"]["far"]["n"] + st_["segments"]["near"]["n"] == st_["n"] == 500


# --------------------------------------------------------------------------- replay
def test_replay_reproduces_results_and_records_derivation(tmp_path, toy_kind):
    src = tmp_path / "s.h5"
    uid, _ = toy_session(src)
    r = replay(src, tmp_path / "r.h5")
    a, b = read_session(src), read_session(tmp_path / "r.h5")
    for name, col in a.results["pose"].items():
        assert np.array_equal(col, b.results["pose"][name]), name
        assert a.unit("results", "pose", name) == b.unit("results", "pose", name)
    for name, col in a.streams["sensor"].items():
        assert np.array_equal(col, b.streams["sensor"][name])
    assert a.statistics == b.statistics
    assert b.provenance["derived_from_uuid"] == uid
    assert b.provenance["derived_from_sha256"] == file_sha256(src)
    assert b.provenance["source"] == "replay" and b.uuid != uid
    assert r.speedup > 1.0   # 5 s of data in far less


def test_replay_with_perturbed_calibration_differs(tmp_path, toy_kind):
    src = tmp_path / "s.h5"
    toy_session(src)
    cal = dict(read_session(src).calibrations["toy"])
    cal["offset"] = [1e-3, 0.0, 0.0]
    replay(src, tmp_path / "p.h5", calibrations={"toy": cal})
    a, b = read_session(src), read_session(tmp_path / "p.h5")
    d = b.results["pose"]["pitch"] - a.results["pose"]["pitch"]
    assert np.allclose(d, 1e-3, atol=1e-15)
    assert np.array_equal(a.results["pose"]["yaw"], b.results["pose"]["yaw"])
    assert b.calibrations["toy"]["offset"] == [1e-3, 0.0, 0.0]
    assert json.loads(b.provenance["replaced_calibrations"]) == ["toy"]
    pa = a.statistics["groups"]["pose"]["attitude"]["raw"]["pitch"]["mean"]
    pb = b.statistics["groups"]["pose"]["attitude"]["raw"]["pitch"]["mean"]
    assert pb - pa == pytest.approx(1e-3 * ARCMIN, rel=1e-6)
    assert b.residuals == {}  # residuals belonged to the replaced calibration


def test_replay_errors_are_input_errors(tmp_path, toy_kind):
    src = tmp_path / "s.h5"
    toy_session(src)
    with pytest.raises(InputError, match="no calibration 'nope'"):
        replay(src, tmp_path / "x.h5", calibrations={"nope": {}})
    record_session(tmp_path / "k.h5", "unknown-kind", streams={"a": {"t": [0.0, 1.0]}})
    with pytest.raises(InputError, match="no replay pipeline"):
        replay(tmp_path / "k.h5", tmp_path / "y.h5")
    with pytest.raises(InputError):
        get_pipeline("also-unknown")
    assert not (tmp_path / "x.h5").exists() and not (tmp_path / "y.h5").exists()
