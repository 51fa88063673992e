"""System A benchmarks: attitude over 10⁶ samples, image → world of 10⁶ points, one
nine-point calibration; each against the obvious alternative in the same run."""

from __future__ import annotations

import time

import numpy as np
from benchtime import best_wall


def _best(fn, repeat=3):
    return best_wall(fn, repeat)


def run() -> str:
    import cv2
    from scipy.spatial.transform import Rotation

    from core.system_a import beams
    from core.system_a.chain import WallCamera
    from core.system_a.planecal import Features, calibrate_plane, fit_opencv, flexible_target
    from core.system_a.sim import simulate_beams

    cv2.setNumThreads(1)
    rng = np.random.default_rng(0)
    rows = []

    # ---- attitude over 10⁶ samples
    n = 1_000_000
    sim = simulate_beams(0)
    reps = int(np.ceil(n / len(sim.t_s)))
    spots = np.tile(sim.spots_world, (reps, 1, 1))[:n]
    spots = spots + 0.3 * rng.standard_normal(spots.shape)
    body = sim.beams_body
    t_opt = _best(lambda: beams.attitude(spots, body, "optimal"))
    t_pap = _best(lambda: beams.attitude(spots, body, "paper"))
    aw1, aw2, chord = beams.beam_directions(spots)

    def svd_wahba():
        B = np.einsum("ni,j->nij", aw1, body[0]) + np.einsum("ni,j->nij", aw2, body[1])
        U, _, Vt = np.linalg.svd(B)
        d = np.sign(np.linalg.det(U @ Vt))
        U[:, :, 2] *= d[:, None]
        return U @ Vt
    t_svd = _best(svd_wahba, 1)
    m = 5000
    t0 = time.perf_counter()
    for k in range(m):
        Rotation.align_vectors(np.stack([aw1[k], aw2[k]]), body)
    t_scipy = (time.perf_counter() - t0) / m * n
    rows.append("## System A\n")
    rows.append("### Attitude from beam vectors, 10⁶ samples (one core)\n")
    rows.append("| method | time for 10⁶ | samples/s | vs posemeter optimal |")
    rows.append("|---|---:|---:|---:|")
    for name, t in (("posemeter `optimal` (closed-form weighted Wahba)", t_opt),
                    ("posemeter `paper` (eq. 14, batched 3×3 inverses)", t_pap),
                    ("numpy batched SVD Wahba (obvious vectorised alternative)", t_svd),
                    (f"scipy `Rotation.align_vectors` loop (timed on {m}, scaled)", t_scipy)):
        rows.append(f"| {name} | {t:.3f} s | {n / t:,.0f} | {t / t_opt:.1f}× |")
    rows.append(f"\nAim ≥ 500 000 samples/s: {'met' if n / t_opt >= 5e5 else 'NOT met'} "
                f"({n / t_opt:,.0f}/s).\n")

    # ---- image → world mapping of 10⁶ points
    w = sim.walls[0]
    f = Features(w.feature_ids, w.feature_uv, w.feature_xy,
                 tuple(tuple(s.split(";")) for s in w.feature_lines))
    cal = calibrate_plane(f, sim.config.image_size, check=(w.check_uv, w.check_xy))
    uv = np.c_[rng.uniform(0, 1279, n), rng.uniform(0, 1023, n)]
    R, t = w.R_pw, w.t_pw

    def ours(mapping):       # the chain's image → world step
        return WallCamera(w.name, mapping, R, t).to_world(uv)
    t_rad = _best(lambda: ours(cal.mappings["tsai"]))
    t_brown = _best(lambda: ours(cal.mappings["opencv"]))
    mcv = cal.mappings["opencv"]
    K, dist = mcv.K, np.array([mcv.brown[0], mcv.brown[1], 0, 0, 0])
    Hn = np.linalg.inv(K) @ mcv.H
    Hinv = np.linalg.inv(Hn)
    pts = uv.reshape(-1, 1, 2)

    def opencv():
        xn = cv2.undistortPoints(pts, K, dist)
        xy = cv2.perspectiveTransform(xn, Hinv).reshape(-1, 2)
        return xy[:, :1] * R[:, 0] + xy[:, 1:] * R[:, 1] + t
    t_cv = _best(opencv)
    err_cv = np.max(np.abs(opencv() - ours(mcv)))
    rows.append("### Image → wall → world, 10⁶ points (one core)\n")
    rows.append("| pipeline | time | points/s | vs posemeter radial |")
    rows.append("|---|---:|---:|---:|")
    for name, tt in (("posemeter, radial model eq. 3 (tsai/joint/homography)", t_rad),
                     ("posemeter, OpenCV k1 k2 model, Newton inversion", t_brown),
                     ("`cv2.undistortPoints` + `cv2.perspectiveTransform`", t_cv)):
        rows.append(f"| {name} | {tt:.3f} s | {n / tt:,.0f} | {tt / t_rad:.1f}× |")
    rows.append(f"\nAim ≥ 5 000 000 points/s: {'met' if n / t_rad >= 5e6 else 'NOT met'} "
                f"({n / t_rad:,.0f}/s). OpenCV's fixed-point undistortion differs from the "
                f"Newton inverse by up to {err_cv:.2g} mm on the wall here.\n")

    # ---- one nine-point calibration
    t_cal = _best(lambda: calibrate_plane(f, sim.config.image_size,
                                          check=(w.check_uv, w.check_xy)), 5)
    m_h = cal.mappings["homography"]
    t_xy, _, t_real = flexible_target(m_h, sim.config.image_size, 20)
    t_cvcal = _best(lambda: fit_opencv(t_real, t_xy, sim.config.image_size, 1536.0,
                                       m_h.center), 5)
    rows.append("### One nine-point calibration (whole chain: k1, ML H, target, Tsai, joint ML, "
                "OpenCV comparison, 95 check points)\n")
    rows.append("| step | time |")
    rows.append("|---|---:|")
    rows.append(f"| `calibrate_plane` (everything) | {t_cal * 1e3:.1f} ms |")
    rows.append(f"| of which `cv2.calibrateCamera` on the {len(t_xy)}-point target | "
                f"{t_cvcal * 1e3:.1f} ms |")
    rows.append(f"\nAim < 200 ms: {'met' if t_cal < 0.2 else 'NOT met'}.")
    return "\n".join(rows)


if __name__ == "__main__":
    print(run())
