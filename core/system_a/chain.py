"""System A's measuring chain as library functions (seed 000): rig → wall → world → attitude.

    spot pixels (N, 4, 2) ──mapping.image_to_plane──► wall mm ──plane_to_world──► world mm
        (N, 4, 3) ──beams.attitude (eq. 14 | optimal)──► attitude, world → body

:func:`measure_attitude` is that chain; ``measure beams``, the ``beams`` session
pipeline (and so replay), the demo and the GUI call it.  :func:`solve_attitude` is its
last step alone (``posemeter attitude``: world spots in).  The wall calibration from
in-memory features is :func:`calibrate_wall`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from core.geometry.attitude import Attitude
from core.geometry.homography import estimate_sigma
from core.io.errors import InputError
from core.io.fileio import json_get
from core.system_a import beams as beams_mod
from core.system_a.planecal import (
    Features,
    calibrate_plane,
    load_mapping,
    parse_lines,
    plane_to_world,
)

#: the spots of the rig, numbered as in the files
SPOTS = (1, 2, 3, 4)


@dataclass(frozen=True)
class WallCamera:
    """One calibrated wall camera: its image → wall-plane ``mapping`` (a
    :mod:`core.system_a.planecal` mapping) and the wall plane's pose in the world,
    ``x_world = R (X, Y, 0) + t`` (mm)."""

    name: str
    mapping: object
    R: np.ndarray
    t: np.ndarray

    def to_world(self, uv) -> np.ndarray:
        """Pixels ``(N, 2)`` → world points ``(N, 3)`` mm."""
        return plane_to_world(self.mapping.image_to_plane(uv), self.R, self.t)


@dataclass(frozen=True)
class BeamsRig:
    """The System A rig: wall cameras, the camera that sees each spot 1–4, and the two
    laser beams in the body frame (``(2, 3)`` unit vectors)."""

    cameras: Mapping[str, WallCamera]
    spot_camera: tuple[str, str, str, str]
    body_beams: np.ndarray


def rig_from_dict(rig: Mapping, calibrations: Mapping[str, Mapping], file: str | None = None,
                  calibration_files: Mapping[str, str] | None = None) -> BeamsRig:
    """A :class:`BeamsRig` from RIG.json content and each camera's calibration record
    (``calibrate plane``'s CAMERA.json); ``file``/``calibration_files`` locate errors."""
    cams = json_get(rig, "cameras", file, "object")
    if not cams:
        raise InputError("'cameras' is empty; at least one camera is needed", file)
    spots = json_get(rig, "spots", file, "object")
    spot_cam = []
    for k in SPOTS:
        if str(k) not in spots:
            raise InputError(f"'spots' must name the camera of spots 1-4; spot {k} is missing",
                             file)
        if not isinstance(spots[str(k)], str):
            raise InputError(f"'spots.{k}' is {json.dumps(spots[str(k)])[:40]}; the name of a "
                             "camera (a string) is needed", file)
        if spots[str(k)] not in cams:
            raise InputError(f"spot {k} names camera {spots[str(k)]!r}, which 'cameras' does not "
                             "define", file)
        spot_cam.append(str(spots[str(k)]))
    walls = {}
    for name, c in cams.items():
        where = f"cameras.{name}"
        if name not in calibrations:
            if name not in spot_cam:
                continue
            raise InputError(f"spot {spot_cam.index(name) + 1} is seen by camera {name!r}, which "
                             "has no calibration", file)
        pw = json_get(c, "plane_to_world", file, "object", where=where)
        R = json_get(pw, "R", file, "array", (3, 3), where=where + ".plane_to_world")
        t = json_get(pw, "t", file, "array", (3,), where=where + ".plane_to_world")
        if np.max(np.abs(R)) > 1 + 1e-6 or np.max(np.abs(R.T @ R - np.eye(3))) > 1e-6 \
                or np.linalg.det(R) < 0:
            raise InputError(f"{where}.plane_to_world.R is not a rotation matrix (orthonormal, "
                             "det +1)", file)
        cfile = (calibration_files or {}).get(name, file)
        walls[name] = WallCamera(name, load_mapping(calibrations[name], None, cfile), R, t)
    body = beams_mod.check_body_beams(json_get(rig, "beams", file, "array"), file)
    return BeamsRig(walls, tuple(spot_cam), body)


def spots_to_world(rig: BeamsRig, uv) -> np.ndarray:
    """Spot pixels ``(N, 4, 2)`` (NaN: not extracted) → world spots ``(N, 4, 3)`` mm."""
    uv = np.asarray(uv, float)
    P = np.full(uv.shape[:-1] + (3,), np.nan)
    for k in range(len(SPOTS)):
        ok = np.all(np.isfinite(uv[:, k]), axis=1)
        P[ok, k] = rig.cameras[rig.spot_camera[k]].to_world(uv[ok, k])
    return P


@dataclass(frozen=True)
class AttitudeMeasurement:
    """The chain's output over ``N`` samples: ``valid`` (N,) samples solved (four
    distinct spots, beams not parallel); ``R`` (N, 3, 3) world → body (NaN where not
    valid); ``spots_world`` (N, 4, 3) mm."""

    valid: np.ndarray
    R: np.ndarray
    spots_world: np.ndarray

    @property
    def attitude(self) -> Attitude:
        """Pitch, yaw, roll (rad) of every sample (NaN where not valid)."""
        return Attitude.from_matrix(self.R)

    @property
    def n_left_out(self) -> int:
        return int(np.sum(~self.valid))


def solve_attitude(spots_world, body_beams, method: str = "optimal") -> AttitudeMeasurement:
    """World spots ``(N, 4, 3)`` mm → attitude; degenerate samples (missing,
    coincident or parallel spots) are left out (seed 000 §3, eq. 14 or optimal)."""
    P = np.asarray(spots_world, float)
    bad = beams_mod.degenerate_samples(P)
    R = np.full((len(P), 3, 3), np.nan)
    if np.any(~bad):
        R[~bad] = beams_mod.attitude(P[~bad], body_beams, method)
    return AttitudeMeasurement(~bad, R, P)


def measure_attitude(rig: BeamsRig, spots, method: str = "optimal") -> AttitudeMeasurement:
    """System A end to end: spot pixels ``(N, 4, 2)`` (NaN: not extracted) → attitude."""
    return solve_attitude(spots_to_world(rig, spots), rig.body_beams, method)


# --------------------------------------------------------------------------- calibration
def calibrate_wall(features: Features, image_size, *, repeats=None, repeats_file: str | None = None,
                   sigma: float | None = None, sigma_source: str | None = None, check=None,
                   **options):
    """Calibrate one wall camera (:func:`core.system_a.planecal.calibrate_plane`); when
    ``sigma`` (px) is not given, the feature noise is measured from ``repeats`` =
    ``(ids, uv)``, repeated extractions of the same points (``repeats_file`` names where
    they came from, for the record and for errors).  ``options`` go to
    ``calibrate_plane``."""
    if sigma is None and repeats is not None:
        ids, uv = repeats
        try:
            sigma, dof = estimate_sigma(ids, uv)
        except InputError as exc:
            raise exc.located(repeats_file) from None
        where = f"{repeats_file}, " if repeats_file else ""
        sigma_source = f"repeated extractions ({where}{dof} degrees of freedom)"
    return calibrate_plane(features, image_size, sigma=sigma, sigma_source=sigma_source,
                           check=check, **options)


def calibrate_simulated_walls(sim, out=None) -> dict:
    """Calibrate each wall of a :class:`core.system_a.sim.BeamsSimulation` as
    ``calibrate plane --repeats --check`` does (σ from the repeated extractions, the model
    chosen on the check points).  ``out``: the directory the input set was written to
    (named in the records).  Returns the calibrations by wall name."""
    cals = {}
    for w in sim.walls:
        lines = tuple(parse_lines(s) for s in w.feature_lines)
        feats = Features(np.asarray(w.feature_ids), w.feature_uv, w.feature_xy, lines)
        files = {k: None if out is None else str(Path(out) / f"{w.name}_{k}.csv")
                 for k in ("features", "repeats")}
        cals[w.name] = calibrate_wall(feats, sim.config.image_size,
                                      repeats=(w.repeat_ids, w.repeat_uv),
                                      repeats_file=files["repeats"],
                                      check=(w.check_uv, w.check_xy), file=files["features"])
    return cals


def check_residuals(mapping, uv, xy) -> dict[str, np.ndarray]:
    """Per check point: reconstruction error on the wall (mm), seed 000 Fig. 8."""
    d = mapping.image_to_plane(uv) - np.asarray(xy, float)
    return {"point": np.arange(len(d)), "dX": d[:, 0], "dY": d[:, 1], "error": np.hypot(*d.T)}


def format_calibration(rec: dict, title: str = "") -> str:
    """The summary of one wall calibration record (``calibrate plane``, demo Table 1)."""
    lines = [title] if title else []
    ts = rec["tsai"]
    lines.append(f"  k1 (cross ratio) = {rec['k1']:.6e} px^-2 ± {rec['crossratio']['k1_std']:.1e}"
                 f"   sigma = {rec['sigma_px']:.4f} px ({rec['sigma_source']})")
    if "f_px" in ts:
        lines.append(f"  Tsai: f = {ts['f_px']:.3f} px, k1 = {ts['k1']:.6e}, Tz = {ts['T'][2]:.1f} "
                     f"mm, residual {ts['rms_px']:.4f} px RMS on "
                     f"{rec['flexible_target']['n_points']} target points")
    else:                       # a degenerate view: the other models still map
        lines.append(f"  Tsai: failed ({ts.get('error', 'no result')})")
    lines.append(f"  {'model':<11} {'features RMS/px':>15} {'check max/mm':>13} {'check RMS/mm':>13}")
    for name, m in rec["methods"].items():
        c = m.get("check")
        cs = f"{c['max_mm']:13.3f} {c['rms_mm']:13.3f}" if c else f"{'-':>13} {'-':>13}"
        mark = "  <- mapping" if name == rec["mapping"] else ""
        lines.append(f"  {name:<11} {m['features_rms_px']:15.4f} {cs}{mark}")
    return "\n".join(lines)
