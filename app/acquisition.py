"""The application's acquisition controller (no Qt): rig, engine, pipelines, recording.

:class:`Acquisition` owns the rig (its simulated twins start with it), makes a new
:class:`devices.engine.Engine` for every start, subscribes the far and near
pipelines (``devices.pipeline``) on their own threads, and reduces their results
*on those threads* to dashboard samples, which it hands to ``post`` — in the
application :meth:`app.qtbridge.Bridge.post`, the one way into the GUI thread.

Posted kinds (payloads are plain dicts / frames; angles in rad, lengths in mm,
times ``t`` in s on the devices' clock):

``sample``
    one batch of dashboard samples: ``segment`` (``"far"``/``"near"``), ``t`` (k,),
    ``pos`` (k, 3) target centre, ``att`` (k, 3) pitch, yaw, roll (NaN on the far
    segment, which measures position only), ``pos_err`` (k, 3) against the truth
    (simulated rig; else NaN), ``att_err_tilt`` (k, 3) pitch and roll against the
    tilt sensor (yaw NaN), ``att_err_truth`` (k, 3).
``tilt``
    every tilt-sensor batch: ``device``, ``t``, ``pitch``, ``roll``.
``line``, ``peaks``, ``image``
    the newest frame of a device (``latest`` policy: display only).
``event``
    every :class:`devices.base.Event`.
``health``
    a segment's recent solved fraction (``latest`` policy, key ``"far"``/``"near"``):
    :meth:`core.segmented.health.SegmentHealth.as_dict` — ``segment``, ``solved``,
    ``expected``, ``fraction``, ``fault`` (under 50 %: show it as a fault), ``cause``.

Far segment: the pipeline gives the lit outer LED's position per aligned set.  Every
``FAR_SAMPLE_S`` (20 ms) of device time (at 2 kHz several strobe cycles; one dispatch, or
a part of a call that coalesced several) becomes one sample:
the centre is the mean of the four LEDs' mean positions
(:func:`core.far.strobe.ring_centre`), the error the mean of the per-LED
errors against the true LED positions.

Recording: a :class:`devices.recorder.SessionSink` on a
:class:`core.session.SessionRecorder` (kind ``acquisition``, the groups of
``posemeter acquire``), attached and detached while the engine runs through a
gate, so recording can start and stop without restarting the acquisition.  The
recorder flushes every 0.25 s: a crash loses at most that.

Length (over 400 lines): one controller owns the engine's lifecycle, the pipelines it
subscribes and the recording, which must start and stop together.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from core.far.strobe import DEFAULT_PATTERN, ring_centre
from core.geometry.attitude import Attitude, Pose
from core.stats import wrap_angle
from devices.engine import QueuedSubscriber
from devices.rigconfig import Rig, load_rig

Post = Callable[..., None]


def far_sample(res: dict, truth: Callable | None) -> dict | None:
    """One dashboard sample from a far-pipeline batch (see the module docstring)."""
    ok = (res["status"] == 0) & (res["led"] >= 0) & np.isfinite(res["X"])
    if not ok.any():
        return None
    led = res["led"][ok] % 4
    P = np.column_stack([res["X"][ok], res["Y"][ok], res["Z"][ok]])
    t = res["t"][ok]
    centre = ring_centre(P, led)
    if centre is None:                # the centre needs the whole ring
        return None
    err = np.full(3, np.nan)
    if truth is not None:
        err = (P - truth(t, led)).mean(0)
    nan3 = np.full((1, 3), np.nan)
    return {"segment": "far", "t": np.array([t.mean()]), "pos": centre[None],
            "att": nan3, "pos_err": err[None], "att_err_tilt": nan3, "att_err_truth": nan3}


#: a far dashboard sample covers this much device time (several strobe cycles)
FAR_SAMPLE_S = 0.02
#: ... and at least this many frames (two cycles of the default strobe pattern)
MIN_RING_FRAMES = 2 * len(DEFAULT_PATTERN)


def _far_bins(t: np.ndarray, every_s: float) -> list[np.ndarray]:
    """Row indices of each ``every_s`` bin of device time ``t`` (s), in order; a bin
    holds at least :data:`MIN_RING_FRAMES` frames whatever the line rate."""
    ft = np.unique(t[np.isfinite(t)])
    dt = float(np.median(np.diff(ft))) if len(ft) > 1 else 0.0
    every_s = max(every_s, MIN_RING_FRAMES * dt)
    k = np.floor((t - np.nanmin(t)) / every_s)
    k[~np.isfinite(k)] = -1
    return np.split(np.arange(len(t)), np.flatnonzero(np.diff(k)) + 1)


def far_samples(res: dict, truth: Callable | None, every_s: float = FAR_SAMPLE_S) -> list[dict]:
    """Dashboard samples of a far result, one per ``every_s`` of device time: however
    many dispatches a pipeline call holds (a coalesced call after a pause holds many),
    the dashboard gets the same time resolution (one call of :class:`FarSampler`, its
    carried remainder dropped)."""
    return FarSampler(truth, every_s)(res)


_FAR_KEYS = ("t", "led", "status", "X", "Y", "Z")


class FarSampler:
    """:func:`far_samples` over a stream of pipeline calls: the last bin of a call
    that does not yet hold the whole ring is carried into the next call (at a low line
    rate one dispatch holds less than a strobe cycle, and no call alone would ever give
    a sample); carried rows older than ``max_carry_s`` are dropped."""

    def __init__(self, truth: Callable | None, every_s: float = FAR_SAMPLE_S,
                 max_carry_s: float = 0.5):
        self.truth, self.every_s, self.max_carry_s = truth, every_s, max_carry_s
        self.carry: dict | None = None

    def __call__(self, r: dict) -> list[dict]:
        res = {c: np.asarray(r[c]) for c in _FAR_KEYS}
        if self.carry is not None:
            res = {c: np.concatenate([self.carry[c], res[c]]) for c in _FAR_KEYS}
            self.carry = None
        t = res["t"].astype(float)
        if len(t) == 0 or not np.isfinite(t).any():
            return []
        bins = _far_bins(t, self.every_s)
        out = []
        for i, idx in enumerate(bins):
            s = far_sample({c: v[idx] for c, v in res.items()}, self.truth)
            if s is not None:
                out.append(s)
            elif i == len(bins) - 1 and np.nanmax(t) - np.nanmin(t[idx]) < self.max_carry_s:
                self.carry = {c: v[idx] for c, v in res.items()}
        return out


class _TiltHistory:
    """The newest tilt samples (written on the dispatch thread, read by the near
    pipeline's thread): pitch/roll at any time by linear interpolation."""

    def __init__(self, n: int = 512):
        self.t = np.full(n, np.nan)
        self.v = np.full((n, 2), np.nan)
        self.i = 0
        self.lock = threading.Lock()

    def add(self, t, v) -> None:
        n = len(self.t)
        t, v = np.asarray(t, float)[-n:], np.asarray(v, float)[-n:]
        with self.lock:
            idx = (self.i + np.arange(len(t))) % n
            self.t[idx] = t
            self.v[idx] = v
            self.i += len(t)

    def at(self, t) -> np.ndarray:
        with self.lock:
            ok = np.isfinite(self.t)
            tt, vv = self.t[ok], self.v[ok]
        out = np.full((len(t), 2), np.nan)
        if len(tt) < 2:
            return out
        o = np.argsort(tt)
        tt, vv = tt[o], vv[o]
        inside = (t >= tt[0] - 0.06) & (t <= tt[-1] + 0.06)
        for j in range(2):
            out[:, j] = np.where(inside, np.interp(t, tt, vv[:, j]), np.nan)
        return out


class _Abandonable:
    """A pipeline callable that can be told to skip the rest of its backlog (closing)."""

    def __init__(self, fn: Callable, name: str):
        self.fn = fn
        self.__name__ = name
        self.abandon = False

    def __call__(self, batch) -> None:
        if not self.abandon:
            self.fn(batch)


def _app_event(message: str, kind: str = "info"):
    from devices.base import Event
    return Event("app", kind, message, time.time())


def free_path(path: str | Path) -> Path:
    """``path``, or ``stem_1.h5``, ``stem_2.h5`` … when it exists: a recording never
    overwrites an earlier session."""
    p = Path(path)
    k = 1
    while p.exists():
        p = Path(path).with_name(f"{Path(path).stem}_{k}{Path(path).suffix}")
        k += 1
    return p


class Recording:
    """A session file being written: recorder + sink (see the module docstring)."""

    def __init__(self, path: str | Path, acq: "Acquisition", line_every: int = 1,
                 image_every: int = 6):
        from core.session.recorder_process import RecorderProcess
        from devices.recorder import SessionSink

        p = free_path(path)
        self.path = str(p)
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
        except (FileExistsError, NotADirectoryError):
            # a file where a folder of the path must be: say which (mkdir's own message
            # named only the file, "[Errno 17] File exists: '/etc/passwd'")
            f = next((q for q in [p.parent, *p.parent.parents] if q.exists() and not q.is_dir()),
                     p.parent)
            raise OSError(f"{f} is a file, not a folder (for {p})") from None
        from devices.rig_beams import session_kind
        kind, config = session_kind(acq.cfg)     # a System A rig records a "beams" session
        self.rec = RecorderProcess(p, kind, spare=True, config=config,
                                   title=f"posemeter gui acquisition on {acq.cfg.name}",
                                   provenance={"command": "posemeter gui",
                                               "rig_file": acq.cfg.path})
        for name, record in acq.rig.calibration_records().items():
            self.rec.add_calibration(name, record)
        self.sink = SessionSink(self.rec, image_every=image_every, line_every=line_every)
        self.started = time.time()

    def close(self, status: str = "success") -> dict:
        self.sink.close()
        if self.sink.error is not None and status == "success":
            status = "failed"
        self.rec.close(status)
        return dict(self.sink.stats)


class Acquisition:
    """Rig + engine + pipelines + optional recording; every result goes to ``post``."""

    def __init__(self, rig: str | Path | None = None, post: Post | None = None,
                 queue_batches: int = 25, coalesce: bool = False,
                 near_process: bool = False):
        self.cfg = load_rig(rig)
        #: pipeline queue length (batches); beyond it batches are dropped and counted
        self.queue_batches = int(queue_batches)
        #: a pipeline that fell behind takes every waiting batch in one call
        self.coalesce = bool(coalesce)
        #: the near pipeline runs in a process of its own (devices.pipeline_process)
        self.near_process = bool(near_process)
        self.rig = Rig(self.cfg)
        self.post = post or (lambda *a, **k: None)
        self.engine = None
        self.far = self.near = None
        self._pipes: list = []          # what has an ``abandon`` flag
        self._own_queues: list = []     # what has ``name``, ``stats``, ``close(timeout)``
        self.tilt = _TiltHistory()
        self._rec_lock = threading.Lock()
        self.recording: Recording | None = None
        self._opened = False
        self.t0: float | None = None
        self.t_stopped: float | None = None     # host time of the last Stop
        #: the drivers' own counters at Start (they live as long as the device): the
        #: figures shown are this acquisition's only
        self._baseline: dict[str, dict] = {}
        self.last_stop_s: float | None = None
        self._stats: dict = {}
        #: devices the operator disconnected (they stay so across Stop/Start)
        self.disabled: set[str] = set()

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> "Acquisition":
        if not self._opened:
            self.rig.start()
            self._opened = True
            if self.near_process:
                from devices.pipeline import NEAR_FACTORY, area_cameras
                if area_cameras(self.rig) and self.rig.area_camera_model() is not None:
                    # the near pipeline's process, started now and waiting: Start only
                    # builds its pipeline (devices/pipeline_process.py, "Start-up")
                    from devices.pipeline_process import prespawn
                    prespawn(NEAR_FACTORY)
        return self

    @property
    def devices(self) -> dict:
        return {d.name: d for d in self.rig.devices}

    @property
    def running(self) -> bool:
        return self.engine is not None

    @property
    def simulated(self) -> bool:
        return any(d.sim for d in self.cfg.devices)

    def start(self, done: Callable | None = None) -> None:
        """Start a new engine on the rig (no-op when running).  ``done(None, error)``, when
        given, is called when it has started (here: before returning; the worker's
        stand-in :class:`app.worker.WorkerAcquisition` returns at once) — the error
        passed instead of raised."""
        if done is not None:
            try:
                self.start()
            except Exception as exc:
                done(None, exc)
            else:
                done(None, None)
            return
        if self.engine is not None:
            return
        self.open()
        # a simulated device process that ended is started again (Stop/Start recovers)
        back = self.rig.restart_twins()
        eng = self.rig.engine(disabled=sorted(self.disabled))
        eng.subscribe(self._on_frames)
        eng.subscribe(lambda ev: self.post("event", ev), "events")
        self._pipes = []
        self._own_queues = []
        self.far = self._far_pipeline(eng)
        self.near = self._near_pipeline(eng)
        self.system_a = None
        if self.cfg.raw.get("beams"):            # System A: app/systema.py
            from app.systema import SystemALive
            self.system_a = SystemALive(self, eng, self.post, self._append, self.queue_batches)
            self._own_queues.append(self.system_a.queue)
        self._baseline = {d.name: dict(d.counters()) for d in self.rig.devices}
        self._stats = {}
        self.t0 = time.time()
        self.engine = eng
        eng.start()
        if back:
            self.post("event", _app_event(f"simulated device process started again "
                                          f"(pid {self.rig._server.proc.pid}): "
                                          f"{', '.join(back)}"))

    def stop(self, abandon: bool = False) -> float:
        """Stop the engine (recording, if any, is closed too); returns the engine's
        shutdown time (s).  ``abandon``: the pipelines drop their backlog (closing)."""
        eng, self.engine = self.engine, None
        if eng is None:
            return 0.0
        for p in self._pipes:
            p.abandon = abandon
        t = eng.stop()
        self.t_stopped = time.time()
        for q in self._own_queues:          # after the engine: nothing more is queued
            q.close(10.0)
        self._stats = self._with_queues(self._safe_stats(eng))
        self.last_stop_s = t
        self.stop_recording("aborted" if abandon else "success")
        return t

    def close(self) -> float:
        for q in self._own_queues:       # no next near process: nothing will start again
            if getattr(q, "spare", False):
                q.spare = False
        t = self.stop(abandon=True)
        self.stop_recording("aborted")
        if self._opened:
            self.rig.stop()
            self._opened = False
        if self.near_process:
            from devices.pipeline_process import discard_spares
            discard_spares()
        return t

    # ------------------------------------------------------------------ recording
    def start_recording(self, path: str | Path, line_every: int = 1, image_every: int = 6,
                        done: Callable | None = None) -> str | None:
        """Record to ``path``: the file's path (a number added if it exists); with
        ``done``, ``done(path, error)`` instead (as :meth:`start`)."""
        if done is not None:
            try:
                p = self.start_recording(path, line_every, image_every)
            except (OSError, ValueError) as exc:
                done(None, exc)
            else:
                done(p, None)
            return None
        self.stop_recording()
        r = Recording(path, self, line_every, image_every)
        with self._rec_lock:
            self.recording = r
        return r.path

    def stop_recording(self, status: str = "success") -> dict | None:
        with self._rec_lock:
            r, self.recording = self.recording, None
        return None if r is None else r.close(status)

    def _append(self, section: str, group: str, cols: dict, units: dict | None = None) -> None:
        with self._rec_lock:
            if self.recording is not None:
                self.recording.sink.append(section, group, cols, units)

    # ------------------------------------------------------------------ counters
    def _safe_stats(self, eng) -> dict:
        for _ in range(3):   # counters are plain dicts updated by the device threads
            try:
                return self._since_start(eng, eng.stats())
            except RuntimeError:
                continue
        return {}

    def _since_start(self, eng, st: dict) -> dict:
        """The drivers' counters minus their values at Start (the engine's own counters
        are per engine already)."""
        for name, base in self._baseline.items():
            c = st.get(name)
            if c is None:
                continue
            own = eng.counts.get(name, {})
            for k, v0 in base.items():
                if k not in own and isinstance(c.get(k), (int, float)) and \
                        isinstance(v0, (int, float)):
                    c[k] = c[k] - v0
        return st

    def stats(self) -> dict:
        """The engine's counters (the last run's after a stop)."""
        eng = self.engine
        if eng is not None:
            self._stats = self._with_queues(self._safe_stats(eng)) or self._stats
        faults = self.twin_faults()
        for name, c in self._stats.items():
            if name != "engine" and isinstance(c, dict):
                if name in faults:
                    c["twin_fault"] = faults[name]
                else:
                    c.pop("twin_fault", None)
        return self._stats

    def _with_queues(self, st: dict) -> dict:
        """Add the counters of the app's own pipeline queues to the engine's."""
        if st:
            e = st.setdefault("engine", {})
            for q in self._own_queues:
                for k, v in dict(q.stats).items():
                    e[f"subscriber.{q.name}.{k}"] = v
        return st

    # ------------------------------------------------------------------ subscribers
    def _on_frames(self, frames: list) -> None:
        """Dispatch thread: display frames, tilt samples, recording."""
        f = frames[-1]
        if f.kind in ("line", "peaks"):
            for g in reversed(frames):      # show a lit frame, not the strobe's dark slot
                if g.meta.get("strobe") not in (None, -1):
                    f = g
                    break
        if f.kind in ("line", "peaks", "image"):
            self.post(f.kind, f, key=f.device, latest=True)
        elif f.kind == "tilt":
            t = np.array([g.t_device for g in frames])
            v = np.array([g.data for g in frames], float).reshape(-1, 2)
            self.tilt.add(t, v)
            self.post("tilt", {"device": f.device, "t": t, "pitch": v[:, 0], "roll": v[:, 1],
                               "counter": f.counter})
            self._append("reference", "near_pose_tilt", {"t": t, "pitch": v[:, 0],
                                                         "roll": v[:, 1]})
        with self._rec_lock:
            if self.recording is not None:
                self.recording.sink(frames)

    def _far_pipeline(self, eng):
        from devices.pipeline import FAR_UNITS, FarPipeline, far_located, far_reference, far_truth

        far_rig = self.rig.linecam_rig()
        if far_rig is None or eng.aligner is None or set(far_rig.names) - set(eng.devices):
            return None
        truth = far_truth(self.rig, far_rig)
        sampler = FarSampler(truth)

        def on_result(r: dict) -> None:
            res = far_located(r)
            if res is not None:
                self._append("results", "far_points", res, FAR_UNITS)
                if truth is not None:
                    self._append("reference", "far_points", far_reference(res, truth))
            for s in sampler(r):
                self.post("sample", s)

        fp = FarPipeline(far_rig, on_result, survey_to_camera=self.rig.survey_to_camera())
        fp.on_health = lambda h: self.post("health", h.as_dict(), key="far", latest=True)
        g = _Abandonable(fp, "far_pipeline")
        self._pipes.append(g)
        # a short queue: when the machine cannot keep up, whole batches are dropped (and
        # counted) rather than the display falling seconds behind; the raw lines are
        # recorded in full all the same, so a replay recomputes every point
        # coalescing, at most one call per dashboard sample period: the pipeline's fixed
        # cost per call (~1 ms) is paid 50 times a second, not at every dispatch
        eng.subscribe(g, "aligned", own_thread=True, max_batches=self.queue_batches,
                      coalesce=self.coalesce, min_period_s=FAR_SAMPLE_S)
        return fp

    def _near_pipeline(self, eng):
        from devices.pipeline import (
            NEAR_FACTORY,
            NEAR_UNITS,
            NearPipeline,
            area_cameras,
            near_solved,
            near_truth,
        )

        cams = area_cameras(self.rig)
        model = self.rig.area_camera_model()
        if not cams or model is None:
            return None
        pose = near_truth(self.rig, model)
        cam = cams[0]

        def on_result(r: dict) -> None:
            res = near_solved(r)
            if res is None:
                return
            t = res["t"]
            pos = np.column_stack([res["X"], res["Y"], res["Z"]])
            att = np.column_stack([res["pitch"], res["yaw"], res["roll"]])
            self._append("results", "near_pose", res, NEAR_UNITS)
            k = len(t)
            pos_err = np.full((k, 3), np.nan)
            att_truth = np.full((k, 3), np.nan)
            if pose is not None:
                e, _, c = pose(t)
                pos_err = pos - c
                att_truth = wrap_angle(att - e)
                self._append("reference", "near_pose",
                             {"t": t, **Pose(c, Attitude(e)).columns()})
            tilt = self.tilt.at(t)
            att_tilt = np.column_stack([att[:, 0] - tilt[:, 0], np.full(k, np.nan),
                                        att[:, 2] - tilt[:, 1]])
            self.post("sample", {"segment": "near", "t": t, "pos": pos, "att": att,
                                 "pos_err": pos_err, "att_err_tilt": att_tilt,
                                 "att_err_truth": att_truth})

        def on_health(h) -> None:
            self.post("health", h.as_dict(), key="near", latest=True)

        if self.near_process:
            # its own interpreter: the pose solver's many small numpy calls no longer pay
            # for this one's threads (devices/pipeline_process.py says how much)
            from devices.pipeline_process import PipelineProcess
            def on_fault(message: str) -> None:
                self.post("event", _app_event(f"{message}: no near-segment results until "
                                              "the next Start", "error"))

            npl = PipelineProcess(NEAR_FACTORY, (model, self.rig.near_target()),
                                  name="near_pipeline", on_result=on_result,
                                  on_health=on_health, on_fault=on_fault, spare=True)
            self._pipes.append(npl)
            self._own_queues.append(npl)
            q = npl
        else:
            npl = NearPipeline(model, self.rig.near_target(), on_result)
            npl.on_health = on_health
            # the pipeline's own thread and queue get the camera's batches only (routed
            # on the dispatch thread), so the line boards' many batches never fill it
            g = _Abandonable(npl, "near_pipeline")
            self._pipes.append(g)
            q = QueuedSubscriber(g, "near_pipeline", max_batches=self.queue_batches,
                                 coalesce=self.coalesce)
            self._own_queues.append(q)

        def near(frames) -> None:
            if frames[0].device == cam:
                q(frames)

        eng.subscribe(near)
        return npl

    # ------------------------------------------------------------------ device actions
    def control(self, name: str, action: str) -> dict:
        """The operator's ``connect`` / ``disconnect`` / ``restart`` of device ``name``
        (running or not: a disconnected device stays so at the next Start).  ``restart``
        of a simulated device whose process ended starts that process again first.
        Returns ``{"restarted_twins": [...]}``."""
        if name not in self.devices:
            raise ValueError(f"no device {name!r} on this rig; devices: "
                             f"{', '.join(self.devices)}")
        from devices.engine import Engine
        if action not in Engine.CONTROLS:
            raise ValueError(f"device action {action!r}: one of {', '.join(Engine.CONTROLS)}")
        (self.disabled.add if action == "disconnect" else self.disabled.discard)(name)
        back: list[str] = []
        if action in ("restart", "connect") and name in self.rig.twin_faults():
            back = self.rig.restart_twins()
            self.post("event", _app_event(f"simulated device process started again (pid "
                                          f"{self.rig._server.proc.pid}): {', '.join(back)}"))
        eng = self.engine
        if eng is not None:
            eng.control(name, action)
        return {"restarted_twins": back}

    def twin_faults(self) -> dict[str, str]:
        """Simulated devices whose twin process is gone, with why."""
        return self.rig.twin_faults() if self._opened else {}

    def configure(self, name: str, changes: dict) -> dict:
        """Validate and apply parameter changes to device ``name`` (the open device too);
        :class:`core.io.errors.InputError` names what is wrong.  Returns all its values."""
        d = self.devices.get(name)
        if d is None:
            raise ValueError(f"no device {name!r} on this rig")
        d.configure(**changes)
        return d.params.as_dict()

    def zero_tilt(self, name: str) -> bool:
        d = self.devices.get(name)
        if d is None or not hasattr(d, "zero"):
            return False
        d.zero()
        return True

    def inject(self, device: str, kind: str, n: float = 1) -> bool:
        """Tell a simulated twin to fail (``kind`` as its ``inject``): the sim server's
        board, an in-process board twin, or a simulated camera."""
        srv = getattr(self.rig, "_server", None)
        if srv is not None and device in getattr(self.rig, "server_devices", ()):
            if not srv.alive():
                return False
            srv.inject(device, kind, n)
            return True
        for t in self.rig.twins:
            if getattr(t, "camera", None) == device and hasattr(t, "inject"):
                t.inject(kind, n)
                return True
        d = self.devices.get(device)
        if d is not None and hasattr(d, "inject"):
            d.inject(kind, int(n))
            return True
        return False

    def set_view(self, devices) -> None:
        """In-process every display frame reaches the bridge (nothing to select)."""

    def describe(self) -> dict[str, Any]:
        return {"name": self.cfg.name, "path": self.cfg.path, "simulated": self.simulated}
