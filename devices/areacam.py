"""Area cameras: OpenCV ``VideoCapture``, an HDF5 replay source, and a simulated twin.

:class:`AreaCamera` opens a device index (``"0"``), a video file or a capture
pipeline string (GStreamer, FFmpeg URL) through ``cv2.VideoCapture``.  Exposure,
gain, size and frame rate are set where the backend allows it: what the backend
refused is counted (``unsupported_settings``) and reported as a warning, and
``applied`` holds what the backend reads back.  Frames are grey ``uint8 (H, W)``
(``kind = "image"``).  A file is played at its own frame rate (``pace``) and,
with ``loop``, rewound at its end; otherwise its end is reported once and the
device goes quiet (state ``fault``).

:class:`ReplayCamera` plays the ``images`` dataset (frames, H, W) of an HDF5
recording — or any dataset named by ``dataset``, e.g.
``entry/streams/image_area/image`` of a session recorded by ``posemeter acquire`` —
paced by the ``t`` dataset (s) beside it (or at the root) when present, else by
``fps``.

:class:`SimAreaCamera` renders the scene's lit inner-ring LEDs as Gaussian blobs
on a noisy background at ``fps``, with frame counter from its own clock; a reader
up to ``buffers`` frames late gets them all, a later one sees a gap (as with a
camera whose capture buffers overflowed); ``inject("drop", n)`` loses n frames.
"""

from __future__ import annotations

import collections
import time
from typing import Any

import cv2
import numpy as np

from devices.base import Device, DeviceError, Frame, State, counter_gap
from devices.params import Param
from devices.scene import SimpleScene

_BACKENDS = {"any": cv2.CAP_ANY, "v4l2": cv2.CAP_V4L2, "gstreamer": cv2.CAP_GSTREAMER,
             "ffmpeg": cv2.CAP_FFMPEG}
_PROPS = {"width": cv2.CAP_PROP_FRAME_WIDTH, "height": cv2.CAP_PROP_FRAME_HEIGHT,
          "fps": cv2.CAP_PROP_FPS, "exposure": cv2.CAP_PROP_EXPOSURE, "gain": cv2.CAP_PROP_GAIN}


def _gray(img: np.ndarray) -> np.ndarray:
    if img.ndim == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    return img


class _Paced(Device):
    """Common pacing and counter-gap accounting."""

    def _pace(self, k: int, fps: float, timeout: float) -> bool:
        """Wait until frame ``k`` is due; False if that is more than ``timeout`` away."""
        if fps <= 0:
            return True
        due = self._t_start + k / fps
        wait = due - time.monotonic()
        if wait > timeout:
            time.sleep(max(0.0, timeout))
            return False
        if wait > 0:
            time.sleep(wait)
        return True

    def _due_counters(self, timeout: float) -> range:
        """The counters of the simulated frames due now (empty: none within ``timeout``).

        Frame ``k`` of a simulated camera is exposed at ``epoch + k / fps``; ``self._next`` is
        the first frame not delivered yet (set by the caller on the first read). Like a driver's
        queue of capture buffers, a reader up to ``buffers`` frames late still gets every frame;
        later than that, the oldest are lost (a counter gap). An injected drop skips frames.
        """
        fps = self.params["fps"]
        now = time.time()
        due = self.epoch + self._next / fps
        if due - now > timeout:
            time.sleep(max(0.0, timeout))
            return range(0)
        time.sleep(max(0.0, due - now))
        k_now = int(np.floor((time.time() - self.epoch) * fps))
        k = max(self._next, k_now - self.params["buffers"] + 1)
        if self._faults:
            k += self._faults.popleft()
            self.stats["injected_drops"] += 1
        return range(k, max(k, k_now) + 1)

    def close(self) -> None:
        """Close on purpose: frames until the next open were not asked for (not missing)."""
        super().close()
        self._last = None

    def _count(self, counter: int) -> None:
        gap = counter_gap(self._last, counter)
        if gap > 0:
            self.stats["missing"] += gap
            self.emit("drop", f"{gap} frame(s) missing before {counter}", missing=gap,
                      counter=counter)
        self._last = counter
        self.stats["frames"] += 1


class AreaCamera(_Paced):
    KIND = "areacam"
    PARAMS = (
        Param("source", "", "0", str, doc="device index, video file or pipeline string"),
        Param("backend", "", "any", str, choices=tuple(_BACKENDS)),
        Param("width", "px", None, int, 1, 16384, optional=True),
        Param("height", "px", None, int, 1, 16384, optional=True),
        Param("fps", "Hz", None, float, 0.1, 10000, optional=True),
        Param("exposure", "backend units", None, float, optional=True),
        Param("gain", "backend units", None, float, optional=True),
        Param("pace", "", True, bool, doc="play files at their own frame rate"),
        Param("loop", "", False, bool, doc="rewind files at their end"),
        Param("fail_after", "reads", 10, int, 1, 10000,
              doc="failed reads in a row from a live camera: disconnected"),
    )

    def __init__(self, name: str, **params: Any):
        super().__init__(name, **params)
        self.cap = None
        self.applied: dict[str, float] = {}
        self.is_file = False
        self._last = None
        self._k = 0
        self._fails = 0
        self._ended = False

    def _open(self) -> None:
        src: Any = self.params["source"]
        live = src.strip().isdigit() or "!" in src or "://" in src or src.startswith("/dev/")
        self.is_file = not live
        if not self.is_file and src.strip().isdigit():
            src = int(src)
        cap = cv2.VideoCapture(src, _BACKENDS[self.params["backend"]])
        if not cap.isOpened():
            cap.release()
            raise DeviceError(f"OpenCV cannot open {self.params['source']!r}")
        self.cap = cap
        self._apply({k: self.params[k] for k in _PROPS if self.params[k] is not None})
        self.applied.update({k: float(cap.get(p)) for k, p in _PROPS.items()})
        self._t_start = time.monotonic()
        self._k = 0
        self._fails = 0
        self._ended = False

    def _apply(self, changes: dict) -> None:
        for name, value in changes.items():
            prop = _PROPS.get(name)
            if prop is None or value is None or self.cap is None:
                continue
            ok = bool(self.cap.set(prop, float(value)))
            if not ok:
                self.stats["unsupported_settings"] += 1
                self.emit("warning", f"the {self.cap.getBackendName()} backend does not allow "
                          f"setting {name}")
            self.applied[name] = float(self.cap.get(prop))

    def _close(self) -> None:
        if self.cap is not None:
            self.cap.release()
            self.cap = None

    def _read(self, timeout: float) -> list[Frame]:
        if self._ended:
            time.sleep(timeout)
            return []
        fps = float(self.applied.get("fps") or 0.0) if (self.is_file and self.params["pace"]) else 0
        if not self._pace(self._k, fps, timeout):
            return []
        ok, img = self.cap.read()
        if not ok:
            if self.is_file:
                if self.params["loop"] and self._k > 0:
                    self.cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                    self._t_start = time.monotonic()
                    self._k = 0
                    self.stats["rewinds"] += 1
                    return []
                self._ended = True
                self._set_state(State.FAULT, "end of the video file")
                return []
            self._fails += 1
            self.stats["read_failures"] += 1
            if self._fails >= self.params["fail_after"]:
                raise DeviceError(f"{self._fails} failed reads in a row: camera gone")
            return []
        self._fails = 0
        now = time.time()
        if self.is_file:
            counter = int(self.cap.get(cv2.CAP_PROP_POS_FRAMES)) - 1
            t_dev = float(self.cap.get(cv2.CAP_PROP_POS_MSEC)) / 1000.0
        else:
            counter, t_dev = self._k, now
        self._k += 1
        self._count(counter)
        return [Frame(self.name, counter, now, t_dev, "image", _gray(img), {})]


class ReplayCamera(_Paced):
    KIND = "replay"
    PARAMS = (
        Param("path", "", "", str),
        Param("dataset", "", "images", str),
        Param("fps", "Hz", 60.0, float, 0, 100000, doc="0: as fast as read"),
        Param("loop", "", False, bool),
    )

    def __init__(self, name: str, **params: Any):
        super().__init__(name, **params)
        self.file = None
        self._last = None

    def _open(self) -> None:
        import h5py
        try:
            self.file = h5py.File(self.params["path"], "r")
        except OSError as exc:
            raise DeviceError(f"cannot open {self.params['path']}: {exc}") from exc
        ds = self.file.get(self.params["dataset"])
        if ds is None or ds.ndim != 3:
            self.file.close()
            raise DeviceError(f"{self.params['path']} has no dataset "
                              f"{self.params['dataset']!r} of shape (frames, H, W)")
        self.images = ds
        # time stamps: a "t" beside the images (a posemeter session's stream group), else at
        # the root (the detect-blobs layout)
        t = ds.parent.get("t")
        if t is None:
            t = self.file.get("t")
        ok = t is not None and isinstance(t, type(ds)) and t.shape == (ds.shape[0],)
        self.times = np.asarray(t[...], float) if ok else None
        self._k = 0
        self._t_start = time.monotonic()
        self._ended = False

    def _close(self) -> None:
        if self.file is not None:
            self.file.close()
            self.file = None

    def _read(self, timeout: float) -> list[Frame]:
        n = self.images.shape[0]
        if self._k >= n:
            if self.params["loop"] and n:
                self._k = 0
                self._t_start = time.monotonic()
                self.stats["rewinds"] += 1
            else:
                if not self._ended:
                    self._ended = True
                    self._set_state(State.FAULT, "end of the recording")
                time.sleep(timeout)
                return []
        k = self._k
        if self.times is not None and self.params["fps"] > 0:
            due = self._t_start + (self.times[k] - self.times[0])
            wait = due - time.monotonic()
            if wait > timeout:
                time.sleep(timeout)
                return []
            time.sleep(max(0.0, wait))
        elif not self._pace(k, self.params["fps"], timeout):
            return []
        img = np.asarray(self.images[k])
        self._k += 1
        now = time.time()
        t_dev = float(self.times[k]) if self.times is not None else now
        self._count(k)
        return [Frame(self.name, k, now, t_dev, "image", img, {"replay": True})]


class SimAreaCamera(_Paced):
    """Simulated area camera (in-process twin; same Frame stream as :class:`AreaCamera`)."""

    KIND = "sim-areacam"
    PARAMS = (
        Param("fps", "Hz", 60.0, float, 0.1, 1000),
        Param("exposure", "us", 2000.0, float, 1, 1e6),
        Param("gain", "x", 1.0, float, 0.1, 64),
        Param("noise", "counts", 3.0, float, 0, 100),
        Param("blob_sigma_px", "px", 2.0, float, 0.3, 20),
        Param("seed", "", 0, int),
        Param("buffers", "frames", 10, int, 1, 64, doc="capture buffers: lateness tolerated"),
    )

    def __init__(self, name: str, scene=None, epoch: float | None = None, **params: Any):
        super().__init__(name, **params)
        self.epoch = time.time() if epoch is None else epoch
        self.scene = scene if scene is not None else SimpleScene(t0=self.epoch)
        W, H = self.scene.area_size
        rng = np.random.default_rng(self.params["seed"] + 5)
        self.bank = np.clip(rng.normal(12.0, self.params["noise"], (4, H, W)), 0, 255
                            ).astype(np.uint8)
        self.bank.flags.writeable = False     # frames without a lit LED are views of it
        self._faults: collections.deque = collections.deque()
        self._last = None
        self._next = None

    def inject(self, kind: str, n: int = 1) -> None:
        if kind != "drop":
            raise ValueError("SimAreaCamera faults: 'drop'")
        self._faults.append(int(n))

    def _open(self) -> None:
        self._next = None

    def _close(self) -> None:
        pass

    def render(self, t: float, counter: int) -> np.ndarray:
        """The image of frame ``counter`` at ``t``: the noise bank's frame with the lit
        LEDs drawn on a copy — or, with none in view (the far segment's whole approach),
        the bank frame itself, read-only: no 0.9 MB copy per frame."""
        uv = self.scene.image_points(t)
        if not len(uv):
            return self.bank[counter % len(self.bank)]
        img = self.bank[counter % len(self.bank)].copy()
        s = self.params["blob_sigma_px"]
        amp = 180.0 * self.params["gain"] * self.params["exposure"] / 2000.0
        r = int(np.ceil(4 * s))
        H, W = img.shape
        for u, v in uv:
            u0, v0 = int(round(u)), int(round(v))
            x0, x1, y0, y1 = max(0, u0 - r), min(W, u0 + r + 1), max(0, v0 - r), min(H, v0 + r + 1)
            yy, xx = np.mgrid[y0:y1, x0:x1]
            blob = amp * np.exp(-0.5 * ((xx - u) ** 2 + (yy - v) ** 2) / s ** 2)
            img[y0:y1, x0:x1] = np.clip(img[y0:y1, x0:x1] + blob, 0, 255).astype(np.uint8)
        return img

    def _read(self, timeout: float) -> list[Frame]:
        fps = self.params["fps"]
        if self._next is None:
            self._next = int(np.floor((time.time() - self.epoch) * fps)) + 1
        out = []
        for j in self._due_counters(timeout):
            t = self.epoch + j / fps
            r0 = time.perf_counter()
            img = self.render(t, j)
            self.stats["twin_render_s"] += time.perf_counter() - r0   # the twin's own cost
            self._count(j)
            out.append(Frame(self.name, j, time.time(), t, "image", img, {"sim": True}))
        if out:
            self._next = out[-1].counter + 1
        return out
