"""The files of a segmented run (``track DIR``, ``calibrate frames DIR``, ``simulate
segmented``): reading them into a :class:`core.segmented.chain.ChainInput` and writing
a simulation as them.  Every file, column and frame is documented in
``docs/track_files.md``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.io.errors import InputError
from core.io.fileio import read_json, read_table, write_json, write_table
from core.segmented.chain import ChainInput, LineFrames

SURVEY_FILE = "survey_to_camera.json"


def read_line_frames(rig, path, frames_path) -> LineFrames:
    """The line-camera frames from ``far_obs.csv`` (``id,camera,u,t,counter``: one id per
    lit line frame) and ``far_frames.csv`` (``counter,t``, every received frame, lit or
    dark; without it the counters are taken as contiguous); the LED of each frame from
    its counter and the strobe pattern."""
    from core.far.linecam import observation_matrix

    tab = read_table(path, ["id", "camera", "u", "t", "counter"], numeric=["u", "t", "counter"],
                     integer=["counter"])
    ids, U = observation_matrix(rig, tab["id"], tab["camera"], tab["u"], file=str(path),
                                lines=tab.lines)
    first = {}
    for k, i in enumerate(tab["id"].tolist()):
        first.setdefault(i, k)
    rows = np.array([first[i] for i in ids.tolist()])
    counter = tab["counter"][rows].astype(np.int64)
    t = tab["t"][rows]
    order = np.argsort(counter, kind="stable")
    counter, t, U = counter[order], t[order], U[order]
    dup = np.flatnonzero(np.diff(counter) == 0)
    if dup.size:
        raise tab.error(f"frame counter {counter[dup[0]]} belongs to two ids; one id per "
                        "line frame is needed", int(rows[order][dup[0] + 1]))
    if Path(frames_path).exists():
        fr = read_table(frames_path, ["counter", "t"], integer=["counter"])
        all_c = fr["counter"].astype(np.int64)
        all_t = fr["t"]
        if np.any(np.diff(all_c) <= 0):
            raise InputError("far_frames.csv: the counters must increase", str(frames_path))
    else:
        all_c = np.arange(counter[0], counter[-1] + 1)
        all_t = np.interp(all_c, counter, t)
    pos = np.searchsorted(all_c, counter)
    if np.any(pos >= len(all_c)) or np.any(all_c[np.minimum(pos, len(all_c) - 1)] != counter):
        raise InputError("far_obs.csv has frame counters that far_frames.csv does not list",
                         str(path))
    U_all = np.full((len(all_c), U.shape[1]), np.nan)
    U_all[pos] = U
    return LineFrames.from_counter(all_c, all_t, U_all)


def read_near(d: Path, inner):
    """Area-camera frames: ``obs.csv`` (``frame,point,u,v[,t]``) and, when present,
    ``near_frames.csv`` (``frame,t`` of every received frame, dark ones included).
    Returns ``(frames (N,), times (N,), uv (N, n, 2))``."""
    from core.near.files import read_observations

    frames, uv, times = read_observations(d / "obs.csv", inner)
    nf = d / "near_frames.csv"
    if nf.exists():
        tab = read_table(nf, ["frame", "t"], integer=["frame"])
        all_f = tab["frame"].astype(np.int64)
        all_t = tab["t"]
        if np.any(np.diff(all_f) <= 0) or np.any(np.diff(all_t) <= 0):
            raise InputError("frame and t must both increase", str(nf))
        pos = np.searchsorted(all_f, frames)
        if np.any(pos >= len(all_f)) or np.any(all_f[np.minimum(pos, len(all_f) - 1)] != frames):
            raise InputError("obs.csv has frames that near_frames.csv does not list; "
                             "near_frames.csv must list every received camera frame",
                             str(d / "obs.csv"))
        full = np.full((len(all_f),) + uv.shape[1:], np.nan)
        full[pos] = uv
        return all_f, all_t, full
    if times is None or np.any(np.diff(times) <= 0):
        raise InputError("obs.csv needs a t column (s) increasing with the frame number "
                         "(or near_frames.csv beside it)", str(d / "obs.csv"))
    return frames, times, uv


def read_track_dir(d, sigma_px: float = 0.03, line_sigma_px: float = 0.1,
                   survey_to_camera=None) -> tuple[ChainInput, list[str]]:
    """A directory as ``simulate segmented`` writes it (or a near-only one as ``simulate
    near`` writes it) → ``(ChainInput, warnings)``.  ``survey_to_camera``: a path (None:
    ``DIR/survey_to_camera.json`` when it exists, else the survey frame is taken as the
    camera's, with a warning)."""
    from core.far.linecam import rig_from_dict
    from core.geometry.camera import load_camera
    from core.near.pnp import load_target
    from core.segmented.frames import load_survey_to_camera, rig_covariance_from_dict

    d = Path(d)
    warnings: list[str] = []
    camera = load_camera(d / "camera.json")
    inner = load_target(d / "target.json", order="ids")
    frames, times, uv = read_near(d, inner)
    if not ((d / "rig.json").exists() or (d / "far_obs.csv").exists()):
        return ChainInput(camera, inner, times, uv, sigma_px, near_frame=frames), warnings
    rig_obj = read_json(d / "rig.json")
    rig = rig_from_dict(rig_obj, str(d / "rig.json"))
    rig_cov = rig_covariance_from_dict(rig_obj, rig, str(d / "rig.json"))
    outer = load_target(d / "outer.json", order="strobe")
    line = read_line_frames(rig, d / "far_obs.csv", d / "far_frames.csv")
    if survey_to_camera is None and (d / SURVEY_FILE).exists():
        survey_to_camera = d / SURVEY_FILE
    s2c = None
    if survey_to_camera is not None:
        s2c = load_survey_to_camera(survey_to_camera)
    else:
        warnings.append(f"no {SURVEY_FILE} in {d}: the far segment's survey frame is taken as "
                        "the area camera's frame; estimate it with 'posemeter calibrate frames "
                        f"{d} -o {d / SURVEY_FILE}'")
    return ChainInput(camera, inner, times, uv, sigma_px, near_frame=frames, rig=rig, line=line,
                      outer=outer, line_sigma_px=line_sigma_px, survey_to_camera=s2c,
                      rig_cov=rig_cov), warnings


def rig_record(sim) -> dict:
    """RIG.json of the simulation's calibrated rig, with its ``extrinsics_cov``."""
    d = sim.rig.as_dict()
    if sim.rig_cov is not None:
        d["extrinsics_cov"] = {"cameras": list(sim.rig.names),
                               "parameters": "per camera: small rotation theta_x, theta_y, "
                                             "theta_z (rad, left-multiplied onto R), t1, t3 (mm)",
                               "matrix": np.asarray(sim.rig_cov).tolist()}
    return d


def write_segmented_simulation(sim, d: Path) -> list[str]:
    """Write a :class:`core.segmented.sim.SegmentedSimulation` as input files for
    ``track`` and ``calibrate frames`` (and ``locate`` / ``pose`` on their own)."""
    from core.near.pnp import target_json
    from core.segmented.frames import SurveyToCamera

    d = Path(d)
    deg = np.degrees
    write_json(d / "rig.json", rig_record(sim))
    write_json(d / "rig_true.json", sim.rig_true.as_dict())
    write_json(d / "camera.json", sim.camera.as_json())
    write_json(d / "target.json", target_json(sim.inner, "ids"))
    write_json(d / "outer.json", target_json(sim.outer, "strobe"))
    R, t = sim.survey_to_camera
    identity = bool(np.array_equal(R, np.eye(3)) and not np.any(t))
    s2c = SurveyToCamera(np.asarray(R, float), np.asarray(t, float), None,
                         {"source": "simulation truth"})
    # the survey frame differs from the camera's: the transform is to be calibrated
    # ('calibrate frames'); its truth is written beside it for checking
    s2c_name = SURVEY_FILE if identity else "survey_to_camera_true.json"
    write_json(d / s2c_name, s2c.as_json())
    seen = np.isfinite(sim.line_u)
    j, c = np.nonzero(seen)
    ids = np.char.add("L", sim.line_counter.astype(str))
    led_names = np.array(sim.outer.names + ("",))[np.where(sim.line_led >= 0, sim.line_led, 4)]
    write_table(d / "far_obs.csv", {"id": ids[j], "camera": np.array(sim.rig.names)[c],
                                    "u": sim.line_u[j, c], "t": sim.line_time[j],
                                    "counter": sim.line_counter[j]})
    write_table(d / "far_frames.csv", {"counter": sim.line_counter, "t": sim.line_time})
    lit = np.all(np.isfinite(sim.line_truth), 1) & (sim.line_led >= 0)
    write_table(d / "far_truth.csv", {"id": ids[lit], "t": sim.line_time[lit],
                                      "led": led_names[lit],
                                      "X": sim.line_truth[lit, 0], "Y": sim.line_truth[lit, 1],
                                      "Z": sim.line_truth[lit, 2]},
                comments=["true positions of the lit outer LED (survey frame, mm)"])
    N, n = sim.near_uv.shape[:2]
    frames = np.arange(N) if sim.near_frame is None else np.asarray(sim.near_frame)
    ok = np.all(np.isfinite(sim.near_uv), -1).ravel()
    write_table(d / "obs.csv", {"frame": np.repeat(frames, n)[ok],
                                "point": np.tile(np.array(sim.inner.names), N)[ok],
                                "u": sim.near_uv[..., 0].ravel()[ok],
                                "v": sim.near_uv[..., 1].ravel()[ok],
                                "t": np.repeat(sim.time, n)[ok]})
    write_table(d / "near_frames.csv", {"frame": frames, "t": sim.time})
    write_table(d / "truth.csv", {"frame": frames, "t": sim.time,
                                  **sim.pose.columns(degrees=True)},
                comments=["true pose of the target (target -> area camera frame)"])
    write_table(d / "tilt.csv", {"t": sim.tilt_time, "pitch": deg(sim.tilt[:, 0]),
                                 "roll": deg(sim.tilt[:, 1])},
                comments=[f"tilt sensor: zero offset pitch {deg(sim.tilt_offset[0]):.4f} deg, "
                          f"roll {deg(sim.tilt_offset[1]):.4f} deg (truth)"])
    write_json(d / "sim.json", {"kind": "segmented-simulation", "line_sigma_px": sim.line_sigma_px,
                                "centroid_sigma_px": sim.centroid_sigma_px,
                                "both_rings_always_lit": not sim.recorded,
                                "recorded": bool(sim.recorded),
                                "survey_frame_is_camera_frame": identity})
    return ["rig.json", "rig_true.json", "camera.json", "target.json", "outer.json", s2c_name,
            "far_obs.csv", "far_frames.csv", "far_truth.csv", "obs.csv", "near_frames.csv",
            "truth.csv", "tilt.csv", "sim.json"]


def truth_errors(cols, truth_path) -> str:
    """Errors of a track table (:meth:`core.segmented.chain.ChainResult.table`, degrees)
    against a truth CSV ``t,X,Y,Z,pitch,yaw,roll`` (camera frame), per segment: the
    truth is interpolated linearly to each row's time (rows outside its span are
    skipped)."""
    from core.stats import relative_error, wrap_angle

    tab = read_table(truth_path, ["t", "X", "Y", "Z", "pitch", "yaw", "roll"])
    tt = tab["t"]
    if np.any(np.diff(tt) <= 0):
        raise InputError("the truth file's t must increase", str(truth_path))
    t = np.asarray(cols["t"], float)
    inside = (t >= tt[0]) & (t <= tt[-1])
    P = np.stack([np.interp(t, tt, tab[c]) for c in ("X", "Y", "Z")], -1)
    E = np.radians(np.stack([np.interp(t, tt, np.unwrap(np.radians(tab[c])) * 180 / np.pi)
                             for c in ("pitch", "yaw", "roll")], -1))
    pos = np.stack([cols["X"], cols["Y"], cols["Z"]], -1)
    eul = np.radians(np.stack([cols["pitch"], cols["yaw"], cols["roll"]], -1))
    rel = relative_error(pos, P) * 100
    att = np.degrees(np.abs(wrap_angle(eul - E)))
    seg = np.asarray(cols["segment"])
    lines = []
    for name in ("far", "near"):
        m = (seg == name) & inside
        if m.any():
            lines.append(f"{name}: {int(m.sum())} rows, relative position error max "
                         f"{np.nanmax(rel[m]):.3f} % mean {np.nanmean(rel[m]):.3f} %, attitude "
                         f"error max pitch {np.nanmax(att[m, 0]):.3f}° yaw "
                         f"{np.nanmax(att[m, 1]):.3f}° roll {np.nanmax(att[m, 2]):.3f}°")
    u5 = (np.linalg.norm(P, axis=1) < 5000) & inside
    if u5.any():
        lines.append(f"under 5 m: attitude error max pitch {np.nanmax(att[u5, 0]):.3f}° yaw "
                     f"{np.nanmax(att[u5, 1]):.3f}° roll {np.nanmax(att[u5, 2]):.3f}°")
    return "\n".join(lines)
