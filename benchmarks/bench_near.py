"""Near segment benchmarks (``python benchmarks/run.py near``) and the figures and
tables of ``docs/near_segment.md`` (``python benchmarks/bench_near.py --docs``).

* ``pose`` on 10⁵ frames: :func:`core.near.pnp.solve_planar_pose` (linear start, both
  candidates refined by LM, covariance) against a Python loop over
  ``cv2.solvePnP(SOLVEPNP_IPPE)`` + ``cv2.solvePnPRefineLM`` on the same observations;
  and the whole ``posemeter pose`` command (CSV in, CSV out) on the same frames.
* ``detect blobs`` on 1280×720 LED images (frames per second).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import cv2  # noqa: E402
from benchtime import best  # noqa: E402

from core.geometry.camera import project  # noqa: E402
from core.geometry.rotation import angle_between, euler_to_matrix, matrix_to_euler  # noqa: E402
from core.near.pnp import ring_target, solve_planar_pose  # noqa: E402
from core.near.sim import near_camera, simulate_near  # noqa: E402


def random_frames(n, seed=0, sigma=0.03):
    cam, tg = near_camera(), ring_target(280.0)
    rng = np.random.default_rng(seed)
    e = np.radians(rng.uniform(-30, 30, (n, 3)))
    R = euler_to_matrix(e)
    t = np.stack([rng.uniform(-200, 200, n), rng.uniform(-100, 100, n),
                  rng.uniform(1000, 5000, n)], -1)
    uv = project(cam, R, t, tg.points) + rng.normal(0, sigma, (n, 4, 2))
    return cam, tg, R, t, uv


def opencv_loop(cam, tg, uv):
    """Per-frame OpenCV: IPPE (best of its two candidates) then RefineLM."""
    R = np.empty((len(uv), 3, 3))
    t = np.empty((len(uv), 3))
    P = np.ascontiguousarray(tg.points)
    for f in range(len(uv)):
        img = np.ascontiguousarray(uv[f])
        ok, rv, tv = cv2.solvePnP(P, img, cam.K, cam.dist, flags=cv2.SOLVEPNP_IPPE)
        rv, tv = cv2.solvePnPRefineLM(P, img, cam.K, cam.dist, rv, tv)
        R[f] = cv2.Rodrigues(rv)[0]
        t[f] = tv.ravel()
    return R, t


def _best(fn, repeat=1):
    """Best-of-``repeat`` CPU time of this process (s) and the result.  CPU time, not
    wall-clock: the benchmark machine is shared, and every candidate here runs on one
    core (OpenCV is set to one thread)."""
    t = best(fn, repeat)
    return t.cpu_s, t.result


def bench_pose(n=100_000):
    cam, tg, R, t, uv = random_frames(n)
    t_pm, res = _best(lambda: solve_planar_pose(cam, tg, uv, sigma_px=0.03))
    t_cv, (Rc, tc) = _best(lambda: opencv_loop(cam, tg, uv))
    # the command end to end: CSV in, pose, CSV out
    from core.cli.main import main
    from core.io.fileio import write_table
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        import json
        (d / "cam.json").write_text(json.dumps(cam.as_json()))
        (d / "tgt.json").write_text(json.dumps({"points": {n_: p.tolist() for n_, p in
                                                           zip(tg.names, tg.points)}}))
        write_table(d / "obs.csv", {"frame": np.repeat(np.arange(n), 4),
                                    "point": np.tile(np.array(tg.names), n),
                                    "u": uv[..., 0].ravel(), "v": uv[..., 1].ravel()})
        t_cli, _ = _best(lambda: main(["pose", str(d / "cam.json"), str(d / "tgt.json"),
                                       str(d / "obs.csv"), "-o", str(d / "out.csv"),
                                       "--independent"]))
    ang_pm = np.degrees(angle_between(res.R, R))
    ang_cv = np.degrees(angle_between(Rc, R))
    return {"n": n, "t_pm": t_pm, "t_cv": t_cv, "t_cli": t_cli,
            "rms_pm": float(np.sqrt(np.mean(ang_pm ** 2))),
            "rms_cv": float(np.sqrt(np.nanmean(ang_cv ** 2))),
            "flips_pm": int(np.sum(ang_pm > 5)), "flips_cv": int(np.sum(ang_cv > 5)),
            "iters": float(res.iterations.mean())}


def bench_blobs(n=200):
    from core.near.blobs import detect_blobs
    sim = simulate_near(1, frames_per_distance=max(n // 2, 1), n_images=n)
    imgs = np.ascontiguousarray(sim.images)
    detect_blobs(imgs[:5])  # warm up
    t_b, b = _best(lambda: detect_blobs(imgs), repeat=3)
    return {"n": len(imgs), "t": t_b, "fps": len(imgs) / t_b, "blobs": len(b)}


def run() -> str:
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        p = bench_pose()
        b = bench_blobs()
    finally:
        cv2.setNumThreads(threads)
    return f"""## Near segment (`pose`, `detect blobs`)

Planar P4P on {p['n']:,} frames (280 mm ring, 1–5 m, ±30°, 0.03 px centroid noise, random
poses), same observations for both; CPU time of one process on one core (OpenCV set to
one thread), best of one run each:

| what | time | per frame | ratio |
| --- | ---: | ---: | ---: |
| `core.near.pnp.solve_planar_pose` (linear start, both candidates LM-refined, covariance) | {p['t_pm']:.2f} s | {1e6 * p['t_pm'] / p['n']:.1f} µs | {p['t_cv'] / p['t_pm']:.2f}× faster |
| Python loop `cv2.solvePnP(SOLVEPNP_IPPE)` + `cv2.solvePnPRefineLM` | {p['t_cv']:.2f} s | {1e6 * p['t_cv'] / p['n']:.1f} µs | 1 |
| `posemeter pose` command (CSV read, solve, CSV write) | {p['t_cli']:.2f} s | {1e6 * p['t_cli'] / p['n']:.1f} µs | {p['t_cv'] / p['t_cli']:.2f}× faster |

Accuracy on the same frames (independent frames, no tracking): attitude RMS error
{p['rms_pm']:.3f}° (posemeter) vs {p['rms_cv']:.3f}° (OpenCV); frames off by more than 5°
(flips): {p['flips_pm']} vs {p['flips_cv']}. Mean LM iterations {p['iters']:.1f}.

LED blob detection (threshold, connected components, windowed intensity centroids,
shape tests) on {b['n']} simulated 1280×720 8-bit frames ({b['blobs']} blobs):
{b['t']:.3f} s, **{b['fps']:.0f} frames/s** (goal ≥ 200).
"""


# --------------------------------------------------------------------------- docs
def _per_distance_table(sim, res, Rc, tc, lin_R, lin_t, filt=None):
    """Rows for docs: per distance, per method: attitude and position errors vs truth
    and pitch/roll vs tilt sensor after zero alignment."""
    from core.near.reference import compare, tilt_series
    ref = tilt_series(sim.tilt_time, sim.tilt[:, 0], sim.tilt[:, 1])
    rows = []
    methods = [("linear start (eq. 15–18)", lin_R, lin_t),
               ("posemeter LM (eq. 19–24)", res.R, res.t),
               ("OpenCV IPPE + RefineLM", Rc, tc)]
    if filt is not None:
        methods.append(("posemeter `track` (LM + filter)", *filt))
    for d in np.unique(sim.distance_mm):
        m = sim.distance_mm == d
        for name, R, t in methods:
            eul = matrix_to_euler(R[m])
            ang = np.degrees(angle_between(R[m], sim.R[m]))
            pe = np.linalg.norm(t[m] - sim.t_mm[m], axis=1)
            c = compare(sim.time[m], eul, ref)
            rows.append((f"{d / 1000:.0f} m", name, c.stats["pitch"].rms / 60,
                         c.stats["pitch"].max_abs / 60, c.stats["roll"].rms / 60,
                         c.stats["roll"].max_abs / 60, float(np.sqrt(np.mean(ang ** 2))),
                         float(np.sqrt(np.mean(pe ** 2))), int(np.sum(ang > 5))))
    return rows


def make_docs(out_dir=ROOT / "docs" / "img", seed=0, sigma=0.03):
    """Recompute the tables of docs/near_segment.md and write the Fig. 14/15-like plots."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from core.segmented.chain import ChainInput, track

    out_dir.mkdir(parents=True, exist_ok=True)
    sim = simulate_near(seed, n_images=0, centroid_sigma_px=sigma)
    res = solve_planar_pose(sim.camera, sim.target, sim.uv, sigma_px=sigma, track=True)
    Rc, tc = opencv_loop(sim.camera, sim.target, sim.uv)
    # the filtered output, per distance block (the chain of `posemeter track`)
    fR = np.full_like(res.R, np.nan)
    ft = np.full_like(res.t, np.nan)
    for d in np.unique(sim.distance_mm):
        m = sim.distance_mm == d
        tr = track(ChainInput(sim.camera, sim.target, sim.time[m], sim.uv[m], sigma)).track
        fR[m], ft[m] = euler_to_matrix(tr.euler), tr.position
    rows = _per_distance_table(sim, res, Rc, tc, res.linear_R, res.linear_t, (fR, ft))
    lines = ["| distance | method | pitch RMS/° | pitch max/° | roll RMS/° | roll max/° | "
             "attitude RMS vs truth/° | position RMS/mm | flips (>5°) |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in rows:
        lines.append(f"| {r[0]} | {r[1]} | {r[2]:.3f} | {r[3]:.3f} | {r[4]:.4f} | {r[5]:.4f} | "
                     f"{r[6]:.3f} | {r[7]:.2f} | {r[8]} |")
    # plots like the paper's Fig. 14-15: roll, pitch, yaw against time, linear vs refined
    from core.near.reference import compare, tilt_series
    ref = tilt_series(sim.tilt_time, sim.tilt[:, 0], sim.tilt[:, 1])
    for d, fig_name in ((1000.0, "near_1m.png"), (3000.0, "near_3m.png")):
        m = sim.distance_mm == d
        tt = sim.time[m] - sim.time[m][0]
        lin = np.degrees(matrix_to_euler(res.linear_R[m]))
        ref_m = np.degrees(compare(sim.time[m], res.euler[m], ref).reference)
        off = np.degrees(compare(sim.time[m], res.euler[m], ref).offset)
        fig, axes = plt.subplots(3, 1, figsize=(7.0, 6.2), sharex=True, dpi=80)
        for ax, k, label in zip(axes, (2, 0, 1), ("roll", "pitch", "yaw")):
            ax.plot(tt, lin[:, k], ":", lw=0.9, color="tab:orange", label="linear start")
            ax.plot(tt, np.degrees(res.euler[m, k]), "--", lw=0.9, color="tab:blue",
                    label="LM refined")
            if k != 1:
                ax.plot(tt, ref_m[:, k] + off[k], "-", lw=0.6, color="k",
                        label="tilt sensor (zero-aligned)")
            ax.set_ylabel(f"{label} / °")
            ax.grid(alpha=0.3)
        axes[0].legend(loc="upper right", fontsize=7, ncol=3)
        axes[-1].set_xlabel("time / s")
        fig.suptitle(f"near segment at {d / 1000:.0f} m ({sigma} px centroid noise)", fontsize=10)
        fig.tight_layout()
        fig.savefig(out_dir / fig_name, dpi=80)
        plt.close(fig)
    # error plot: pitch error against the tilt sensor, linear vs refined vs filtered
    fig, axes = plt.subplots(2, 1, figsize=(7.0, 4.4), sharex=True, dpi=80)
    for ax, d in zip(axes, (1000.0, 3000.0)):
        m = sim.distance_mm == d
        tt = sim.time[m] - sim.time[m][0]
        for R_, style, lab in ((res.linear_R, ":", "linear start"), (res.R, "-", "LM refined"),
                               (fR, "-", "track (filtered)")):
            c = compare(sim.time[m], matrix_to_euler(R_[m]), ref)
            ax.plot(tt, c.errors[:, 0] / 60, style, lw=0.8, label=lab)
        ax.axhline(1, color="k", lw=0.6)
        ax.axhline(-1, color="k", lw=0.6)
        ax.set_ylabel(f"pitch err {d / 1000:.0f} m / °")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=3, loc="upper right")
    axes[-1].set_xlabel("time / s")
    fig.tight_layout()
    fig.savefig(out_dir / "near_pitch_error.png", dpi=80)
    plt.close(fig)
    # noise sweep: max pitch error at 3 m (per frame) against the centroid noise
    sweep = []
    for s in (0.01, 0.02, 0.03, 0.05, 0.1):
        simx = simulate_near(seed, n_images=0, centroid_sigma_px=s)
        rx = solve_planar_pose(simx.camera, simx.target, simx.uv, sigma_px=s, track=True)
        Rcx, tcx = opencv_loop(simx.camera, simx.target, simx.uv)
        refx = tilt_series(simx.tilt_time, simx.tilt[:, 0], simx.tilt[:, 1])
        for d in (1000.0, 3000.0):
            m = simx.distance_mm == d
            cp = compare(simx.time[m], rx.euler[m], refx)
            cc = compare(simx.time[m], matrix_to_euler(Rcx[m]), refx)
            sweep.append((s, d, cp.stats["pitch"].max_abs / 60, cc.stats["pitch"].max_abs / 60,
                          float(np.degrees(np.median(rx.sd[m, 0]))),
                          float(np.degrees(np.max(rx.sd[m, 0])))))
    sw = ["| centroid σ / px | distance | posemeter pitch max/° | OpenCV pitch max/° | "
          "predicted σ pitch median/° | predicted σ pitch max/° |",
          "| ---: | --- | ---: | ---: | ---: | ---: |"]
    for s, d, a, b, c, e in sweep:
        sw.append(f"| {s} | {d / 1000:.0f} m | {a:.3f} | {b:.3f} | {c:.3f} | {e:.3f} |")
    approach = make_approach_figure(out_dir)
    return "\n".join(lines), "\n".join(sw), approach


def make_approach_figure(out_dir, seed=0):
    """The simulated approach 35 m → 1 m through the tracker: range and segment,
    relative position error, attitude error; returns the summary numbers."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from core.segmented.sim import simulate_segmented, streams_from_simulation
    from core.segmented.tracker import TrackerConfig, track
    from core.stats import relative_error, wrap_angle

    sim = simulate_segmented(seed)
    st = streams_from_simulation(sim)
    tr = track(st)
    raw = track(st, TrackerConfig(filter=False))
    rng = np.linalg.norm(sim.t_mm, axis=1)
    rel = 100 * relative_error(tr.position, sim.t_mm)
    att = np.degrees(np.abs(wrap_angle(tr.euler - sim.euler)))
    att_raw = np.degrees(np.abs(wrap_angle(raw.euler - sim.euler)))
    far = tr.segment == 0
    u5 = rng < 5000
    k = tr.commands[0][0]

    def steps(tr_):
        dev_ = np.linalg.norm(np.diff(tr_.position, axis=0) - np.diff(sim.t_mm, axis=0), axis=1)
        return [float(dev_[k - 100:k].max()), float(dev_[k:k + 30].max()),
                float(dev_[k + 30:k + 130].max())]
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 6.0), sharex=True, dpi=80)
    axes[0].plot(sim.time[far], rng[far] / 1000, ".", ms=1.5, label="far segment")
    axes[0].plot(sim.time[~far], rng[~far] / 1000, ".", ms=1.5, label="near segment")
    for _, t_c, _name in tr.commands:
        axes[0].axvline(t_c, color="k", lw=0.5)
    if tr.commands:
        axes[0].text(tr.commands[0][1], 28, "  hand-over: " + ", ".join(
            f"{name} ({t_c:.2f} s)" for _, t_c, name in tr.commands), fontsize=7)
    axes[0].set_ylabel("range / m")
    axes[0].legend(fontsize=7)
    axes[1].semilogy(sim.time, np.maximum(rel, 1e-4), lw=0.7)
    axes[1].axhline(0.5, color="r", lw=0.6)
    axes[1].set_ylabel("position δ / %")
    axes[2].plot(sim.time[u5], att_raw[u5].max(1), lw=0.6, label="per-frame P4P")
    axes[2].plot(sim.time[u5], att[u5].max(1), lw=0.8, label="tracker output")
    axes[2].axhline(1.0, color="r", lw=0.6)
    axes[2].set_ylabel("max |att err| / °\n(under 5 m)")
    axes[2].legend(fontsize=7)
    axes[-1].set_xlabel("time / s")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_dir / "approach.png", dpi=80)
    plt.close(fig)
    return {"samples": len(tr.time), "far": int(far.sum()), "near": int((~far).sum()),
            "commands": [(round(t_c, 3), name) for _, t_c, name in tr.commands],
            "rel_far_max": float(rel[far].max()), "rel_far_mean": float(rel[far].mean()),
            "rel_near_max": float(rel[~far].max()),
            "att_u5_max": att[u5].max(0).tolist(), "att_u5_raw_max": att_raw[u5].max(0).tolist(),
            "steps_before_at_after": steps(tr),
            "steps_without_fade": steps(track(st, TrackerConfig(fade=0))),
            "handover_samples": int(tr.handover.sum()),
            "quality": np.bincount(tr.quality, minlength=3).tolist()}


if __name__ == "__main__":
    if "--docs" in sys.argv:
        table, sweep, approach = make_docs()
        print(table)
        print()
        print(sweep)
        print()
        print(approach)
    else:
        print(run())
