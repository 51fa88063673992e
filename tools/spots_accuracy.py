#!/usr/bin/env python3
"""Accuracy of laser-spot centres on rendered wall frames with known truth.

    python tools/spots_accuracy.py [N_FRAMES]

For both walls of the simulated rig (seed 0, ``core.system_a.render``), N_FRAMES
(default 200) frames of the attitude sweep per wall and per look, the spot centres of:

* posemeter's tracker (``core.system_a.spots``: window search, LM fit of a rotated
  elliptical Gaussian + tilted plane on the flat-fielded window of the learned wall),
  as ``detect spots`` runs it (two passes) and live (one pass; also from frame 60 on);
* the same tracker without the learned wall (LM on the raw window);
* the reference: least squares of a rotated elliptical Gaussian on a tilted-plane
  background, saturated pixels left out, to convergence (``gaussfit.reference_fit``,
  scipy), on the raw window around the true spot;
* the obvious alternative: full-frame threshold + connected components (OpenCV) +
  intensity-weighted centroid above the threshold.

Prints Markdown: RMS error per coordinate (u / v, px) for saturated and unsaturated
spots, and the fraction of spots found.  Used for docs/system_a.md.
"""

from __future__ import annotations

import sys
import time

import cv2
import numpy as np

from core.system_a.gaussfit import reference_fit
from core.system_a.render import WallLook, render_wall_run
from core.system_a.sim import BeamsRigConfig, simulate_beams
from core.system_a.spots import SpotParams, estimate_noise, track_spots

LOOKS = {
    "textured wall (5 % grain, 4 % blotches), 8-bit": WallLook(bits=8),
    "textured wall, 12-bit": WallLook(bits=12),
    "light texture (2 %, 2 %), 8-bit": WallLook(bits=8, texture=0.02, blotches=0.02),
    "smooth wall (1 %, 1 %), 8-bit": WallLook(bits=8, texture=0.01, blotches=0.01),
}


def tracker_uv(frames, tr, static: bool, passes: int = 1) -> np.ndarray:
    start = {s: tr.uv[0, j] + [12.0, -15.0] for j, s in enumerate(tr.spots)}
    dets = track_spots(frames, start, SpotParams(static_wall=static), passes=passes)
    return np.array([d.uv for d in dets])


def reference_uv(frames, tr, fs) -> np.ndarray:
    out = np.full(tr.uv.shape, np.nan)
    for i, f in enumerate(frames):
        for j in range(tr.uv.shape[1]):
            smax = np.sqrt(np.linalg.eigvalsh(tr.cov[i, j])[-1])
            h = int(np.clip(np.ceil(3.5 * smax), 7, 24))
            cu, cv = np.round(tr.uv[i, j]).astype(int)
            z = f[cv - h:cv + h + 1, cu - h:cu + h + 1].astype(float)
            w = (z < fs).astype(float)
            b0 = float(np.median(np.r_[z[0], z[-1], z[:, 0], z[:, -1]]))
            q = reference_fit(z, w, (0.0, 0.0, z.max() - b0, 2.5, 2.5, 0.0, b0))
            out[i, j] = (cu + q[0], cv + q[1])
    return out


def threshold_uv(frames, tr, min_area: int = 12) -> np.ndarray:
    out = np.full(tr.uv.shape, np.nan)
    noise = estimate_noise(frames[0])
    for i, f in enumerate(frames):
        T = float(np.percentile(f[::4, ::4], 99.9)) + 6 * noise
        fl = f.astype(np.float32)
        n, lab, st, _ = cv2.connectedComponentsWithStats((fl > T).astype(np.uint8), connectivity=8)
        cs = []
        for k in range(1, n):
            x, y, w, h, a = st[k]
            if a < min_area:
                continue
            win = np.where(lab[y:y + h, x:x + w] == k, fl[y:y + h, x:x + w] - T, 0)
            s = win.sum()
            cs.append((x + (win.sum(0) @ np.arange(w)) / s, y + (win.sum(1) @ np.arange(h)) / s))
        if cs:
            cs = np.array(cs)
            for j in range(tr.uv.shape[1]):
                d = np.hypot(*(cs - tr.uv[i, j]).T)
                if d.min() < 5:
                    out[i, j] = cs[np.argmin(d)]
    return out


def main(argv) -> int:
    n = int(argv[0]) if argv else 200
    cv2.setNumThreads(1)
    sim = simulate_beams(0, BeamsRigConfig(n_samples=n))
    print(f"{n} frames per wall, 2 walls, 2 spots per wall (seed 0); RMS error u / v in px\n")
    print("| look | method | saturated spots | unsaturated spots | found |")
    print("|---|---|---:|---:|---:|")
    t_ref = []
    for name, look in LOOKS.items():
        errs = {k: [] for k in ("batch", "tracker", "steady", "plain", "reference", "threshold")}
        for wi in (0, 1):
            frames, tr, _ = render_wall_run(sim, wi, look)
            errs["batch"].append(tracker_uv(frames, tr, True, passes=2) - tr.uv)
            e = tracker_uv(frames, tr, True) - tr.uv
            errs["tracker"].append(e)
            errs["steady"].append(e[60:])
            errs["plain"].append(tracker_uv(frames, tr, False) - tr.uv)
            t0 = time.process_time()
            errs["reference"].append(reference_uv(frames, tr, look.full_scale) - tr.uv)
            t_ref.append((time.process_time() - t0) / tr.uv[:, :, 0].size)
            errs["threshold"].append(threshold_uv(frames, tr) - tr.uv)
        labels = {"batch": "`detect spots` (two passes: the wall learned first)",
                  "tracker": "live tracker (one pass, learns the wall as it goes)",
                  "steady": "live tracker, frames 60 and later",
                  "plain": "posemeter tracker, no learned wall",
                  "reference": "reference LS fit (Gaussian + plane, scipy, converged)",
                  "threshold": "threshold + connected components + centroid"}
        for k, e in errs.items():
            e = np.concatenate(e)                       # (2n, 2 spots, 2)
            cells = []
            for j in (0, 1):                            # beam line 1 spots saturate
                r = np.sqrt(np.nanmean(e[:, j] ** 2, axis=0))
                cells.append(f"{r[0]:.3f} / {r[1]:.3f}")
            found = np.mean(np.isfinite(e[..., 0]))
            print(f"| {name} | {labels[k]} | {cells[0]} | {cells[1]} | {found:.3f} |")
    print(f"\nReference fit: {1e3 * np.mean(t_ref):.1f} ms per spot (CPU).")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
