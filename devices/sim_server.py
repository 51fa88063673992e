"""The simulated devices in a process of their own (as hardware is outside the host).

    python -m devices.sim_server --boards 1L,1R,2L,2R --rate 2000 [--tilt bin68] [--seed 0]
                                 [--scene core --start-s 30]

starts one :class:`~devices.sim_board.FakeLineBoard` per name (camera ids 0, 1,
...) on loopback sockets and, with ``--tilt``, a
:class:`~devices.sim_tilt.FakeInclinometer` on a pseudo-terminal, all sharing one
epoch and one scene; prints one JSON line ``{"epoch": e, "boards": {name: url},
"tilt": path}`` and serves until its standard input closes (its parent ended)
or ``--max-seconds`` have passed.  Lines on standard input control it:
``inject NAME KIND N`` queues a fault on a board (see ``FakeLineBoard.inject``),
``stats`` prints every board's counters as one JSON line.  :func:`spawn` does this from Python.

A server that ended (killed, as a powered-off instrument) is started again by
:meth:`Spawned.respawn` on the same endpoints: ``--ports`` gives each board its old port,
``--link-dir`` keeps the tilt sensor's port a stable symbolic link (as
``/dev/serial/by-id`` links are), so the drivers find their devices where they were.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import threading
import time

from devices.scene_core import make_scene
from devices.sim_board import FakeLineBoard
from devices.sim_tilt import FakeInclinometer


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m devices.sim_server")
    p.add_argument("--boards", default="1L,1R,2L,2R")
    p.add_argument("--rate", type=float, default=2000.0)
    p.add_argument("--mode", default="raw", choices=("raw", "peaks"))
    p.add_argument("--tilt", default="", choices=("", "bin68", "ascii"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--epoch", type=float, default=None)
    p.add_argument("--scene", default="simple", choices=("simple", "core"))
    p.add_argument("--start-s", type=float, default=0.0, help="scene time at the epoch (s)")
    p.add_argument("--max-seconds", type=float, default=3600.0)
    p.add_argument("--ports", default="", help="the boards' TCP ports, in order (0: any)")
    p.add_argument("--link-dir", default="", help="the tilt port as a link in this folder")
    p.add_argument("--tilt-name", default="tilt", help="the tilt sensor's name for inject")
    a = p.parse_args(argv)
    # Ctrl-C in the terminal reaches the whole process group: the parent stops us by
    # closing our standard input, after its own clean shutdown
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    epoch = time.time() if a.epoch is None else a.epoch
    scene = make_scene(a.scene, seed=a.seed, t0=epoch - a.start_s)
    # NAME or NAME:CAMERA_ID (default: the position in the list)
    specs = [(w.split(":")[0], int(w.split(":")[1]) if ":" in w else i)
             for i, w in enumerate(x for x in a.boards.split(",") if x)]
    names = [n for n, _ in specs]
    ports = [int(x) for x in a.ports.split(",") if x] if a.ports else []
    ports += [0] * (len(specs) - len(ports))
    boards = [FakeLineBoard(cid, n if n in scene.linecams else "1L", scene, epoch=epoch,
                            line_rate_hz=a.rate, mode=a.mode, seed=a.seed, port=port).start()
              for (n, cid), port in zip(specs, ports)]
    tilt = FakeInclinometer(a.tilt, scene=scene, seed=a.seed,
                            link_dir=a.link_dir or None).start() if a.tilt else None
    print(json.dumps({"epoch": epoch, "boards": {n: b.url for n, b in zip(names, boards)},
                      "tilt": tilt.path if tilt else None}), flush=True)
    done = threading.Event()
    by_name = dict(zip(names, boards))
    if tilt is not None:
        by_name[a.tilt_name] = tilt

    def control() -> None:
        # "inject NAME KIND N" queues a fault; "stats" prints every board's counters
        for line in sys.stdin:
            words = line.split()
            if len(words) == 4 and words[0] == "inject" and words[1] in by_name:
                by_name[words[1]].inject(words[2], float(words[3]))
            elif words == ["stats"]:
                print(json.dumps({n: dict(b.stats) for n, b in by_name.items()
                                  if n in names}), flush=True)
        done.set()

    threading.Thread(target=control, daemon=True).start()
    done.wait(a.max_seconds)
    for b in boards:
        b.stop()
    if tilt:
        tilt.stop()
    return 0


class Spawned:
    """A running sim server: ``info`` is its JSON line; ``close()`` ends it;
    ``respawn()`` starts it again (same endpoints) after it ended."""

    def __init__(self, proc: subprocess.Popen, info: dict, cmd: list[str] | None = None):
        self.proc, self.info, self.cmd = proc, info, cmd

    def alive(self) -> bool:
        return self.proc.poll() is None

    def ended(self) -> str | None:
        """Why the server is not running (``None`` while it runs)."""
        code = self.proc.poll()
        if code is None:
            return None
        how = f"killed by signal {-code}" if code < 0 else f"ended with exit code {code}"
        return f"simulator process (pid {self.proc.pid}) {how}"

    def respawn(self) -> "Spawned":
        """Start the server again on the same ports and tilt link (it must have ended);
        ``info`` and ``proc`` are the new server's."""
        if self.alive():
            return self
        self.proc.wait()
        cmd = list(self.cmd or [])
        ports = ",".join(u.rsplit(":", 1)[1] for u in self.info["boards"].values())
        if "--ports" in cmd:
            i = cmd.index("--ports")
            del cmd[i:i + 2]
        cmd += ["--ports", ports]
        new = _start(cmd)
        self.proc, self.info = new.proc, new.info
        return self

    def inject(self, board: str, kind: str, n: float = 1) -> None:
        self.proc.stdin.write(f"inject {board} {kind} {n}\n")
        self.proc.stdin.flush()

    def board_stats(self) -> dict:
        self.proc.stdin.write("stats\n")
        self.proc.stdin.flush()
        return json.loads(self.proc.stdout.readline())

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()
                self.proc.wait(3.0)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()


def spawn(boards: list[str], rate: float = 2000.0, mode: str = "raw", tilt: str = "",
          seed: int = 0, epoch: float | None = None, max_seconds: float = 3600.0,
          scene: str = "simple", start_s: float = 0.0, link_dir: str | None = None,
          tilt_name: str = "tilt") -> Spawned:
    cmd = [sys.executable, "-m", "devices.sim_server", "--boards", ",".join(boards),
           "--rate", str(rate), "--mode", mode, "--seed", str(seed),
           "--max-seconds", str(max_seconds), "--scene", scene, "--start-s", repr(start_s)]
    if tilt:
        cmd += ["--tilt", tilt]
    if epoch is not None:
        cmd += ["--epoch", repr(epoch)]
    if link_dir:
        cmd += ["--link-dir", str(link_dir), "--tilt-name", tilt_name]
    return _start(cmd)


def _start(cmd: list[str]) -> Spawned:
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    if not line:
        proc.wait()
        raise RuntimeError("the simulated device server did not start")
    return Spawned(proc, json.loads(line), cmd)


if __name__ == "__main__":
    sys.exit(main())
