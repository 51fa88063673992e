"""LED identification by strobe phase."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from core.far.strobe import DEFAULT_PATTERN, estimate_offset, identify

PAT = np.array(DEFAULT_PATTERN)
P = len(PAT)


def sequence(F, offset=0, slips=(), occluded=(), dropped=()):
    """Truth: counters, lit flags and LED per frame.  ``slips`` = [(frame, shift)]:
    from that frame on the controller runs ``shift`` slots ahead; ``occluded`` =
    [(led, first frame, last frame)]; ``dropped`` frame numbers the camera lost."""
    counter = np.arange(F)
    shift = np.zeros(F, int)
    for f, s in slips:
        shift[f:] += s
    led = PAT[(counter - offset + shift) % P]
    lit = led >= 0
    for k, a, b in occluded:
        lit &= ~((led == k) & (counter >= a) & (counter <= b))
    keep = ~np.isin(counter, list(dropped))
    truth = np.where(lit, led, -1)
    return counter[keep], lit[keep], truth[keep]


def check_no_wrong_label(res, truth):
    labelled = res.led >= 0
    assert np.array_equal(res.led[labelled], truth[labelled])


def test_clean_sequence_labels_every_lit_frame_between_sync_slots():
    c, lit, truth = sequence(100, offset=2)
    assert estimate_offset(c, lit, PAT) == 2
    res = identify(c, lit)
    check_no_wrong_label(res, truth)
    assert res.slips == []
    # only the frames before the first and after the last dark slot stay unknown
    assert res.unknown <= 2 * (P - 1)
    assert np.sum(res.led >= 0) >= np.sum(lit) - 2 * (P - 1)


def test_an_occluded_led_loses_only_its_own_frames():
    c, lit, truth = sequence(200, occluded=[(2, 50, 120)])
    res = identify(c, lit, offset=0)
    check_no_wrong_label(res, truth)
    assert res.slips == []
    inner = (c > 5) & (c < 194)
    others = inner & (truth >= 0)
    assert np.all(res.led[others] == truth[others])


def test_dropped_frames_do_not_shift_the_phase():
    c, lit, truth = sequence(200, dropped=[17, 18, 60, 61, 62, 63, 64, 65, 140])
    res = identify(c, lit, offset=0)
    check_no_wrong_label(res, truth)
    assert res.slips == []


@pytest.mark.parametrize("shift", [1, 2, 3, 4])
def test_a_phase_slip_is_reported_and_nothing_is_mislabelled(shift):
    c, lit, truth = sequence(300, slips=[(151, shift)])
    res = identify(c, lit, offset=0)
    check_no_wrong_label(res, truth)
    assert len(res.slips) == 1
    frame, old, new = res.slips[0]
    assert old == 0 and new == (-shift) % P
    assert 151 <= frame < 151 + P
    # labelling resumes after the slip
    assert np.sum(res.led[200:] >= 0) > 0.9 * np.sum(truth[200:] >= 0)


def test_a_pattern_without_dark_slot_is_refused():
    with pytest.raises(ValueError, match="dark slot"):
        identify(np.arange(10), np.ones(10, bool), pattern=(0, 1, 2, 3))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, P - 1), st.lists(st.tuples(st.integers(20, 380), st.integers(1, P - 1)),
                                       max_size=3),
       st.lists(st.integers(0, 399), max_size=30), st.integers(0, 3), st.integers(0, 399))
def test_never_a_wrong_label(offset, slips, dropped, occ_led, occ_start):
    """Slips, drop-outs and an occlusion that does not overlap a slip: every label
    given is right."""
    slips = sorted(slips)
    # a slip is a lasting shift; a one-frame glitch that misses the dark slot is
    # invisible to timing (the u tracks catch it: the test below)
    assume(all(b[0] - a[0] >= 2 * P for a, b in zip(slips, slips[1:])))
    occ = (occ_led, occ_start, occ_start + 40)
    if any(occ[1] - P <= f <= occ[2] + P for f, _ in slips):
        occ = (occ_led, -1, -1)
    c, lit, truth = sequence(400, offset, sorted(slips), [occ], dropped)
    res = identify(c, lit)
    check_no_wrong_label(res, truth)


def test_simulated_track_end_to_end():
    """Raw strobed signals of the four cameras → peaks → LED labels → 3-D LEDs."""
    from core.far.linecam import locate
    from core.far.peaks import find_peaks
    from core.far.sim import FarConfig, simulate_far
    sim = simulate_far(11, FarConfig(n_calibration=9, n_verification_random=0, track_cycles=60))
    F = len(sim.track_frame)
    U = np.full((F, 4), np.nan)
    labels = []
    for c in range(4):
        pk = find_peaks(sim.signals[c])
        U[pk.frame, c] = pk.u
        lit = np.zeros(F, bool)
        lit[pk.frame] = True
        res = identify(sim.track_frame, lit, sim.strobe_pattern)
        assert res.slips == []
        labels.append(res.led)
    labels = np.array(labels)
    truth = np.where(np.isfinite(sim.track_true[:, 0]), sim.track_led, -1)
    for c in range(4):
        ok = labels[c] >= 0
        assert np.array_equal(labels[c][ok], truth[ok])
        assert ok.sum() >= (truth >= 0).sum() - 8       # at most the ends are unconfirmed
    # the occluded LED lost only its own frames
    occ = (sim.track_led == sim.config.occluded_led) & (truth < 0)
    assert occ.sum() > 0 and np.all(labels[:, occ] < 0)
    res = locate(sim.rig, U)
    lit = truth >= 0
    assert np.all(res.ok[lit])
    err = res.points[lit] - sim.track_true[lit]
    rel = np.linalg.norm(err, axis=1) / np.linalg.norm(sim.track_true[lit], axis=1)
    assert rel.max() < 0.002                             # true rig: only pixel noise left


def test_a_slip_hidden_by_an_occlusion_is_caught_by_the_led_tracks():
    """LED 2 occluded while the controller slips by 3: the dark slot lands on LED 2's
    slot, so timing alone sees nothing and mislabels; the u tracks catch it."""
    F = 400
    c, lit, truth = sequence(F, slips=[(150, 3)], occluded=[(2, 100, 260)])
    t = np.arange(F)
    led_u = 1000.0 + 0.05 * t[:, None] + np.array([30.0, -30.0, -15.0, 15.0])  # rolled ring
    u = np.where(truth >= 0, led_u[t, np.maximum(truth, 0)], np.nan)
    timing_only = identify(c, lit, offset=0)
    wrong = (timing_only.led >= 0) & (timing_only.led != truth)
    assert wrong.any()                        # the limitation that the tracks close
    res = identify(c, lit, offset=0, u=u)
    check_no_wrong_label(res, truth)
    assert len(res.slips) == 1 and 150 <= res.slips[0][0] < 150 + 2 * P
    assert np.sum(res.led[280:] >= 0) > 0.9 * np.sum(truth[280:] >= 0)   # relocked
    # without a slip the tracks change nothing
    c2, lit2, truth2 = sequence(F, occluded=[(2, 100, 260)])
    u2 = np.where(truth2 >= 0, led_u[t, np.maximum(truth2, 0)], np.nan)
    a, b = identify(c2, lit2, offset=0), identify(c2, lit2, offset=0, u=u2)
    assert np.array_equal(a.led, b.led) and b.slips == []


@settings(max_examples=60, deadline=None)
@given(st.integers(0, P - 1), st.lists(st.tuples(st.integers(20, 380), st.integers(1, P - 1)),
                                       max_size=2),
       st.integers(0, 3), st.integers(0, 399), st.integers(5, 120))
# LED 3 occluded over 13 cycles, the slip on the frame before it reappears: the wrong
# label's predecessor on LED 3's track is 65 frames back, too far for the motion test
@example(0, [(73, 4)], 3, 9, 65)
@example(1, [(20, 4)], 0, 0, 16)
def test_never_a_wrong_label_with_tracks_even_when_slips_hide_behind_occlusions(
        offset, slips, occ_led, occ_start, occ_len):
    F = 400
    c, lit, truth = sequence(F, offset, sorted(slips), [(occ_led, occ_start, occ_start + occ_len)])
    t = np.arange(F)
    led_u = 900.0 + 0.05 * t[:, None] + np.array([30.0, -30.0, -15.0, 15.0])
    u = np.where(truth >= 0, led_u[t, np.maximum(truth, 0)], np.nan)
    check_no_wrong_label(identify(c, lit, u=u), truth)


def _two_camera_tracks(truth, F):
    """u of the paper's ring in a horizontal camera (LEDs 0/3 and 1/2 at the same u)
    and in the vertical camera of the group (LEDs 0/1 and 2/3 at the same u)."""
    t = np.arange(F)
    hor = 1000.0 + 0.05 * t[:, None] + np.array([30.0, -30.0, -30.0, 30.0])
    ver = 800.0 - 0.03 * t[:, None] + np.array([30.0, 30.0, -30.0, -30.0])
    k = np.maximum(truth, 0)
    return np.column_stack([np.where(truth >= 0, hor[t, k], np.nan),
                            np.where(truth >= 0, ver[t, k], np.nan)])


def test_tracks_of_a_camera_group():
    """The horizontal camera (LEDs 0/3 and 1/2 image alike) and the vertical one
    (0/1 and 2/3) together, as an (F, 2) array: the hidden slip is caught."""
    F = 400
    c, lit, truth = sequence(F, slips=[(150, 3)], occluded=[(2, 100, 260)])
    u = _two_camera_tracks(truth, F)
    both = identify(c, lit, offset=0, u=u)
    check_no_wrong_label(both, truth)
    assert len(both.slips) == 1 and 150 <= both.slips[0][0] < 150 + 2 * P
    assert np.sum(both.led[280:] >= 0) > 0.9 * np.sum(truth[280:] >= 0)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, P - 1), st.lists(st.tuples(st.integers(20, 380), st.integers(1, P - 1)),
                                       max_size=2),
       st.integers(0, 3), st.integers(0, 399), st.integers(5, 120))
# LED 2 dark until 41 and a slip by 2 at 43: [39, 49) looks like a complete double
# cycle (one unlit frame per half, same place) and locks a wrong phase before the slip
@example(0, [(20, 1), (43, 2)], 2, 0, 41)
@example(0, [(35, 1), (168, 2)], 2, 46, 120)
def test_never_a_wrong_label_with_a_camera_group(offset, slips, occ_led, occ_start, occ_len):
    F = 400
    c, lit, truth = sequence(F, offset, sorted(slips), [(occ_led, occ_start, occ_start + occ_len)])
    check_no_wrong_label(identify(c, lit, u=_two_camera_tracks(truth, F)), truth)


def test_a_one_frame_glitch_is_caught_by_the_tracks():
    """The controller skips ahead for one frame and back: no dark slot is touched,
    so timing cannot see it; the tracks can."""
    F = 200
    c, lit, truth = sequence(F, slips=[(100, 1), (101, 4)])
    timing = identify(c, lit, offset=0)
    assert timing.led[100] >= 0 and timing.led[100] != truth[100]
    res = identify(c, lit, offset=0, u=_two_camera_tracks(truth, F))
    check_no_wrong_label(res, truth)
    assert res.slips and res.slips[0][0] == 100
