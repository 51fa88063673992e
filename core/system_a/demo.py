"""The main job on the simulated System A rig, end to end, with the paper's tables.

simulate → calibrate both wall cameras from nine points (cross ratio, ML homography,
flexible target, Tsai; OpenCV and joint ML for comparison; 95 check points) →
measure the 1000-sample attitude sweep from spot pixels → errors against the
turntable (raw, and with the fixed turntable↔world misalignment removed), against
the truth, and the noise floor (the same pixels through the true cameras).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from core.geometry.rotation import ARCMIN, euler_to_matrix, matrix_to_euler
from core.stats import (
    attitude_errors_arcmin,
    attitude_report,
    attitude_table,
    format_attitude_table,
)
from core.system_a import beams as beams_mod

#: the paper's limits (seed 000 §4): max |error| per axis and 1σ, arcminutes
LIMITS_MAX = {"pitch": 3.0, "yaw": 1.5, "roll": 1.5}
LIMIT_SIGMA = 1.0
LIMIT_CHECK_MM = 1.5


def _table_dict(table) -> dict:
    return {k: v.as_dict() for k, v in table.items()}


def run_demo(args) -> int:
    from core.cli.simulate import beams_config
    from core.cli.system_a import format_calibration, run_calibrate_plane, run_measure
    from core.system_a.sim import simulate_beams, write_beams_simulation

    t0 = time.perf_counter()
    out = Path(args.output)
    sim = simulate_beams(args.seed, beams_config(args))
    write_beams_simulation(sim, out)   # the session is recorded below, with these calibrations
    print(f"posemeter demo beams: simulated System A rig, seed {args.seed} -> {out}/")
    print(f"  walls {sim.config.wall_distance:.0f} mm apart, beams {sim.config.beam_angle_deg:g}° "
          f"apart, {sim.config.image_size[0]}x{sim.config.image_size[1]} cameras, spot noise "
          f"{sim.config.spot_sigma_px:g} px, {len(sim.t)} samples every {sim.config.dt * 1e3:.0f} ms")
    print()
    print("Table 1. Wall-camera calibration from nine points; 95 check points not used in "
          "calibration (paper: < 1.5 mm)")
    summary: dict = {"seed": args.seed, "calibration": {}, "limits": {
        "check_max_mm": LIMIT_CHECK_MM, "max_arcmin": LIMITS_MAX, "sigma_arcmin": LIMIT_SIGMA}}
    ok = True
    records = {}
    for w in sim.walls:
        cam_path = out / f"{w.name}_camera.json"
        cal = run_calibrate_plane(str(out / f"{w.name}_features.csv"), sim.config.image_size,
                                  str(cam_path), repeats=str(out / f"{w.name}_repeats.csv"),
                                  check=str(out / f"{w.name}_check.csv"))
        rec = cal.record
        records[w.name] = dict(rec)
        print(format_calibration(rec, f" {w.name}: true k1 = {w.camera.k1:.6e}, f = "
                                      f"{w.camera.f:.3f} px; mapping: {rec['mapping']} "
                                      f"({rec['mapping_reason']})"))
        chk = rec["methods"][rec["mapping"]]["check"]
        ok &= chk["max_mm"] < LIMIT_CHECK_MM
        summary["calibration"][w.name] = {"mapping": rec["mapping"], "check": chk,
                                          "methods": rec["methods"], "k1": rec["k1"],
                                          "k1_true": w.camera.k1}
    print()
    res = {}
    for method in ("optimal", "paper"):
        name = "attitude.csv" if method == "optimal" else "attitude_paper.csv"
        times, R = run_measure(str(out / "rig.json"), str(out / "spots_pixels.csv"),
                               str(out / name), method)
        res[method] = (times, R)
    times, R = res["optimal"]
    idx = np.searchsorted(sim.t, times)
    R_ref = euler_to_matrix(sim.table_angles[idx])
    rep = attitude_report(R, R_ref)
    truth = attitude_table(attitude_errors_arcmin(matrix_to_euler(R), sim.angles_true[idx]))
    floor_R = beams_mod.attitude(sim.spots_world[idx], sim.beams_body)
    floor = attitude_table(attitude_errors_arcmin(matrix_to_euler(floor_R), sim.angles_true[idx]))
    paper_rep = attitude_report(res["paper"][1], R_ref)
    Q = rep["alignment"]
    print(f"Table 2. Attitude errors over the {len(times)}-sample sweep (±10°, sinusoidal), "
          "arcminutes; measured minus turntable")
    print(format_attitude_table(rep["raw"], " raw (includes the turntable base misalignment)"))
    mis = np.round(rep["alignment_euler_deg"] * 60, 3).tolist()
    tru = np.round(np.rad2deg(matrix_to_euler(sim.misalignment)) * 60, 3).tolist()
    print(f" estimated world->turntable misalignment (pitch, yaw, roll) = {mis}′ (true {tru}′)")
    print(format_attitude_table(rep["aligned"], " with the misalignment removed"))
    print(format_attitude_table(paper_rep["aligned"], " method 'paper' (eq. 14), misalignment "
                                                      "removed"))
    print(format_attitude_table(truth, " against the true attitude (no turntable noise)"))
    print(format_attitude_table(floor, " noise floor: the same spot pixels through the TRUE "
                                       "cameras"))
    verdict = []
    for ax, s in rep["aligned"].items():
        good = s.max_abs < LIMITS_MAX[ax] and s.std < LIMIT_SIGMA
        ok &= good
        verdict.append(f"{ax} 1σ {s.std:.3f}′ max {s.max_abs:.3f}′ "
                       f"(limit {LIMIT_SIGMA}′ / {LIMITS_MAX[ax]}′) {'ok' if good else 'FAIL'}")
    print()
    print("Verdict against the paper's figures: " + "; ".join(verdict))
    summary.update({
        "samples": int(len(times)),
        "attitude_raw": _table_dict(rep["raw"]), "attitude_aligned": _table_dict(rep["aligned"]),
        "attitude_paper_method_aligned": _table_dict(paper_rep["aligned"]),
        "attitude_vs_truth": _table_dict(truth), "noise_floor": _table_dict(floor),
        "misalignment_estimated": Q.tolist(),
        "misalignment_estimated_euler_arcmin": mis, "misalignment_true_euler_arcmin": tru,
        "pass": bool(ok), "seconds": time.perf_counter() - t0,
        "arcmin_per_rad": ARCMIN,
    })
    from core.io.fileio import write_json
    write_json(out / "summary.json", summary)
    session = ""
    if not getattr(args, "no_session", False):
        from core.session.pipeline_beams import record_beams_simulation
        record_beams_simulation(out / "session.h5", sim, calibrations=records)
        session = f", session {out}/session.h5 (posemeter report {out}/session.h5)"
    print(f"{'PASS' if ok else 'FAIL'}: results in {out}/attitude.csv, {out}/summary.json, "
          f"calibrations {out}/wall1_camera.json, {out}/wall2_camera.json{session} "
          f"({time.perf_counter() - t0:.1f} s)")
    return 0
