"""report / export / replay commands end to end, and System A (beams) sessions."""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pytest

from core.cli.main import main
from core.geometry.rotation import ARCMIN
from core.io.fileio import read_json, read_table, write_json
from core.session import read_session, record_session, register_pipeline
from core.session.pipeline_beams import beams_pipeline, record_beams_simulation
from core.session.replay import unregister_pipeline
from core.system_a.sim import BeamsRigConfig, simulate_beams


def toy_pipeline(streams, calibrations, config):
    s = streams["sensor"]
    g = calibrations["toy"]["gain"]
    return {"pose": {"t": s["t"], "X": s["v"] * g, "Y": s["v"] * 0.0, "Z": s["v"] * 0 + 5000.0}}


@pytest.fixture
def toy(tmp_path):
    register_pipeline("toy", toy_pipeline)
    n = 300
    t = np.arange(n) * 0.02
    rng = np.random.default_rng(3)
    v = 1000 + 10 * t
    x = v * 1.0
    p = tmp_path / "toy.h5"
    record_session(p, "toy", config={"scale": 1}, calibrations={"toy": {"kind": "toy", "gain": 1.0}},
                   streams={"sensor": {"t": t, "v": v + rng.normal(0, 0.2, n)}},
                   results={"pose": {"t": t, "X": x + 2.0, "Y": np.zeros(n), "Z": np.full(n, 5000.0)}},
                   reference={"pose": {"t": t, "X": x, "Y": np.zeros(n), "Z": np.full(n, 5000.0)}},
                   residuals={"linecams": {"point": np.arange(20), "dX": rng.normal(0, 1, 20),
                                           "dZ": rng.normal(0, 3, 20)}},
                   provenance={"operator_note": "toy run"})
    yield p
    unregister_pipeline("toy")


@pytest.fixture(scope="module")
def beams(tmp_path_factory):
    d = tmp_path_factory.mktemp("beams")
    sim = simulate_beams(4, BeamsRigConfig(n_samples=300, dropout=0.01))
    p = d / "session.h5"
    uid = record_beams_simulation(p, sim)
    return p, sim, uid


# --------------------------------------------------------------------------- report
def test_report_prints_the_paper_tables(toy, capsys):
    assert main(["report", str(toy)]) == 0
    out = capsys.readouterr().out
    assert "results/pose vs reference/pose: 300 samples" in out
    # X is off by exactly 2 mm: RMSE 2, δ = 2/|P|
    row = re.search(r"^\s+X\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)", out, re.M)
    assert [float(x) for x in row.groups()] == [2.0, 2.0, 2.0]
    assert "residuals/linecams" in out and "toy run" in out


def test_report_html_is_self_contained_with_plots(toy, tmp_path, capsys):
    out = tmp_path / "r.html"
    assert main(["report", str(toy), "-o", str(out)]) == 0
    html = out.read_text(encoding="utf-8")
    imgs = re.findall(r"src='data:image/png;base64,([A-Za-z0-9+/=]+)'", html)
    assert len(imgs) >= 4   # position, position error, histograms, residuals
    assert all(base64.b64decode(i)[:8] == b"\x89PNG\r\n\x1a\n" for i in imgs)
    assert "http" not in html.replace("http-equiv", "")  # nothing fetched from elsewhere
    assert "How to read this report" in html and "RMSE" in html


def test_report_png_directory(toy, tmp_path, capsys):
    d = tmp_path / "figs"
    assert main(["report", str(toy), "-o", str(d)]) == 0
    names = sorted(p.name for p in d.iterdir())
    assert "summary.txt" in names and "position_pose.png" in names
    assert "residuals_linecams.png" in names
    assert all((d / n).read_bytes()[:4] == b"\x89PNG" for n in names if n.endswith(".png"))


# --------------------------------------------------------------------------- export
def test_export_csv_has_reference_and_errors(toy, tmp_path, capsys):
    out = tmp_path / "pose.csv"
    assert main(["export", str(toy), "-o", str(out)]) == 0
    t = read_table(out, ["t", "X", "ref_X", "err_X"])
    assert len(t) == 300 and np.allclose(t["err_X"], 2.0)
    assert "units:" in out.read_text().splitlines()[1]


def test_export_json_and_directory(toy, tmp_path, capsys):
    assert main(["export", str(toy), "-o", str(tmp_path / "all.json")]) == 0
    obj = read_json(tmp_path / "all.json")
    s = read_session(toy)
    assert obj["results"]["pose"]["X"] == s.results["pose"]["X"].tolist()
    assert obj["units"]["results/pose/X"] == "mm" and obj["session"]["uuid"] == s.uuid
    assert main(["export", str(toy), "-o", str(tmp_path / "csv")]) == 0
    assert sorted(p.name for p in (tmp_path / "csv").iterdir()) == [
        "reference_pose.csv", "residuals_linecams.csv", "results_pose.csv"]


def test_export_bad_group_is_one_error_line(toy, tmp_path, capsys):
    assert main(["export", str(toy), "-o", str(tmp_path / "x.csv"), "--group", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("posemeter: error: ") and "nope" in err[0]
    assert not (tmp_path / "x.csv").exists()


# --------------------------------------------------------------------------- replay CLI
def test_replay_cli_with_other_calibration(toy, tmp_path, capsys):
    cal = tmp_path / "better.json"
    write_json(cal, {"kind": "toy", "gain": 1.001})
    new = tmp_path / "new.h5"
    assert main(["replay", str(toy), "-o", str(new), "--calibration", f"toy={cal}",
                 "--note", "recalibrated"]) == 0
    out = capsys.readouterr().out
    assert "x real time" in out
    s = read_session(new)
    assert s.provenance["derived_from_uuid"] == read_session(toy).uuid
    assert s.provenance["operator_note"] == "recalibrated"
    assert s.calibrations["toy"]["gain"] == 1.001
    # replaying over an existing file or with a malformed option is bad input
    assert main(["replay", str(toy), "-o", str(new)]) == 2
    assert main(["replay", str(toy), "-o", str(tmp_path / "n2.h5"), "--calibration", "toy"]) == 2


# --------------------------------------------------------------------------- System A sessions
def test_beams_session_round_trip(beams):
    p, sim, uid = beams
    s = read_session(p)
    assert s.kind == "beams" and s.uuid == uid
    assert np.array_equal(s.streams["spots"]["u"], sim.spots_uv[:, :, 0], equal_nan=True)
    assert np.array_equal(s.reference["attitude"]["roll"], sim.table_angles[:, 2])
    again = beams_pipeline(s.streams, s.calibrations, s.config)["attitude"]
    for k, v in again.items():    # the recorded results are exactly the pipeline's
        assert np.array_equal(v, s.results["attitude"][k], equal_nan=True), k
    assert s.results["attitude"]["valid"].sum() < 300          # dropouts left out
    a = s.statistics["groups"]["attitude"]["attitude"]["aligned"]
    assert a["pitch"]["std"] < 1.5 and a["yaw"]["std"] < 1.0    # seed 000 §4.2 scale
    assert len(s.residuals["wall1"]["error"]) == 95


def test_beams_exact_data_give_exact_attitude(tmp_path):
    sim = simulate_beams(1, BeamsRigConfig(n_samples=50).exact())
    p = tmp_path / "exact.h5"
    record_beams_simulation(p, sim)
    st = read_session(p).statistics["groups"]["attitude_truth"]["attitude"]["raw"]
    assert max(st[a]["max_abs"] for a in ("pitch", "yaw", "roll")) < 1e-6   # arcmin


def test_beams_replay_same_and_perturbed(beams, tmp_path, capsys):
    p, _, uid = beams
    same = tmp_path / "same.h5"
    assert main(["replay", str(p), "-o", str(same)]) == 0
    a, b = read_session(p), read_session(same)
    for k in a.results["attitude"]:
        assert np.array_equal(a.results["attitude"][k], b.results["attitude"][k], equal_nan=True)
    assert b.descriptions == a.descriptions
    # a perturbed wall-1 calibration (k1 of the model in use ×1.5) changes the attitude
    rec = json.loads(json.dumps(a.calibrations["wall1"]))
    rec["models"][rec["mapping"]]["k1"] *= 1.5
    f = tmp_path / "wall1_perturbed.json"
    write_json(f, rec)
    pert = tmp_path / "perturbed.h5"
    assert main(["replay", str(p), "-o", str(pert), "--calibration", f"wall1={f}"]) == 0
    c = read_session(pert)
    d = (c.results["attitude"]["pitch"] - a.results["attitude"]["pitch"]) * ARCMIN
    assert np.nanmax(np.abs(d)) > 0.01
    assert c.provenance["derived_from_uuid"] == uid
    assert json.loads(c.provenance["replaced_calibrations"]) == ["wall1"]
    assert c.provenance["source"] == "replay" and c.residuals == {}


def test_beams_report_html(beams, tmp_path, capsys):
    p, _, _ = beams
    out = tmp_path / "beams.html"
    assert main(["report", str(p), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Attitude error, alignment removed" in text and "residuals/wall1" in text
    html = out.read_text(encoding="utf-8")
    # attitude, error, histograms vs the turntable; error vs the truth; two walls' residuals;
    # the raw spot positions
    assert html.count("<img") == 7 and "System A" in html and "Key figures" in html


def test_help_documents_every_option(capsys):
    for cmd in ("report", "export", "replay"):
        with pytest.raises(SystemExit) as e:
            main([cmd, "--help"])
        assert e.value.code == 0
    assert "--calibration" in capsys.readouterr().out



def test_report_lists_streams_with_rate_and_missing_frames(tmp_path, capsys):
    p = tmp_path / "live.h5"
    frame = np.array([0, 1, 2, 5, 6, 7, 8, 12])          # 2 + 3 frames lost
    record_session(p, "far", streams={"peaks_1L": {"t": frame * 5e-4, "frame": frame,
                                                   "u": np.linspace(0, 1, 8)},
                                      "line_1L": {"t": frame * 5e-4, "frame": frame,
                                                  "signal": np.zeros((8, 2048), np.uint16)}})
    assert main(["report", str(p)]) == 0
    out = capsys.readouterr().out
    # the rate is the frame counter's (12 frames in 6 ms), not rows over time
    assert "streams/peaks_1L: 8 rows, 2000 Hz over 0.006 s, 5 frames missing" in out
    assert "signal[2048] (DN)" in out
    assert "no reference series" in out


def test_time_axes_are_seconds_since_the_first_sample_not_an_offset(tmp_path, monkeypatch):
    """An absolute (Unix) time axis showed "+1.7973524e9" (issue 14, item 5)."""
    import importlib

    from core.session import SessionRecorder, read_session
    F = importlib.import_module("core.session.report.figures")
    p = tmp_path / "abs.h5"
    t = 1797352400.25 + np.arange(300) * 0.1
    with SessionRecorder(p, "far", flush_interval=None) as rec:
        rec.append("results", "far_points", {"t": t, "X": np.sin(t), "Y": np.cos(t),
                                             "Z": 5000 + t - t[0]})
        rec.append("reference", "far_points", {"t": t, "X": np.sin(t), "Y": np.cos(t),
                                               "Z": 5000 + t - t[0]})
        rec.append("results", "other", {"t": t, "X": np.sin(t)})
    drawn = []
    real_png = F._png

    def keep(fig):
        drawn.append(fig)
        return real_png(fig)
    monkeypatch.setattr(F, "_png", keep)
    F.figures(read_session(p, streams="1d"))
    timed = [ax for fig in drawn for ax in fig.axes if ax.get_xlabel().startswith("time")]
    assert timed, [ax.get_xlabel() for fig in drawn for ax in fig.axes]
    for ax in timed:
        assert ax.get_xlabel() == "time since 2026-12-15 16:33:20 UTC / s"
        assert ax.xaxis.get_major_formatter().get_offset() == ""
        lo, hi = ax.get_xlim()
        assert -5 < lo < 1 and 29 < hi < 35
    assert F._time_axis(np.array([0.0, 1.5]))[1] == "time / s"      # relative times stay
