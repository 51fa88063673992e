"""Far pose (absolute orientation, strobe alignment), the segmented tracker, the approach."""

import numpy as np
import pytest

from core.geometry.absorient import absolute_orientation, align_strobe
from core.geometry.rotation import angle_between, euler_to_matrix
from core.segmented.sim import outer_target, simulate_segmented, streams_from_simulation
from core.segmented.tracker import (
    COAST,
    FAR,
    INNER_OFF,
    INNER_ON,
    LOST,
    NEAR,
    OK,
    OUTER_OFF,
    OUTER_ON,
    SegmentStreams,
    TrackerConfig,
    track,
)
from core.stats import relative_error, wrap_angle


def test_absolute_orientation_exact_with_missing_points_and_scale():
    rng = np.random.default_rng(0)
    X = outer_target().points
    F = 50
    R = euler_to_matrix(rng.uniform(-1, 1, (F, 3)))
    t = rng.uniform(-5000, 5000, (F, 3))
    Y = np.einsum("fij,nj->fni", R, X) + t[:, None]
    Y[3, 1] = np.nan                       # three points are enough
    fit = absolute_orientation(X, Y)
    assert fit.ok.all()
    assert np.max(angle_between(fit.R, R)) < 1e-12
    assert np.max(np.abs(fit.t - t)) < 1e-9 and np.max(fit.rms) < 1e-9
    fit_s = absolute_orientation(X, 1.0 + 0 * Y[:5] + 2.5 * (Y[:5] - t[:5, None]) + t[:5, None],
                                 with_scale=True)
    np.testing.assert_allclose(fit_s.scale, 2.5, rtol=1e-12)


def test_absolute_orientation_refuses_too_few_or_collinear_points():
    X = np.array([[0.0, 0, 0], [100, 0, 0], [200, 0, 0], [300, 0, 0]])
    Y = np.stack([X + 5.0, X])
    Y[1, 1:] = np.nan
    fit = absolute_orientation(X, Y)
    assert not fit.ok.any() and np.isnan(fit.R).all()


def test_strobe_offsets_are_removed_for_a_moving_target():
    # target moving 3 m/s sideways and turning; each LED measured in its own strobe phase
    X = outer_target().points
    rate = 400.0
    lt = np.arange(-0.01, 2.0, 1 / rate)
    led = np.arange(len(lt)) % 4

    def pose(t):
        return euler_to_matrix(np.stack([0.2 * t, 0 * t, 0.1 * t], -1)), \
            np.stack([3000.0 * t, 0 * t, 20000.0 + 0 * t], -1)

    Rl, cl = pose(lt)
    P = np.einsum("fij,fj->fi", Rl, X[led]) + cl
    times = np.arange(0.0, 1.95, 0.05)
    series_t = [lt[led == k] for k in range(4)]
    Y = align_strobe(series_t, [P[led == k] for k in range(4)], times)
    R, c = pose(times)
    fit = absolute_orientation(X, Y)
    # linear interpolation of a rigid motion: exact for the translation, second order
    # in the small rotation per cycle
    assert np.max(np.abs(fit.t - c)) < 0.01
    assert np.max(np.degrees(angle_between(fit.R, R))) < 1e-3
    # without alignment (latest sample of each LED) the ring is smeared by the motion
    idx = [np.searchsorted(s, times, side="right") - 1 for s in series_t]
    Yraw = np.stack([P[led == k][idx[k]] for k in range(4)], 1)
    raw = absolute_orientation(X, Yraw)
    assert np.max(np.abs(raw.t - c)) > 10.0


def synthetic_streams(rng_mm, seed=0, rate=20.0):
    """Both segments measuring a target at ranges ``rng_mm`` with realistic noise."""
    rng = np.random.default_rng(seed)
    N = len(rng_mm)
    t = np.arange(N) / rate
    c = np.stack([0 * t + 50.0, 0 * t - 20.0, rng_mm], -1)
    e = np.stack([0.1 * np.sin(t), 0.05 * np.sin(0.7 * t), 0.1 * np.cos(0.3 * t)], -1)
    fsd = np.array([1.0, 1.0, 5.0, 0.01, 0.01, 0.005])
    nsd = np.array([0.3, 0.3, 2.0, 0.004, 0.004, 0.0005])
    fz = np.concatenate([c, e], 1) + rng.normal(0, 1, (N, 6)) * fsd
    nz = np.concatenate([c, e], 1) + rng.normal(0, 1, (N, 6)) * nsd
    s = SegmentStreams(t, fz[:, :3], fz[:, 3:], np.tile(fsd ** 2, (N, 1)), nz[:, :3], nz[:, 3:],
                       np.tile(nsd ** 2, (N, 1)))
    return s, c, e


def test_hysteresis_never_chatters_inside_the_band():
    r = np.concatenate([np.linspace(7000, 4600, 200),                   # in
                        5000 + 150 * np.sin(np.linspace(0, 20 * np.pi, 600)),   # inside band
                        np.linspace(4900, 6000, 150),                   # out
                        5000 + 150 * np.sin(np.linspace(0, 20 * np.pi, 400))])
    s, c, e = synthetic_streams(r)
    tr = track(s)
    names = [cmd for _, _, cmd in tr.commands]
    assert names == [INNER_ON, OUTER_OFF, OUTER_ON, INNER_OFF]
    k_on = tr.commands[0][0]
    assert np.linalg.norm(c[k_on - 1]) < 4800 < np.linalg.norm(c[k_on - 2])
    k_out = tr.commands[2][0]
    assert np.linalg.norm(c[k_out - 1]) > 5200
    # every sample measured, labelled, and the segment follows the rings
    assert np.all(tr.quality == OK)
    assert set(tr.segment[k_on + 10:k_out]) == {NEAR}
    assert set(tr.segment[:k_on]) == {FAR}
    assert tr.handover.sum() > 0
    assert not np.any(~tr.outer_lit & ~tr.inner_lit)   # never both dark


def test_dropouts_coast_then_lose_then_recover():
    s, c, e = synthetic_streams(np.full(200, 3000.0))
    for arr in (s.near_t, s.near_euler):
        arr[50:53] = np.nan
        arr[100:120] = np.nan
    tr = track(s, start_outer=False)
    assert np.all(tr.quality[50:53] == COAST)
    assert np.all(tr.quality[100:105] == COAST) and np.all(tr.quality[105:120] == LOST)
    assert np.all(np.isnan(tr.position[105:120]))
    assert np.all(tr.quality[120:] == OK)


@pytest.fixture(scope="module")
def approach():
    sim = simulate_segmented(1)
    return sim, streams_from_simulation(sim)


def test_approach_35_to_1_m_is_continuous_and_meets_the_papers_accuracy(approach):
    sim, st = approach
    tr = track(st)
    assert np.all(tr.quality == OK) and np.all(np.isfinite(tr.position))
    assert [cmd for _, _, cmd in tr.commands] == [INNER_ON, OUTER_OFF]
    far = tr.segment == FAR
    rng = np.linalg.norm(sim.t_mm, axis=1)
    assert rng[far].min() > 4700 and rng[~far].max() < 4800
    rel = relative_error(tr.position, sim.t_mm)
    assert rel[far].max() < 0.005                      # far segment: 0.5 %
    under5 = rng < 5000
    att = np.degrees(np.abs(wrap_angle(tr.euler - sim.euler)))
    assert att[under5].max() < 1.0                     # near segment: 1°
    # the raw near-segment pose (no filter) is bounded by the noise: the filter matters
    raw = track(st, TrackerConfig(filter=False))
    att_raw = np.degrees(np.abs(wrap_angle(raw.euler - sim.euler)))
    assert att_raw[under5 & (rng < 4000)].max() < 1.5


def test_no_gap_and_no_jump_at_the_hand_over(approach):
    sim, st = approach

    def step_errors(tr):
        k = tr.commands[0][0]
        dev = np.linalg.norm(np.diff(tr.position, axis=0) - np.diff(sim.t_mm, axis=0), axis=1)
        return dev[k - 100:k].max(), dev[k:k + 30].max(), dev[k + 30:k + 130].max()

    tr = track(st)
    assert np.all(tr.quality == OK)
    assert tr.handover.sum() == TrackerConfig().fade + 2  # both rings lit over the fade
    # output step minus true step: at the hand-over no larger than the noise of the far
    # segment before it or of the near segment after it
    before, at, after = step_errors(tr)
    assert at <= max(before, after)
    # without the cross-fade the calibration offset between the segments shows as a step
    b0, at0, a0 = step_errors(track(st, TrackerConfig(fade=0)))
    assert at0 > max(b0, a0)
    k = tr.commands[0][0]
    ang = np.degrees(angle_between(euler_to_matrix(tr.euler[1:]), euler_to_matrix(tr.euler[:-1])))
    true_ang = np.degrees(angle_between(sim.R[1:], sim.R[:-1]))
    assert np.max(np.abs(ang - true_ang)[k - 5:k + 30]) < 0.5


def test_exact_streams_give_the_exact_track():
    N = 300
    t = np.arange(N) / 20.0
    c = np.stack([10.0 + 30.0 * t, -5.0 + 0 * t, 6000.0 - 200.0 * t], -1)   # constant velocity
    e = np.stack([0.01 * t, -0.02 * t, 0.005 * t], -1)
    var = np.full((N, 6), 1e-4)
    s = SegmentStreams(t, c, e, var, c.copy(), e.copy(), var)
    raw = track(s, TrackerConfig(filter=False))
    np.testing.assert_allclose(raw.position, c, atol=1e-12)
    np.testing.assert_allclose(raw.euler, e, atol=1e-12)
    filt = track(s)
    # a constant-velocity filter locks onto constant-velocity motion (the start-up
    # transient of the rates decays geometrically)
    np.testing.assert_allclose(filt.position[100:], c[100:], atol=1e-9)
    np.testing.assert_allclose(filt.euler[200:], e[200:], atol=1e-10)
    assert np.abs(filt.euler[-1] - e[-1]).max() < 1e-13
