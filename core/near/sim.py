"""Simulated near rig of System B (seed 001 §4, §5.2).

The rig: one 1280×720 area camera with a 50° horizontal field, the cooperative
target's inner ring (4 LEDs on a 280 mm diameter, names ``I1..I4``), a two-axis tilt
sensor at the target centre (±30°, ±0.01°).  As in the paper's experiment the target
stands still at a distance (1 m, then 3 m) while a turntable under it varies pitch and
roll continuously; yaw stays near zero.

Frames: the camera frame is the measuring frame (``x`` right, ``y`` down, ``z`` along
the optical axis, mm).  The target frame has ``X`` right, ``Y`` down and ``Z`` away from
the camera when the attitude is zero, so ``R = I`` there and the Euler angles of ``R``
(pitch, yaw, roll) are the attitude the tilt sensor sees.  The tilt sensor reads
pitch and roll plus a fixed zero offset (the paper's §5.2 step 1 aligns it by hand)
plus white noise, at its own rate and clock.

Everything is returned as a :class:`NearSimulation` of plain arrays (radians, mm, px,
seconds) so that the session layer can record it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import erf

from core.geometry.attitude import Attitude, Pose
from core.geometry.camera import PinholeCamera, camera_from_fov, project
from core.geometry.rotation import euler_to_matrix
from core.near.pnp import PlanarTarget, ring_target

IMAGE_SIZE = (1280, 720)
HFOV_DEG = 50.0
INNER_RING_MM = 280.0
INNER_NAMES = ("I1", "I2", "I3", "I4")
#: mild barrel distortion of a 50° lens (k1, k2, p1, p2, k3)
DIST = (-0.08, 0.015, 2e-4, -1e-4, 0.0)


@dataclass(frozen=True)
class NearSimulation:
    """One simulated near-segment run (arrays over the ``F`` camera frames).

    ``time`` (F,) s; ``R`` (F, 3, 3), ``t_mm`` (F, 3) mm, ``euler`` (F, 3) rad: the true pose
    (target → camera); ``distance_mm`` (F,) the nominal distance of the block the frame
    belongs to; ``uv_true`` / ``uv`` (F, 4, 2) px: exact and noisy centroids of the LEDs
    in ``target.names`` order; ``centroid_sigma_px`` the noise added.
    ``tilt_time`` (M,) s and ``tilt`` (M, 2) rad [pitch, roll]: the tilt-sensor stream;
    ``tilt_offset`` (2,) rad its zero offset; ``tilt_sigma`` rad its noise.
    ``images`` (I, H, W) uint8: LED images of frames ``image_frames`` (I,), whose exact
    LED centres are ``uv_true[image_frames]``.
    """

    camera: PinholeCamera
    target: PlanarTarget
    time: np.ndarray
    R: np.ndarray
    t_mm: np.ndarray
    euler: np.ndarray
    distance_mm: np.ndarray
    uv_true: np.ndarray
    uv: np.ndarray
    centroid_sigma_px: float
    tilt_time: np.ndarray
    tilt: np.ndarray
    tilt_offset: np.ndarray
    tilt_sigma: float
    images: np.ndarray
    image_frames: np.ndarray

    @property
    def pose(self) -> Pose:
        """The true pose ``(t_mm, euler)`` as a :class:`core.geometry.attitude.Pose`."""
        return Pose(self.t_mm, Attitude(self.euler))


def near_camera() -> PinholeCamera:
    """The simulated area camera: 1280×720, 50° horizontal field, mild distortion."""
    return camera_from_fov(*IMAGE_SIZE, HFOV_DEG, dist=DIST)


def attitude_profile(time, amplitude_deg: float = 25.0, phase: float = 0.0) -> np.ndarray:
    """Turntable motion: pitch and roll as sums of two sines within ±``amplitude``,
    a slow small yaw (rad, (N, 3))."""
    a = np.radians(amplitude_deg)
    tt = np.asarray(time, float)
    pitch = a * (0.7 * np.sin(2 * np.pi * 0.05 * tt + phase) + 0.3 * np.sin(2 * np.pi * 0.13 * tt))
    roll = a * (0.6 * np.sin(2 * np.pi * 0.037 * tt + 1.0 + phase)
                + 0.4 * np.sin(2 * np.pi * 0.11 * tt + 0.3))
    yaw = np.radians(3.0) * np.sin(2 * np.pi * 0.02 * tt + 0.5)
    return np.stack([pitch, yaw, roll], -1)


def render_spots(shape, centres, sigma_px, peak, background: float = 12.0,
                 noise: float = 2.0, rng=None) -> np.ndarray:
    """One 8-bit image with Gaussian LED spots, pixel-integrated (erf), so the exact
    intensity centroid of each spot is its ``centre``.

    ``centres`` (k, 2) px, ``sigma_px`` and ``peak`` (k,) spot widths and peak levels;
    additive Gaussian read noise ``noise`` (grey levels) and quantisation.
    """
    H, W = shape
    rng = np.random.default_rng() if rng is None else rng
    img = np.full((H, W), float(background))
    for (cu, cv), s, a in zip(np.asarray(centres, float), np.atleast_1d(sigma_px),
                              np.atleast_1d(peak)):
        if not (np.isfinite(cu) and np.isfinite(cv)):
            continue
        h = int(np.ceil(5 * s)) + 1
        u0, u1 = max(int(cu) - h, 0), min(int(cu) + h + 2, W)
        v0, v1 = max(int(cv) - h, 0), min(int(cv) + h + 2, H)
        if u0 >= u1 or v0 >= v1:
            continue
        k = 1.0 / (np.sqrt(2.0) * s)
        eu = np.arange(u0, u1 + 1) - 0.5 - cu
        ev = np.arange(v0, v1 + 1) - 0.5 - cv
        gu = 0.5 * np.diff(erf(eu * k))
        gv = 0.5 * np.diff(erf(ev * k))
        img[v0:v1, u0:u1] += a * 2 * np.pi * s * s * np.outer(gv, gu)
    img += rng.normal(0.0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def led_images(camera: PinholeCamera, centres, t_z, rng, led_diameter_mm: float = 5.0):
    """Render frames (I, H, W) uint8 for LED centres (I, k, 2) at depth ``t_z`` (I,) mm:
    the spot size follows the LED's image size, never below the optics' 0.9 px blur."""
    W, H = camera.image_size
    out = np.empty((len(centres), H, W), np.uint8)
    for i, c in enumerate(centres):
        size = camera.fx * led_diameter_mm / t_z[i]
        s = max(0.9, 0.35 * size)
        out[i] = render_spots((H, W), c, np.full(len(c), s), np.full(len(c), 180.0), rng=rng)
    return out


def simulate_near(seed: int = 0, distances_mm=(1000.0, 3000.0), frames_per_distance: int = 600,
                  rate_hz: float = 20.0, centroid_sigma_px: float = 0.1,
                  tilt_rate_hz: float = 50.0, tilt_sigma_deg: float = 0.005,
                  tilt_offset_deg=(0.6, -0.4), amplitude_deg: float = 25.0,
                  n_images: int = 12) -> NearSimulation:
    """Simulate the paper's §5.2 experiment: one block of frames per distance.

    The target centre sits at ``(40, −30, d)`` mm for each distance ``d``; pitch and roll
    follow :func:`attitude_profile` (within ±``amplitude_deg``).  Centroid noise is white
    Gaussian ``centroid_sigma_px``; the tilt sensor (``tilt_sigma_deg`` 1σ, so ±0.01° at
    2σ) runs on its own clock, starting 13 ms after the camera.  ``n_images`` frames,
    spread over the run, are also rendered as LED images.
    """
    rng = np.random.default_rng(seed)
    cam = near_camera()
    target = ring_target(INNER_RING_MM, INNER_NAMES)
    nb = len(distances_mm)
    F = nb * frames_per_distance
    time = np.arange(F) / rate_hz
    dist = np.repeat(np.asarray(distances_mm, float), frames_per_distance)
    euler = attitude_profile(time, amplitude_deg)
    R = euler_to_matrix(euler)
    t = np.stack([np.full(F, 40.0), np.full(F, -30.0), dist], -1)
    uv_true = project(cam, R, t, target.points)
    uv = uv_true + rng.normal(0.0, centroid_sigma_px, uv_true.shape)
    tilt_time = np.arange(0.013, time[-1], 1.0 / tilt_rate_hz)
    true_tilt = attitude_profile(tilt_time, amplitude_deg)[:, [0, 2]]
    offset = np.radians(np.asarray(tilt_offset_deg, float))
    tilt = true_tilt + offset + rng.normal(0.0, np.radians(tilt_sigma_deg), true_tilt.shape)
    frames = np.linspace(0, F - 1, n_images).round().astype(int) if n_images else np.zeros(0, int)
    images = led_images(cam, uv_true[frames], t[frames, 2], rng)
    return NearSimulation(cam, target, time, R, t, euler, dist, uv_true, uv,
                          float(centroid_sigma_px), tilt_time, tilt, offset,
                          float(np.radians(tilt_sigma_deg)), images, frames)
