#!/usr/bin/env python3
"""Accuracy of the nine-point wizard's click refinement on realistic wall frames.

    python tools/wallclick_accuracy.py [N_SEEDS] [--clicks K] [--offset PX]

For N_SEEDS (default 20) simulated System A rigs (``core.system_a.sim.simulate_beams``)
and both walls, a live frame as the wall-camera twin renders it (``core.system_a.render``
``grabbed_frame``, the look of ``devices.wallcam.wall_renderer``: textured, lamp-lit 8-bit
wall with the nine feature marks, the plumb-line and string dots and lines, read noise
2 DN, the two laser spots of a sample of the sweep that stay clear of the marks).  The
operator's clicks: each feature's true centre moved by up to ``--offset`` px (default 3) per coordinate,
``--clicks`` (default 5) click sets per wall.  Each click goes through the wizard's
:func:`app.wallcal_model.mark_test` (refinement + refusal); the refined pixels with the
wall's survey are calibrated through :func:`core.system_a.chain.calibrate_wall` (as the
wizard's Calibrate) and judged on the wall's 95 check points.

Prints: refinement error RMS per coordinate (u / v) and its largest, clicks refused, and
the check-point RMS / max (mm) of the model the chain chose — for the refined clicks and
for the exact feature centres (the floor: survey noise, cross-ratio ``k1``).  Used for
docs/system_a.md.  ``--method centroid`` measures the earlier window-centroid refinement.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def _calibrator(w, calibrate_wall, Features, parse_lines):
    """Pixels of the nine features → (check RMS, check max) mm of the model chosen."""
    lines = tuple(parse_lines(s) for s in w.feature_lines)
    ids = np.asarray(w.feature_ids)

    def cal(uv):
        c = calibrate_wall(Features(ids, uv, w.feature_xy, lines), w.camera.image_size,
                           check=(w.check_uv, w.check_xy))
        m = c.record["methods"][c.record["mapping"]]["check"]
        return m["rms_mm"], m["max_mm"]
    return cal


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("seeds", nargs="?", type=int, default=20)
    ap.add_argument("--clicks", type=int, default=5)
    ap.add_argument("--offset", type=float, default=3.0)
    ap.add_argument("--method", choices=("fit", "centroid"), default="fit")
    a = ap.parse_args(argv)

    import app.wallimage as wi_mod
    from app.wallcal_model import mark_test
    from core.system_a.chain import calibrate_wall
    from core.system_a.planecal import Features, parse_lines
    from core.system_a.render import grabbed_frame
    from core.system_a.sim import simulate_beams

    if a.method == "centroid":
        wi_mod.refine_click = wi_mod.refine_centroid
    t0 = time.perf_counter()
    errs, refused, chk, chk_floor = [], 0, [], []
    for seed in range(a.seeds):
        sim = simulate_beams(seed)
        rng = np.random.default_rng(1000 + seed)
        for wi, w in enumerate(sim.walls):
            img, truth = grabbed_frame(sim, wi, seed, rng)
            cal = _calibrator(w, calibrate_wall, Features, parse_lines)
            chk_floor.append(cal(truth))
            for _ in range(a.clicks):
                clicks = truth + rng.uniform(-a.offset, a.offset, truth.shape)
                uv = np.empty_like(truth)
                ref = None
                for i, (u, v) in enumerate(clicks):
                    mk = mark_test(img, u, v, reference_amplitude=ref)
                    if mk.refused:
                        refused += 1
                    uv[i] = mk.u, mk.v
                    ref = mk.amplitude if ref is None else ref
                errs.append(uv - truth)
                chk.append(cal(uv))
    e = np.concatenate(errs)
    chk, chk_floor = np.array(chk), np.array(chk_floor)
    rms = np.sqrt(np.mean(e ** 2, 0))
    print(f"## Wizard click refinement ({a.method}), {a.seeds} rigs × 2 walls × {a.clicks} "
          f"click sets, clicks within ±{a.offset:g} px  ({time.perf_counter() - t0:.0f} s)")
    print()
    print("| | u | v |")
    print("|---|---:|---:|")
    print(f"| refinement error RMS (px) | {rms[0]:.3f} | {rms[1]:.3f} |")
    print(f"| largest (px) | {np.abs(e[:, 0]).max():.3f} | {np.abs(e[:, 1]).max():.3f} |")
    print()
    print(f"clicks refused: {refused} of {len(e)}")
    print()
    print("| features | check RMS median (mm) | check RMS worst | check max median | "
          "check max worst |")
    print("|---|---:|---:|---:|---:|")
    for name, c in (("refined clicks", chk), ("exact centres (floor)", chk_floor)):
        print(f"| {name} | {np.median(c[:, 0]):.2f} | {c[:, 0].max():.2f} | "
              f"{np.median(c[:, 1]):.2f} | {c[:, 1].max():.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
