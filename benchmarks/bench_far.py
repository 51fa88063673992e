"""Far-segment benchmarks and accuracy comparisons (``python benchmarks/run.py far``).

Speed: ``locate`` of 10⁶ points, peak location of 10⁵ lines of 2048 px, one
109-point calibration of four cameras, each against the obvious alternative; the far
chain (:func:`core.far.chain.locate_lines`: raw lines of four cameras → located LED)
as the session pipeline, replay and the live pipeline run it.
Accuracy: sub-pixel estimators on simulated signals of known centre; the four
calibration refinements over many simulated rigs (Table 1 / check points).

``python benchmarks/bench_far.py`` prints the same Markdown without touching
``docs/benchmarks.md``.
"""

from __future__ import annotations

import os

import numpy as np
from benchtime import best, best_wall
from scipy.optimize import curve_fit, least_squares

from core.far.chain import locate_lines
from core.far.linecal import REFINEMENTS, calibrate_rig
from core.far.linecam import locate
from core.far.peaks import ESTIMATORS, centre_bound, find_peaks, simulate_lines
from core.far.sim import FarConfig, make_rig, sample_points, simulate_far
from core.stats import position_stats


def _best(fn, repeat=3):
    """Best wall-clock time of ``repeat`` runs."""
    return best_wall(fn, repeat)


def _best2(fn, repeat=3):
    """Best (wall-clock, CPU) times of ``repeat`` runs (CPU time is what a shared,
    oversubscribed machine does not distort)."""
    t = best(fn, repeat)
    return t.wall_s, t.cpu_s


def _load() -> str:
    try:
        return f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    except OSError:
        return "load unknown"


def _verdict(rate_wall, rate_cpu, aim, unit) -> str:
    if rate_wall >= aim:
        return f"met ({rate_wall:,.0f} {unit}/s wall-clock)"
    if rate_cpu >= aim:
        return (f"met on CPU time ({rate_cpu:,.0f} {unit}/s); wall-clock {rate_wall:,.0f} {unit}/s "
                f"with the machine shared ({_load()})")
    return f"NOT met ({rate_wall:,.0f} {unit}/s wall, {rate_cpu:,.0f} {unit}/s CPU)"


def bench_locate(n=1_000_000) -> str:
    rig = make_rig(np.random.default_rng(0))
    base = sample_points(np.random.default_rng(1), rig, 20_000, FarConfig())
    P = np.tile(base, (n // len(base), 1))
    U = rig.project(P) + np.random.default_rng(2).normal(0, 0.1, P.shape[:1] + (4,))
    t_ml, c_ml = _best2(lambda: locate(rig, U, "ml"), 7)
    t_pa = _best(lambda: locate(rig, U, "paper"), 7)
    # the obvious alternative: scipy least_squares on the pixel residuals, one point at a time
    m = 300
    start = locate(rig, U[:m], "paper").points

    def per_point():
        for i in range(m):
            least_squares(lambda p, i=i: rig.project(p[None])[0] - U[i], start[i], method="lm")
    t_sp = _best(per_point, 1) * n / m
    return "\n".join([
        f"### `locate`: 3-D points from four line cameras, {n:,} points (one core)",
        "",
        "| method | time | points/s | vs posemeter ml |",
        "|---|---:|---:|---:|",
        f"| posemeter `ml` (eq. 5 + 1 Gauss–Newton step on pixels, batched) | {t_ml:.3f} s | "
        f"{n / t_ml:,.0f} | 1.0× |",
        f"| posemeter `paper` (eq. 5 least squares, batched) | {t_pa:.3f} s | {n / t_pa:,.0f} | "
        f"{t_pa / t_ml:.2f}× |",
        f"| `scipy.optimize.least_squares` per point (timed on {m}, scaled) | {t_sp:.1f} s | "
        f"{n / t_sp:,.0f} | {t_sp / t_ml:.0f}× |",
        "",
        f"Aim ≥ 1 000 000 points/s: {_verdict(n / t_ml, n / c_ml, 1e6, 'points')}.",
    ])


def bench_peaks(n=100_000) -> str:
    rng = np.random.default_rng(3)
    u = rng.uniform(20, 2027, n)
    S = simulate_lines(u, rng.uniform(1500, 3500, n), rng.uniform(1.6, 2.4, n), rng=rng)
    rows = []
    times = {}
    cpu_fit = None
    for e in ESTIMATORS:
        times[e], cpu = _best2(lambda e=e: find_peaks(S, e), 3)
        cpu_fit = cpu if e == "fit" else cpu_fit
        pk = find_peaks(S, e)
        rows.append((e, times[e], np.sqrt(np.mean((pk.u - u[pk.frame]) ** 2))))
    # the obvious alternative: argmax + scipy curve_fit of a Gaussian per line
    m = 400

    def gauss(x, a, mu, s, b):
        return a * np.exp(-0.5 * ((x - mu) / s) ** 2) + b

    def per_line():
        out = np.empty(m)
        for i in range(m):
            k = int(np.argmax(S[i]))
            x = np.arange(max(k - 5, 0), min(k + 6, S.shape[1]))
            p, _ = curve_fit(gauss, x, S[i, x].astype(float), p0=[S[i, k], k, 2.0, 60.0])
            out[i] = p[1]
        return out
    t_cf = _best(per_line, 1) * n / m
    cf_rms = np.sqrt(np.mean((per_line() - u[:m]) ** 2))
    lines = [f"### Peak location, {n:,} lines of 2048 px, uint16 (one core)", "",
             "| estimator | time | lines/s | RMS error / px | vs posemeter fit |",
             "|---|---:|---:|---:|---:|"]
    for e, t, r in rows:
        lines.append(f"| posemeter `{e}` | {t:.3f} s | {n / t:,.0f} | {r:.4f} | "
                     f"{t / times['fit']:.2f}× |")
    lines.append(f"| `np.argmax` + `scipy.optimize.curve_fit` per line (timed on {m}, scaled) | "
                 f"{t_cf:.1f} s | {n / t_cf:,.0f} | {cf_rms:.4f} | {t_cf / times['fit']:.0f}× |")
    lines += ["", f"Aim ≥ 50 000 lines/s (four cameras at 10 kHz need 40 000), with `fit`: "
                  f"{_verdict(n / times['fit'], n / cpu_fit, 5e4, 'lines')}."]
    return "\n".join(lines)


def bench_chain(cycles=1000) -> str:
    """The far chain on the simulated strobed track: frames/s and the error against truth."""
    sim = simulate_far(5, FarConfig(track_cycles=cycles))
    F = len(sim.track_frame)
    lines = {n: (np.arange(F), sim.signals[c]) for c, n in enumerate(sim.rig.names)}
    t, c = _best2(lambda: locate_lines(sim.rig, lines, F), 3)
    _, loc = locate_lines(sim.rig, lines, F)
    lit = np.isfinite(sim.track_true[:, 0])
    e = loc.points[lit] - sim.track_true[lit]
    rel = np.linalg.norm(e, axis=1) / np.linalg.norm(sim.track_true[lit], axis=1)
    return "\n".join([
        f"### Far chain: {F:,} frames of four 2048-px line cameras → located LED (one core)",
        "",
        "`core.far.chain.locate_lines` (`find_peaks` `fit` per camera, then `locate` `ml`) on "
        f"the simulated strobed track (34 m → 6 m, true rig): {t:.3f} s, {F / t:,.0f} frames/s; "
        f"{int(loc.ok.sum())} of {F} frames located ({int(lit.sum())} lit), "
        f"RMS error X/Y/Z {' / '.join(f'{x:.2f}' for x in np.sqrt(np.mean(e ** 2, 0)))} mm, "
        f"max {100 * rel.max():.3f} % of the range.",
        "",
        f"Aim ≥ 10 000 frames/s (the boards' 10 kHz): {_verdict(F / t, F / c, 1e4, 'frames')}.",
    ])
def saturated_table(n=3000, seed=21) -> str:
    """Peak location on clipped frames (12 bit), fit without the clipped samples against
    the centroid on the same frames and the Cramér–Rao bound; the same frames as
    float32 give the same answer."""
    lines = [f"### Saturated frames: {n:,} lines per row, 12-bit, LED σ 1.6–2.4 px", "",
             "| over full scale | e⁻/count, read noise | flagged | `fit` RMS / px | "
             "`centroid` RMS / px | Cramér–Rao bound / px | `fit`: uint16 vs float32 | "
             "saturated lines/s |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for over in ((1.2, 2.0), (2.0, 6.0)):
        for gain, rn in ((1.0, 3.0), (4.0, 1.0)):
            rng = np.random.default_rng(seed)
            u = rng.uniform(20, 2027, n)
            amp = rng.uniform(*over, n) * 4035
            width = rng.uniform(1.6, 2.4, n)
            S = simulate_lines(u, amp, width, gain=gain, read_noise=rn, rng=rng)
            t = _best(lambda S=S: find_peaks(S), 3)
            fit, cen = find_peaks(S), find_peaks(S, "centroid")
            f32 = find_peaks(S.astype(np.float32))
            rms = [np.sqrt(np.mean((pk.u - u[pk.frame]) ** 2)) for pk in (fit, cen)]
            bound = np.sqrt(np.mean(centre_bound(u, amp, width, gain, rn) ** 2))
            lines.append(f"| {over[0]}–{over[1]}× | {gain:g}, {rn:g} | "
                         f"{100 * fit.saturated.mean():.1f} % | {rms[0]:.4f} | {rms[1]:.4f} | "
                         f"{bound:.4f} | {np.max(np.abs(fit.u - f32.u)):.1e} px | "
                         f"{n / t:,.0f} |")
    lines += ["", "A clipped top is read from the signal (a run of equal samples at the "
              "frame's maximum), so integer and float copies of the same frames agree. "
              "Before (`core/far/peaks.py` of 366382f^ on these frames), saturation was "
              "read from the data type: the same frames as float32 were fitted through their "
              "clipped tops (0.16 px RMS at 1.2–2×, 1.41 px at 2–6×; up to 2.7 px apart from "
              "uint16), and uint16 frames were located by the plateau centroid (0.016/0.010 "
              "px at 1.2–2×, 0.079/0.078 px at 2–6×)."]
    return "\n".join(lines)


def bench_calibration() -> str:
    sim = simulate_far(0)
    lines = ["### One calibration: 4 cameras × 109 points (one core)", "",
             "| refinement | time |", "|---|---:|"]
    for m in REFINEMENTS:
        t = _best(lambda m=m: calibrate_rig(sim.intrinsics, sim.cal_ids, sim.cal_surveyed,
                                            sim.cal_u, m))
        lines.append(f"| `{m}`{' (default)' if m == 'plane' else ''} | {t * 1e3:.1f} ms |")
    lines += ["", "Aim < 0.5 s with the default refinement. The per-camera fits use "
                  "`scipy.optimize.least_squares` (LM); `joint` is a sparse trust-region "
                  "bundle adjustment over 20 camera and 327 point parameters."]
    return "\n".join(lines)


# --------------------------------------------------------------------------- accuracy


def estimator_table(n=4000, seed=7) -> str:
    """RMS error (px) of each estimator on simulated LED lines of known centre."""
    rng = np.random.default_rng(seed)
    lines = ["| amplitude / counts | LED σ / px | " + " | ".join(ESTIMATORS) + " |",
             "|---:|---:|" + "---:|" * len(ESTIMATORS)]
    for amp in (300.0, 1000.0, 2500.0):
        for w in (1.2, 2.0, 3.0):
            u = rng.uniform(20, 2027, n)
            S = simulate_lines(u, amp, w, rng=rng)
            cells = []
            for e in ESTIMATORS:
                pk = find_peaks(S, e)
                cells.append(f"{np.sqrt(np.mean((pk.u - u[pk.frame]) ** 2)):.4f}")
            lines.append(f"| {amp:.0f} | {w:.1f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def refinement_table(seeds=range(20), cfg: FarConfig | None = None) -> str:
    """Mean over simulated rigs of Table 1 (calibration points), the check points, and
    the error the calibration alone causes (exact pixels of 3000 random points)."""
    cfg = cfg or FarConfig()
    acc = {m: [] for m in REFINEMENTS}
    for s in seeds:
        sim = simulate_far(s, cfg)
        probe = sample_points(np.random.default_rng(1000 + s), sim.rig, 3000, cfg)
        exact_u = sim.rig.project(probe)
        for m in REFINEMENTS:
            cal = calibrate_rig(sim.intrinsics, sim.cal_ids, sim.cal_surveyed, sim.cal_u, m)
            loc = locate(cal.rig, sim.ver_u)
            v = position_stats(loc.points, sim.ver_surveyed)
            e = locate(cal.rig, exact_u).points - probe
            c = cal.stats
            acc[m].append([*c.rmse, 100 * c.delta_max, 100 * c.delta_mean, *v.rmse,
                           100 * v.delta_max, *np.sqrt(np.mean(e ** 2, axis=0))])
    lines = ["| refinement | cal RMSE X | Y | Z / mm | cal δ max / % | δ mean / % | "
             "check RMSE X | Y | Z / mm | check δ max / % | calibration-only error X | Y | "
             "Z / mm |",
             "|---|" + "---:|" * 12]
    best = min(REFINEMENTS, key=lambda m: np.mean(np.array(acc[m])[:, 7]))
    best_cal = min(REFINEMENTS, key=lambda m: np.mean(np.array(acc[m])[:, 11]))
    for m in REFINEMENTS:
        a = np.mean(np.array(acc[m]), axis=0)
        name = f"**{m}**" if m == best else m
        lines.append(f"| {name} | " + " | ".join(f"{x:.2f}" for x in a) + " |")
    return "\n".join(lines) + (f"\n\nBest on check points (RMSE Z): **{best}**; smallest "
                               f"calibration-only error (RMSE Z): **{best_cal}**.")


def accuracy() -> str:
    return "\n".join([
        "### Sub-pixel estimators: RMS error / px (4000 simulated lines per cell)", "",
        estimator_table(), "",
        "### Calibration refinements, mean over 20 simulated rigs (seeds 0–19)", "",
        "Intrinsics with their own calibration error (default simulator):", "",
        refinement_table(range(20)), "",
        "Exact intrinsics (pixel + survey noise only):", "",
        refinement_table(range(20), FarConfig(intrinsic_error=(0.0, 0.0, 0.0), track_cycles=1)),
    ])


def run() -> str:
    return "\n\n".join(["## Far segment (System B)", bench_locate(), bench_peaks(),
                        bench_chain(), saturated_table(), bench_calibration(), accuracy()])


if __name__ == "__main__":
    print(run())
