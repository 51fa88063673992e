"""Line-camera extrinsic calibration (seed 001 eq. 6-10) and the paper's Tables 1-2."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.far.linecal import (
    _plane_residuals,
    calibrate_rig,
    estimate_noise,
    format_table1,
    format_table2,
    linear_extrinsics,
    refine_camera,
)
from core.far.linecam import locate
from core.far.sim import FarConfig, simulate_far
from core.geometry.rotation import rotvec_to_matrix
from core.io.errors import InputError
from core.stats import position_stats


@pytest.fixture(scope="module")
def sims():
    return [simulate_far(s) for s in (0, 1, 2)]


def test_exact_data_give_exact_extrinsics_from_the_linear_step(sims):
    sim = sims[0]
    for cam in sim.rig.cameras:
        R, t1, t3 = linear_extrinsics(sim.cal_true, cam.project_xn(sim.cal_true))
        assert np.max(np.abs(R - cam.R)) < 1e-9
        assert abs(t1 - cam.t1) < 1e-9 * 1e3 and abs(t3 - cam.t3) < 1e-9 * 1e3
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.linalg.det(R) > 0


@settings(max_examples=15, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=3, max_size=3),
       st.lists(st.floats(-2e5, 2e5), min_size=3, max_size=3))
def test_exact_in_any_survey_frame(w, shift):
    """A total-station frame far from the rig and rotated any way (coordinates up to
    hundreds of metres): normalisation keeps the linear step exact."""
    sim = simulate_far(0, FarConfig(n_calibration=12, track_cycles=1, n_verification_random=0))
    Q, s = rotvec_to_matrix(np.array(w)), np.array(shift)
    P2 = sim.cal_true @ Q.T + s
    for cam in sim.rig.cameras:
        x = cam.project_xn(sim.cal_true)
        R, t1, t3 = linear_extrinsics(P2, x)
        R_true = cam.R @ Q.T
        t_true = np.array([cam.t1, 0, cam.t3]) - R_true @ s
        assert np.max(np.abs(R - R_true)) < 1e-9
        assert abs(t1 - t_true[0]) < 1e-9 * max(1.0, np.abs(s).max())
        assert abs(t3 - t_true[2]) < 1e-9 * max(1.0, np.abs(s).max())
        assert np.all(P2 @ R[2] + t3 > 0)          # cheirality


def test_too_few_and_coplanar_points_are_bad_input(sims):
    sim = sims[0]
    cam = sim.rig.cameras[0]
    P = sim.cal_true[:6]
    with pytest.raises(InputError, match="at least 7"):
        linear_extrinsics(P, cam.project_xn(P), "1L")
    flat = sim.cal_true[:20].copy()
    flat[:, 1] = 1000.0 + 0.1 * flat[:, 0]          # a plane
    with pytest.raises(InputError, match="coplanar"):
        linear_extrinsics(flat, cam.project_xn(flat), "1L")


def test_refinement_lowers_the_eq10_cost(sims):
    sim = sims[0]
    for c, intr in enumerate(sim.intrinsics):
        x = intr.normalise(sim.cal_u[:, c])
        R, t1, t3 = linear_extrinsics(sim.cal_surveyed, x)
        e0 = np.sum(_plane_residuals(R, t1, t3, sim.cal_surveyed, x) ** 2)
        cam = refine_camera(intr, R, t1, t3, sim.cal_surveyed, sim.cal_u[:, c], "plane")
        e1 = np.sum(_plane_residuals(cam.R, cam.t1, cam.t3, sim.cal_surveyed, x) ** 2)
        assert e1 < e0


def _meets_goal(sims, method):
    for sim in sims:
        cal = calibrate_rig(sim.intrinsics, sim.cal_ids, sim.cal_surveyed, sim.cal_u, method)
        assert cal.stats.n == len(sim.cal_ids)
        assert cal.stats.delta_max < 0.005 and cal.stats.rmse[2] < 40.0
        loc = locate(cal.rig, sim.ver_u)
        assert loc.ok.all()
        st_ = position_stats(loc.points, sim.ver_surveyed)
        assert st_.delta_max < 0.005 and st_.rmse[2] < 40.0


def test_simulated_rig_meets_the_paper_goal(sims):
    """Table 1 and Table 2 goals with the default refinement (eq. 10): δ max < 0.5 %,
    RMSE Z < 40 mm, on calibration and verification points (against the surveyed
    values, as the paper measures), intrinsics with their own calibration error."""
    _meets_goal(sims, "plane")


def test_joint_refinement_meets_the_goal_when_its_model_holds():
    """The bundle adjustment models pixel and survey noise but not intrinsic errors:
    with exact intrinsics it meets the goal too (docs/far_segment.md compares)."""
    cfg = FarConfig(intrinsic_error=(0.0, 0.0, 0.0), track_cycles=1)
    _meets_goal([simulate_far(s, cfg) for s in (0, 1)], "joint")


def test_the_paper_verification_points_are_in_every_simulation(sims):
    from core.far.sim import PAPER_VERIFICATION
    for sim in sims:
        assert np.array_equal(sim.ver_true[:3], PAPER_VERIFICATION)
        assert sim.cal_true.shape == (109, 3)
        z = sim.cal_true[:, 2]
        assert z.min() >= 5000 and z.max() <= 35000 and np.ptp(z) > 25000


def test_noise_estimate_separates_pixel_and_survey_noise():
    """Point-to-plane residuals hold both noises; the fit over depth tells them apart
    when both matter (here 0.3 px and 2 mm)."""
    cfg = FarConfig(intrinsic_error=(0.0, 0.0, 0.0), survey_sigma=(2.0, 0.0), track_cycles=1)
    sim = simulate_far(4, cfg)
    rng = np.random.default_rng(0)
    U = sim.rig.project(sim.cal_true) + rng.normal(0, 0.3, sim.cal_u.shape)
    s_px, s_s = estimate_noise(sim.rig.cameras, sim.cal_surveyed, U)
    assert 0.22 < s_px < 0.38
    assert 1.6 < s_s < 2.4


def test_tables_print_like_the_paper(sims):
    sim = sims[0]
    cal = calibrate_rig(sim.intrinsics, sim.cal_ids, sim.cal_surveyed, sim.cal_u)
    t1 = format_table1(cal.stats)
    assert "RMSE Z/mm" in t1 and f"{cal.stats.rmse[2]:.2f}" in t1
    loc = locate(cal.rig, sim.ver_u[:3])
    t2 = format_table2(sim.ver_ids[:3], loc.points, sim.ver_true[:3])
    lines = t2.splitlines()
    assert len(lines) == 5 and lines[2].split()[:4] == ["V01", "-2420.0", "-110.0", "9680.0"]
    dz = float(lines[2].split("|")[2].split()[2])
    assert dz == pytest.approx(loc.points[0, 2] - 9680.0, abs=0.06)
