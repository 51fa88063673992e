#!/usr/bin/env python3
"""Monte-Carlo accuracy of the System A chain over many simulated rigs (seeds).

    python tools/system_a_accuracy.py [N_SEEDS]

Prints Markdown: per seed the chosen mapping's check-point max error (both walls) and
the aligned attitude statistics; then pass rates against the paper's figures. Used
for docs/system_a.md.
"""

from __future__ import annotations

import sys

import numpy as np

from core.geometry.attitude import Attitude
from core.stats import attitude_report
from core.system_a.chain import calibrate_wall, measure_attitude, rig_from_dict
from core.system_a.planecal import Features
from core.system_a.sim import rig_record, simulate_beams


def one(seed: int):
    """One simulated rig: each wall calibrated from its nine points (model chosen on the check
    points), the sweep measured by the System A chain, errors against the turntable."""
    sim = simulate_beams(seed)
    records, chk, methods = {}, [], []
    for w in sim.walls:
        f = Features(w.feature_ids, w.feature_uv, w.feature_xy,
                     tuple(tuple(s.split(";")) for s in w.feature_lines))
        cal = calibrate_wall(f, sim.config.image_size, check=(w.check_uv, w.check_xy))
        records[w.name] = cal.record
        chk.append(cal.record["methods"][cal.record["mapping"]]["check"]["max_mm"])
        methods.append({k: v["check"]["max_mm"] for k, v in cal.record["methods"].items()})
    m = measure_attitude(rig_from_dict(rig_record(sim), records), sim.spots_uv)
    rep = attitude_report(m.R[m.valid], Attitude(sim.table_angles[m.valid]).as_matrix())
    return chk, methods, rep["aligned"]


def main(n: int) -> None:
    rows, ok_cal, ok_att = [], 0, 0
    per_method = {}
    for seed in range(n):
        chk, methods, a = one(seed)
        for mm in methods:
            for k, v in mm.items():
                per_method.setdefault(k, []).append(v)
        c_ok = max(chk) < 1.5
        a_ok = (all(a[k].std < 1 for k in a) and a["pitch"].max_abs < 3
                and a["yaw"].max_abs < 1.5 and a["roll"].max_abs < 1.5)
        ok_cal += c_ok
        ok_att += a_ok
        rows.append((seed, chk, a))
    print(f"Over {n} simulated rigs (seeds 0..{n - 1}):\n")
    print("| | check max, best model (mm) | pitch 1σ / max (′) | yaw 1σ / max (′) | roll 1σ / max (′) |")
    print("|---|---:|---:|---:|---:|")
    q = lambda v: f"{np.median(v):.2f} (worst {np.max(v):.2f})"  # noqa: E731
    print(f"| median (worst) | {q([max(r[1]) for r in rows])} | "
          + " | ".join(f"{np.median([r[2][k].std for r in rows]):.3f} / "
                       f"{np.median([r[2][k].max_abs for r in rows]):.3f} "
                       f"(worst {np.max([r[2][k].std for r in rows]):.3f} / "
                       f"{np.max([r[2][k].max_abs for r in rows]):.3f})"
                       for k in ("pitch", "yaw", "roll")) + " |")
    print(f"\nCheck points < 1.5 mm on both walls: {ok_cal}/{n} rigs; attitude within all the "
          f"paper's limits: {ok_att}/{n} rigs.\n")
    print("Check-point max error by model over both walls of all rigs (mm): median / 90th "
          "percentile / worst\n")
    print("| model | median | p90 | worst |")
    print("|---|---:|---:|---:|")
    for k, v in per_method.items():
        print(f"| {k} | {np.median(v):.2f} | {np.percentile(v, 90):.2f} | {np.max(v):.2f} |")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 50)
