"""System A on the core: exact data give exact answers, noisy data reach the paper's figures."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from core.geometry import distortion, homography
from core.geometry.rotation import (
    ARCMIN,
    angle_between,
    euler_to_matrix,
    matrix_to_euler,
    nearest_rotation,
    rotvec_to_matrix,
)
from core.io.errors import InputError
from core.stats import attitude_report, estimate_alignment
from core.system_a import beams, tsai
from core.system_a.chain import measure_attitude, rig_from_dict
from core.system_a.crossratio import CollinearSet, cross_ratio, estimate_k1
from core.system_a.planecal import (
    Features,
    calibrate_plane,
    flexible_target,
    point_errors,
)
from core.system_a.sim import (
    BeamsRigConfig,
    WallCameraTruth,
    nine_point_layout,
    rig_record,
    simulate_beams,
)

SIZE = (1280, 1024)
CENTER = ((SIZE[0] - 1) / 2, (SIZE[1] - 1) / 2)


def camera(k1=1.0e-8, tilt=(0.1, -0.08, 0.02), T=(40.0, -60.0, 4800.0), f=1536.0):
    R = rotvec_to_matrix(tilt) @ np.diag([1.0, -1.0, -1.0])
    return WallCameraTruth(R, np.asarray(T), f, k1, CENTER, SIZE)


def features_of(cam, xy=None, labels=None, noise=0.0, rng=None):
    if xy is None:
        xy, labels = nine_point_layout()
    uv = cam.project(xy)
    if noise:
        uv = uv + noise * rng.standard_normal(uv.shape)
    return Features(np.array([f"F{i}" for i in range(len(xy))]), uv, xy,
                    tuple(tuple(s.split(";")) for s in labels))


# --------------------------------------------------------------------------- distortion
@given(st.floats(-2e-8, 3e-8), st.floats(-700, 700), st.floats(-600, 600))
def test_distortion_round_trip(k1, x, y):
    ideal = np.array([CENTER[0] + x, CENTER[1] + y])
    real = distortion.distort(ideal, k1, CENTER)
    assert np.allclose(distortion.undistort(real, k1, CENTER), ideal, atol=1e-9)


def test_distort_refuses_a_folding_model():
    with pytest.raises(ValueError):
        distortion.distort(np.array([[2000.0, 0.0]]), -1e-6, (0, 0))


# --------------------------------------------------------------------------- cross ratio
def test_cross_ratio_is_projective_invariant():
    p = np.array([0.0, 1.0, 2.5, 4.0])
    H = np.array([[1.2, 0.1, 3], [0.05, 0.9, -2], [1e-3, 2e-3, 1]])
    xy = np.c_[p, 0.5 * p + 1]
    q = homography.apply(H, xy)
    assert cross_ratio(p) == pytest.approx(cross_ratio(q[:, 0]), rel=1e-12)


@pytest.mark.parametrize("form", ["line", "paper"])
@pytest.mark.parametrize("k1", [0.0, 1e-8, -8e-9, 2.5e-8])
def test_k1_exact_from_the_nine_point_layout(form, k1):
    f = features_of(camera(k1))
    r = estimate_k1(f.collinear_sets(), CENTER, form=form)
    assert abs(r.k1 - k1) < 1e-9 * 1e-8 + 1e-6 * abs(k1)
    assert r.n_sets == 3


def test_k1_paper_form_drops_axis_parallel_lines():
    # a vertical line: the x cross ratio is 0/0 and must not be used
    cam = camera(1e-8, tilt=(0, 0, 0))
    xy = np.c_[np.zeros(4), [-1200.0, -300.0, 500.0, 1400.0]]
    s = CollinearSet("v", cam.project(xy), xy)
    xy2 = np.c_[[-1500.0, -600.0, 400.0, 1500.0], np.full(4, -1300.0)]
    s2 = CollinearSet("h", cam.project(xy2), xy2)
    r = estimate_k1([s, s2], CENTER, form="paper")
    assert r.n_equations == 2
    assert abs(r.k1 - 1e-8) < 1e-14


def test_k1_refuses_too_few_or_non_collinear_points():
    xy = np.c_[[0.0, 1, 2], [0.0, 0, 0]]
    with pytest.raises(InputError, match="at least 4"):
        estimate_k1([CollinearSet("a", xy, xy)], CENTER)
    xy = np.c_[[0.0, 100, 200, 300], [0.0, 0, 50, 0]]
    with pytest.raises(InputError, match="not on a straight line"):
        estimate_k1([CollinearSet("a", xy, xy)], CENTER)


# --------------------------------------------------------------------------- homography
@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000))
def test_homography_exact_and_ml_reduces_residual(seed):
    rng = np.random.default_rng(seed)
    H = np.array([[1.1, 0.05, 600], [-0.03, -0.95, 500], [2e-5, -1e-5, 1.0]])
    xy = rng.uniform(-1500, 1500, (9, 2))
    uv = homography.apply(H, xy)
    assert np.allclose(homography.dlt(xy, uv), H, rtol=1e-9, atol=1e-12)
    fit = homography.fit_ml(xy, uv)
    assert np.allclose(homography.apply(fit.H, xy), uv, atol=1e-8)
    noisy = uv + 0.3 * rng.standard_normal(uv.shape)
    h_dlt = homography.dlt(xy, noisy)
    fit = homography.fit_ml(xy, noisy)
    rss_dlt = np.sum((homography.apply(h_dlt, xy) - noisy) ** 2)
    assert np.sum(fit.residuals**2) <= rss_dlt * (1 + 1e-9)


def test_sigma_from_repeats_and_from_residuals():
    rng = np.random.default_rng(5)
    ids = np.repeat(np.arange(9), 50)
    uv = np.repeat(rng.uniform(0, 1000, (9, 2)), 50, axis=0) + 0.2 * rng.standard_normal((450, 2))
    s, dof = homography.estimate_sigma(ids, uv)
    assert dof == 2 * 9 * 49 and abs(s - 0.2) < 0.02
    H = np.array([[1.0, 0.1, 640], [0.0, -1.0, 512], [1e-5, 0, 1.0]])
    xy = rng.uniform(-1500, 1500, (400, 2))
    fit = homography.fit_ml(xy, homography.apply(H, xy) + 0.2 * rng.standard_normal((400, 2)))
    assert abs(fit.sigma_hat - 0.2) < 0.02


def test_homography_refuses_collinear_points():
    xy = np.c_[np.arange(6.0), 2 * np.arange(6.0)]
    with pytest.raises(InputError, match="collinear"):
        homography.fit_ml(xy, xy)


# --------------------------------------------------------------------------- Tsai
@settings(max_examples=25, deadline=None)
@given(st.floats(0.05, 0.3), st.sampled_from([-1, 1]), st.floats(-0.25, 0.25),
       st.floats(-3.0, 3.0), st.floats(-1.5e-8, 2.5e-8), st.floats(3000, 7000))
def test_tsai_exact_on_exact_target(rx, sx, ry, rz, k1, tz):
    rx = sx * rx   # coplanar Tsai needs the plane tilted from the image plane
    cam = camera(k1, tilt=(rx, ry, 0.0), T=(30.0, -20.0, tz))
    cam = WallCameraTruth(rotvec_to_matrix([0, 0, rz]) @ cam.R, rotvec_to_matrix([0, 0, rz]) @ cam.T,
                          cam.f, k1, CENTER, SIZE)
    g = np.linspace(-1, 1, 15)
    xy = np.c_[np.repeat(g, 15), np.tile(g, 15)] * 1500 * tz / 4800
    uv = cam.project(xy)
    keep = np.all((uv > 0) & (uv < np.array(SIZE) - 1), axis=1)
    r = tsai.calibrate(uv[keep], xy[keep], CENTER)
    assert abs(r.camera.f - cam.f) < 1e-6
    assert abs(r.camera.k1 - k1) < 1e-15
    assert np.max(np.abs(r.camera.R - cam.R)) < 1e-9
    assert np.max(np.abs(r.camera.T - cam.T)) < 1e-5
    assert r.rms < 1e-7


# --------------------------------------------------------------------------- the chain
def test_calibration_chain_exact():
    cam = camera(1.2e-8)
    cal = calibrate_plane(features_of(cam), SIZE)
    rec = cal.record
    assert abs(rec["k1"] - 1.2e-8) < 1e-18
    assert abs(rec["tsai"]["f_px"] - cam.f) < 1e-6
    assert np.max(np.abs(np.asarray(rec["tsai"]["R"]) - cam.R)) < 1e-9
    rng = np.random.default_rng(0)
    uv = np.c_[rng.uniform(0, SIZE[0] - 1, 200), rng.uniform(0, SIZE[1] - 1, 200)]
    truth = cam.image_to_plane(uv)
    for name in ("tsai", "homography", "joint"):
        assert np.max(np.abs(cal.mappings[name].image_to_plane(uv) - truth)) < 1e-6, name
    assert np.max(np.abs(cal.mappings["opencv"].image_to_plane(uv) - truth)) < 0.05


def test_tsai_refuses_a_fronto_parallel_plane_and_the_chain_goes_on():
    cam = camera(1e-8, tilt=(0.0, 0.0, 0.0))
    g = np.linspace(-1500, 1500, 9)
    xy = np.c_[np.repeat(g, 9), np.tile(g, 9)] * 0.8
    with pytest.raises(InputError, match="parallel to the image"):
        tsai.calibrate(cam.project(xy), xy, CENTER)
    cal = calibrate_plane(features_of(cam), SIZE)
    assert "tsai" not in cal.mappings and "error" in cal.record["tsai"]
    assert cal.record["mapping"] == "joint"
    # the summary the CLI prints and the wizard shows says so instead of failing
    from core.system_a.chain import format_calibration
    text = format_calibration(cal.record)
    assert "Tsai: failed (" in text and "parallel to the image" in text
    assert "joint" in text and "<- mapping" in text


def test_flexible_target_fills_the_image():
    cam = camera(1e-8)
    cal = calibrate_plane(features_of(cam), SIZE, grid=20)
    xy, ideal, real = flexible_target(cal.mappings["homography"], SIZE, 20)
    assert len(xy) > 250
    assert real[:, 0].min() < 80 and real[:, 0].max() > SIZE[0] - 80
    assert real[:, 1].min() < 80 and real[:, 1].max() > SIZE[1] - 80
    assert np.allclose(cam.project(xy), real, atol=1e-6)


def test_results_invariant_under_a_rigid_move_of_the_plane_frame():
    """Moving the survey frame of the wall rigidly moves the mapped points with it."""
    cam = camera(1e-8)
    f = features_of(cam)
    a, tx, ty = 0.4, 250.0, -120.0
    Rz = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    moved = Features(f.ids, f.uv, f.xy @ Rz.T + [tx, ty], f.lines)
    c1, c2 = calibrate_plane(f, SIZE), calibrate_plane(moved, SIZE)
    uv = np.array([[100.0, 80.0], [640.0, 512.0], [1200.0, 990.0]])
    for name in ("tsai", "homography", "joint"):
        p1 = c1.mappings[name].image_to_plane(uv)
        p2 = c2.mappings[name].image_to_plane(uv)
        assert np.allclose(p1 @ Rz.T + [tx, ty], p2, atol=1e-6), name
    assert c1.record["k1"] == pytest.approx(c2.record["k1"], rel=1e-9)


def test_simulated_walls_reach_the_paper_on_check_points():
    """Paper §4.1: 95 check points reconstruct within 1.5 mm (default simulated rig)."""
    sim = simulate_beams(0)
    for w in sim.walls:
        f = Features(w.feature_ids, w.feature_uv, w.feature_xy,
                     tuple(tuple(s.split(";")) for s in w.feature_lines))
        cal = calibrate_plane(f, SIZE, check=(w.check_uv, w.check_xy))
        e = point_errors(cal.mapping, w.check_uv, w.check_xy)
        assert e["n"] == 95
        assert e["max_mm"] < 1.5
        assert cal.record["mapping"] == min(cal.record["methods"],
                                            key=lambda k: cal.record["methods"][k]["check"]["rms_mm"])


def test_bad_features_are_refused():
    cam = camera()
    f = features_of(cam)
    with pytest.raises(InputError, match="collinear set"):
        calibrate_plane(Features(f.ids, f.uv, f.xy, ((),) * 9), SIZE)
    with pytest.raises(InputError, match="outside"):
        calibrate_plane(Features(f.ids, f.uv + [800, 0], f.xy, f.lines), SIZE)
    with pytest.raises(InputError, match="at least"):
        calibrate_plane(Features(f.ids[:3], f.uv[:3], f.xy[:3], f.lines[:3]), SIZE)


# --------------------------------------------------------------------------- attitude
def _wahba_svd(aw1, aw2, body, w):
    B = w[:, 0, None, None] * np.einsum("ni,j->nij", aw1, body[0]) + \
        w[:, 1, None, None] * np.einsum("ni,j->nij", aw2, body[1])
    U, _, Vt = np.linalg.svd(B)
    d = np.sign(np.linalg.det(U @ Vt))
    U[:, :, 2] *= d[:, None]
    return np.swapaxes(U @ Vt, 1, 2)


def _body():
    h = np.deg2rad(12.5)
    return np.array([[np.cos(h), np.sin(h), 0.0], [np.cos(h), -np.sin(h), 0.0]])


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_attitude_exact_for_both_methods(seed):
    rng = np.random.default_rng(seed)
    R = Rotation.random(20, random_state=seed).as_matrix()        # world → body
    body = _body()
    spots = np.empty((20, 4, 3))
    for j in range(2):
        o = rng.uniform(-100, 100, (20, 3))
        d = np.einsum("nji,j->ni", R, body[j])                     # Rᵀ body
        s1, s3 = rng.uniform(-5000, -3000, 20), rng.uniform(3000, 5000, 20)
        spots[:, j], spots[:, j + 2] = o + s1[:, None] * d, o + s3[:, None] * d
    for method in beams.METHODS:
        Rm = beams.attitude(spots, body, method)
        assert np.max(np.abs(Rm - R)) < 1e-9, method


def test_optimal_equals_weighted_wahba_svd_and_beats_paper():
    rng = np.random.default_rng(3)
    n = 2000
    R = Rotation.random(n, random_state=4).as_matrix()
    body = _body()
    aw = np.stack([np.einsum("nji,j->ni", R, body[j]) for j in range(2)], 1)
    aw = aw + 6e-5 * rng.standard_normal(aw.shape)
    aw /= np.linalg.norm(aw, axis=-1, keepdims=True)
    w = rng.uniform(0.5, 2.0, (n, 2))
    Ropt = beams.attitude_optimal(aw[:, 0], aw[:, 1], body, w)
    assert np.max(angle_between(Ropt, _wahba_svd(aw[:, 0], aw[:, 1], body, w))) < 1e-10
    Rp = beams.attitude_paper(aw[:, 0], aw[:, 1], body)
    # equal noise on both beams: the equal-weight optimum is at least as good as the
    # paper's matrix, even after projecting that onto a rotation (PITFALLS)
    e_opt = angle_between(beams.attitude_optimal(aw[:, 0], aw[:, 1], body), R)
    e_pap = angle_between(nearest_rotation(Rp), R)
    assert np.mean(e_opt**2) <= np.mean(e_pap**2) * 1.001
    # the paper's matrix is not orthogonal under noise (PITFALLS: ~1e-4 at this level)
    assert np.max(np.abs(Rp @ np.swapaxes(Rp, 1, 2) - np.eye(3))) > 1e-6


@given(st.integers(0, 1000))
@settings(max_examples=20, deadline=None)
def test_attitude_equivariant_under_a_rigid_move_of_the_world(seed):
    rng = np.random.default_rng(seed)
    sim_spots = rng.uniform(-4000, 4000, (5, 4, 3))
    sim_spots[:, 0, 0], sim_spots[:, 1, 0] = -4000, -4000
    sim_spots[:, 2, 0], sim_spots[:, 3, 0] = 4000, 4000
    G = Rotation.random(random_state=seed).as_matrix()
    g = rng.uniform(-1e4, 1e4, 3)
    moved = sim_spots @ G.T + g
    for method in beams.METHODS:
        R1 = beams.attitude(sim_spots, _body(), method)
        R2 = beams.attitude(moved, _body(), method)
        assert np.allclose(R2, R1 @ G.T, atol=1e-9)


def test_bad_beams_are_refused():
    with pytest.raises(InputError, match="parallel"):
        beams.check_body_beams([[1, 0, 0], [2, 0, 0]])
    with pytest.raises(InputError, match="zero length"):
        beams.check_body_beams([[0, 0, 0], [1, 0, 0]])
    with pytest.raises(InputError, match="two 3-vectors"):
        beams.check_body_beams([[1, 0, 0]])


# --------------------------------------------------------------------------- whole rig
def test_exact_simulation_gives_exact_attitude():
    sim = simulate_beams(2, BeamsRigConfig().exact())
    R = beams.attitude(sim.spots_world, sim.beams_body)
    assert np.max(angle_between(R, sim.R_true)) < 1e-9
    e = matrix_to_euler(R)
    assert np.max(np.abs(e - sim.angles_true)) < 1e-9
    Q = estimate_alignment(R, euler_to_matrix(sim.table_angles))
    assert angle_between(Q, sim.misalignment) < 1e-9


def test_noisy_sweep_reaches_the_paper_through_calibrated_cameras():
    """Paper §4.2: < 1′ (1σ) on every axis, roll and yaw max < 1.5′, pitch max < 3′."""
    sim = simulate_beams(7)
    records = {}
    for w in sim.walls:
        f = Features(w.feature_ids, w.feature_uv, w.feature_xy,
                     tuple(tuple(s.split(";")) for s in w.feature_lines))
        records[w.name] = calibrate_plane(f, SIZE, check=(w.check_uv, w.check_xy)).record
    m = measure_attitude(rig_from_dict(rig_record(sim), records), sim.spots_uv)
    assert m.valid.all()
    rep = attitude_report(m.R, euler_to_matrix(sim.table_angles))
    a = rep["aligned"]
    assert all(a[k].std < 1.0 for k in a)
    assert a["yaw"].max_abs < 1.5 and a["roll"].max_abs < 1.5 and a["pitch"].max_abs < 3.0
    # pitch (rotation about the mean beam direction) is the worst axis, as in the paper
    assert a["pitch"].std > 2 * a["yaw"].std
    # the estimated turntable misalignment matches the simulated one to a fraction of 1′
    assert angle_between(rep["alignment"], sim.misalignment) * ARCMIN < 0.3


@settings(max_examples=15)
@given(st.floats(0.03, 0.2), st.sampled_from([-1, 1]), st.floats(-0.15, 0.15),
       st.floats(-0.3, 0.3), st.floats(-1.5e-8, 2.5e-8), st.floats(3500, 6500))
def test_exact_data_recover_k1_h_and_tsai(rx, sx, ry, rz, k1, tz):
    """Property: for any plausible wall camera, exact nine points give exact k1, H, Tsai."""
    cam = camera(k1, tilt=(sx * rx, ry, 0.0), T=(20.0, -35.0, tz))
    Rz = rotvec_to_matrix([0, 0, rz])
    cam = WallCameraTruth(Rz @ cam.R, Rz @ cam.T, cam.f, k1, CENTER, SIZE)
    xy, labels = nine_point_layout()
    xy = xy * 0.75 * tz / 4800          # keep the layout inside the field whatever the distance
    f = features_of(cam, xy, labels)
    if np.any((f.uv < 0) | (f.uv > np.array(SIZE) - 1)):
        return                           # this pose does not see the whole layout
    cal = calibrate_plane(f, SIZE)
    rec = cal.record
    assert abs(rec["k1"] - k1) < 1e-9 * 1e-8
    K = np.array([[cam.f, 0, CENTER[0]], [0, cam.f, CENTER[1]], [0, 0, 1.0]])
    H = K @ np.column_stack([cam.R[:, 0], cam.R[:, 1], cam.T])
    assert np.allclose(np.asarray(rec["homography"]), H / H[2, 2], rtol=1e-8, atol=1e-12)
    assert abs(rec["tsai"]["f_px"] - cam.f) < 1e-9 * cam.f
    assert np.max(np.abs(np.asarray(rec["tsai"]["R"]) - cam.R)) < 1e-8


def test_read_survey_leaves_unextracted_pixels_nan_and_names_bad_cells(tmp_path):
    from core.system_a.files import read_survey
    p = tmp_path / "survey.csv"
    p.write_text("id,X,Y,lines,u,v\nA,0,0,top;left,10.5,20\nB,100,0,top,,\nC,0,100,,3,4\n")
    ids, xy, lines, uv = read_survey(str(p))
    assert list(ids) == ["A", "B", "C"] and lines == (("top", "left"), ("top",), ())
    np.testing.assert_array_equal(xy, [[0, 0], [100, 0], [0, 100]])
    assert uv[0].tolist() == [10.5, 20.0] and np.isnan(uv[1]).all()
    p.write_text("id,X,Y,u,v\nA,0,0,x,1\n")
    with pytest.raises(InputError, match=r"survey.csv:2: u = 'x' is not a number"):
        read_survey(str(p))
    p.write_text("id,X,Y\nA,0,0\nA,1,1\n")
    with pytest.raises(InputError, match="duplicate point id 'A'"):
        read_survey(str(p))


def test_two_points_at_one_pixel_are_refused_naming_both_not_a_division_by_zero():
    """Cross ratios of coincident image points divide by zero (a RuntimeWarning and NaN
    residuals before): the features and the collinear sets are checked first."""
    import warnings

    from core.io.errors import InputError
    from core.system_a.chain import calibrate_wall
    from core.system_a.crossratio import CollinearSet, estimate_k1
    from core.system_a.planecal import Features, parse_lines
    from core.system_a.sim import simulate_beams

    w = simulate_beams(0).walls[0]
    lines = tuple(parse_lines(s) for s in w.feature_lines)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for a, b in ((0, 1), (1, 2), (0, 3)):
            uv = w.feature_uv.copy()
            uv[b] = uv[a] + 0.3
            with pytest.raises(InputError, match=f"{w.feature_ids[a]} and {w.feature_ids[b]} "
                               "are at the same pixel"):
                calibrate_wall(Features(np.asarray(w.feature_ids), uv, w.feature_xy, lines),
                               (1280, 1024))
        lab, luv, lxy = w.collinear_sets[0]
        luv = luv.copy()
        luv[2] = luv[1]
        with pytest.raises(InputError, match=f"collinear set '{lab}': point 2 and point 3"):
            estimate_k1([CollinearSet(lab, luv, lxy)], (639.5, 511.5))
        extra = [CollinearSet(lab, luv, lxy)]
        with pytest.raises(InputError, match="point 2 and point 3 are at the same pixel"):
            calibrate_wall(Features(np.asarray(w.feature_ids), w.feature_uv, w.feature_xy, lines),
                           (1280, 1024), extra_sets=extra)
