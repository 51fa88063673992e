"""The far chain as one library function (``core.far.chain``): raw lines → peaks → LED."""

from __future__ import annotations

import numpy as np
import pytest

from core.far.chain import locate_lines, peak_matrix, peak_u
from core.far.linecam import OK, TOO_FEW, locate
from core.far.peaks import find_peaks
from core.far.sim import FarConfig, simulate_far


@pytest.fixture(scope="module")
def sim():
    return simulate_far(1, FarConfig(track_cycles=40))


def _lines(sim):
    F = len(sim.track_frame)
    return F, {n: (np.arange(F), sim.signals[c]) for c, n in enumerate(sim.rig.names)}


def test_the_chain_locates_every_lit_frame_and_only_those(sim):
    F, lines = _lines(sim)
    U, loc = locate_lines(sim.rig, lines, F)
    lit = np.isfinite(sim.track_true[:, 0])
    assert lit.sum() > 100 and (~lit).sum() > 20          # dark slots and the occlusion
    np.testing.assert_array_equal(loc.status == OK, lit)
    assert np.all(loc.status[~lit] == TOO_FEW) and np.all(np.isnan(loc.points[~lit]))
    assert np.all(np.isnan(U[~lit]))
    # pixels to the peak estimator's accuracy, positions to well under 0.1 % of the range
    assert np.max(np.abs(U[lit] - sim.track_u_true[lit])) < 0.2
    err = np.linalg.norm(loc.points[lit] - sim.track_true[lit], axis=1)
    assert np.max(err / np.linalg.norm(sim.track_true[lit], axis=1)) < 1e-3


def test_the_chain_is_find_peaks_per_camera_then_locate(sim):
    F, lines = _lines(sim)
    U = np.full((F, len(sim.rig)), np.nan)
    for c in range(len(sim.rig)):
        pk = find_peaks(sim.signals[c])
        U[pk.frame, c] = pk.u
    U_chain, loc = locate_lines(sim.rig, lines, F)
    np.testing.assert_array_equal(U_chain, U)
    np.testing.assert_array_equal(loc.points, locate(sim.rig, U).points)


def test_lines_on_a_subset_of_frames_and_board_peaks(sim):
    """A camera's lines land on their own rows; peaks a board found itself override."""
    F, _ = _lines(sim)
    rows = np.arange(0, F, 2)
    lines = {"1L": (rows, sim.signals[0][rows])}
    own = np.flatnonzero(np.isfinite(sim.track_u_true[:, 3]))[:7]
    U = peak_matrix(sim.rig, lines, F, peaks={"2R": (own, sim.track_u_true[own, 3])})
    np.testing.assert_array_equal(U[rows, 0], peak_u(sim.signals[0][rows]))
    assert np.all(np.isnan(U[1::2, 0]))
    np.testing.assert_array_equal(U[own, 3], sim.track_u_true[own, 3])
    assert np.isnan(np.delete(U[:, 3], own)).all() and np.isnan(U[:, 1:3]).all()


def test_peak_u_is_nan_for_a_line_without_an_led():
    dark = np.full((3, 2048), 100, np.uint16) + np.arange(3, dtype=np.uint16)[:, None]
    assert np.isnan(peak_u(dark)).all()
    assert peak_u(np.empty((0, 2048))).shape == (0,)
