"""Engine subscribers that feed the core's measurement pipeline.

:class:`FarPipeline` takes the engine's aligned sets of the four line boards (one
frame counter = one exposure = one lit outer LED), finds the sub-pixel peak of
every raw line with :func:`core.far.peaks.find_peaks` (or takes the board's own
strongest peak in peak mode), and locates the LED in 3-D with
:func:`core.far.linecam.locate` on the calibrated line-camera rig: the far chain,
:func:`core.far.chain.locate_lines`, as the session pipeline and replay run it.  Results go to
``on_result`` as column arrays: ``t`` (s, device time), ``frame`` (counter),
``led`` (strobe phase, -1 unknown), ``X, Y, Z`` (mm, the rig's survey frame, or the
area camera's frame when a ``survey_to_camera`` transform is given — the tracker's
measuring frame, ``core.segmented.frames``), ``n_cams``, ``status``
(``core.far.linecam`` codes; rows that could not be solved keep NaN coordinates and
are counted in ``stats``).

Both pipelines keep a :class:`core.segmented.health.HealthMonitor`: ``health()`` is the
segment's recent solved fraction and its fault (under 50 %), the data the dashboard
shows as a fault; ``on_health`` (when set) gets it after every batch.

Device names must be the rig's camera names (``1L``, ``1R``, ``2L``, ``2R``).
"""

from __future__ import annotations

from collections import Counter
from typing import Callable

import numpy as np

from core.far.chain import locate_lines
from core.far.linecam import OK, LineRig
from core.geometry.attitude import Attitude, Pose
from devices.base import strongest_peaks

#: units of the live result groups ``results/far_points`` and ``results/near_pose`` (beyond
#: the session layer's defaults)
FAR_UNITS = {"led": "1", "n_cams": "1", "status": "1"}
NEAR_UNITS = {"rms_px": "px", "status": "1"}
#: device kinds whose frames are area-camera images for :class:`NearPipeline`
AREA_CAMERA_KINDS = ("areacam", "sim-areacam", "replay")


def far_located(r: dict) -> dict | None:
    """The rows of a :class:`FarPipeline` result with a located LED of known strobe slot
    (what ``results/far_points`` records); None when there is none."""
    ok = (r["status"] == OK) & (r["led"] >= 0)
    return {k: v[ok] for k, v in r.items()} if ok.any() else None


def near_solved(r: dict) -> dict | None:
    """The rows of a :class:`NearPipeline` result with a solved pose (what
    ``results/near_pose`` records); None when there is none."""
    from core.near.pnp import OK as POSE_OK

    ok = r["status"] == POSE_OK
    return {k: v[ok] for k, v in r.items()} if ok.any() else None


def far_truth(rig, far_rig: LineRig) -> Callable | None:
    """The true outer-LED positions ``(t, led) → (k, 3)`` mm when ``rig`` is the simulated
    rig whose scene is seen through ``far_rig`` (its own line cameras); else None."""
    scene = rig.scene
    if far_rig is getattr(scene, "rig", 0) and hasattr(scene, "outer_leds"):
        return scene.outer_leds
    return None


def near_truth(rig, model) -> Callable | None:
    """The true target pose ``t → (euler (k, 3) rad, R, centre (k, 3) mm)`` when ``rig``
    is the simulated rig whose scene is seen through the camera ``model``; else None."""
    scene = rig.scene
    if model is getattr(scene, "camera", 0) and hasattr(scene, "pose"):
        return scene.pose
    return None


def far_reference(res: dict, truth: Callable) -> dict:
    """``reference/far_points``: the true positions of the LEDs of ``res`` at its times."""
    P = truth(res["t"], res["led"])
    return {"t": res["t"], "X": P[:, 0], "Y": P[:, 1], "Z": P[:, 2]}


def area_cameras(rig) -> list[str]:
    """Names of the rig's area cameras (devices of :data:`AREA_CAMERA_KINDS`)."""
    return [d.name for d in rig.devices if d.KIND in AREA_CAMERA_KINDS]


class FarPipeline:
    def __init__(self, rig: LineRig, on_result: Callable[[dict], None] | None = None,
                 estimator: str = "gauss3", min_snr: float = 8.0, survey_to_camera=None):
        from core.segmented.health import HealthMonitor
        self.rig = rig
        self.survey_to_camera = survey_to_camera
        self.monitor = HealthMonitor("far")
        self.on_health: Callable | None = None
        self.names = tuple(rig.names)
        self.on_result = on_result
        self.estimator = estimator
        self.min_snr = min_snr
        self.stats: Counter[str] = Counter()

    def process(self, sets: list) -> dict | None:
        if not sets:
            return None
        lines, peaks = {}, {}
        for n in self.names:
            frames = [s.frames.get(n) for s in sets]
            rows = [i for i, f in enumerate(frames) if f is not None and f.kind == "line"]
            lines[n] = (rows, np.stack([frames[i].data for i in rows]) if rows else None)
            # boards in peak mode send their own peaks (u, amplitude): the strongest one
            own = [i for i, f in enumerate(frames) if f is not None and f.kind == "peaks"
                   and len(f.data)]
            peaks[n] = (own, strongest_peaks([frames[i].data for i in own])[0][:, 0])
        _, loc = locate_lines(self.rig, lines, len(sets), self.estimator, self.min_snr, peaks)
        led = np.full(len(sets), -1)
        for i, s in enumerate(sets):
            for f in s.frames.values():
                if f.meta.get("strobe") is not None:
                    led[i] = f.meta["strobe"]
                    break
        ok = loc.status == OK
        dark = loc.n_cams == 0
        self.stats["sets"] += len(sets)
        self.stats["located"] += int(ok.sum())
        self.stats["dark"] += int(dark.sum())               # no LED lit (strobe dark slot)
        self.stats["not_located"] += int((~ok & ~dark).sum())
        self.monitor.add(ok[led >= 0])               # frames whose strobe slot is lit
        P = loc.points
        if self.survey_to_camera is not None:
            P = self.survey_to_camera.apply(P)
        res = {"t": np.array([s.t for s in sets]), "frame": np.array([s.counter for s in sets]),
               "led": led, "X": P[:, 0], "Y": P[:, 1], "Z": P[:, 2],
               "n_cams": loc.n_cams.astype(np.int16), "status": loc.status.astype(np.int16)}
        return res

    def health(self):
        """The far segment's :class:`core.segmented.health.SegmentHealth`."""
        return self.monitor.health()

    def __call__(self, sets: list) -> None:
        res = self.process(sets)
        if res is not None and self.on_result is not None:
            self.on_result(res)
        if self.on_health is not None:
            self.on_health(self.health())


#: the near pipeline as :class:`devices.pipeline_process.PipelineProcess` names it (a
#: process of its own: the GUI's worker and ``posemeter acquire``)
NEAR_FACTORY = "devices.pipeline:NearPipeline"


class NearPipeline:
    """Area-camera frames → LED centres (:func:`core.near.blobs.detect_frame`), ring
    identification (:func:`core.near.blobs.identify_ring`, tracking the previous frame) →
    planar pose (:func:`core.near.pnp.solve_planar_pose`, LM refined, flip resolved by
    continuity).  ``on_result`` gets ``t``, ``frame``, ``X, Y, Z`` (mm, target centre in
    the camera frame), ``pitch, yaw, roll`` (rad), ``rms_px``, ``status``; frames where
    the four LEDs were not found are counted (``stats["no_ring"]``), not returned.
    A ``frames`` subscriber; only ``image`` frames are used.
    """

    def __init__(self, camera, target, on_result: Callable[[dict], None] | None = None,
                 sigma_px: float = 0.05):
        from core.near.blobs import BlobParams
        from core.segmented.health import HealthMonitor
        self.monitor = HealthMonitor("near")
        self.on_health: Callable | None = None
        self.camera, self.target = camera, target
        self.on_result = on_result
        self.sigma = sigma_px
        self.params = BlobParams()
        self.previous = None
        self.stats: Counter[str] = Counter()

    def process(self, frames: list) -> dict | None:
        from core.near.blobs import detect_frame, identify_ring
        from core.near.pnp import OK as POSE_OK
        from core.near.pnp import solve_planar_pose

        imgs = [f for f in frames if f.kind == "image"]
        if not imgs:
            return None
        uv, keep = [], []
        lit = []
        for f in imgs:
            b = detect_frame(f.data, self.params)
            ring = identify_ring(b[:, :2], self.previous)
            self.stats["frames"] += 1
            if len(b):
                lit.append(len(keep))
            if np.all(np.isfinite(ring)):
                self.previous = ring
                uv.append(ring)
                keep.append(f)
            else:
                if len(b):
                    lit[-1] = -1                    # LEDs seen, no ring: unsolved
                self.previous = None
                self.stats["no_ring"] += 1
        if not keep:
            self.monitor.add([False] * len(lit))
            return None
        res = solve_planar_pose(self.camera, self.target, np.stack(uv), sigma_px=self.sigma,
                                track=True)
        ok = res.status == POSE_OK
        self.monitor.add([i >= 0 and bool(ok[i]) for i in lit])   # frames with LEDs seen
        self.stats["solved"] += int(ok.sum())
        self.stats["not_solved"] += int((~ok).sum())
        return {"t": np.array([f.t_device for f in keep]),
                "frame": np.array([f.counter for f in keep]),
                **Pose(res.t, Attitude(res.euler)).columns(),
                "rms_px": res.rms_px, "status": res.status.astype(np.int16)}

    def health(self):
        """The near segment's :class:`core.segmented.health.SegmentHealth`."""
        return self.monitor.health()

    def __call__(self, frames: list) -> None:
        res = self.process(frames)
        if res is not None and self.on_result is not None:
            self.on_result(res)
        if self.on_health is not None:
            self.on_health(self.health())
