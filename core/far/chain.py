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

The extrinsic calibration of the line cameras (seed 001 §3.2) is the chain
:func:`read_obs` / :func:`read_intrinsics` → :func:`match_inputs` →
:func:`calibrate_linecams` → :func:`rig_record`; ``calibrate linecams`` and the GUI's
total-station page (``app/surveycal_model.py``) call it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from core.far.linecam import LineRig, Located, locate
from core.far.peaks import DEFAULT_ESTIMATOR, find_peaks
from core.far.survey import Match, match_ids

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


# --------------------------------------------------------------------------- calibration
# ``posemeter calibrate linecams`` and the GUI's total-station page (app/surveycal_model.py)
# both run this chain: read_obs / read_intrinsics → match_inputs → calibrate_linecams →
# rig_record.  Surveyed points come from core.far.survey.read_points.


def read_obs(path):
    """Line-camera observations ``id,camera,u`` (px), a :class:`core.io.fileio.Table`."""
    from core.io.fileio import read_table
    return read_table(path, ["id", "camera", "u"], numeric=["u"])


def read_intrinsics(path) -> dict:
    """``INTRINSICS.json`` → ``{name: LineIntrinsics}`` in the file's order."""
    from core.far.linecam import intrinsics_from_dict
    from core.io.errors import InputError
    from core.io.fileio import read_json
    spec = read_json(path)
    cams = spec.get("cameras") if isinstance(spec, dict) else None
    if not isinstance(cams, dict) or not cams:
        raise InputError("'cameras' must be an object of line cameras "
                         "{\"1L\": {\"f_px\": ..., \"u0\": ...}, ...}", path)
    return {str(k): intrinsics_from_dict(str(k), v, path) for k, v in cams.items()}


@dataclass(frozen=True, eq=False)
class LinecamInputs:
    """What :func:`calibrate_linecams` needs, matched: ``ids`` ``(N,)`` points both
    surveyed and observed (first-seen order of the observations), ``S`` ``(N, 3)`` their
    surveyed mm, ``U`` ``(N, C)`` px (NaN: not seen), ``intrinsics`` the ``C`` cameras
    that have observations (INTRINSICS.json order), ``match`` the id comparison."""

    ids: np.ndarray
    S: np.ndarray
    U: np.ndarray
    intrinsics: tuple
    match: Match
    obs_file: str = ""

    @property
    def cameras(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.intrinsics)


def match_inputs(points, obs, intr: Mapping, obs_file: str = "",
                 intr_file: str = "") -> LinecamInputs:
    """Survey ``points`` (:class:`core.far.survey.SurveyPoints`) + observations ``obs``
    (:func:`read_obs`) + ``intr`` (:func:`read_intrinsics`) → :class:`LinecamInputs`.

    Bad input: a camera INTRINSICS.json does not have, ``u`` off a sensor, a point seen
    twice by one camera (each located at its line of ``obs_file``)."""
    from core.far.linecam import observation_matrix
    camcol = obs["camera"]
    unknown = np.flatnonzero(~np.isin(camcol, list(intr)))
    if unknown.size:
        k = int(unknown[0])
        raise obs.error(f"unknown camera {str(camcol[k])!r}; {intr_file} has "
                        f"{', '.join(intr)}", k)
    used = [n for n in intr if np.any(camcol == n)]
    for n in used:
        m = camcol == n
        out = np.flatnonzero(m & ((obs["u"] < -0.5) | (obs["u"] > intr[n].pixels - 0.5)))
        if out.size:
            raise obs.error(f"u = {obs['u'][out[0]]} is off the {intr[n].pixels}-pixel sensor of "
                            f"camera {n}; 0 … {intr[n].pixels - 1} is needed", int(out[0]))
    match = match_ids(points.ids, obs["id"])
    keep = np.isin(obs["id"], match.matched)
    dummy = LineRig(tuple(intr[n].with_extrinsics(np.eye(3), 0.0, 0.0) for n in used))
    ids, U = observation_matrix(dummy, obs["id"][keep], camcol[keep], obs["u"][keep],
                                obs_file, obs.lines[keep])
    order = {pid: i for i, pid in enumerate(points.ids)}
    S = points.xyz[[order[i] for i in ids]].reshape(-1, 3)
    return LinecamInputs(ids, S, U, tuple(intr[n] for n in used), match, str(obs_file))


def calibrate_linecams(inp: LinecamInputs, refine: str | None = None,
                       sigma_px: float | None = None,
                       survey_sigma: tuple[float, float] = (2.0, 2.0), progress=None):
    """:func:`core.far.linecal.calibrate_rig` on matched inputs (``progress(done, total,
    what)`` is called between its stages; an exception raised there stops it)."""
    from core.far.linecal import DEFAULT_REFINEMENT, calibrate_rig
    return calibrate_rig(list(inp.intrinsics), inp.ids, inp.S, inp.U,
                         refine or DEFAULT_REFINEMENT, sigma_px, tuple(survey_sigma),
                         file=inp.obs_file, progress=progress)


def rig_record(cal, points, inp: LinecamInputs, points_file: str) -> dict:
    """The RIG.json object ``calibrate linecams`` writes: the calibration
    (:meth:`core.far.linecal.RigCalibration.as_dict`) plus where the points came from."""
    out = cal.as_dict()
    out["points_file"] = str(points_file)
    out["points_read"] = points.summary()
    out["id_matching"] = inp.match.summary()
    return out


def report_lines(cal, inp: LinecamInputs) -> list[str]:
    """What ``calibrate linecams`` prints on stdout: Table 1 (seed 001) over the
    calibration points, then one line per camera."""
    from core.far.linecal import format_table1
    out = []
    if cal.stats is not None:
        out.append(format_table1(cal.stats, f"Table 1: calibration points ({cal.method} "
                                            f"refinement, {len(inp.ids)} points, "
                                            f"{len(inp.cameras)} cameras)"))
    for name, r in cal.per_camera.items():
        if name != "noise_estimate":
            out.append(f"camera {name}: {r['points']} points, RMS {r['rms_image_px']:.3f} px, "
                       f"{r['rms_plane_mm']:.2f} mm from the viewing planes")
    return out
