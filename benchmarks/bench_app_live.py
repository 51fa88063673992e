"""The live path of the application: ``python -m app.measure`` on the simulated rigs.

    python benchmarks/run.py app_live      # POSEMETER_APP_BENCH_S sets the run length (20 s)

Runs ``python -m app.measure RIG --seconds S`` (offscreen window, Start, S seconds)
on the default System B rig with the acquisition in the GUI process (``--inprocess``,
the application before issue 13) and in the worker process (now), then the near rig
and — when the window opens it — the System A rig, each in the worker.  Reports the
measure line (skipped batches, latency device time → painted, display fps, GUI stalls)
with the CPU of the GUI process, the worker and the twins' own process, and the
machine's load average: the machine is shared, so the load says how much of the CPU
the application had.  Then a short profiled run of each (``--profile``): the top
entries by own time.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LINE = re.compile(r"measure: skipped (\d+), latency median (\S+) ms, p99 (\S+) ms, "
                  r"display (\S+) fps, stalls (\d+)")


def _measure(args: list[str], seconds: float) -> dict:
    env = {**os.environ, "QT_QPA_PLATFORM": "offscreen", "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-m", "app.measure", *args, "--seconds", str(seconds)],
                       cwd=ROOT, capture_output=True, text=True, timeout=900, env=env)
    out = r.stdout
    m = LINE.search(out)
    if r.returncode != 0 or m is None:
        return {"error": (r.stderr or out).strip().splitlines()[-1:] or ["no output"]}
    d = {"skipped": int(m.group(1)), "median": m.group(2), "p99": m.group(3),
         "fps": m.group(4), "stalls": int(m.group(5)), "out": out}
    cpu = re.search(r"CPU: GUI process (\S+) s \((\d+) %[^,]*(?:, worker process (\S+) s "
                    r"\((\d+) %[^,]*)?(?:, twins' process (\S+) s \((\d+) %)?", out)
    d["cpu"] = cpu.groups() if cpu else ()
    load = re.search(r"load average \(1/5/15 min\): (.*)", out)
    d["load"] = load.group(1) if load else ""
    sk = re.search(r"pipeline batches skipped: \d+ \((\d+) items\)", out)
    d["items"] = sk.group(1) if sk else "?"
    return d


#: functions that wait (for bytes, a lock, a timer): they fill a wall-time profile of
#: threads that mostly wait, and say nothing about where the CPU goes
WAITS = ("select.select", "'acquire' of '_thread.lock'", "time.sleep", "posix.read",
         "'recv' of '_socket.socket'", "'__enter__' of '_thread.lock'", "select.poll",
         "'readline' of '_io", "'poll' of 'select.poll'", "'wait' of", "processEvents")


def _profile_top(text: str, n: int = 10) -> list[str]:
    """The first ``n`` rows of a printed pstats table, waits left out."""
    rows, on = [], False
    for line in text.splitlines():
        if line.strip().startswith("ncalls"):
            on = True
            rows.append(line.rstrip())
            continue
        if on:
            if not line.strip():
                break
            if any(w in line for w in WAITS):
                continue
            rows.append(line.rstrip().replace(str(ROOT) + "/", ""))
            if len(rows) == n + 1:
                break
    return rows


def _system_a_rig(fps: int) -> str:
    """The System A rig with both wall cameras at ``fps`` (a temporary file, absolute
    calibration paths)."""
    import json

    from devices.rigconfig import SYSTEM_A_RIG
    raw = json.loads(SYSTEM_A_RIG.read_text())
    for c in raw["beams"]["cameras"].values():
        c["calibration"] = str((SYSTEM_A_RIG.parent / c["calibration"]).resolve())
    for d in raw["devices"].values():
        if d.get("type") == "wallcam":
            d["fps"] = fps
    p = Path(tempfile.gettempdir()) / f"posemeter_bench_rig_system_a_{fps}.json"
    p.write_text(json.dumps(raw))
    return str(p)


def _acquire_peaks(seconds: float) -> dict:
    """Headless ``posemeter acquire`` with the four boards at 10 kHz in peak mode."""
    import json
    rig = json.loads((ROOT / "resources" / "rig_simulated.json").read_text())
    for d in rig["devices"].values():
        if d["type"] == "linecam":
            d["mode"], d["line_rate_hz"] = "peaks", 10000
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "rig_peaks.json"
        p.write_text(json.dumps(rig))
        load0 = " ".join(f"{x:.2f}" for x in os.getloadavg())
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        r = subprocess.run([sys.executable, "-m", "app.cli", "acquire", str(p), "--seconds",
                            str(seconds), "-o", str(Path(tmp) / "out")], cwd=ROOT,
                           capture_output=True, text=True, timeout=900, env=env)
        if r.returncode != 0:
            return {"error": r.stderr.strip().splitlines()[-1:]}
        a = json.loads((Path(tmp) / "out" / "acquisition.json").read_text())
        rep = subprocess.run([sys.executable, "-m", "app.cli", "report",
                              str(Path(tmp) / "out" / "session.h5")], cwd=ROOT,
                             capture_output=True, text=True, timeout=300, env=env).stdout
    a["_load"] = (load0, " ".join(f"{x:.2f}" for x in os.getloadavg()))
    a["_report_streams"] = [ln for ln in rep.splitlines() if ln.startswith("streams/")]
    return a


def _peaks_section(a: dict, seconds: float) -> list[str]:
    if "error" in a:
        return [f"Headless peak mode failed: {' '.join(a['error'])}", ""]
    dev = a["devices"]
    boards = [n for n in ("1L", "1R", "2L", "2R") if n in dev]
    eng = dev.get("engine", {})
    drop = sum(int(v) for k, v in eng.items() if k.endswith(".dropped_items"))
    lines = [f"### Headless `posemeter acquire`, 4 boards × 10 kHz in peak mode, {seconds:g} s",
             "", "| device | delivered | missing | ring dropped |", "|---|---:|---:|---:|"]
    for n in boards + [k for k in ("tilt", "area") if k in dev]:
        c = dev[n]
        lines.append(f"| {n} | {c.get('delivered', 0)} | {c.get('missing', 0)} | "
                     f"{c.get('ring_dropped', 0)} |")
    lat = a.get("latency", {})
    far = a.get("far") or {}
    lines += ["", f"Far pipeline: {far.get('sets', 0)} aligned sets, {far.get('located', 0)} "
              f"located, items dropped {drop}. Frame latency device → subscriber: median "
              f"{lat.get('median_ms', float('nan')):.1f} ms, p99 "
              f"{lat.get('p99_ms', float('nan')):.1f} ms. Load average {a['_load'][0]} → "
              f"{a['_load'][1]}. `posemeter report` on the session (the camera's images are "
              "thinned by design, every 6th):", "", "```", *a["_report_streams"], "```", ""]
    return lines


def run() -> str:
    seconds = float(os.environ.get("POSEMETER_APP_BENCH_S", "20"))
    rigs = [("default System B rig, in the GUI process (before)", ["--inprocess"]),
            ("default System B rig, worker process", []),
            ("near rig (`app_rig_near.json`), in the GUI process (before)",
             ["resources/app_rig_near.json", "--inprocess"]),
            ("near rig (`app_rig_near.json`), worker process",
             ["resources/app_rig_near.json"]),
            ("System A rig (`rig_system_a.json`), worker process",
             ["resources/rig_system_a.json"])]
    rigs.append(("System A rig, wall cameras at 100 fps, worker process", [_system_a_rig(100)]))
    rows = []
    for name, args in rigs:
        d = _measure(args, seconds)
        rows.append((name, args, d))
    lines = [f"## Live path: `python -m app.measure`, {seconds:g} s per run",
             "",
             "Offscreen window, Start, then the whole run measured. Latency: device time "
             "stamp of every dashboard sample → the paint of the position plot that first "
             "showed it. Display: paints of that plot per second. Stalls: GUI event-loop "
             "stalls over 50 ms. Skipped: pipeline batches dropped (items in them). CPU: "
             "seconds of CPU per wall second (% of one core). The machine has 2 cores and "
             "is shared: the load average (1 min, start → end) says how much of them the "
             "run had.",
             "",
             "| run | skipped (items) | latency median / p99 (ms) | display fps | stalls > 50 ms "
             "| CPU GUI / worker / twins' process | load avg |",
             "|---|---:|---:|---:|---:|---|---|"]
    for name, _args, d in rows:
        if "error" in d:
            lines.append(f"| {name} | — | failed: {' '.join(d['error'])[:120]} | | | | |")
            continue
        c = list(d["cpu"]) + [None] * 6
        cpu = f"{c[1]} %" + (f" / {c[3]} %" if c[3] else " / —") + \
            (f" / {c[5]} %" if c[5] else " / —")
        lines.append(f"| {name} | {d['skipped']} ({d['items']}) | {d['median']} / {d['p99']} | "
                     f"{d['fps']} | {d['stalls']} | {cpu} | {d['load']} |")
    lines += ["", "The measure lines:", "", "```"]
    for _n, _a, d in rows:
        if "error" not in d:
            lines.append(d["out"].strip().splitlines()[-1])
    lines += ["```", ""]
    lines += _peaks_section(_acquire_peaks(seconds), seconds)
    # ------------------------------------------------------------ profiles
    with tempfile.TemporaryDirectory() as tmp:
        for name, args in (("in the GUI process (before)", ["--inprocess"]),
                           ("worker process", [])):
            prof = str(Path(tmp) / "p.prof")
            d = _measure(args + ["--profile", prof, "--top", "40"], min(seconds, 12.0))
            if "error" in d:
                continue
            parts = d["out"].split("profile, ")
            for part in parts[1:]:
                title = part.splitlines()[0].rstrip(":").replace(" (own time)", "")
                top = _profile_top(part, 12)
                lines += [f"### Profile, default rig, acquisition {name} — the {title}",
                          "", "cProfile on every thread (`app/profiling.py`), top 12 by own "
                          "time with the waits (select, locks, sleeps, reads) left out; wall "
                          f"time, so on a loaded machine GIL hand-overs count. Load "
                          f"{d['load']}.", "", "```", *top, "```", ""]
    return "\n".join(lines)
