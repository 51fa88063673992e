"""Laser spots in 1280×1024 wall-camera frames (``core.system_a.spots``): the tracker once
the spots are found against the obvious alternative (full-frame threshold + connected
components + centroid, OpenCV) and the least-squares reference fit; the renderer the
wall-camera twins use.  CPU time of this process (one core, OpenCV on one thread)."""

from __future__ import annotations

import os
import time

import numpy as np
from benchtime import best_cpu


def _cpu(fn, repeat: int = 2) -> float:
    return best_cpu(fn, repeat)


def run() -> str:
    import cv2

    load0 = os.getloadavg()[0]

    from core.system_a.gaussfit import reference_fit
    from core.system_a.render import WallLook, WallRenderer, beam_spots, wall_marks
    from core.system_a.sim import BeamsRigConfig, simulate_beams
    from core.system_a.spots import SpotTracker, estimate_noise

    cv2.setNumThreads(1)
    n_warm, n = 60, 300
    sim = simulate_beams(0, BeamsRigConfig(n_samples=n_warm + n))
    rows = ["## System A: laser spots in wall-camera frames\n",
            f"1280×1024 frames of the simulated sweep (wall 1, textured and unevenly lit, "
            f"nine feature marks, plumb line and string, one saturated and one unsaturated "
            f"spot); {n} frames after {n_warm} of warm-up (the wall learned); CPU time of one "
            "process, OpenCV on one thread, best of 2.\n",
            "| bits | method | ms per frame | frames/s | vs posemeter tracker |",
            "|---|---|---:|---:|---:|"]
    aims, render_rows = [], []
    for bits in (8, 12):
        w = sim.walls[0]
        r = WallRenderer(w.camera, wall_marks(w), WallLook(bits=bits), seed=0)
        tr = beam_spots(sim, 0)
        frames = r.render_sequence(tr.uv, tr.cov, tr.peak)
        buf = np.empty_like(frames[0])
        t_render = _cpu(lambda r=r, tr=tr, buf=buf: [
            r.render(i, tr.uv[i], tr.cov[i], tr.peak[i], out=buf) for i in range(n)]) / n
        # as the twin renders: into a ring of 8 slots (a multiple of the 8-frame bank), only
        # the spots' rectangles of the frame a slot held restored from the bank
        ring = np.empty((8,) + frames.shape[1:], frames.dtype)

        def into_ring(r=r, tr=tr, ring=ring):
            held = {}
            for i in range(n):
                r.render(i, tr.uv[i], tr.cov[i], tr.peak[i], out=ring[i % 8], held=held.get(i % 8))
                held[i % 8] = r.drawn
        render_rows.append((bits, t_render, _cpu(into_ring) / n))

        def tracker(tr=tr, frames=frames):
            T = SpotTracker({s: tr.uv[0, j] for j, s in enumerate(tr.spots)})
            for f in frames[:n_warm]:
                T.update(f)
            t0 = time.process_time()
            for f in frames[n_warm:]:
                T.update(f)
            return (time.process_time() - t0) / n, T
        res = [tracker() for _ in range(2)]
        t_track = min(x[0] for x in res)
        assert res[0][1].full_searches == 0

        noise = estimate_noise(frames[0])

        def threshold_cc(frames=frames, noise=noise):
            for f in frames[n_warm:]:
                T = float(np.percentile(f[::4, ::4], 99.9)) + 6 * noise
                fl = f.astype(np.float32)
                k, lab, st, _ = cv2.connectedComponentsWithStats((fl > T).astype(np.uint8),
                                                                 connectivity=8)
                for c in range(1, k):
                    x, y, ww, hh, a = st[c]
                    if a < 12:
                        continue
                    win = np.where(lab[y:y + hh, x:x + ww] == c, fl[y:y + hh, x:x + ww] - T, 0)
                    s = win.sum()
                    (win.sum(0) @ np.arange(ww)) / s, (win.sum(1) @ np.arange(hh)) / s
        t_cc = _cpu(threshold_cc) / n

        def full_search(tr=tr, frames=frames):
            T = SpotTracker({s: tr.uv[0, j] for j, s in enumerate(tr.spots)})
            T.update(frames[0])
            t0 = time.process_time()
            for f in frames[n_warm:n_warm + 20]:
                T.states[0].lost = T.states[1].lost = True
                T.update(f)
            return (time.process_time() - t0) / 20
        t_full = min(full_search() for _ in range(2))

        fs = r.look.full_scale
        m = 40

        def reference(tr=tr, frames=frames, fs=fs, m=m):
            for i in range(n_warm, n_warm + m):
                for j in range(2):
                    cu, cv = np.round(tr.uv[i, j]).astype(int)
                    z = frames[i][cv - 12:cv + 13, cu - 12:cu + 13].astype(float)
                    b0 = float(np.median(z[0]))
                    reference_fit(z, (z < fs).astype(float), (0, 0, z.max() - b0, 2.5, 2.5, 0, b0))
        t_ref = _cpu(reference, 1) / m
        for name, t in (("posemeter tracker (window search, batched LM, learned wall)", t_track),
                        ("full-frame threshold + connected components + centroid (OpenCV)", t_cc),
                        ("posemeter tracker, full-frame search every frame (after a loss)", t_full),
                        ("least-squares reference fit of both spots (scipy, converged)", t_ref)):
            rows.append(f"| {bits} | {name} | {1e3 * t:.2f} | {1 / t:,.0f} | {t / t_track:.1f}× |")
        aims.append((bits, 1 / t_track))
    rows.append("")
    rows += [f"Aim ≥ 250 frames/s per camera once found, {b}-bit: "
             f"{'met' if fps >= 250 else 'NOT met'} ({fps:,.0f}/s)." for b, fps in aims]
    rows.append("\n### Wall renderer (the wall-camera twins)\n")
    rows.append("| bits | ms per 1280×1024 frame: copy of a noise-bank frame + 2 spot patches | "
                "frame pairs/s | ms per frame into a reused ring slot (the twin: only the "
                "last spots restored) | frame pairs/s | vs the copy |")
    rows.append("|---|---:|---:|---:|---:|---:|")
    for b, t, th in render_rows:
        rows.append(f"| {b} | {1e3 * t:.2f} | {1 / (2 * t):,.0f} | {1e3 * th:.3f} | "
                    f"{1 / (2 * th):,.0f} | {t / th:.1f}× |")
    rows.append(f"\nMachine load average (1 min) {load0:.1f} at the start, "
                f"{os.getloadavg()[0]:.1f} at the end ({os.cpu_count()} cores shared with other "
                "jobs: CPU times rise with the load through shared caches).")
    return "\n".join(rows)
