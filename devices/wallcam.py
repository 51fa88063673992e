"""System A wall cameras: the simulated twin of a high-speed wall camera.

A real wall camera is an :class:`devices.areacam.AreaCamera` (OpenCV
``VideoCapture`` index, URL or file, with ``exposure`` and ``gain``); rig type
``wallcam``.  :class:`SimWallCamera` is its twin: it renders the wall as that
camera sees it (:class:`devices.scene_beams.BeamsScene`: texture, uneven light,
the nine feature marks, the two laser spots moving with the attitude sweep) at
the camera's real size and rate.

Rendering is cheap: the static wall (:func:`wall_image`) is rendered once, with
``bank`` pre-computed noisy versions of it; frame ``k`` is bank image ``k %
bank`` copied into slot ``k`` of a shared-memory ring (:class:`devices.shmring.ShmRing`)
with the two spots added as small Gaussian patches.  ``Frame.data`` is a view of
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

import cv2
import numpy as np

from devices.areacam import _Paced
from devices.base import Frame
from devices.params import Param
from devices.shmring import ShmRing

#: exposure and gain at which the wall and spots have their nominal brightness
REF_EXPOSURE_US, REF_GAIN = 500.0, 1.0


def wall_image(scene, name: str, seed: int = 0) -> np.ndarray:
    """The static wall as camera ``name`` sees it, float32 (H, W) in DN at the reference
    exposure: a fine texture, light falling off from one side, the nine feature marks
    (small, dim discs).  Uses the core renderer when it is available."""
    try:   # h12a's renderer (core/system_a/render.py), when present
        from core.system_a import render as _render
        fn = getattr(_render, "wall_background", None)
        if fn is not None:
            return np.asarray(fn(scene.walls[name].camera, scene.walls[name], seed=seed),
                              np.float32)
    except ImportError:
        pass
    W, H = scene.config.image_size
    rng = np.random.default_rng(seed + 17)
    tex = cv2.GaussianBlur(rng.normal(0.0, 1.0, (H, W)).astype(np.float32), (0, 0), 1.5)
    tex *= 6.0 / max(float(tex.std()), 1e-6)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    light = 40.0 + 25.0 * (xx / W) + 10.0 * np.exp(-((xx - 0.3 * W) ** 2 + (yy - 0.4 * H) ** 2)
                                                    / (2 * (0.4 * W) ** 2))
    marks = np.zeros((H, W), np.float32)
    for u, v in scene.feature_uv(name):
        cv2.circle(marks, (int(round(u * 4)), int(round(v * 4))), 6, 1.0, -1, cv2.LINE_AA, 2)
    return light + tex + 30.0 * marks


def _gauss_patch(img: np.ndarray, u: float, v: float, sigma: float, amp: float) -> None:
    """Add a Gaussian spot (peak ``amp`` DN) centred at (u, v) to uint8 ``img`` in place."""
    H, W = img.shape
    r = int(np.ceil(4 * sigma))
    u0, v0 = int(round(u)), int(round(v))
    x0, x1, y0, y1 = max(0, u0 - r), min(W, u0 + r + 1), max(0, v0 - r), min(H, v0 + r + 1)
    if x0 >= x1 or y0 >= y1:
        return
    gx = np.exp(-0.5 * ((np.arange(x0, x1) - u) / sigma) ** 2)
    gy = np.exp(-0.5 * ((np.arange(y0, y1) - v) / sigma) ** 2)
    patch = img[y0:y1, x0:x1]
    patch[...] = np.clip(patch + amp * np.outer(gy, gx) + 0.5, 0, 255)   # saturates at 255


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
        Param("noise", "DN", 2.0, float, 0, 50, doc="read-out noise, 1 sigma"),
        Param("spot_sigma_px", "px", 2.5, float, 0.5, 10),
        Param("spot_peak", "DN", 170.0, float, 1, 2000, doc="spot peak above the wall at the "
              "reference exposure; above 255 - wall the core saturates"),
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
        self.wall = wall_image(scene, name, self.params["seed"])
        self.ring: ShmRing | None = None
        self._bank: np.ndarray | None = None
        self._build_bank()                    # here, so that open() is quick
        self._faults: collections.deque = collections.deque()
        self._last = None
        self._next: int | None = None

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
        rng = np.random.default_rng(self.params["seed"] + 5)
        base = self.wall * self._scale()
        n = self.params["bank"]
        bank = np.empty((n,) + self.wall.shape, np.uint8)
        for i in range(n):
            noisy = base + rng.normal(0.0, self.params["noise"] * self.params["gain"],
                                      base.shape).astype(np.float32)
            np.clip(noisy, 0, 255, out=noisy)
            bank[i] = noisy
        self._bank = bank

    def _open(self) -> None:
        if self.ring is None:
            self.ring = ShmRing(self.params["slots"], self.wall.shape)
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
        """Frame ``counter`` (exposed at ``t``) into its ring slot; returns the view."""
        img = self.ring.slot(counter)
        np.copyto(img, self._bank[counter % len(self._bank)])
        amp = self.params["spot_peak"] * self._scale()
        for u, v in self.scene.spots_uv(self.name, t):
            _gauss_patch(img, float(u), float(v), self.params["spot_sigma_px"], amp)
        self.ring.commit(counter)
        return img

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
