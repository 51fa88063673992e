"""Session recorder at the soak rate: sustained write rate and file size per minute.

Soak rate (devices issue): 4 line-CCD boards × 2 kHz of 2048-px raw lines (uint16)
plus their peaks (one per line), and 60 fps blob centroids of the area camera
(4 LEDs).  Raw lines alone are 4 × 2000 × 4096 B = 32.8 MB/s.

The producer appends as fast as it can, in batches of 100 lines per board (50 ms of
data, as the acquisition engine delivers them); the recorder flushes on its 1 s
timer.  "Real-time factor" is seconds of data written per wall-clock second (> 1:
keeps up); "CPU per data-second" is the process CPU time (producer + flush thread)
per second of data, i.e. the fraction of one core the recording costs at the soak
rate.  Compared with the obvious alternatives: ``np.save`` of each batch into one
open file (fast, but no structure, no units, no metadata), and unchunked h5py (one
contiguous dataset per batch, since a contiguous dataset cannot grow).

Run: ``python benchmarks/run.py session`` (about a minute; writes ~1.5 GB to a
temporary directory and removes it).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

from core.far.peaks import simulate_lines
from core.session import SessionRecorder, read_session
from core.session.recorder_process import RecorderProcess

BOARDS = 4
RATE = 2000          # lines per second per board
PIXELS = 2048
FPS = 60
BATCH = 100          # lines per board per append (50 ms)
SECONDS = 10         # of data per scenario


def _lines(rng) -> np.ndarray:
    """One second of a board's raw lines: one strobed LED per frame (a quarter dark)."""
    u = rng.uniform(100, PIXELS - 100, RATE)
    u[rng.random(RATE) < 0.25] = np.nan
    return simulate_lines(u, 3000.0, 2.0, pixels=PIXELS, background=150.0, rng=rng)


def _batches(rng, raw: bool):
    """Yield (per-board batches, blob batch) for SECONDS of data."""
    base = [_lines(rng) for _ in range(BOARDS)]
    blobs_per_batch = FPS * BATCH // RATE      # 3 frames per 50 ms
    n_batches = SECONDS * RATE // BATCH
    for k in range(n_batches):
        i = np.arange(k * BATCH, (k + 1) * BATCH)
        boards = []
        for b in range(BOARDS):
            cols = {"t": i / RATE, "host_time": i / RATE + 1e-4, "frame": i.astype(np.int64),
                    "u": rng.uniform(0, PIXELS, BATCH), "amplitude": rng.uniform(0, 3000, BATCH)}
            if raw:
                j = (k * BATCH) % RATE
                cols["signal"] = base[b][j:j + BATCH]
            boards.append(cols)
        f = np.arange(k * blobs_per_batch, (k + 1) * blobs_per_batch)
        blobs = {"t": f / FPS, "frame": f.astype(np.int64),
                 "u": rng.uniform(0, 720, (len(f), 4)), "v": rng.uniform(0, 576, (len(f), 4)),
                 "area": rng.uniform(10, 50, (len(f), 4))}
        yield boards, blobs


_DATA: dict[bool, list] = {}
REPEATS = 2          # best of, against the noise of a shared machine


def _run(label: str, writer, raw: bool, tmp: Path, check=None) -> dict:
    if raw not in _DATA:
        _DATA[raw] = list(_batches(np.random.default_rng(0), raw))
    batches = _DATA[raw]
    path = tmp / f"{label}.bin"
    best = None
    for _ in range(REPEATS):
        for p in tmp.glob(f"{label}*"):
            p.unlink()
        # the writer's own process and the children it waited for (RecorderProcess)
        k0 = os.times()
        c0, t0 = time.process_time(), time.perf_counter()
        writer(path, batches)
        wall = time.perf_counter() - t0
        own = time.process_time() - c0
        k1 = os.times()
        cpu = own + (k1.children_user - k0.children_user) + (k1.children_system -
                                                             k0.children_system)
        if best is None or wall < best[0]:
            best = (wall, cpu, own)
    wall, cpu, own = best
    if check:
        check(path)
    size = sum(p.stat().st_size for p in tmp.glob(f"{label}*"))
    raw_bytes = sum(sum(a.nbytes for c in bs for a in c.values()) + sum(
        a.nbytes for a in bl.values()) for bs, bl in batches)
    out = {"label": label, "wall": wall, "rtf": SECONDS / wall, "cpu": cpu / SECONDS,
           "cpu_own": own / SECONDS,
           "mb_s": raw_bytes / wall / 1e6, "mb_min": size / SECONDS * 60 / 1e6,
           "ratio": raw_bytes / size}
    for p in tmp.glob(f"{label}*"):
        p.unlink()
    return out


def _recorder(compression, process: bool = False):
    def write(path, batches):
        make = RecorderProcess if process else SessionRecorder
        rec = make(path, "bench", flush_interval=1.0, compression=compression,
                   units={"amplitude": "DN", "area": "px^2"})
        for boards, blobs in batches:
            for b, cols in enumerate(boards):
                rec.append("streams", f"board{b}", cols)
            rec.append("streams", "blobs", blobs)
        rec.close()
    return write


def _check(path):
    """Outside the timing: the file is a complete session with every row."""
    s = read_session(path, streams=False)
    assert s.complete and s.n_samples["streams/board0"] == SECONDS * RATE


def _npsave(path, batches):
    with open(path, "wb") as fh:
        last = time.perf_counter()
        for boards, blobs in batches:
            for cols in boards:
                for a in cols.values():
                    np.save(fh, a)
            for a in blobs.values():
                np.save(fh, a)
            if time.perf_counter() - last > 1.0:
                fh.flush()
                os.fsync(fh.fileno())
                last = time.perf_counter()


def _unchunked(path, batches):
    with h5py.File(path, "w") as f:
        last = time.perf_counter()
        for k, (boards, blobs) in enumerate(batches):
            for b, cols in enumerate(boards):
                g = f.create_group(f"board{b}/{k:06d}")
                for n, a in cols.items():
                    g.create_dataset(n, data=a)
            g = f.create_group(f"blobs/{k:06d}")
            for n, a in blobs.items():
                g.create_dataset(n, data=a)
            if time.perf_counter() - last > 1.0:
                f.flush()
                last = time.perf_counter()


def _replays(tmp: Path) -> list[str]:
    """Replay speed of each simulated kind (pipeline wall time vs the data's time span)."""
    from core.far.sim import simulate_far
    from core.near.sim import simulate_near
    from core.segmented.sim import simulate_segmented
    from core.session.pipeline_beams import record_beams_simulation
    from core.session.pipeline_far import record_far_simulation
    from core.session.pipeline_near import record_near_simulation
    from core.session.pipeline_segmented import record_segmented_simulation
    from core.session.replay import replay
    from core.system_a.sim import simulate_beams

    cases = [("beams", lambda p: record_beams_simulation(p, simulate_beams(0))),
             ("far", lambda p: record_far_simulation(p, simulate_far(0))),
             ("near", lambda p: record_near_simulation(p, simulate_near(0))),
             ("segmented", lambda p: record_segmented_simulation(p, simulate_segmented(0)))]
    rows = ["| kind | data span (s) | samples | replay (s) | × real time | session MB |",
            "|---|---:|---:|---:|---:|---:|"]
    for kind, make in cases:
        src, out = tmp / f"{kind}.h5", tmp / f"{kind}_replay.h5"
        make(src)
        best = None
        for _ in range(REPEATS):
            if out.exists():
                out.unlink()
            r = replay(src, out)
            best = r if best is None or r.replay_seconds < best.replay_seconds else best
        rows.append(f"| {kind} | {best.data_seconds:.2f} | {best.n_samples} | "
                    f"{best.replay_seconds:.3f} | {best.speedup:.0f} | "
                    f"{src.stat().st_size / 1e6:.1f} |")
    return rows


def run() -> str:
    tmp = Path(tempfile.mkdtemp(prefix="bench_session_"))
    try:
        replay_rows = _replays(tmp)
        rows = [
            ("posemeter recorder, raw lines + peaks + blobs, auto (shuffle + deflate by "
             "core.session.chunks on raw lines)",
             _run("auto", _recorder("auto"), True, tmp, _check)),
            ("posemeter recorder, same, gzip level 1 everywhere",
             _run("gzip", _recorder("gzip"), True, tmp, _check)),
            ("posemeter recorder, same, no compression",
             _run("none", _recorder(None), True, tmp, _check)),
            ("posemeter recorder, peaks + blobs only (boards send peaks)",
             _run("peaks", _recorder("auto"), False, tmp, _check)),
            ("np.save per batch into one file, raw lines + peaks + blobs",
             _run("npsave", _npsave, True, tmp)),
            ("unchunked h5py (a dataset per batch), raw lines + peaks + blobs",
             _run("unchunked", _unchunked, True, tmp)),
            ("posemeter recorder, same, LZF + shuffle by HDF5 (the default before issue 13)",
             _run("lzf", _recorder("lzf"), True, tmp, _check)),
            ("posemeter recorder in its own process (RecorderProcess), auto",
             _run("process", _recorder("auto", process=True), True, tmp, _check)),
        ]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    lines = ["## Session recorder at the soak rate",
             "",
             f"{BOARDS} line boards × {RATE} Hz × {PIXELS}-px uint16 raw lines (with one peak per "
             f"line) + {FPS} fps blob centroids (4 LEDs); {SECONDS} s of data per run, appended in "
             f"{BATCH}-line batches per board, 1 s timed flush. Real-time factor = data seconds "
             "per wall second (> 1 keeps up); CPU = process CPU seconds per data second "
             "(fraction of one core at the soak rate). Best of "
             f"{REPEATS} runs; the machine's 2 cores are shared, so the CPU column is the "
             "steadier figure.",
             "",
             "| writer | real-time factor | input MB/s | CPU per data-s | file MB per minute "
             "| ratio |",
             "|---|---:|---:|---:|---:|---:|"]
    for name, r in rows:
        lines.append(f"| {name} | {r['rtf']:.1f}× | {r['mb_s']:.0f} | {r['cpu']:.2f} | "
                     f"{r['mb_min']:.0f} | {r['ratio']:.2f} |")
    auto = rows[0][1]
    nps = rows[4][1]
    unch = rows[5][1]
    none = rows[2][1]
    gz = rows[1][1]
    peaks = rows[3][1]
    lzf = rows[6][1]
    proc = rows[7][1]
    lines += ["",
              f"The default (shuffle + deflate on raw lines, each byte plane deflated only "
              f"where that pays, made by `core.session.chunks` and written as whole chunks; "
              f"nothing on per-sample columns) keeps up with the soak rate {auto['rtf']:.1f}× "
              f"over, using {auto['cpu']:.2f} of a core, and halves the file: "
              f"{auto['mb_min'] / 1000:.2f} GB per minute instead of "
              f"{none['mb_min'] / 1000:.2f}. HDF5's own LZF + shuffle (the default before "
              f"issue 13) gives about the same file ({lzf['mb_min'] / 1000:.2f} GB per minute) "
              f"for {lzf['cpu']:.2f} of a core, holding the GIL while it compresses; the "
              "default's chunks are deflate streams, readable by every HDF5 tool, and zlib "
              "releases the GIL. In its own process (`RecorderProcess`, what `posemeter gui` "
              f"and `posemeter acquire` use) the recorder costs {proc['cpu']:.2f} of a core in "
              f"all, of which {proc['cpu_own']:.2f} in the acquiring process (pickling the "
              "columns into a socket). gzip saves a further "
              f"{100 * (1 - gz['mb_min'] / auto['mb_min']):.0f} % but costs {gz['cpu']:.2f} of a "
              "core. Uncompressed, the "
              f"recorder runs at {none['rtf']:.1f}× real time ({none['cpu']:.2f} of a core), "
              f"unchunked h5py at {unch['rtf']:.1f}× ({unch['cpu']:.2f}) and np.save at "
              f"{nps['rtf']:.1f}× ({nps['cpu']:.2f}): all keep up, but unchunked h5py leaves "
              f"{SECONDS * RATE // BATCH} datasets per board that no viewer can plot as one "
              "series, np.save keeps no structure, units or metadata and needs its own reader, "
              "and both write 2 GB per minute. "
              f"Peaks-only sessions (boards sending peaks, not lines) cost "
              f"{peaks['mb_min']:.0f} MB per minute.",
              "",
              "### Replay speed",
              "",
              "`posemeter replay` of each simulated session (`simulate_*(seed 0)` recorded with "
              "`record_*_simulation`): the pipeline's wall time against the time span of the "
              "recorded data (the far simulator counts frames; 2 kHz is assumed).",
              "", *replay_rows]
    return "\n".join(lines)


if __name__ == "__main__":
    print(run())
