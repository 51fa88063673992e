"""Far and near figures of the segmented tracker (``posemeter track``) on the simulated
approach in its variants — the table of ``docs/near_segment.md`` ("Variants").

    python tools/segmented_variants.py [--seeds 0,1,2] [--duration 80]

Variants: ``simulated`` (both rings always lit in the data, the tracker's commands applied
by the chain), ``survey frame`` (the far segment surveyed in a frame rotated and shifted
from the camera's; tracked with the transform ``calibrate frames`` estimates from the
run's own hand-over band), ``recorded`` (rings really switched, inner ring unseen beyond
8 m, 0.5 % of the frames dropped and of the peaks missed; ``track --recorded``).
Figures per row of the output against the truth interpolated to the row's time: far
segment relative position error δ (eq. 25, max and mean), near segment attitude error
(max per axis), the rows and the share of them measured.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core.segmented.chain import calibrate_frames, track  # noqa: E402
from core.segmented.frames import SurveyToCamera  # noqa: E402
from core.segmented.sim import accuracy as figures  # noqa: E402
from core.segmented.sim import chain_input, simulate_segmented  # noqa: E402


def run(seed: int, duration: float) -> list[tuple[str, dict, str]]:
    out = []
    sim = simulate_segmented(seed, duration_s=duration)
    out.append(("simulated", figures(track(chain_input(sim)), sim), ""))
    sv = simulate_segmented(seed, duration_s=duration, survey_frame=True)
    est = calibrate_frames(chain_input(sv, survey_to_camera=SurveyToCamera(np.eye(3),
                                                                           np.zeros(3))))
    from scipy.spatial.transform import Rotation
    R0, t0 = sv.survey_to_camera
    err = np.r_[Rotation.from_matrix(est.R @ R0.T).as_rotvec(), est.t - t0]
    sd = np.sqrt(np.diag(est.cov))
    note = (f"transform error {np.degrees(np.linalg.norm(err[:3])) * 60:.2f}′, "
            f"{np.linalg.norm(err[3:]):.2f} mm; largest |error|/σ {np.max(np.abs(err / sd)):.1f}")
    out.append(("survey frame, calibrated", figures(track(chain_input(sv, survey_to_camera=est)),
                                                    sv), note))
    out.append(("survey frame, true transform", figures(track(chain_input(sv)), sv), ""))
    rec = simulate_segmented(seed, duration_s=duration, recorded=True)
    out.append(("recorded", figures(track(chain_input(rec), recorded=True), rec), ""))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--duration", type=float, default=80.0)
    a = ap.parse_args(argv)
    print("| seed | variant | rows (far / near) | measured | far δ max / mean | near δ max | "
          "near attitude error max (pitch, yaw, roll) | note |")
    print("| ---: | --- | ---: | ---: | ---: | ---: | ---: | --- |")
    for seed in (int(s) for s in a.seeds.split(",")):
        for name, f, note in run(seed, a.duration):
            att = ", ".join(f"{x:.2f}°" for x in f["att"])
            print(f"| {seed} | {name} | {f['rows']} ({f['far_rows']} / {f['near_rows']}) | "
                  f"{100 * f['ok']:.2f} % | {f['far_max']:.3f} % / {f['far_mean']:.3f} % | "
                  f"{f['near_rel']:.3f} % | {att} | {note} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
