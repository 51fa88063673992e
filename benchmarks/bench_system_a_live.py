"""System A live: the highest wall-camera rate this machine carries with nothing lost.

    python benchmarks/run.py system_a_live        # ~1 min; POSEMETER_LIVE_S sets the run length

Runs ``posemeter acquire`` on the built-in simulated System A rig
(``resources/rig_system_a.json``: two 1280×1024 wall-camera twins on one trigger, the
turntable twin on a pty at 200 Hz, the spot pipeline, the session recorder) at several
frame rates and counts every loss: frames the cameras' capture buffers lost
(``missing``), frames the engine's rings dropped, frame pairs left incomplete,
shared-memory slots reused before the pipeline was done (``overwritten``), pipeline
batches dropped.  The machine's load average (``uptime``) is given beside each run:
the machine is shared.  Also: the cost per frame of the twin's render into its
shared-memory slot, against rendering into a fresh array and copying it (what a
frame moved by value costs).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RATES = (25, 50, 75, 100)


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _acquire(fps: int, seconds: float, tmp: Path) -> dict:
    from devices.rigconfig import SYSTEM_A_RIG
    raw = json.loads(SYSTEM_A_RIG.read_text())
    for c in raw["beams"]["cameras"].values():
        c["calibration"] = str((SYSTEM_A_RIG.parent / c["calibration"]).resolve())
    for n in ("wall1", "wall2"):
        raw["devices"][n]["fps"] = fps
    rig = tmp / f"rig_{fps}.json"
    rig.write_text(json.dumps(raw))
    out = tmp / f"run_{fps}"
    load0 = _load()
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "app.cli", "acquire", str(rig), "--seconds",
                        str(seconds), "-o", str(out)], cwd=ROOT, capture_output=True, text=True,
                       timeout=600)
    if r.returncode != 0:
        raise RuntimeError(r.stderr)
    s = json.loads((out / "acquisition.json").read_text())
    s["_load"] = (load0, _load())
    s["_wall_s"] = time.perf_counter() - t0
    return s


def _losses(s: dict) -> dict:
    d = s["devices"]
    eng = d["engine"]
    b = s["beams"] or {}
    return {
        "delivered": min(d[n]["delivered"] for n in ("wall1", "wall2")),
        "missing": sum(d[n].get("missing", 0) for n in ("wall1", "wall2")),
        "ring": sum(d[n].get("ring_dropped", 0) for n in ("wall1", "wall2", "turntable")),
        "incomplete": eng.get("incomplete_sets", 0),
        "overwritten": b.get("overwritten", 0),
        "batches": sum(v for k, v in eng.items() if k.endswith("dropped_batches")),
        "solved": b.get("solved", 0),
        "tt_missing": d["turntable"].get("missing", 0) + d["turntable"].get("timeouts", 0),
    }


def _render_cost() -> tuple[float, float, float]:
    """ms per frame: the twin's render into its slot; handing the frame on as a view; as a
    copy (what moving a 1.3 MB frame by value costs each consumer)."""
    from devices.scene_beams import BeamsScene
    from devices.wallcam import SimWallCamera
    ep = time.time()
    cam = SimWallCamera("wall1", scene=BeamsScene(0, t0=ep), epoch=ep)
    cam.open()
    n = 300
    t0 = time.perf_counter()
    frames = [cam.render(k, ep + k / 100) for k in range(n)]
    render = (time.perf_counter() - t0) / n
    t0 = time.perf_counter()
    views = [np.asarray(f) for f in frames]
    view = (time.perf_counter() - t0) / n
    t0 = time.perf_counter()
    copies = [np.array(f) for f in frames[:100]]
    copy = (time.perf_counter() - t0) / 100
    del frames, views, copies
    cam.release()
    return render * 1e3, view * 1e3, copy * 1e3


def run() -> str:
    seconds = float(os.environ.get("POSEMETER_LIVE_S", "8"))
    rows, carried = [], None
    with tempfile.TemporaryDirectory() as d:
        for fps in RATES:
            s = _acquire(fps, seconds, Path(d))
            lo = _losses(s)
            lost = lo["missing"] + lo["ring"] + lo["incomplete"] + lo["overwritten"] + lo["batches"]
            if lost == 0:
                carried = fps
            rows.append(f"| {fps} | {lo['delivered']} | {lo['missing']} | {lo['ring']} | "
                        f"{lo['incomplete']} | {lo['overwritten']} | {lo['batches']} | "
                        f"{lo['solved']} | {lo['tt_missing']} | {s['_load'][0]} → {s['_load'][1]} |")
    render_ms, view_ms, copy_ms = _render_cost()
    return "\n".join([
        "## System A live: two wall cameras + turntable through the engine",
        "",
        f"`posemeter acquire` on the simulated System A rig for {seconds:g} s per rate "
        "(2 × 1280×1024 uint8 at the given rate, turntable 200 Hz on a pty, spot pipeline "
        "on its own thread, session recorder with one image pair per 100 frames). Losses "
        "per run, both cameras together:",
        "",
        "| fps | pairs delivered | missing (capture buffers) | ring dropped | incomplete pairs "
        "| slots overwritten | pipeline batches dropped | attitudes solved | turntable lost | "
        "load avg 1/5/15 min (start → end) |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
        *rows,
        "",
        f"Highest rate carried with nothing lost in this run: **{carried or 'none'} fps** "
        "(the goal is 100 fps, the paper's high-speed cameras). On 2 cores a load average "
        "above ~2 means other work competes with the twins' clocks and the pipeline; "
        "the losses are then counted, never silent. The simulated rig's default "
        "(`resources/rig_system_a.json`) is 50 fps: below that limit, with a margin for the "
        "shared machine's swings in load.",
        "",
        f"Render of one frame by the twin into its shared-memory slot (wall + noise bank + two "
        f"spot patches): **{render_ms:.2f} ms**. Handing a frame on: as a view of the slot "
        f"{view_ms * 1e3:.1f} µs; as a copy {copy_ms:.2f} ms "
        f"({copy_ms / max(view_ms, 1e-9):.0f}× the view), per frame and per consumer — at "
        f"2 × 100 fps a copy per consumer would cost {0.2 * copy_ms * 100:.0f} % of a core.",
    ])


if __name__ == "__main__":
    print(run())
