"""The segmented chain as one library function (core.segmented.chain.track): every
caller gets the same track."""

import numpy as np
import pytest

from core.segmented import tracker
from core.segmented.chain import near_variance, track
from core.segmented.sim import line_frames, simulate_segmented, streams_from_simulation


@pytest.fixture(scope="module")
def sim():
    return simulate_segmented(5, duration_s=30.0)


def _same(a, b):
    for name in ("position", "euler", "sd", "segment", "quality", "handover"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_chain_equals_streams_then_tracker(sim):
    tr = track(sim.time, sim.camera, sim.inner, sim.near_uv, sigma_px=sim.centroid_sigma_px,
               rig=sim.rig, line=line_frames(sim), outer=sim.outer,
               line_sigma_px=sim.line_sigma_px)
    _same(tr, tracker.track(streams_from_simulation(sim)))
    assert np.mean(tr.quality == tracker.OK) > 0.99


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


def test_near_only_chain_stays_near(sim):
    tr = track(sim.time, sim.camera, sim.inner, sim.near_uv, sigma_px=0.03)
    assert np.all(tr.segment == tracker.NEAR)
