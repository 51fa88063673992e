"""Simulator of the far segment of System B (seed 001 §2, §3, §5.1).

The rig: a left (group 1, x ≈ −600 mm) and a right (group 2, x ≈ +600 mm) group of
two line cameras, baseline ≈ 1.2 m, parallel optical axes along +Z, 50° field,
2048 px.  In each group camera ``L`` images horizontally (its CCD along X: it
measures the horizontal angle) and camera ``R`` vertically (CCD along Y).  Each
camera has small mounting errors (0.3° and 2 mm, 1σ) and its own intrinsics
(known exactly to the calibration, as the paper's are from [16]).

World frame = the survey frame: X right, Y down, Z forward (range), origin at the
middle of the baseline, as the paper's Table 2 coordinates are.  The total
station is at the origin; its points have noise ``2 mm + 2 ppm`` (1σ per
coordinate).

What is simulated (:func:`simulate_far` → :class:`FarSimulation`, plain arrays):

* 109 calibration points over 5–35 m inside every camera's field;
* verification points: the paper's three of Table 2 plus random ones;
* their observations ``u``: each one a raw line signal (pixel-integrated Gaussian
  LED image, shot and read noise, 12 bit) measured by the far chain's first step,
  :func:`core.far.chain.peak_u` (:func:`core.far.peaks.find_peaks`);
* a track: the target's four outer LEDs (440 mm ring) strobed one per frame in the
  phase pattern ``(0, 1, 2, 3, dark)`` while the target approaches from 34 m to
  6 m; LED 2 is occluded for a while; raw signals ``(frames, 2048)`` per camera.

:func:`write_far_simulation` writes the contract's input files and the truth (file
list in ``docs/far_segment.md``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from core.far.chain import peak_u
from core.far.linecam import LineIntrinsics, LineRig
from core.far.peaks import simulate_lines
from core.far.survey import format_gsi
from core.geometry.rotation import rotvec_to_matrix
from core.io.fileio import atomic_write, write_json, write_table

NAMES = ("1L", "1R", "2L", "2R")
#: the paper's verification points, Table 2 (mm)
PAPER_VERIFICATION = np.array([[-2420.0, -110.0, 9680.0],
                               [-4840.0, -1320.0, 30250.0],
                               [5060.0, -1100.0, 18150.0]])
#: strobe phase pattern: LED lit in each slot of a cycle (−1 = all dark, the sync slot)
STROBE_PATTERN = (0, 1, 2, 3, -1)


@dataclass(frozen=True)
class FarConfig:
    """Parameters of the simulated far rig (mm, px, degrees where named so)."""

    pixels: int = 2048
    fov_deg: float = 50.0
    baseline: float = 1200.0
    group_spacing: float = 100.0          # between the two cameras of a group
    mount_angle_deg: float = 0.3          # 1σ per axis
    mount_offset: float = 2.0             # 1σ per axis
    n_calibration: int = 109
    n_verification_random: int = 7
    z_range: tuple[float, float] = (5000.0, 35000.0)
    field_margin_deg: float = 3.0
    survey_sigma: tuple[float, float] = (2.0, 2.0)   # mm + ppm
    amplitude: tuple[float, float] = (1500.0, 3500.0)  # LED peak, counts
    led_width: tuple[float, float] = (1.6, 2.4)        # Gaussian σ, px
    background: float = 60.0
    read_noise: float = 3.0
    ring_diameter: float = 440.0
    track_cycles: int = 100
    occluded_led: int = 2
    occluded_cycles: tuple[int, int] = (30, 45)
    # error of the intrinsics handed to the calibration (their own calibration, [16])
    intrinsic_error: tuple[float, float, float] = (3e-4, 0.1, 5e-4)   # f rel, u0 px, k1


@dataclass(frozen=True, eq=False)
class FarSimulation:
    """Everything one simulated far-segment run holds (plain numpy arrays).

    ``rig`` true cameras; ``intrinsics`` what the calibration is given;
    ``cal_ids``/``cal_true``/``cal_surveyed`` ``(109, 3)``/``cal_u`` ``(109, 4)``
    (px, column per camera in ``NAMES`` order); the same for ``ver_*``;
    ``track_frame`` ``(F,)``, ``track_led`` ``(F,)`` (−1 dark), ``track_true``
    ``(F, 3)`` lit LED position (NaN when dark or occluded), ``track_u_true``
    ``(F, 4)``, ``signals`` ``(4, F, pixels)`` uint16 raw lines.
    """

    seed: int
    config: FarConfig
    rig: LineRig
    intrinsics: tuple[LineIntrinsics, ...]
    cal_ids: np.ndarray
    cal_true: np.ndarray
    cal_surveyed: np.ndarray
    cal_u: np.ndarray
    ver_ids: np.ndarray
    ver_true: np.ndarray
    ver_surveyed: np.ndarray
    ver_u: np.ndarray
    track_frame: np.ndarray
    track_led: np.ndarray
    track_true: np.ndarray
    track_u_true: np.ndarray
    signals: np.ndarray
    strobe_pattern: tuple[int, ...] = STROBE_PATTERN
    meta: dict[str, Any] = field(default_factory=dict)

    def as_arrays(self) -> dict[str, Any]:
        """Flat name → array/scalar mapping (for the session recorder)."""
        out = {k: getattr(self, k) for k in (
            "cal_ids", "cal_true", "cal_surveyed", "cal_u", "ver_ids", "ver_true",
            "ver_surveyed", "ver_u", "track_frame", "track_led", "track_true",
            "track_u_true", "signals")}
        out["camera_names"] = np.array(self.rig.names)
        out["R"] = self.rig.R
        out["t1"], out["t3"] = self.rig.t1, self.rig.t3
        out["f_px"], out["u0"], out["k1"], out["k2"] = (self.rig.f, self.rig.u0,
                                                        self.rig.k1, self.rig.k2)
        out["strobe_pattern"] = np.array(self.strobe_pattern)
        out["seed"] = self.seed
        return out


def make_rig(rng, cfg: FarConfig = FarConfig()) -> LineRig:
    """The four cameras with random intrinsics and mounting errors."""
    f0 = 0.5 * cfg.pixels / np.tan(np.deg2rad(cfg.fov_deg / 2))
    horiz = np.eye(3)
    vert = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # x_c = Y
    cams = []
    for name in NAMES:
        group = -1.0 if name[0] == "1" else 1.0
        within = -0.5 if name[1] == "L" else 0.5
        centre = np.array([group * cfg.baseline / 2 + within * cfg.group_spacing, 0.0, 0.0])
        centre = centre + rng.normal(0, cfg.mount_offset, 3)
        R = rotvec_to_matrix(rng.normal(0, np.deg2rad(cfg.mount_angle_deg), 3)) @ (
            horiz if name[1] == "L" else vert)
        t = -R @ centre
        intr = LineIntrinsics(name, f0 * (1 + rng.normal(0, 0.003)),
                              (cfg.pixels - 1) / 2 + rng.normal(0, 3.0),
                              rng.normal(0, 0.02), rng.normal(0, 0.005), cfg.pixels)
        cams.append(intr.with_extrinsics(R, t[0], t[2]))
    return LineRig(tuple(cams))


def in_field(rig: LineRig, P, margin_deg: float) -> np.ndarray:
    """Points inside every camera's field (both directions) less ``margin_deg``."""
    lim = np.tan(np.deg2rad(25.0 - margin_deg))
    cam = np.einsum("cij,nj->nci", rig.R, P)
    cam[..., 0] += rig.t1
    cam[..., 2] += rig.t3
    z = cam[..., 2]
    ok = (z > 0) & (np.abs(cam[..., 0]) < lim * z) & (np.abs(cam[..., 1]) < lim * z + 700.0)
    U = rig.project(P)
    ok &= (U > 10) & (U < rig.cameras[0].pixels - 11)
    return ok.all(axis=1)


def sample_points(rng, rig: LineRig, n: int, cfg: FarConfig) -> np.ndarray:
    """``n`` points spread over ``z_range`` inside all fields (rejection sampling)."""
    out = [np.zeros((0, 3))]
    lim = np.tan(np.deg2rad(25.0 - cfg.field_margin_deg))
    while sum(len(o) for o in out) < n:
        Z = rng.uniform(*cfg.z_range, 4 * n)
        X = rng.uniform(-1, 1, 4 * n) * (Z * lim - cfg.baseline / 2)
        Y = rng.uniform(np.maximum(-Z * lim, -4000.0), np.minimum(Z * lim, 1500.0))
        P = np.column_stack([X, Y, Z])
        out.append(P[in_field(rig, P, cfg.field_margin_deg)])
    return np.concatenate(out)[:n]


def survey(rng, P, cfg: FarConfig) -> np.ndarray:
    """Total-station measurement: ``a mm + b ppm`` of the distance, 1σ per coordinate."""
    s = cfg.survey_sigma[0] + cfg.survey_sigma[1] * 1e-6 * np.linalg.norm(P, axis=1)
    return P + rng.normal(size=P.shape) * s[:, None]


def observe(rng, rig: LineRig, P, cfg: FarConfig) -> np.ndarray:
    """``(N, C)`` peak positions measured on simulated raw line signals."""
    U_true = rig.project(P)
    flat = U_true.ravel()
    n = len(flat)
    lines = simulate_lines(flat, rng.uniform(*cfg.amplitude, n), rng.uniform(*cfg.led_width, n),
                           cfg.pixels, cfg.background, cfg.read_noise, rng=rng)
    return peak_u(lines).reshape(U_true.shape)


def led_positions(centre, ring_diameter: float) -> np.ndarray:
    """``(F, 4, 3)`` outer-ring LED positions for target centres ``(F, 3)`` (ring ⟂ Z)."""
    th = np.deg2rad(45.0 + 90.0 * np.arange(4))
    ring = 0.5 * ring_diameter * np.column_stack([np.cos(th), np.sin(th), np.zeros(4)])
    return np.asarray(centre, float)[:, None, :] + ring


def simulate_track(rng, rig: LineRig, cfg: FarConfig, pattern=STROBE_PATTERN):
    """Strobed LED track: frames, lit LED, its position, true pixels, raw signals."""
    period = len(pattern)
    F = cfg.track_cycles * period
    frame = np.arange(F)
    s = frame / max(F - 1, 1)
    centre = np.column_stack([800.0 * np.sin(2 * np.pi * s), -300.0 + 200.0 * np.cos(3 * s),
                              34000.0 - 28000.0 * s])
    leds = led_positions(centre, cfg.ring_diameter)
    led = np.array(pattern)[frame % period]
    cycle = frame // period
    occluded = (led == cfg.occluded_led) & (cycle >= cfg.occluded_cycles[0]) & (
        cycle < cfg.occluded_cycles[1])
    lit = (led >= 0) & ~occluded
    P = np.full((F, 3), np.nan)
    P[lit] = leds[frame[lit], led[lit]]
    U = np.full((F, len(rig)), np.nan)
    U[lit] = rig.project(P[lit])
    signals = np.stack([
        simulate_lines(U[:, c], rng.uniform(*cfg.amplitude, F), rng.uniform(*cfg.led_width, F),
                       cfg.pixels, cfg.background, cfg.read_noise, rng=rng)
        for c in range(len(rig))])
    return frame, led, P, U, signals


def simulate_far(seed: int = 0, cfg: FarConfig = FarConfig()) -> FarSimulation:
    """One complete simulated far-segment run (deterministic for a given ``seed``)."""
    rng = np.random.default_rng(seed)
    rig = make_rig(rng, cfg)
    cal = sample_points(rng, rig, cfg.n_calibration, cfg)
    ver = np.vstack([PAPER_VERIFICATION, sample_points(rng, rig, cfg.n_verification_random, cfg)])
    cal_s, ver_s = survey(rng, cal, cfg), survey(rng, ver, cfg)
    cal_u, ver_u = observe(rng, rig, cal, cfg), observe(rng, rig, ver, cfg)
    frame, led, P, U, signals = simulate_track(rng, rig, cfg)
    fe, ue, ke = cfg.intrinsic_error
    intr = tuple(LineIntrinsics(c.name, c.f_px * (1 + rng.normal(0, fe)), c.u0 + rng.normal(0, ue),
                                c.k1 + rng.normal(0, ke), c.k2, c.pixels) for c in rig.cameras)
    return FarSimulation(
        seed, cfg, rig, intr,
        np.array([f"C{i + 1:03d}" for i in range(len(cal))]), cal, cal_s, cal_u,
        np.array([f"V{i + 1:02d}" for i in range(len(ver))]), ver, ver_s, ver_u,
        frame, led, P, U, signals)


def _obs_rows(ids, U, names):
    ii, cc = np.nonzero(np.isfinite(U))
    return {"id": np.asarray(ids)[ii], "camera": np.asarray(names)[cc], "u": U[ii, cc]}


def write_far_simulation(sim: FarSimulation, out_dir) -> list[Path]:
    """Write the input set and the truth under ``out_dir`` (created); returns the paths."""
    d = Path(out_dir)
    (d / "truth").mkdir(parents=True, exist_ok=True)
    names = sim.rig.names
    written = []

    def table(rel, cols, comments=()):
        write_table(d / rel, cols, comments)
        written.append(d / rel)

    def xyz(ids, P):
        return {"id": ids, "X": P[:, 0], "Y": P[:, 1], "Z": P[:, 2]}

    table("points.csv", xyz(sim.cal_ids, sim.cal_surveyed),
          ["units: mm", f"simulated total-station survey (seed {sim.seed}), calibration points"])
    with atomic_write(d / "points.gsi") as fh:
        fh.write(format_gsi(sim.cal_ids, sim.cal_surveyed, gsi16=True, unit="8",
                            angle_blocks=True, rng=np.random.default_rng(sim.seed)))
    written.append(d / "points.gsi")
    table("OBS.csv", _obs_rows(sim.cal_ids, sim.cal_u, names))
    write_json(d / "INTRINSICS.json", {"cameras": {c.name: c.as_dict() for c in sim.intrinsics}})
    written.append(d / "INTRINSICS.json")
    table("verify_points.csv", xyz(sim.ver_ids, sim.ver_surveyed),
          ["units: mm", "surveyed verification points (V01-V03: seed 001 Table 2)"])
    table("verify_obs.csv", _obs_rows(sim.ver_ids, sim.ver_u, names))
    for c, name in enumerate(names):
        p = d / f"signals_{name}.npy"
        with atomic_write(p, "wb") as fh:
            np.save(fh, sim.signals[c])
        written.append(p)
    # truth
    true_rig = sim.rig.as_dict()
    true_rig["note"] = "true cameras of the simulation (t2 omitted: unobservable)"
    write_json(d / "truth" / "RIG.json", true_rig)
    written.append(d / "truth" / "RIG.json")
    ids = np.concatenate([sim.cal_ids, sim.ver_ids])
    table("truth/points.csv", xyz(ids, np.vstack([sim.cal_true, sim.ver_true])))
    cols = {"frame": sim.track_frame, "led": sim.track_led, "X": sim.track_true[:, 0],
            "Y": sim.track_true[:, 1], "Z": sim.track_true[:, 2]}
    cols.update({f"u_{n}": sim.track_u_true[:, c] for c, n in enumerate(names)})
    table("truth/track.csv", cols, [f"strobe pattern (LED per slot, -1 dark): "
                                    f"{' '.join(map(str, sim.strobe_pattern))}; slot = frame mod "
                                    f"{len(sim.strobe_pattern)}"])
    cfg = {k: getattr(sim.config, k) for k in sim.config.__dataclass_fields__}
    write_json(d / "truth" / "config.json", {"seed": sim.seed, "config": cfg,
                                              "strobe_pattern": list(sim.strobe_pattern)})
    written.append(d / "truth" / "config.json")
    return written
