"""System A wall cameras: the simulated twin of a high-speed wall camera.

A real wall camera is an :class:`devices.areacam.AreaCamera` (OpenCV
``VideoCapture`` index, URL or file, with ``exposure`` and ``gain``); rig type
``wallcam``.  :class:`SimWallCamera` is its twin: it renders the wall as that
camera sees it (:class:`devices.scene_beams.BeamsScene`: texture, uneven light,
the nine feature marks, the two laser spots moving with the attitude sweep) at
the camera's real size and rate.

Rendering is cheap and is the core's (:func:`wall_renderer`,
:class:`core.system_a.render.WallRenderer`, as ``posemeter simulate beams --images``
renders): the static wall is rendered once, with ``bank`` pre-computed noisy versions
of it; frame ``k`` is bank image ``k % bank`` in slot ``k`` of a shared-memory
ring (:class:`devices.shmring.ShmRing`; when ``slots`` is a multiple of ``bank`` a slot
always holds the same bank image, so only the rectangles of the spots it last held are
restored, not the megapixel copied) with the two spots drawn as small elliptical
Gaussian patches (:meth:`devices.scene_beams.BeamsScene.spots`: the beam's elliptical
cross-section projected obliquely onto the wall, turning with the attitude, reflected
by the wall's texture, with shot noise; beam line 1's spot saturates).  ``Frame.data`` is a view of
that slot: no copy from here to the pipeline (``meta["ring"]`` is the ring, whose
``valid(counter)`` says whether the slot still holds the frame).

Triggering: frame ``k`` is exposed at ``epoch + k / fps``; cameras built with the
same ``epoch`` and ``fps`` share counters and time stamps, as two cameras on one
trigger line do (the engine aligns them by counter).  With a shared
:class:`Trigger`, no camera delivers before all of them are open (the trigger
generator starts once every camera is armed), so the first frame pair is already
complete; its ``on_start`` callbacks get the start time (the simulated rig starts
the turntable's sweep there).  Like a driver's capture
buffers, a reader up to ``buffers`` frames late still gets every frame; later, the
oldest are lost and counted (``missing``).  ``inject("drop", n)`` loses n frames.
"""

from __future__ import annotations

import collections
import threading
import time
from typing import Any, Mapping

import numpy as np

from devices.areacam import _Paced
from devices.base import Frame
from devices.params import Param
from devices.shmring import ShmRing

#: exposure and gain at which the wall and spots have their nominal brightness
REF_EXPOSURE_US, REF_GAIN = 500.0, 1.0
#: frames whose spot geometry a twin computes in one call
AHEAD = 16


def wall_renderer(scene, name: str, seed: int = 0, scale: float = 1.0, noise_dn: float = 2.0,
                  bank: int = 8):
    """The core renderer (:class:`core.system_a.render.WallRenderer`) of camera ``name``'s
    wall: its true camera and marks (the nine features, the plumb-line and string dots),
    8-bit, the light scaled by ``scale`` (exposure × gain), read noise ``noise_dn`` DN,
    ``bank`` noisy copies.  The wall's texture depends on ``seed`` only."""
    from core.system_a.render import WallLook, WallRenderer, wall_marks

    w = scene.walls[name]
    look = WallLook(bits=8, wall_level=WallLook.wall_level * scale,
                    read_noise=max(noise_dn, 0.0) / 255.0, n_noise=bank)
    return WallRenderer(w.camera, wall_marks(w), look, seed=seed + 101 * (name != "wall1"))


class Trigger:
    """A trigger line shared by simulated cameras: starts when ``n`` cameras are armed."""

    def __init__(self, n: int, on_start=()):
        self.n = n
        self.armed: set[str] = set()
        self.t_start: float | None = None
        self.on_start = list(on_start)
        self._lock = threading.Lock()

    def arm(self, name: str) -> None:
        with self._lock:
            self.armed.add(name)
            if self.t_start is None and len(self.armed) >= self.n:
                self.t_start = time.time()
                for fn in self.on_start:
                    fn(self.t_start)


class SimWallCamera(_Paced):
    KIND = "sim-wallcam"
    PARAMS = (
        Param("fps", "Hz", 100.0, float, 0.1, 2000),
        Param("exposure", "us", REF_EXPOSURE_US, float, 1, 1e6),
        Param("gain", "x", REF_GAIN, float, 0.1, 64),
        Param("noise", "DN", 1.0, float, 0, 50, doc="read-out noise, 1 sigma (shot noise "
              "comes on top)"),
        Param("spot_peak", "DN", 357.0, float, 1, 5000, doc="beam line 1's spot peak above "
              "the wall at the reference exposure and start attitude; above 255 - wall its "
              "core saturates"),
        Param("spot2_peak", "DN", 178.0, float, 1, 5000, doc="beam line 2's spot peak"),
        Param("bank", "frames", 8, int, 1, 64, doc="pre-computed noise frames"),
        Param("slots", "frames", 64, int, 4, 1024, doc="shared-memory ring size"),
        Param("buffers", "frames", 10, int, 1, 64, doc="capture buffers: lateness tolerated"),
        Param("seed", "", 0, int),
    )

    def __init__(self, name: str, scene=None, epoch: float | None = None,
                 trigger: Trigger | None = None, **params: Any):
        super().__init__(name, **params)
        self.trigger = trigger
        if scene is None:
            from devices.scene_beams import BeamsScene
            scene = BeamsScene(t0=epoch)
        self.scene = scene
        self.epoch = time.time() if epoch is None else epoch
        self.ring: ShmRing | None = None
        self.renderer = None
        self._build_bank()                    # here, so that open() is quick
        self.wall = self.renderer.wall        # the noise-free wall (float32 DN)
        self._faults: collections.deque = collections.deque()
        self._last = None
        self._next: int | None = None
        self._held: dict[int, tuple] = {}     # ring slot → what the renderer left in it
        self._ahead: tuple | None = None       # (key, first counter, uv, cov, rel) ahead

    @property
    def image_size(self) -> tuple[int, int]:
        H, W = self.wall.shape
        return W, H

    def inject(self, kind: str, n: int = 1) -> None:
        if kind != "drop":
            raise ValueError("SimWallCamera faults: 'drop'")
        self._faults.append(int(n))

    def _scale(self) -> float:
        return (self.params["exposure"] / REF_EXPOSURE_US) * (self.params["gain"] / REF_GAIN)

    def _build_bank(self) -> None:
        p = self.params
        self.renderer = wall_renderer(self.scene, self.name, p["seed"], self._scale(),
                                      p["noise"] * p["gain"], p["bank"])

    def _open(self) -> None:
        if self.ring is None:
            self.ring = ShmRing(self.params["slots"], self.wall.shape)
            self._held = {}
        self._next = None
        if self.trigger is not None:
            self.trigger.arm(self.name)

    def _close(self) -> None:
        pass

    def release(self) -> None:
        """Free the shared memory (after the last consumer is done with the frames)."""
        if self.ring is not None:
            self.ring.close()
            self.ring = None

    def _apply(self, changes: Mapping[str, Any]) -> None:
        if {"exposure", "gain", "noise", "bank", "seed"} & set(changes):
            self._build_bank()

    def render(self, counter: int, t: float) -> np.ndarray:
        """Frame ``counter`` (exposed at ``t``) into its ring slot; returns the view.

        Cheap by construction, as the twin should be on a host that also runs the
        application: the slot is restored from the noise bank only where the frame it
        held had its spots (:meth:`WallRenderer.render`'s ``held``; the ring's slot count
        is a multiple of the bank's, so a slot always holds the same bank frame), and the
        spots' geometry is computed for :data:`AHEAD` frames at a time."""
        img = self.ring.slot(counter)
        uv, cov, rel = self._spots(counter, t)
        peak = rel * np.array([self.params["spot_peak"], self.params["spot2_peak"]]) \
            * (self._scale() / 255.0)
        slot = counter % self.ring.slots
        self.renderer.render(counter, uv, cov, peak, out=img, held=self._held.get(slot))
        self._held[slot] = self.renderer.drawn
        self.ring.commit(counter)
        return img

    def _spots(self, counter: int, t: float):
        """The scene's spots for frame ``counter`` at ``t``, from a block of the next
        :data:`AHEAD` frames' computed at once (recomputed when the sweep's start, the rate
        or ``t`` is not the trigger's)."""
        fps = self.params["fps"]
        if t != self.epoch + counter / fps:
            return self.scene.spots(self.name, t)
        key = (getattr(getattr(self.scene, "sweep", None), "t0", None), fps)
        a = self._ahead
        if a is None or a[0] != key or not a[1] <= counter < a[1] + AHEAD:
            j = np.arange(counter, counter + AHEAD)
            a = self._ahead = (key, counter, *self.scene.spots(self.name, self.epoch + j / fps))
        i = counter - a[1]
        return a[2][i], a[3][i], a[4][i]

    def _read(self, timeout: float) -> list[Frame]:
        fps = self.params["fps"]
        now = time.time()
        if self._next is None:
            start = now
            if self.trigger is not None:
                if self.trigger.t_start is None:      # the other cameras are not armed yet
                    time.sleep(min(timeout, 0.005))
                    return []
                start = self.trigger.t_start      # the same first frame for every camera
            self._next = int(np.floor((start - self.epoch) * fps)) + 1
        out = []
        ring = self.ring
        for j in self._due_counters(timeout):
            t = self.epoch + j / fps
            r0 = time.perf_counter()
            img = self.render(j, t)
            self.stats["twin_render_s"] += time.perf_counter() - r0   # the twin's own cost
            self._count(j)
            out.append(Frame(self.name, j, time.time(), t, "image", img,
                             {"sim": True, "ring": ring}))
        if out:
            self._next = out[-1].counter + 1
        return out
