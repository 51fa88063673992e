"""The segmented chain as one library function (core.segmented.chain.track) and issue 11:
one frame for both segments, explicit LED identity, a complete output, loud failures."""

import json
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from core.io.errors import InputError
from core.near.pnp import load_target
from core.segmented import tracker
from core.segmented.chain import calibrate_frames, near_variance, track
from core.segmented.files import read_track_dir, write_segmented_simulation
from core.segmented.frames import SurveyToCamera
from core.segmented.sim import accuracy as sim_accuracy
from core.segmented.sim import (
    chain_input,
    line_frames,
    simulate_segmented,
    streams_from_simulation,
)

DURATION = 50.0


@pytest.fixture(scope="module")
def sim():
    return simulate_segmented(5, duration_s=DURATION)


@pytest.fixture(scope="module")
def surveyed():
    return simulate_segmented(5, duration_s=DURATION, survey_frame=True)


@pytest.fixture(scope="module")
def recorded():
    return simulate_segmented(5, duration_s=DURATION, recorded=True)


def accuracy(res, s):
    """Far δ max (%) and near attitude error max (°) against the truth."""
    f = sim_accuracy(res, s)
    return f["far_max"], float(np.max(f["att"]))


def test_chain_equals_the_tracker_on_its_streams_where_both_clocks_agree(sim):
    """Streams on the area camera's clock + tracker = the chain's output before any
    strobe epoch is involved: near-only input (no far epochs)."""
    inp = replace(chain_input(sim), rig=None, line=None, outer=None)
    res = track(inp)
    st = streams_from_simulation(sim)
    nan = np.full_like(st.far_t, np.nan)
    tr = tracker.track(tracker.SegmentStreams(st.time, nan, nan, np.full_like(st.far_var, np.nan),
                                              st.near_t, st.near_euler, st.near_var),
                       start_outer=False, simulate_rings=False)
    np.testing.assert_array_equal(res.track.position, tr.position)
    np.testing.assert_array_equal(res.track.euler, tr.euler)
    assert np.all(res.track.segment == tracker.NEAR) and len(res.rows) == len(sim.time)


def test_counter_identification_matches_recorded_led(sim):
    """The session records the LED of each line frame; identification from the counter
    gives the same labels on clean simulated data, except the frames before the first
    and after the last confirmed dark slot, which it leaves unlabelled."""
    lf = line_frames(sim)
    labelled = lf.led >= 0
    np.testing.assert_array_equal(lf.led[labelled], sim.line_led[labelled])
    assert np.sum(~labelled & (sim.line_led >= 0)) <= 8


def test_near_variance_order():
    class R:
        cov = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])[None]
    np.testing.assert_array_equal(near_variance(R), [[4.0, 5.0, 6.0, 1.0, 2.0, 3.0]])


def test_one_row_per_epoch_of_the_active_segment(sim):
    res = track(chain_input(sim))
    tb = res.table()
    far = (tb["epoch"] == "far") & (tb["handover"] == 0)
    cyc = tb["cycle"][far]
    assert np.all(np.diff(cyc) == 5)                 # every strobe cycle while far
    near = tb["epoch"] == "near"
    assert np.all(np.diff(tb["frame"][near]) == 1)   # every camera frame while near
    assert tb["frame"][near][-1] == len(sim.time) - 1
    assert np.mean(tb["quality"] == "ok") > 0.999
    assert res.solved["far"][0] >= 0.99 * res.solved["far"][1]
    assert res.solved["near"][0] == res.solved["near"][1]
    assert not [w for w in res.warnings if "likely cause" in w]


def _transform_error(est, truth):
    R0, t0 = truth
    th = Rotation.from_matrix(est.R @ R0.T).as_rotvec()
    return np.r_[th, est.t - t0]


def test_calibrate_frames_recovers_a_rotated_and_shifted_survey_frame(surveyed, sim):
    R0, t0 = surveyed.survey_to_camera
    assert np.degrees(Rotation.from_matrix(R0).magnitude()) > 30 and np.linalg.norm(t0) > 5000
    est = calibrate_frames(chain_input(surveyed, survey_to_camera=SurveyToCamera(
        np.eye(3), np.zeros(3))))
    err = _transform_error(est, (R0, t0))
    sd = np.sqrt(np.diag(est.cov))
    assert np.all(np.abs(err) < 3 * sd), (err, sd)           # within its stated uncertainty
    assert np.all(np.degrees(sd[:3]) * 60 < 1.0) and np.all(sd[3:] < 5.0)   # < 1′, < 5 mm
    assert est.info["frames_used"] > 100 and est.info["chi2_per_dof"] < 2
    # track with the estimate: the accuracy of tracking with the true transform
    far_e, near_e = accuracy(track(chain_input(surveyed, survey_to_camera=est)), surveyed)
    far_t, near_t = accuracy(track(chain_input(surveyed)), surveyed)
    assert far_e <= 1.05 * far_t + 0.005 and near_e <= 1.05 * near_t + 0.01
    assert far_t < 0.5 and near_t < 1.0
    # and the camera-frame run (same pixels) is reproduced
    far_c, near_c = accuracy(track(chain_input(sim)), sim)
    assert abs(far_t - far_c) < 0.01 and abs(near_t - near_c) < 0.01


def test_calibrate_frames_needs_both_segments(sim):
    with pytest.raises(InputError, match="both segments"):
        calibrate_frames(replace(chain_input(sim), rig=None))
    with pytest.raises(InputError, match="frames where both segments"):
        calibrate_frames(chain_input(sim), max_range_mm=200.0, min_range_mm=100.0)


def test_recorded_variant_is_complete_and_as_accurate(recorded, sim):
    assert recorded.recorded and len(recorded.time) < len(sim.time)          # dropped frames
    dark = ~np.any(np.isfinite(recorded.near_uv), axis=(1, 2))
    assert dark.mean() > 0.5                                               # inner ring dark
    assert np.all(dark[np.linalg.norm(recorded.t_mm, axis=1) > 8000])
    assert np.mean(~np.any(np.isfinite(recorded.line_u), 1)) > 0.25       # outer ring dark
    res = track(chain_input(recorded), recorded=True)
    tb = res.table()
    # every epoch of the active segment is a row; ≥ 99 % of them measured
    assert np.mean(tb["quality"] == "ok") >= 0.99
    near = tb["epoch"] == "near"
    expected = np.sum(recorded.time >= tb["t"][near][0])
    assert near.sum() == expected
    far_r, near_r = accuracy(res, recorded)
    far_s, near_s = accuracy(track(chain_input(sim)), sim)
    assert far_r <= 1.1 * far_s + 0.01 and near_r <= 1.1 * near_s + 0.02, (far_r, far_s,
                                                                          near_r, near_s)
    assert [c[2] for c in res.track.commands] == ["inner-on", "outer-off"]


def test_swapped_inner_led_ids_warn_and_report_the_solved_fraction(sim):
    uv = sim.near_uv[:, [1, 0, 2, 3]]
    res = track(replace(chain_input(sim), near_uv=uv))
    w = [x for x in res.warnings if "near segment solved" in x]
    assert len(w) == 1 and "LED ids" in w[0], res.warnings
    k, n = res.solved["near"]
    assert n > 100 and k < 0.5 * n
    kf, nf = res.solved["far"]
    assert kf > 0.9 * nf                                # the far segment still measures
    tb = res.table()
    assert np.mean(tb["quality"] == "ok") > 0.5         # and the output says so per row


def test_target_files_need_explicit_led_identity(sim, tmp_path):
    write_segmented_simulation(sim, tmp_path)
    outer = json.loads((tmp_path / "outer.json").read_text())
    assert outer["strobe"] == ["O1", "O2", "O3", "O4"]
    del outer["strobe"]
    (tmp_path / "o.json").write_text(json.dumps(outer))
    with pytest.raises(InputError, match='add "strobe": \\["O1", "O2", "O3", "O4"\\]'):
        load_target(tmp_path / "o.json", order="strobe")
    outer["strobe"] = ["O1", "O2", "O2", "O4"]
    (tmp_path / "o.json").write_text(json.dumps(outer))
    with pytest.raises(InputError, match="listed twice: O2"):
        load_target(tmp_path / "o.json", order="strobe")
    inner = json.loads((tmp_path / "target.json").read_text())
    del inner["ids"]
    (tmp_path / "target.json").write_text(json.dumps(inner))
    with pytest.raises(InputError, match='"ids"'):
        read_track_dir(tmp_path)


def test_reordered_json_keys_give_identical_results(sim, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        d.mkdir()
        write_segmented_simulation(sim, d)
    for name in ("outer.json", "target.json"):
        obj = json.loads((b / name).read_text())
        pts = obj["points"]
        obj = {k: obj[k] for k in reversed(list(obj))}
        obj["points"] = {k: pts[k] for k in reversed(list(pts))}
        (b / name).write_text(json.dumps(obj))
    assert list(json.loads((b / "outer.json").read_text())["points"])[0] == "O4"
    ta = track(read_track_dir(a)[0]).table()
    tb = track(read_track_dir(b)[0]).table()
    for k in ta:
        np.testing.assert_array_equal(ta[k], tb[k], err_msg=k)


def test_a_wrong_strobe_order_is_reported(sim):
    from core.near.pnp import PlanarTarget
    inp = chain_input(sim)
    swapped = PlanarTarget(inp.outer.names, inp.outer.points[[1, 0, 2, 3]])
    res = track(replace(inp, outer=swapped))
    assert any("strobe order" in w for w in res.warnings), res.warnings
    assert not any("strobe order" in w for w in track(inp).warnings)


def test_recorded_rings_switched_otherwise_are_named(recorded):
    """Recorded data where this run does not hand over (swapped inner ids) while the
    recording did: the far rows after the recording's outer-off are lost, and the warning
    says the recording's outer ring is dark there, beside the near segment's own."""
    res = track(chain_input(recorded), recorded=True)
    assert not [w for w in res.warnings if "dark in the recording" in w], res.warnings
    bad = track(replace(chain_input(recorded), near_uv=recorded.near_uv[:, [1, 0, 2, 3]]),
                recorded=True)
    dark = [w for w in bad.warnings if "outer ring is dark in the recording" in w]
    assert len(dark) == 1, bad.warnings
    t_off = [c[1] for c in res.track.commands if c[2] == "outer-off"][0]
    assert abs(float(dark[0].split("from t = ")[1].split(" s")[0]) - t_off) < 0.2
    assert any("near segment solved 0 of" in w and "LED ids" in w for w in bad.warnings)
