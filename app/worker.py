"""The acquisition in a worker process: the GUI's interpreter only draws (issue 13).

Why a process: the drivers' parsers, the engine's dispatcher, the far pipeline's peak
search over 8000 lines/s, the near pipeline, the recorder and the in-process camera
twin are Python; sharing one interpreter (one GIL) with Qt's drawing made the screen
lag seconds behind and the pipelines skip batches (docs/app.md, docs/benchmarks.md).
Threads cannot fix that; a second interpreter can.  The worker runs
:class:`app.acquisition.Acquisition` unchanged (rig, twins, engine, pipelines,
recorder); the GUI process keeps a :class:`WorkerAcquisition`, which has the same
methods, so :class:`app.main.MainWindow` and its widgets do not change.

Transport (a child process ``python -m app.worker`` with a socket pair wrapped as a
``multiprocessing.connection.Connection``, and ``multiprocessing.shared_memory``; not a
fork — forking a process that runs Qt and threads is unsafe — and not
``multiprocessing.Process(spawn)``, which re-runs the parent's ``__main__`` in the child;
pyqtgraph's ``multiprocess`` module proxies objects call by call, which is the chatty
pattern we want to avoid):

* **one duplex pipe**.  GUI → worker: calls (``start``, ``stop``, ``start_recording``
  …), answered by a reply.  Worker → GUI: every ``SEND_S`` (10 ms) one pickled list of
  what ``Acquisition`` posted meanwhile (``sample``, ``tilt``, ``event`` — the keep
  policy, all of them, in order), the newest display frame of the devices the GUI
  shows (``line``/``peaks``: 4 kB; at most ``DISPLAY_HZ``), and twice a second the
  engine's counters.  Dashboard samples are already reduced in the worker (one row per
  far batch, one per camera frame), so the pipe carries kB/s, not the 33 MB/s of raw
  lines.
* **shared memory for images**: the newest image of a shown camera is copied once
  into a 4-slot :class:`devices.shmring.ShmRing` of the worker; the message names the
  slot and the frame counter; the GUI copies the slot out and checks the counter
  afterwards (a slot rewritten meanwhile is dropped and counted, never shown torn).
  Nothing of an image the display does not show is copied.

A reader thread in the GUI process receives and hands everything to the
:class:`app.qtbridge.Bridge` (the one way into the GUI thread).  When the pipe ends
without a ``closed`` message the worker died: the reader posts ``worker`` with its exit
code and the recording's path; the window shows the fault; the recording's file is
closed by the recording's own writer process (:mod:`core.session.recorder_process`:
status ``failed``, every row it had received) and ``Start``
starts a new worker.  A worker whose GUI dies sees its pipe end and closes the
recording and the rig itself.

Length (over 400 lines): both ends of one protocol (the GUI-side stand-in and the
worker's loop) live together so a message cannot change on one side only.
"""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
import threading
import time
import traceback
from collections import Counter
from typing import Any, Callable

import numpy as np

from core.io.child import cpu_seconds, proc_stat, spawn_with_socket

#: set (to the JSON of the worker's arguments) in a bundle's worker process
WORKER_ENV = "POSEMETER_ACQUISITION_WORKER"
SEND_S = 0.010          # worker → GUI batch period (at the latest)
SEND_GAP_S = 0.002      # ... and at the soonest after the last batch
#: what the sender sends as soon as it is posted (the dashboards' samples), not at the
#: next period: the period's wait was ≈ 5 ms of the live path's median latency
URGENT_KINDS = frozenset({"sample", "beams"})
#: the worker process (and the simulated twins it starts) run this much nicer than the
#: GUI: on a 2-core machine loaded to ~80 %, the GUI thread's paints were sometimes not
#: scheduled for 50-70 ms (a GUI-thread stall); at +2 the GUI gets the CPU first when both
#: want it, the worker's results wait in their queue a little instead.  Recording the
#: default rig, 60 s: stalls 1 (58 ms) and p99 147-155 ms at 0; stalls 0 (longest 22-29
#: ms) and p99 130-153 ms at +2 (issue 13)
WORKER_NICE = 2
#: seconds a dead worker's recording writer is given to close the file (its last rows,
#: the statistics, the end marker) before the window reports the fault
RECORDER_CLOSE_S = 10.0
DISPLAY_HZ = 30         # display frames (line, image) per device at most
STATS_S = 0.5           # counters
READY_TIMEOUT_S = 120.0
CALL_TIMEOUT_S = 30.0
CLOSE_TIMEOUT_S = 1.0
WORKER_QUEUE_BATCHES = 250   # ≈ 5 s of dispatches: the pipelines' queues in the worker   # closing the window waits this long, then ends the worker


def _plain_meta(meta) -> dict:
    return {k: v for k, v in dict(meta).items()
            if v is None or isinstance(v, (bool, int, float, str))}


# ====================================================================== worker side
class _Outbox:
    """What the worker's Acquisition posts, collected for the sender thread."""

    def __init__(self):
        self.lock = threading.Lock()
        self.keep: list = []
        self.latest: dict = {}
        self.stats: Counter[str] = Counter()
        self.urgent = threading.Event()      # something to send now (URGENT_KINDS)

    def post(self, kind: str, payload: Any, key: Any = None, latest: bool = False) -> None:
        with self.lock:
            if latest:
                if (kind, key) in self.latest:
                    self.stats["coalesced_in_worker"] += 1
                self.latest[(kind, key)] = payload
            else:
                self.keep.append((kind, payload))
        if not latest and kind in URGENT_KINDS:
            self.urgent.set()


class _Worker:
    def __init__(self, conn, rig, options: dict):
        from app.acquisition import Acquisition
        self.conn = conn
        self.send_lock = threading.Lock()
        self.out = _Outbox()
        # the display is not in this interpreter: a pipeline that falls behind for a
        # moment catches up (coalesced batches, 5 s of queue) instead of skipping
        kw = {"queue_batches": WORKER_QUEUE_BATCHES, "coalesce": True, "near_process": True}
        kw.update(options.get("acquisition", {}))
        self.acq = Acquisition(rig, self.out.post, **kw)
        self.view: set[str] = set()
        self.rings: dict[str, Any] = {}
        self.stop_sending = threading.Event()
        self._last_shown: dict[str, int] = {}

    def send(self, msg) -> None:
        with self.send_lock:
            self.conn.send(msg)

    # ------------------------------------------------------------ sender thread
    def _image_msg(self, f) -> tuple | None:
        from devices.shmring import ShmRing
        img = np.asarray(f.data)
        ring = self.rings.get(f.device)
        if ring is None or ring.shape != img.shape or ring.dtype != img.dtype:
            if ring is not None:
                ring.close()
            ring = self.rings[f.device] = ShmRing(4, img.shape, img.dtype)
        k = int(f.counter)
        ring.slot(k)[...] = img
        ring.commit(k)
        return ("image_shm", f.device, k, f.t_host, f.t_device, _plain_meta(f.meta),
                ring.name, img.shape, img.dtype.str)

    def _sender(self) -> None:
        from devices.base import Frame
        next_display = next_stats = last_send = 0.0
        while True:
            # at the latest every SEND_S; a dashboard sample at once (SEND_GAP_S after
            # the last batch at the soonest: what is posted together goes together)
            self.out.urgent.wait(SEND_S)
            if self.stop_sending.is_set():
                break
            gap = last_send + SEND_GAP_S - time.monotonic()
            if gap > 0:
                time.sleep(gap)
            self.out.urgent.clear()
            now = last_send = time.monotonic()
            with self.out.lock:
                items, self.out.keep = self.out.keep, []
                frames = []
                if now >= next_display:
                    next_display = now + 1.0 / DISPLAY_HZ
                    frames, self.out.latest = list(self.out.latest.items()), {}
            for (kind, key), f in frames:
                if not isinstance(f, Frame):     # another display-only payload: newest one
                    items.append(("latest", (kind, key, f)))
                    continue
                if f.device not in self.view or self._last_shown.get(f.device) == f.counter:
                    continue
                self._last_shown[f.device] = f.counter
                if kind == "image":
                    try:
                        items.append(("image_shm", self._image_msg(f)))
                    except Exception:               # no shared memory: skip the display
                        self.out.stats["image_errors"] += 1
                else:
                    items.append(("frame", (f.device, f.counter, f.t_host, f.t_device, f.kind,
                                            np.asarray(f.data), _plain_meta(f.meta))))
            if now >= next_stats:
                next_stats = now + STATS_S
                items.append(("stats", self._stats()))
            if items:
                try:
                    self.send(("batch", items))
                except (OSError, EOFError, BrokenPipeError):
                    return

    def _stats(self) -> dict:
        st = self.acq.stats()
        r = os.times()
        rec = self.acq.recording
        return {"acq": st, "running": self.acq.running, "twin_pids": _twin_pids(self.acq),
                "recording": None if rec is None else rec.path,
                "recorder_pid": getattr(getattr(rec, "rec", None), "pid", None),
                "pipeline_pids": [q.popen.pid for q in getattr(self.acq, "_own_queues", [])
                                  if getattr(q, "popen", None) is not None],
                "worker": {"cpu_s": r.user + r.system, **self.out.stats,
                           "threads_cpu_s": threads_cpu_s()}}

    # ------------------------------------------------------------ calls
    def call(self, name: str, args: tuple, kw: dict) -> Any:
        acq = self.acq
        if name == "start":
            acq.start()
            return None
        if name == "stop":
            return acq.stop(*args, **kw)
        if name == "start_recording":
            return acq.start_recording(*args, **kw)
        if name == "stop_recording":
            return acq.stop_recording(*args, **kw)
        if name == "zero_tilt":
            return acq.zero_tilt(*args)
        if name == "inject":
            return acq.inject(*args)
        if name == "configure":
            return acq.configure(args[0], args[1])
        if name == "device":                       # connect / disconnect / restart
            return acq.control(args[0], args[1])
        if name == "view":
            self.view = set(args[0])
            return None
        if name == "stats":
            return self._stats()
        raise ValueError(f"unknown worker call {name!r}")

    def run(self, profile: str | None) -> None:
        sender = threading.Thread(target=self._sender, name="worker-send", daemon=True)
        sender.start()
        try:
            while True:
                try:
                    msg = self.conn.recv()
                except (EOFError, OSError):       # the GUI is gone: close cleanly
                    break
                if msg[0] == "close":
                    break
                _, cid, name, args, kw = msg
                try:
                    res, err = self.call(name, args, kw), None
                except Exception as exc:
                    res, err = None, (type(exc).__name__, str(exc), traceback.format_exc())
                try:
                    self.send(("reply", cid, res, err))
                except (OSError, EOFError):
                    break
        finally:
            t = self.acq.close()
            self.stop_sending.set()
            self.out.urgent.set()
            sender.join(1.0)
            for r in self.rings.values():
                r.close()
            if profile:
                from app import profiling
                profiling.stop(profile)
            try:
                self.send(("closed", {"stop_s": t, "stats": self._stats()}))
            except Exception:
                pass


def worker_main(conn, rig, options: dict) -> None:
    """The worker process: build the acquisition, say ``ready``, serve calls."""
    try:
        os.nice(WORKER_NICE)          # the view first (see WORKER_NICE); the twins inherit it
    except (AttributeError, OSError):
        pass
    profile = options.get("profile")
    if profile:
        from app import profiling
        profiling.start()
    try:
        w = _Worker(conn, rig, options)
        w.acq.open()
        w.send(("ready", {"pid": os.getpid(), "twin_pids": _twin_pids(w.acq)}))
        # Record opens its file in milliseconds: the recorder's process is started now
        from core.session.recorder_process import prespawn
        prespawn()
    except BaseException as exc:
        try:
            conn.send(("failed", f"{type(exc).__name__}: {exc}", traceback.format_exc()))
        except OSError:
            pass
        return
    w.run(profile)


def _twin_pids(acq) -> list[int]:
    srv = getattr(acq.rig, "_server", None)
    return [srv.proc.pid] if srv is not None else []


def _call_error(err: tuple) -> Exception:
    """The exception of a call's error reply ``(type name, text, traceback)``: OSError and
    ValueError as such (what a caller can tell the operator), else :class:`WorkerError`."""
    import builtins
    etype, text, _tb = err
    cls = getattr(builtins, etype, None)
    if isinstance(cls, type) and issubclass(cls, OSError):    # not a directory, exists, …
        return OSError(text)
    if etype in ("ValueError", "InputError"):
        return ValueError(text)
    return WorkerError(f"{etype}: {text}")


class _Proc:
    """The worker as a child process: ``python -m app.worker FD OPTIONS`` with one end of
    a socket pair as its pipe (``multiprocessing.connection.Connection``: pickled
    messages).  Not ``multiprocessing.Process``: its ``spawn`` start re-runs the parent's
    ``__main__`` module in the child, which a script that opens the window without a
    ``__main__`` guard cannot survive."""

    def __init__(self, popen: subprocess.Popen):
        self.popen = popen
        self.pid = popen.pid

    @classmethod
    def spawn(cls, rig, options: dict):
        def command(fd: int):
            argv = [str(fd), json.dumps({"rig": rig, "options": options})]
            if getattr(sys, "frozen", False):
                # a bundle (PyInstaller): the executable is the posemeter command, which
                # runs the worker when it finds this variable (app.cli.main)
                return [sys.executable], {WORKER_ENV: json.dumps(argv)}
            return [sys.executable, "-m", "app.worker", *argv], {}
        popen, conn = spawn_with_socket(command)
        return cls(popen), conn

    def is_alive(self) -> bool:
        return self.popen.poll() is None

    def join(self, timeout: float | None = None) -> None:
        try:
            self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            pass

    @property
    def exitcode(self) -> int | None:
        return self.popen.poll()

    def kill(self) -> None:
        if self.is_alive():
            self.popen.kill()

    def terminate(self) -> None:
        if self.is_alive():
            self.popen.terminate()


def run_from_environment() -> int | None:
    """In a process started as the worker of a bundle (:data:`WORKER_ENV` set): run it
    and return its exit code; else None."""
    arg = os.environ.pop(WORKER_ENV, None)
    if arg is None:
        return None
    return _child_main(json.loads(arg))


def _child_main(argv: list[str]) -> int:
    from multiprocessing.connection import Connection
    conn = Connection(int(argv[0]))
    arg = json.loads(argv[1])
    worker_main(conn, arg["rig"], arg["options"])
    return 0


# ====================================================================== GUI side
class DeviceInfo:
    """What the GUI knows of a device that lives in the worker: name, ``KIND``, rig
    ``type``, ``sim``, ``params`` (the rig file's values over the driver's defaults) and
    ``configure(**changes)``, forwarded to the device in the worker."""

    def __init__(self, spec, owner: "WorkerAcquisition | None" = None):
        self.name, self.type, self.sim = spec.name, spec.type, spec.sim
        self.KIND = _kind_of(spec)
        self.params = _params_of(spec)
        #: the parameters the driver declares (name, unit, range): the panel's form
        self.PARAMS = _declared_of(spec)
        self._owner = owner

    def configure(self, **changes) -> None:
        if self._owner is None:
            raise WorkerError("no acquisition worker")
        self.params.update(self._owner._call("configure", self.name, changes))

    def __repr__(self) -> str:
        return f"DeviceInfo({self.name!r}, {self.KIND!r})"


def _driver_class(spec):
    from devices.rigconfig import DRIVERS
    if spec.sim and spec.type == "areacam":
        from devices.areacam import SimAreaCamera
        return SimAreaCamera
    if spec.sim and spec.type == "wallcam":
        from devices.wallcam import SimWallCamera
        return SimWallCamera
    return DRIVERS[spec.type]


def _declared_of(spec) -> tuple:
    try:
        return tuple(_driver_class(spec).PARAMS)
    except Exception:
        return ()


def _params_of(spec) -> dict:
    from devices.rigconfig import DRIVERS
    vals = {k: v for k, v in spec.params.items() if k not in ("url", "source")}
    try:
        from devices.params import Params
        cls = DRIVERS[spec.type]
        if spec.sim and spec.type == "areacam":
            from devices.areacam import SimAreaCamera as cls
        elif spec.sim and spec.type == "wallcam":
            from devices.wallcam import SimWallCamera as cls
        return Params(cls.PARAMS, vals, where=spec.name).as_dict()
    except Exception:
        return dict(vals)


def _kind_of(spec) -> str:
    from devices.rigconfig import DRIVERS
    if spec.sim and spec.type == "areacam":
        from devices.areacam import SimAreaCamera
        return SimAreaCamera.KIND
    if spec.sim and spec.type == "wallcam":
        from devices.wallcam import SimWallCamera
        return SimWallCamera.KIND
    return getattr(DRIVERS[spec.type], "KIND", spec.type)


class _RigView:
    """The rig as the GUI process sees it: device descriptions, and the simulated scene
    (built on first use, for static overlays such as feature marks; the twins that
    render it run in the worker)."""

    def __init__(self, cfg, owner=None):
        self.cfg = cfg
        self.devices = [DeviceInfo(s, owner) for s in cfg.devices]
        self._scene = None

    @property
    def scene(self):
        if self._scene is None:
            from devices.scene_core import make_scene
            sim = self.cfg.simulation
            extra = {"hold_s": float(sim.get("hold_s", 0.0))} if sim.get("scene") == "beams" \
                else {}
            self._scene = make_scene(sim.get("scene", "simple"), seed=int(sim.get("seed", 0)),
                                     t0=time.time() - float(sim.get("start_s", 0.0)), **extra)
        return self._scene


class WorkerError(RuntimeError):
    pass


class WorkerAcquisition:
    """GUI-side stand-in for :class:`app.acquisition.Acquisition` (same methods) whose
    work runs in a worker process; ``post`` gets what the worker's acquisition posted,
    on the reader thread (give it :meth:`app.qtbridge.Bridge.post`)."""

    def __init__(self, rig=None, post: Callable | None = None, options: dict | None = None):
        from devices.rigconfig import load_rig
        self.rig_arg = None if rig is None else str(rig)
        self.cfg = load_rig(rig)                 # a bad rig file fails here, in the GUI
        self.rig = _RigView(self.cfg, self)
        self.post = post or (lambda *a, **k: None)
        self.options = dict(options or {})
        self.proc = None
        self.conn = None
        self.pid: int | None = None
        self.twin_pids: list[int] = []
        self.recorder_pid: int | None = None     # the recording's writer process, while recording
        self.pipeline_pids: list[int] = []       # pipelines in processes of their own, running
        self._reader: threading.Thread | None = None
        self._ids = itertools.count(1)
        self._replies: dict[int, tuple] = {}
        #: calls not waited for (:meth:`call_async`): id → (name, done)
        self._pending: dict[int, tuple[str, Callable | None]] = {}
        self._starting = False                   # a Start sent, its reply not yet in
        self._cv = threading.Condition()
        self._stats: dict = {}
        self._running = False
        self.recording: str | None = None
        self.fault: str | None = None
        self.t_stopped: float | None = None
        self.last_stop_s: float | None = None
        self._closing = False
        self._closed_msg: dict | None = None
        self._shm: dict[str, Any] = {}
        self.counts: Counter[str] = Counter()
        self.last_error: Exception | None = None
        self._cpu_dead = 0.0

    # ------------------------------------------------------------ lifecycle
    @property
    def devices(self) -> dict:
        return {d.name: d for d in self.rig.devices}

    @property
    def simulated(self) -> bool:
        return any(d.sim for d in self.cfg.devices)

    @property
    def running(self) -> bool:
        return (self._running or self._starting) and self.alive

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.is_alive()

    def open(self) -> "WorkerAcquisition":
        if self.alive:
            return self
        from devices.shmring import unlink_orphans
        # blocks of workers that died unseen (this window was killed with its worker)
        self.counts["shm_orphans_unlinked"] += len(unlink_orphans())
        try:
            self.proc, parent = _Proc.spawn(self.rig_arg, self.options)
        except OSError as exc:
            raise WorkerError(f"the acquisition worker cannot be started ({exc})") from None
        self.conn = parent
        self.fault = None
        self._closing = False
        self._closed_msg = None
        self._replies.clear()
        self._pending.clear()
        self._starting = False
        if not parent.poll(READY_TIMEOUT_S):
            self._kill()
            raise WorkerError("the acquisition worker did not start within "
                              f"{READY_TIMEOUT_S:.0f} s")
        try:
            msg = parent.recv()
        except EOFError:
            code = self.proc.exitcode
            raise WorkerError(f"the acquisition worker ended while starting (exit code {code})") \
                from None
        if msg[0] == "failed":
            self.proc.join(5.0)
            raise WorkerError(f"the acquisition worker could not open the rig: {msg[1]}")
        self.pid = msg[1]["pid"]
        self.twin_pids = list(msg[1].get("twin_pids", []))
        self._reader = threading.Thread(target=self._read_loop, name="worker-recv", daemon=True)
        self._reader.start()
        return self

    def _kill(self) -> None:
        if self.proc is not None and self.proc.is_alive():
            self.proc.kill()
            self.proc.join(2.0)

    # ------------------------------------------------------------ reader thread
    def _read_loop(self) -> None:
        conn, proc = self.conn, self.proc
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                break
            except Exception as exc:                  # pragma: no cover - a bad pickle
                self.counts["bad_messages"] += 1
                self.last_error = exc
                continue
            tag = msg[0]
            if tag == "batch":
                for kind, payload in msg[1]:
                    self._dispatch(kind, payload)
            elif tag == "reply":
                with self._cv:
                    pend = self._pending.pop(msg[1], None)
                    if pend is None:
                        self._replies[msg[1]] = (msg[2], msg[3])
                        self._cv.notify_all()
                if pend is not None:
                    self._finish(pend, msg[2], None if msg[3] is None else _call_error(msg[3]))
            elif tag == "closed":
                self._closed_msg = msg[1]
                self._stats = msg[1]["stats"].get("acq", self._stats)
        # the pipe ended
        proc.join(2.0)
        with self._cv:
            self._cv.notify_all()
        if self._closed_msg is None and not self._closing:
            code = proc.exitcode
            self.fault = (f"acquisition worker (pid {proc.pid}) died, exit code {code}")
            rec, self.recording = self.recording, None
            self._running = False
            self.t_stopped = time.time()
            # the recording's writer process outlives the worker: it writes the rows it
            # received and closes the file (status failed); wait for it, briefly
            closed = None
            if rec is not None and self.recorder_pid:
                closed = _wait_pid_gone(self.recorder_pid, RECORDER_CLOSE_S)
            self.recorder_pid = None
            self.post("worker", {"state": "dead", "exitcode": code, "message": self.fault,
                                 "recording": rec, "recording_closed": closed})
            self._release_shm(unlink=True)
            # the blocks the display never heard of (the wall cameras' rings, a display
            # ring made just before the death): their names carry the worker's pid
            from devices.shmring import unlink_owned_by
            self.counts["shm_unlinked_after_death"] += len(unlink_owned_by(proc.pid))
        self._release_shm()
        # calls not waited for that the worker never answered
        with self._cv:
            pending, self._pending = list(self._pending.values()), {}
        for pend in pending:
            self._finish(pend, None, WorkerError(self.fault or "the acquisition worker ended "
                                                 f"before answering {pend[0]}"))

    def _dispatch(self, kind: str, payload) -> None:
        from devices.base import Frame
        if kind == "stats":
            self._stats = payload.get("acq", {})
            self._worker_stats = payload.get("worker", {})
            self._running = bool(payload.get("running"))
            if "twin_pids" in payload:           # a simulator started again: its new pid
                self.twin_pids = list(payload["twin_pids"])
            self.recorder_pid = payload.get("recorder_pid")
            self.pipeline_pids = list(payload.get("pipeline_pids") or [])
            return
        if kind == "frame":
            dev, counter, th, td, k, data, meta = payload
            self.post(k, Frame(dev, counter, th, td, k, data, meta), key=dev, latest=True)
            return
        if kind == "image_shm":
            f = self._read_image(payload)
            if f is not None:
                self.post("image", f, key=f.device, latest=True)
            return
        if kind == "latest":
            k, key, p = payload
            self.post(k, p, key=key, latest=True)
            return
        self.post(kind, payload)

    def _read_image(self, msg):
        from devices.base import Frame
        from devices.shmring import ShmRing
        _, dev, counter, th, td, meta, name, shape, dtype = msg
        ring = self._shm.get(name)
        if ring is None:
            try:
                ring = self._shm[name] = ShmRing.attach(name, 4, tuple(shape), np.dtype(dtype))
            except (FileNotFoundError, OSError):
                self.counts["images_unavailable"] += 1
                return None
        img = np.array(ring.images[counter % ring.slots])        # one copy, then check
        if not ring.valid(counter):
            self.counts["images_overwritten"] += 1
            return None
        self.counts["images"] += 1
        return Frame(dev, counter, th, td, "image", img, meta)

    def _release_shm(self, unlink: bool = False) -> None:
        """Forget the worker's image blocks; ``unlink`` (the worker died and cannot):
        remove their names too."""
        for name, r in self._shm.items():
            r.images = r.counters = None
            if unlink:
                try:
                    os.unlink(f"/dev/shm/{name.lstrip('/')}")
                except OSError:
                    pass
        self._shm.clear()

    # ------------------------------------------------------------ calls
    def _call(self, name: str, *args, timeout: float = CALL_TIMEOUT_S, **kw):
        if not self.alive:
            raise WorkerError(self.fault or "the acquisition worker is not running")
        cid = next(self._ids)
        try:
            self.conn.send(("call", cid, name, args, kw))
        except (OSError, BrokenPipeError) as exc:
            raise WorkerError(f"the acquisition worker is gone ({exc})") from None
        end = time.monotonic() + timeout
        with self._cv:
            while cid not in self._replies:
                left = end - time.monotonic()
                if left <= 0 or (self._reader is not None and not self._reader.is_alive()):
                    raise WorkerError(f"no answer from the acquisition worker to {name}")
                self._cv.wait(min(left, 0.1))
            res, err = self._replies.pop(cid)
        if err is not None:
            raise _call_error(err)
        return res

    def call_async(self, name: str, *args, done: Callable | None = None, **kw) -> None:
        """Send call ``name`` and return at once: the worker answers calls in order, so a
        call made after this one is answered after it.  ``done(result, error)`` (error
        None or the exception :meth:`_call` would raise) is called on the reader thread
        when the reply comes, or with a :class:`WorkerError` if the worker ends first — a
        GUI hands it to its own thread (the bridge).  Raises :class:`WorkerError` at once
        when there is no worker to send to."""
        if not self.alive:
            raise WorkerError(self.fault or "the acquisition worker is not running")
        cid = next(self._ids)
        with self._cv:
            self._pending[cid] = (name, done)
        try:
            self.conn.send(("call", cid, name, args, kw))
        except (OSError, BrokenPipeError) as exc:
            with self._cv:
                self._pending.pop(cid, None)
            raise WorkerError(f"the acquisition worker is gone ({exc})") from None

    def _finish(self, pend: tuple, res, exc: Exception | None) -> None:
        """A call not waited for was answered (reader thread): the state it changes,
        then its ``done``."""
        name, done = pend
        if name == "start":
            self._running = exc is None
            self._starting = False
        elif name == "start_recording" and exc is None:
            self.recording = res
        if done is not None:
            try:
                done(res, exc)
            except Exception as e:                     # a caller's error: counted
                self.counts["callback_errors"] += 1
                self.last_error = e

    def start(self, done: Callable | None = None) -> None:
        """Start the acquisition.  Without ``done``, wait for the worker to have started
        it; with ``done``, return at once (:meth:`call_async`: a window's thread must not
        wait the 0.1-0.4 s the worker takes — its pipelines' processes start then):
        :attr:`running` is True from now, False again if the start fails."""
        if self.running:
            return
        self.open()
        if done is None:
            self._call("start")
            self._running = True
            return
        self._starting = True
        try:
            self.call_async("start", done=done)
        except WorkerError:
            self._starting = False
            raise

    def stop(self, abandon: bool = False) -> float:
        if not self.running:
            return 0.0
        t = self._call("stop", abandon)
        self._running = False
        self.recording = None
        self.t_stopped = time.time()
        self.last_stop_s = t
        self._refresh_stats()
        return t

    def _refresh_stats(self) -> None:
        try:
            st = self._call("stats", timeout=5.0)
            self._stats = st.get("acq", self._stats)
        except WorkerError:
            pass

    def close(self) -> float:
        """Stop the worker: it stops the engine (pipelines drop their backlog), closes
        the recording and the rig; after ``CLOSE_TIMEOUT_S`` it is ended (its recording
        stays readable).  Returns the engine's stop time in the worker (s)."""
        if self.proc is None:
            return 0.0
        self._closing = True
        self._running = False
        if self.proc.is_alive():
            try:
                self.conn.send(("close",))
            except (OSError, BrokenPipeError):
                pass
            self.proc.join(float(self.options.get("close_timeout_s", CLOSE_TIMEOUT_S)))
            if self.proc.is_alive():
                self.counts["killed_on_close"] += 1
                self.proc.terminate()
                self.proc.join(1.0)
                self._kill()
        if self._reader is not None:
            self._reader.join(1.0)
        m = self._closed_msg or {}
        self.last_stop_s = m.get("stop_s", self.last_stop_s)
        self.recording = None
        try:
            self.conn.close()
        except OSError:
            pass
        return float(self.last_stop_s or 0.0)

    def start_recording(self, path, line_every: int = 1, image_every: int = 6,
                        done: Callable | None = None) -> str | None:
        """Record to ``path``: the file's path (a number added if it exists), or with
        ``done`` None at once and ``done(path, error)`` when the worker answers."""
        if done is not None:
            self.call_async("start_recording", str(path), line_every, image_every, done=done)
            return None
        p = self._call("start_recording", str(path), line_every, image_every)
        self.recording = p
        return p

    def stop_recording(self, status: str = "success") -> dict | None:
        if not self.alive:
            self.recording = None
            return None
        r = self._call("stop_recording", status)
        self.recording = None
        return r

    def stats(self) -> dict:
        return self._stats

    def zero_tilt(self, name: str) -> bool:
        return bool(self._call("zero_tilt", name))

    def control(self, name: str, action: str) -> dict:
        """``connect`` / ``disconnect`` / ``restart`` device ``name`` in the worker."""
        return self._call("device", name, action)

    def configure(self, name: str, changes: dict) -> dict:
        """Apply parameter changes in the worker (refused: ValueError with the reason)."""
        vals = self._call("configure", name, changes)
        d = self.devices.get(name)
        if d is not None:
            d.params.update(vals)
        return vals

    def inject(self, device: str, kind: str, n: float = 1) -> bool:
        return bool(self._call("inject", device, kind, n))

    def set_view(self, devices) -> None:
        """The devices whose display frames the GUI shows (the visible panel)."""
        if self.alive:
            try:
                self.call_async("view", list(devices))     # nothing to wait for
            except WorkerError:
                pass

    def worker_cpu_s(self) -> float:
        """CPU seconds (user + system) of the worker process so far."""
        return _proc_cpu_s(self.pid) if self.pid else 0.0

    def twin_cpu_s(self) -> float:
        """CPU seconds of the simulated twins' own process(es) (sim server)."""
        return sum(_proc_cpu_s(p) for p in self.twin_pids)

    def recorder_cpu_s(self) -> float:
        """CPU seconds of the recording's writer process so far (0 when not recording)."""
        return _proc_cpu_s(self.recorder_pid) if self.recorder_pid else 0.0

    def pipeline_cpu_s(self) -> float:
        """CPU seconds of the worker's pipeline processes (the near pipeline's,
        ``devices.pipeline_process``) while they run; they start and end with the engine."""
        return sum(_proc_cpu_s(p) for p in self.pipeline_pids)

    def describe(self) -> dict[str, Any]:
        return {"name": self.cfg.name, "path": self.cfg.path, "simulated": self.simulated,
                "worker_pid": self.pid}


def threads_cpu_s() -> dict[str, float]:
    """CPU seconds of every live thread of this process, by thread name (threads of one
    name summed): where the worker's CPU goes, without a profiler's per-call overhead."""
    out: dict[str, float] = {}
    for t in threading.enumerate():
        if t.native_id is not None:
            out[t.name] = out.get(t.name, 0.0) + cpu_seconds(f"self/task/{t.native_id}")
    return out


def _pid_alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie does not)."""
    f = proc_stat(str(pid))
    return bool(f) and f[0] != "Z"


def _wait_pid_gone(pid: int, timeout: float) -> bool:
    """Wait until process ``pid`` (not our child) has ended; True if it did in time."""
    end = time.monotonic() + timeout
    while _pid_alive(pid):
        if time.monotonic() > end:
            return False
        time.sleep(0.05)
    return True


def _proc_cpu_s(pid: int) -> float:
    """CPU seconds process ``pid`` has used (0 when it is gone)."""
    return cpu_seconds(str(pid))


if __name__ == "__main__":
    raise SystemExit(_child_main(sys.argv[1:]))
