"""The main job on the simulated System A rig, end to end, with the paper's tables.

simulate → calibrate both wall cameras from nine points (cross ratio, ML homography,
flexible target, Tsai; OpenCV and joint ML for comparison; 95 check points) →
measure the 1000-sample attitude sweep from spot pixels → errors against the
turntable (raw, and with the fixed turntable↔world misalignment removed), against
the truth, and the noise floor (the same pixels through the true cameras).

Everything is computed in memory by the System A chain (:mod:`core.system_a.chain`);
the input set, the calibrations, the attitude series, ``summary.json`` and the session
are written for the record.  :func:`run_demo` returns whether the paper's figures
are met; ``posemeter demo beams`` exits with :data:`EXIT_FAIL` when they are not.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from core.geometry.attitude import Attitude
from core.geometry.rotation import ARCMIN, matrix_to_euler
from core.io.fileio import write_json, write_table
from core.stats import (
    attitude_errors_arcmin,
    attitude_report,
    attitude_table,
    format_attitude_table,
)
from core.system_a import beams as beams_mod
from core.system_a.chain import (
    calibrate_simulated_walls,
    format_calibration,
    measure_attitude,
    rig_from_dict,
)
from core.system_a.sim import BeamsRigConfig, rig_record, simulate_beams, write_beams_simulation

#: the paper's limits (seed 000 §4): max |error| per axis and 1σ, arcminutes
LIMITS_MAX = {"pitch": 3.0, "yaw": 1.5, "roll": 1.5}
LIMIT_SIGMA = 1.0
LIMIT_CHECK_MM = 1.5
#: exit code of ``demo beams`` when the verdict fails: INTERFACES.md allows 0 (success),
#: 2 (bad input) and 1 (anything else); a verdict that fails is "anything else"
EXIT_FAIL = 1


def _table_dict(table) -> dict:
    return {k: v.as_dict() for k, v in table.items()}


def _attitude_csv(path: Path, t_s, m) -> None:
    write_table(path, {"t": t_s[m.valid], **Attitude.from_matrix(m.R[m.valid]).columns(True)})


def run_demo(output, seed: int = 0, config: BeamsRigConfig | None = None,
             record=None) -> int:
    """The main job; prints the tables, writes to ``output``; returns 0 when the paper's
    figures are met, else :data:`EXIT_FAIL`. ``record(path, sim, calibrations=...)`` writes
    the session (the caller passes
    :func:`core.session.pipeline_beams.record_beams_simulation`: sessions are a layer
    above the systems); None writes none."""
    t0 = time.perf_counter()
    out = Path(output)
    sim = simulate_beams(seed, config)
    write_beams_simulation(sim, out)
    print(f"posemeter demo beams: simulated System A rig, seed {seed} -> {out}/")
    print(f"  walls {sim.config.wall_distance:.0f} mm apart, beams {sim.config.beam_angle_deg:g}° "
          f"apart, {sim.config.image_size[0]}x{sim.config.image_size[1]} cameras, spot noise "
          f"{sim.config.spot_sigma_px:g} px, {len(sim.t_s)} samples every {sim.config.dt * 1e3:.0f} ms")
    print()
    print("Table 1. Wall-camera calibration from nine points; 95 check points not used in "
          "calibration (paper: < 1.5 mm)")
    summary: dict = {"seed": seed, "calibration": {}, "limits": {
        "check_max_mm": LIMIT_CHECK_MM, "max_arcmin": LIMITS_MAX, "sigma_arcmin": LIMIT_SIGMA}}
    ok = True
    records = {}
    cals = calibrate_simulated_walls(sim, out)
    for w in sim.walls:
        cal = cals[w.name]
        rec = dict(cal.record)
        rec["inputs"] = {"features": str(out / f"{w.name}_features.csv"), "collinear": None,
                         "repeats": str(out / f"{w.name}_repeats.csv"),
                         "check": str(out / f"{w.name}_check.csv")}
        write_json(out / f"{w.name}_camera.json", rec)
        records[w.name] = dict(cal.record)
        print(format_calibration(rec, f" {w.name}: true k1 = {w.camera.k1:.6e}, f = "
                                      f"{w.camera.f:.3f} px; mapping: {rec['mapping']} "
                                      f"({rec['mapping_reason']})"))
        chk = rec["methods"][rec["mapping"]]["check"]
        ok &= chk["max_mm"] < LIMIT_CHECK_MM
        summary["calibration"][w.name] = {"mapping": rec["mapping"], "check": chk,
                                          "methods": rec["methods"], "k1": rec["k1"],
                                          "k1_true": w.camera.k1}
    print()
    rig = rig_from_dict(rig_record(sim), {n: c.record for n, c in cals.items()})
    meas = {method: measure_attitude(rig, sim.spots_uv, method) for method in ("optimal", "paper")}
    _attitude_csv(out / "attitude.csv", sim.t_s, meas["optimal"])
    _attitude_csv(out / "attitude_paper.csv", sim.t_s, meas["paper"])
    valid = meas["optimal"].valid
    R = meas["optimal"].R[valid]
    R_ref = Attitude(sim.table_angles[valid]).as_matrix()
    rep = attitude_report(R, R_ref)
    truth = attitude_table(attitude_errors_arcmin(matrix_to_euler(R), sim.angles_true[valid]))
    floor_R = beams_mod.attitude(sim.spots_world[valid], sim.beams_body)
    floor = attitude_table(attitude_errors_arcmin(matrix_to_euler(floor_R),
                                                  sim.angles_true[valid]))
    paper_rep = attitude_report(meas["paper"].R[meas["paper"].valid], R_ref)
    Q = rep["alignment"]
    print(f"Table 2. Attitude errors over the {int(valid.sum())}-sample sweep (±10°, sinusoidal), "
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
        "samples": int(valid.sum()),
        "attitude_raw": _table_dict(rep["raw"]), "attitude_aligned": _table_dict(rep["aligned"]),
        "attitude_paper_method_aligned": _table_dict(paper_rep["aligned"]),
        "attitude_vs_truth": _table_dict(truth), "noise_floor": _table_dict(floor),
        "misalignment_estimated": Q.tolist(),
        "misalignment_estimated_euler_arcmin": mis, "misalignment_true_euler_arcmin": tru,
        "pass": bool(ok), "seconds": time.perf_counter() - t0,
        "arcmin_per_rad": ARCMIN,
    })
    write_json(out / "summary.json", summary)
    note = ""
    if record is not None:
        record(out / "session.h5", sim, calibrations=records)
        note = f", session {out}/session.h5 (posemeter report {out}/session.h5)"
    print(f"{'PASS' if ok else 'FAIL'}: results in {out}/attitude.csv, {out}/summary.json, "
          f"calibrations {out}/wall1_camera.json, {out}/wall2_camera.json{note} "
          f"({time.perf_counter() - t0:.1f} s)")
    if not ok:
        print("posemeter: demo beams: the paper's figures are not met (verdict above)",
              file=sys.stderr)
    return 0 if ok else EXIT_FAIL
