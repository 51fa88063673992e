"""The input set ``simulate segmented`` writes (read back by ``track``, and by ``locate``
and ``pose`` on their own)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.io.fileio import write_json, write_table
from core.near.files import target_json


def write_segmented_simulation(sim, d: Path) -> list[str]:
    """Write a :class:`core.segmented.sim.SegmentedSimulation` as input files for
    ``track`` (and ``locate`` / ``pose`` on their own)."""
    deg = np.degrees
    write_json(d / "rig.json", sim.rig.as_dict())
    write_json(d / "rig_true.json", sim.rig_true.as_dict())
    write_json(d / "camera.json", sim.camera.as_json())
    write_json(d / "target.json", target_json(sim.inner))
    write_json(d / "outer.json", target_json(sim.outer))
    M, C = sim.line_u.shape
    seen = np.isfinite(sim.line_u)
    j, c = np.nonzero(seen)
    ids = np.char.add("L", sim.line_counter.astype(str))
    led_names = np.array(sim.outer.names + ("",))[np.where(sim.line_led >= 0, sim.line_led, 4)]
    write_table(d / "far_obs.csv", {"id": ids[j], "camera": np.array(sim.rig.names)[c],
                                    "u": sim.line_u[j, c], "t": sim.line_time[j],
                                    "counter": sim.line_counter[j]})
    write_table(d / "far_frames.csv", {"counter": sim.line_counter, "t": sim.line_time})
    lit = sim.line_led >= 0
    write_table(d / "far_truth.csv", {"id": ids[lit], "t": sim.line_time[lit],
                                      "led": led_names[lit],
                                      "X": sim.line_truth[lit, 0], "Y": sim.line_truth[lit, 1],
                                      "Z": sim.line_truth[lit, 2]})
    N, n = sim.near_uv.shape[:2]
    ok = np.all(np.isfinite(sim.near_uv), -1).ravel()
    write_table(d / "obs.csv", {"frame": np.repeat(np.arange(N), n)[ok],
                                "point": np.tile(np.array(sim.inner.names), N)[ok],
                                "u": sim.near_uv[..., 0].ravel()[ok],
                                "v": sim.near_uv[..., 1].ravel()[ok],
                                "t": np.repeat(sim.time, n)[ok]})
    write_table(d / "truth.csv", {"frame": np.arange(N), "t": sim.time,
                                  **sim.pose.columns(degrees=True)})
    write_table(d / "tilt.csv", {"t": sim.tilt_time, "pitch": deg(sim.tilt[:, 0]),
                                 "roll": deg(sim.tilt[:, 1])},
                comments=[f"tilt sensor: zero offset pitch {deg(sim.tilt_offset[0]):.4f} deg, "
                          f"roll {deg(sim.tilt_offset[1]):.4f} deg (truth)"])
    write_json(d / "sim.json", {"kind": "segmented-simulation", "line_sigma_px": sim.line_sigma_px,
                                "centroid_sigma_px": sim.centroid_sigma_px,
                                "both_rings_always_lit": True})
    return ["rig.json", "rig_true.json", "camera.json", "target.json", "outer.json",
            "far_obs.csv", "far_frames.csv", "far_truth.csv", "obs.csv", "truth.csv", "tilt.csv",
            "sim.json"]

