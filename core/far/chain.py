"""The far segment's measuring chain as library functions (seed 001 §3):

    raw lines per camera (frames, pixels) ──find_peaks──► u (frames, cameras) px
        ──locate (eq. 3–5, ML)──► LED position per frame (mm, far world frame)

:func:`locate_lines` is that chain.  Its callers: the ``far`` session pipeline (so also
the simulated session and replay, ``core/session/pipeline_far.py``) and the live far
pipeline (``devices/pipeline.py``, which adds the peaks that boards in peak mode found
themselves).  :func:`peak_u` is its first step on one batch of lines, also used by the
simulator to measure the calibration and check points (``core/far/sim.py``).
``posemeter locate`` and the calibration start from observed pixels and call the second
step, :func:`core.far.linecam.locate`, alone; ``detect peaks`` stops after the first.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from core.far.linecam import LineRig, Located, locate
from core.far.peaks import DEFAULT_ESTIMATOR, find_peaks

#: peaks lower than this many noise σ above the background are no LED
DEFAULT_MIN_SNR = 8.0


def peak_u(signals, estimator: str = DEFAULT_ESTIMATOR,
           min_snr: float = DEFAULT_MIN_SNR) -> np.ndarray:
    """Sub-pixel peak ``u`` (px) of every line of ``signals`` ``(k, pixels)``; NaN where
    a line holds no LED image (:func:`core.far.peaks.find_peaks`, one batch: the window
    follows the batch's LED width)."""
    signals = np.asarray(signals)
    u = np.full(len(signals), np.nan)
    if len(signals):
        pk = find_peaks(signals, estimator, min_snr)
        u[pk.frame] = pk.u
    return u


def peak_matrix(rig: LineRig, lines: Mapping[str, tuple[np.ndarray, np.ndarray]],
                n_frames: int, estimator: str = DEFAULT_ESTIMATOR,
                min_snr: float = DEFAULT_MIN_SNR,
                peaks: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None) -> np.ndarray:
    """Sub-pixel peaks ``U`` ``(n_frames, len(rig))`` px in the rig's camera order (NaN:
    no LED image) from each camera's raw lines: ``lines[name] = (rows (k,), signals (k,
    pixels))``, the frames (rows of ``U``) the camera's lines belong to.  ``peaks[name] =
    (rows, u)``: peaks already found (boards in peak mode), written over those rows."""
    U = np.full((n_frames, len(rig)), np.nan)
    for name, (rows, signals) in lines.items():
        if len(rows):
            U[np.asarray(rows, int), rig.index(name)] = peak_u(signals, estimator, min_snr)
    for name, (rows, u) in (peaks or {}).items():
        if len(rows):
            U[np.asarray(rows, int), rig.index(name)] = u
    return U


def locate_lines(rig: LineRig, lines: Mapping[str, tuple[np.ndarray, np.ndarray]],
                 n_frames: int, estimator: str = DEFAULT_ESTIMATOR,
                 min_snr: float = DEFAULT_MIN_SNR,
                 peaks: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None
                 ) -> tuple[np.ndarray, Located]:
    """The far chain: raw lines (and board peaks, see :func:`peak_matrix`) → peaks ``U``
    px → the LED located in every frame (:func:`core.far.linecam.locate`, ML; frames it
    cannot solve are NaN with their status)."""
    U = peak_matrix(rig, lines, n_frames, estimator, min_snr, peaks)
    return U, locate(rig, U)
