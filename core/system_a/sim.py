"""Simulator of the System A rig (seed 000 §4): walls, wall cameras, lasers, turntable.

World frame (mm): origin at the turntable centre, x across the room (perpendicular to
the walls), z up.  Wall 1 is the plane x = −d/2, wall 2 x = +d/2 (d = 8000 mm).  Wall
plane coordinates: X horizontal, Y up, Z out of the wall into the room, so that
``x_world = R_pw (X, Y, 0) + t_pw``.  Each wall is filmed by a 1280×1024 camera with
a ≈ 4000 × 3200 mm field, seen slightly obliquely, with radial distortion of the
seed 000 eq. (3) form (≈ 5 px at the corners).

The object carries two beam lines 25° apart (body directions ±12.5° about body x in
the body x–y plane), so rotation about x — pitch — is the least well determined
axis, as in the paper.  The turntable sweeps pitch, yaw and roll sinusoidally within
±10°, one sample every 10 ms for 10 s; its base is misaligned from the world frame by
a fixed rotation of a few arcminutes (the paper's "fixed bias"), and its read-out
has a small noise.

Everything the rig measures gets noise: feature extraction (σ px), survey (mm),
spot extraction (σ px).  ``exact=True`` turns all noise off.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from core.geometry import distortion
from core.geometry.attitude import Attitude
from core.geometry.rotation import euler_to_matrix, matrix_to_euler, rotvec_to_matrix
from core.io.fileio import write_json, write_table
from core.system_a.planecal import plane_to_world


@dataclass(frozen=True)
class WallCameraTruth:
    """True camera of one wall: plane → camera ``R``, ``T``; pinhole ``f`` px, centre,
    radial ``k1`` (eq. 3)."""

    R: np.ndarray
    T: np.ndarray
    f: float
    k1: float
    center: tuple[float, float]
    image_size: tuple[int, int]

    def project(self, xy) -> np.ndarray:
        """Plane mm ``(..., 2)`` → real pixels."""
        xy = np.asarray(xy, float)
        pc = xy[..., 0:1] * self.R[:, 0] + xy[..., 1:2] * self.R[:, 1] + self.T
        ideal = np.asarray(self.center) + self.f * pc[..., :2] / pc[..., 2:3]
        return distortion.distort(ideal, self.k1, self.center)

    def image_to_plane(self, uv) -> np.ndarray:
        from core.geometry.homography import apply
        K = np.array([[self.f, 0, self.center[0]], [0, self.f, self.center[1]], [0, 0, 1.0]])
        H = K @ np.column_stack([self.R[:, 0], self.R[:, 1], self.T])
        return apply(np.linalg.inv(H), distortion.undistort(uv, self.k1, self.center))

    def as_dict(self) -> dict:
        return {"R": self.R.tolist(), "T": self.T.tolist(), "f_px": self.f, "k1": self.k1,
                "center": list(self.center), "image_size": list(self.image_size)}


@dataclass(frozen=True)
class BeamsRigConfig:
    """Parameters of the simulated rig (defaults: the paper's)."""

    wall_distance: float = 8000.0              # mm between the walls
    beam_angle_deg: float = 25.0               # angle between the beam lines
    image_size: tuple[int, int] = (1280, 1024)
    camera_distance: float = 4800.0            # mm from camera to wall
    k1: tuple[float, float] = (1.0e-8, 1.2e-8)  # px⁻², per wall
    feature_sigma_px: float = 0.1              # one extraction; features average n_repeats
    spot_sigma_px: float = 0.1
    survey_sigma_mm: float = 0.1
    amplitude_deg: tuple[float, float, float] = (10.0, 10.0, 10.0)
    frequency_hz: tuple[float, float, float] = (0.10, 0.13, 0.17)
    phase_rad: tuple[float, float, float] = (0.0, 0.5, 1.0)
    n_samples: int = 1000
    dt: float = 0.01
    misalignment_arcmin: tuple[float, float, float] = (1.5, -2.0, 1.0)  # world → table, rotvec
    turntable_sigma_arcsec: float = 3.0
    n_check: int = 95
    n_repeats: int = 10
    dropout: float = 0.0                       # probability that a spot is not extracted
    n_images: int = 0                          # samples rendered as wall-camera images

    def exact(self) -> "BeamsRigConfig":
        return replace(self, feature_sigma_px=0.0, spot_sigma_px=0.0, survey_sigma_mm=0.0,
                       turntable_sigma_arcsec=0.0, dropout=0.0)


@dataclass
class WallData:
    """What one wall's calibration sees: features, check points, repeated extractions."""

    name: str
    camera: WallCameraTruth
    R_pw: np.ndarray
    t_pw: np.ndarray
    feature_ids: np.ndarray
    feature_uv: np.ndarray
    feature_xy: np.ndarray              # as surveyed (with survey noise)
    feature_xy_true: np.ndarray
    feature_lines: list[str]
    check_uv: np.ndarray
    check_xy: np.ndarray                # as surveyed
    check_xy_true: np.ndarray
    repeat_ids: np.ndarray
    repeat_uv: np.ndarray
    collinear_sets: list = field(default_factory=list)   # [(label, uv (n,2), xy (n,2))]


@dataclass
class BeamsSimulation:
    """A complete simulated System A run (all arrays; times in s, angles in rad)."""

    config: BeamsRigConfig
    seed: int
    walls: list[WallData]
    beams_body: np.ndarray              # (2, 3) unit vectors
    t_s: np.ndarray                     # (N,) sample times, s
    R_true: np.ndarray                  # (N, 3, 3) world → body
    angles_true: np.ndarray             # (N, 3) [pitch, yaw, roll] of R_true
    table_angles: np.ndarray            # (N, 3) turntable read-out (table → body)
    misalignment: np.ndarray            # (3, 3) world → table
    spots_world_true: np.ndarray        # (N, 4, 3) mm
    spots_world: np.ndarray             # (N, 4, 3) from noisy pixels through true cameras
    spots_uv: np.ndarray                # (N, 4, 2) noisy pixels (NaN where not extracted)
    spots_plane_true: np.ndarray = field(repr=False, default=None)


def _look_at_camera(C, target, roll_deg: float, f: float, k1: float, size) -> WallCameraTruth:
    """Camera at plane point ``C`` (Z > 0, room side) looking at ``target``."""
    z = np.asarray(target, float) - C
    z /= np.linalg.norm(z)
    x = np.array([1.0, 0, 0]) - z[0] * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)                   # image v down = plane −Y for a frontal view
    R = np.vstack([x, y, z])
    R = rotvec_to_matrix([0, 0, np.deg2rad(roll_deg)]) @ R
    T = -R @ C
    W, H = size
    return WallCameraTruth(R, T, f, k1, ((W - 1) / 2, (H - 1) / 2), (W, H))


def nine_point_layout() -> tuple[np.ndarray, list[str]]:
    """Nine plane points on three pairwise-intersecting lines of four (seed 000 Fig. 4):
    the sides of a triangle, with the corners shared.  Returns (9, 2) mm and labels."""
    A, B, C = np.array([-1650.0, -1250.0]), np.array([1650.0, -1250.0]), np.array([0.0, 1300.0])
    pts, labels = [A, B, C], ["L1;L3", "L1;L2", "L2;L3"]
    for (P, Q, lab) in ((A, B, "L1"), (B, C, "L2"), (C, A, "L3")):
        for s in (0.36, 0.68):   # unequal spacing: cross ratios far from degenerate
            pts.append(P + s * (Q - P))
            labels.append(lab)
    return np.asarray(pts), labels


def _wall(name, k1, cfg: BeamsRigConfig, rng, C, target, roll, R_pw, t_pw) -> WallData:
    W, H = cfg.image_size
    f = (W / 2) * cfg.camera_distance / 2000.0      # 4000 mm across the image width
    cam = _look_at_camera(np.asarray(C, float), target, roll, f, k1, (W, H))
    xy, lines = nine_point_layout()
    ids = np.array([f"{name}-F{i + 1}" for i in range(len(xy))])
    uv_true = cam.project(xy)
    xy_s = xy + cfg.survey_sigma_mm * rng.standard_normal(xy.shape)
    # the static features are extracted in n_repeats frames: the feature file holds the
    # mean, the repeats file every extraction (from which σ is measured)
    rep_ids = np.repeat(ids, cfg.n_repeats)
    rep_uv = np.repeat(uv_true, cfg.n_repeats, axis=0) + cfg.feature_sigma_px * \
        rng.standard_normal((len(ids) * cfg.n_repeats, 2))
    uv = rep_uv.reshape(len(ids), cfg.n_repeats, 2).mean(axis=1)
    # check points: uniform over the image, mapped to the plane, away from the border
    check_uv_true = np.c_[rng.uniform(20, W - 21, 4 * cfg.n_check), rng.uniform(20, H - 21, 4 * cfg.n_check)]
    check_xy = cam.image_to_plane(check_uv_true)
    # keep the first n_check that are not within 100 mm of a feature
    dmin = np.min(np.linalg.norm(check_xy[:, None] - xy[None], axis=-1), axis=1)
    keep = np.flatnonzero(dmin > 100)[: cfg.n_check]
    check_xy = check_xy[keep]
    # check points are static too: mean of n_repeats extractions
    check_uv = cam.project(check_xy) + cfg.feature_sigma_px / np.sqrt(cfg.n_repeats) * \
        rng.standard_normal((len(keep), 2))
    check_xy_s = check_xy + cfg.survey_sigma_mm * rng.standard_normal(check_xy.shape)
    # extra straight lines an operator can click (a plumb line and a taut string), with
    # their positions along the line measured by tape: the "collinear sets" wizard
    extra = []
    for label, P, Q in (("plumb", (-1250.0, -1150.0), (-1250.0, 1150.0)),
                        ("string", (-1500.0, 650.0), (1500.0, 650.0))):
        s = np.linspace(0, 1, 7)[:, None]
        lxy = np.asarray(P) + s * (np.asarray(Q) - np.asarray(P))
        luv = cam.project(lxy) + cfg.feature_sigma_px / np.sqrt(cfg.n_repeats) * \
            rng.standard_normal(lxy.shape)
        extra.append((label, luv, lxy + cfg.survey_sigma_mm * rng.standard_normal(lxy.shape)))
    return WallData(name, cam, R_pw, t_pw, ids, uv, xy_s, xy, lines, check_uv, check_xy_s,
                    check_xy, rep_ids, rep_uv, extra)


#: body-frame points on beam lines 1 and 2 (mm): the lasers sit 40 mm above and below centre
BEAM_ORIGINS = np.array([[0.0, 0.0, 40.0], [0.0, 0.0, -40.0]])


def spots_on_walls(R_true, body, half: float, origins=BEAM_ORIGINS) -> np.ndarray:
    """World spots ``(n, 4, 3)`` mm of the beam lines for attitudes ``R_true`` (n, 3, 3),
    world → body: spots 1, 2 on wall 1 (x = −half), spots 3, 4 on wall 2 (x = +half)."""
    Cwm = np.swapaxes(np.asarray(R_true, float), -1, -2)
    spots = np.empty(Cwm.shape[:-2] + (4, 3))
    for j in range(2):
        o = Cwm @ origins[j]                      # (n, 3) world point on line j
        d = Cwm @ body[j]                         # (n, 3) world direction
        s1 = (-half - o[..., 0]) / d[..., 0]      # wall 1 (spot j+1)
        s3 = (half - o[..., 0]) / d[..., 0]       # wall 2 (spot j+3)
        spots[..., j, :] = o + s1[..., None] * d
        spots[..., j + 2, :] = o + s3[..., None] * d
    return spots


def simulate_beams(seed: int = 0, config: BeamsRigConfig | None = None) -> BeamsSimulation:
    """Simulate calibration data and an attitude sweep of the System A rig."""
    cfg = config or BeamsRigConfig()
    rng = np.random.default_rng(seed)
    half = cfg.wall_distance / 2
    # wall 1 at x = −d/2 facing +x: X = +y, Y = +z, Z = +x
    R1 = np.array([[0, 0, 1.0], [1, 0, 0], [0, 1, 0]])
    t1 = np.array([-half, 0, 0])
    # wall 2 at x = +d/2 facing −x: X = −y, Y = +z, Z = −x
    R2 = np.array([[0, 0, -1.0], [-1, 0, 0], [0, 1, 0]])
    t2 = np.array([half, 0, 0])
    D = cfg.camera_distance
    walls = [_wall("wall1", cfg.k1[0], cfg, rng, (350.0, -450.0, D), (0, -50.0, 0), 0.8, R1, t1),
             _wall("wall2", cfg.k1[1], cfg, rng, (-300.0, 400.0, D), (30.0, 60.0, 0), -0.6, R2, t2)]

    h = np.deg2rad(cfg.beam_angle_deg / 2)
    body = np.array([[np.cos(h), np.sin(h), 0.0], [np.cos(h), -np.sin(h), 0.0]])
    origins = BEAM_ORIGINS

    n = cfg.n_samples
    t = np.arange(n) * cfg.dt
    amp, fr, ph = (np.deg2rad(np.asarray(cfg.amplitude_deg)), np.asarray(cfg.frequency_hz),
                   np.asarray(cfg.phase_rad))
    table_true = amp * np.sin(2 * np.pi * fr * t[:, None] + ph)        # table → body angles
    Q = rotvec_to_matrix(np.deg2rad(np.asarray(cfg.misalignment_arcmin) / 60.0))
    R_true = euler_to_matrix(table_true) @ Q                             # world → body
    table_read = table_true + np.deg2rad(cfg.turntable_sigma_arcsec / 3600.0) * \
        rng.standard_normal(table_true.shape)

    spots = spots_on_walls(R_true, body, half, origins)
    spots_uv = np.empty((n, 4, 2))
    spots_world = np.empty_like(spots)
    plane_true = np.empty((n, 4, 2))
    for k in range(4):
        w = walls[0] if k < 2 else walls[1]
        p = (spots[:, k] - w.t_pw) @ w.R_pw       # world → plane (R_pwᵀ (x − t))
        plane_true[:, k] = p[:, :2]
        uv = w.camera.project(p[:, :2])
        W, H = cfg.image_size
        if np.any((uv < 0) | (uv > [W - 1, H - 1])):
            raise RuntimeError("a simulated spot left the camera field; reduce the amplitude")
        uv = uv + cfg.spot_sigma_px * rng.standard_normal(uv.shape)
        spots_uv[:, k] = uv
        pn = w.camera.image_to_plane(uv)
        spots_world[:, k] = plane_to_world(pn, w.R_pw, w.t_pw)
    if cfg.dropout > 0:
        lost = rng.random((n, 4)) < cfg.dropout
        spots_uv[lost] = np.nan
        spots_world[lost] = np.nan
    return BeamsSimulation(cfg, seed, walls, body, t, R_true, matrix_to_euler(R_true),
                           table_read, Q, spots, spots_world, spots_uv, plane_true)


def rig_record(sim: BeamsSimulation) -> dict:
    """The RIG.json content of a simulation: each wall's calibration file
    (``wall{1,2}_camera.json``, as ``calibrate plane`` writes it) and plane-to-world
    pose, the camera of each spot, the body beams."""
    return {"cameras": {w.name: {"calibration": f"{w.name}_camera.json",
                                 "plane_to_world": {"R": w.R_pw.tolist(), "t": w.t_pw.tolist()}}
                        for w in sim.walls},
            "spots": {"1": "wall1", "2": "wall1", "3": "wall2", "4": "wall2"},
            "beams": sim.beams_body.tolist()}


def write_beams_simulation(sim: BeamsSimulation, out: str | Path) -> dict[str, Path]:
    """Write the contract's input files and the truth into directory ``out``.

    Files: ``wall{1,2}_features.csv`` (id,u,v,X,Y,lines), ``wall{1,2}_check.csv``
    (id,u,v,X,Y), ``wall{1,2}_repeats.csv`` (id,u,v), ``rig.json`` (for
    ``measure beams``; its calibrations ``wall{1,2}_camera.json`` are what
    ``calibrate plane`` writes), ``beams.json``, ``spots_pixels.csv`` (t,spot,u,v),
    ``spots_world.csv`` (for ``attitude``), ``reference.csv`` (turntable read-out,
    t,pitch,yaw,roll in degrees), and ``truth/`` (true attitude world → body,
    exact spots, true cameras, the misalignment).
    """
    out = Path(out)
    (out / "truth").mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    for w in sim.walls:
        p = out / f"{w.name}_features.csv"
        write_table(p, {"id": w.feature_ids, "u": w.feature_uv[:, 0], "v": w.feature_uv[:, 1],
                        "X": w.feature_xy[:, 0], "Y": w.feature_xy[:, 1],
                        "lines": np.asarray(w.feature_lines)},
                    comments=[f"nine surveyed feature points of {w.name}; lines: collinear sets"])
        files[f"{w.name}_features"] = p
        ids = np.array([f"{w.name}-C{i + 1}" for i in range(len(w.check_uv))])
        p = out / f"{w.name}_check.csv"
        write_table(p, {"id": ids, "u": w.check_uv[:, 0], "v": w.check_uv[:, 1],
                        "X": w.check_xy[:, 0], "Y": w.check_xy[:, 1]},
                    comments=[f"{len(ids)} verification points of {w.name}, not for calibration"])
        files[f"{w.name}_check"] = p
        p = out / f"{w.name}_collinear.csv"
        write_table(p, {"set": np.concatenate([[lab] * len(luv) for lab, luv, _ in w.collinear_sets]),
                        "u": np.concatenate([luv[:, 0] for _, luv, _ in w.collinear_sets]),
                        "v": np.concatenate([luv[:, 1] for _, luv, _ in w.collinear_sets]),
                        "X": np.concatenate([lxy[:, 0] for _, _, lxy in w.collinear_sets]),
                        "Y": np.concatenate([lxy[:, 1] for _, _, lxy in w.collinear_sets])},
                    comments=["extra collinear sets (plumb line, string) for --collinear"])
        files[f"{w.name}_collinear"] = p
        p = out / f"{w.name}_repeats.csv"
        write_table(p, {"id": w.repeat_ids, "u": w.repeat_uv[:, 0], "v": w.repeat_uv[:, 1]},
                    comments=["repeated extractions of the features (to measure sigma)"])
        files[f"{w.name}_repeats"] = p
    rig = rig_record(sim)
    if sim.config.n_images > 0:
        # the wall cameras' frames of the first samples (detect spots), and where the
        # spots start in them
        from core.system_a.render import write_wall_image_files
        img_files, rig["spot_start"] = write_wall_image_files(sim, out, sim.config.n_images,
                                                              seed=sim.seed)
        files.update(img_files)
    write_json(out / "rig.json", rig)
    write_json(out / "beams.json", {"beams": sim.beams_body.tolist()})
    n = len(sim.t_s)
    tt = np.repeat(sim.t_s, 4)
    spot = np.tile(np.arange(1, 5), n)
    uv = sim.spots_uv.reshape(-1, 2)
    ok = np.all(np.isfinite(uv), axis=1)
    write_table(out / "spots_pixels.csv", {"t": tt[ok], "spot": spot[ok], "u": uv[ok, 0],
                                           "v": uv[ok, 1]})

    def spots_cols(P):
        cols = {"t": sim.t_s}
        for k in range(4):
            for a, name in enumerate("xyz"):
                cols[f"{name}{k + 1}"] = P[:, k, a]
        return cols

    okw = np.all(np.isfinite(sim.spots_world.reshape(n, -1)), axis=1)
    write_table(out / "spots_world.csv", {k: v[okw] for k, v in spots_cols(sim.spots_world).items()},
                comments=["world spots from the noisy pixels through the true cameras"])
    write_table(out / "truth" / "spots_world.csv", spots_cols(sim.spots_world_true))
    write_table(out / "reference.csv", {"t": sim.t_s, **Attitude(sim.table_angles).columns(True)},
                comments=["turntable read-out: table -> body, degrees"])
    write_table(out / "truth" / "attitude.csv",
                {"t": sim.t_s, **Attitude(sim.angles_true).columns(degrees=True)},
                comments=["true attitude: world -> body, degrees"])
    cfg = sim.config
    write_json(out / "truth" / "rig.json", {
        "seed": sim.seed, "cameras": {w.name: w.camera.as_dict() for w in sim.walls},
        "misalignment_world_to_table": sim.misalignment.tolist(),
        "misalignment_euler_deg": np.rad2deg(matrix_to_euler(sim.misalignment)).tolist(),
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in cfg.__dict__.items()}})
    files.update({"rig": out / "rig.json", "beams": out / "beams.json",
                  "spots_pixels": out / "spots_pixels.csv", "spots_world": out / "spots_world.csv",
                  "reference": out / "reference.csv"})
    (out / "README.txt").write_text(
        "Simulated System A rig (posemeter simulate beams)\n"
        "  wall{1,2}_features.csv  nine surveyed features: posemeter calibrate plane ...\n"
        "  wall{1,2}_check.csv     95 verification points (--check)\n"
        "  wall{1,2}_repeats.csv   repeated feature extractions (--repeats, sigma)\n"
        "  wall{1,2}_collinear.csv extra collinear sets: plumb line, string (--collinear)\n"
        "  rig.json, spots_pixels.csv   posemeter measure beams rig.json spots_pixels.csv\n"
        "  beams.json, spots_world.csv  posemeter attitude beams.json spots_world.csv\n"
        "  reference.csv           turntable read-out (table -> body, deg)\n"
        "  wall{1,2}_images.h5     with --images N: the wall cameras' first N frames\n"
        "                          posemeter detect spots rig.json wall1_images.h5 wall2_images.h5\n"
        "  truth/                  true attitude, spots, cameras, misalignment\n", encoding="utf-8")
    return files
