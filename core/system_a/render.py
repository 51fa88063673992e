"""Cheap, realistic images of a System A reception wall as its camera sees it.

Pixels ``(u, v)``: u right, v down, origin at the centre of the top-left pixel
(SYSTEM.md).  Grey levels are digital numbers (DN) of an ``bits``-bit camera (8, 12
or 16), full scale ``fs = 2**bits − 1``; 8-bit frames are ``uint8``, 12- and 16-bit
frames ``uint16``.

What a frame holds:

* the **wall**: a textured surface (albedo with a fine grain and coarse blotches)
  under uneven light (a lamp hot-spot and a fall-off towards the edges);
* the **fixed marks**, part of the wall's albedo: the nine surveyed feature points
  (small, dimmer than the spots) and, when given, the extra collinear dots with the
  plumb line and string they lie on;
* **noise**: read noise and shot noise of the wall, as a bank of ``n_noise`` noisy
  copies of the wall computed once (frame ``k`` uses copy ``k mod n_noise``);
* the **laser spots**, drawn per frame as small patches: elliptical Gaussians
  ``fs · peak · albedo · exp(−½ dᵀ Σ⁻¹ d)`` (the wall's texture and marks modulate
  the laser light as they do the lamps') with their own shot noise, clipped at full
  scale (a spot with ``peak`` > 1 above the wall saturates).

A frame therefore costs one copy of a bank frame plus a few ~40×40 patches: well
under 1 ms for 1280×1024 (``benchmarks/bench_spots.py``), so a twin can render two
cameras at 100 fps.

API::

    r = WallRenderer(camera, marks=wall_marks(wall), look=WallLook(bits=12), seed=0)
    frame = r.render(k, uv, cov, peak)          # (H, W) uint8/uint16, spots at uv exactly
    r.render(k, uv, cov, peak, out=buffer)      # into a caller's (shared-memory) buffer
    track = beam_spots(sim, wall_index)         # uv, cov, peak of a wall's two spots per sample
    frames = r.render_sequence(track.uv, track.cov, track.peak)
    cov = spot_covariance(camera, R_pw, xy, Cwm, beam_body)   # spot shapes for any attitude
    B = wall_background(camera, wall)           # the static wall alone (float32 DN)

``uv`` are the exact centres of the drawn Gaussians: the truth for spot detection.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class WallLook:
    """How the wall and the camera look (levels as fractions of full scale)."""

    bits: int = 8                    # 8, 12 or 16
    wall_level: float = 0.22         # mean wall grey level
    lighting: float = 0.45           # depth of the uneven lighting (0 = flat)
    texture: float = 0.05            # 1σ relative albedo variation of the fine grain
    texture_px: float = 1.5          # correlation length of the grain, px
    blotches: float = 0.04           # 1σ relative albedo variation of coarse blotches
    read_noise: float = 0.004        # read noise 1σ
    full_well: float = 12000.0       # electrons at full scale (shot noise)
    mark_peak: float = 0.30          # feature marks: peak above the wall (mean light)
    mark_sigma_px: float = 1.1       # feature marks: Gaussian 1σ
    dot_peak: float = 0.18           # collinear dots
    dot_sigma_px: float = 0.9
    line_depth: float = 0.25         # plumb line / string: relative darkening
    n_noise: int = 8                 # noisy wall copies in the bank

    @property
    def full_scale(self) -> int:
        return (1 << self.bits) - 1

    @property
    def dtype(self):
        return np.uint8 if self.bits <= 8 else np.uint16


@dataclass(frozen=True)
class WallMarks:
    """Fixed marks on a wall, in real pixels: ``features`` (k, 2) and collinear
    ``lines`` [(dots (m, 2), drawn as a line through them: bool)]."""

    features: np.ndarray
    lines: tuple = ()


@dataclass(frozen=True)
class SpotTrack:
    """The spots of one wall over a run: ``uv`` (N, S, 2) px (exact centres), ``cov``
    (N, S, 2, 2) px² image covariance, ``peak`` (N, S) fraction of full scale above the
    wall, ``spots`` (S,) the spot numbers 1–4."""

    uv: np.ndarray
    cov: np.ndarray
    peak: np.ndarray
    spots: tuple


def wall_marks(wall, with_lines: bool = True) -> WallMarks:
    """The marks of a simulated wall (:class:`core.system_a.sim.WallData`) in real
    pixels from its true camera: the nine features and the plumb-line/string dots."""
    feats = wall.camera.project(wall.feature_xy_true)
    lines = ()
    if with_lines:
        lines = tuple((wall.camera.project(lxy), True) for _, _, lxy in wall.collinear_sets)
    return WallMarks(feats, lines)


def _gauss_kernel_image(shape, uv, sigma, peak) -> np.ndarray:
    """Sum of round Gaussians (sigma px, peak) at points uv, on an image of ``shape``."""
    H, W = shape
    img = np.zeros(shape, np.float32)
    h = int(np.ceil(4 * sigma))
    for u, v in np.asarray(uv, float).reshape(-1, 2):
        iu, iv = int(round(u)), int(round(v))
        u0, u1, v0, v1 = max(iu - h, 0), min(iu + h + 1, W), max(iv - h, 0), min(iv + h + 1, H)
        if u0 >= u1 or v0 >= v1:
            continue
        gx = np.exp(-0.5 * ((np.arange(u0, u1) - u) / sigma) ** 2)
        gy = np.exp(-0.5 * ((np.arange(v0, v1) - v) / sigma) ** 2)
        img[v0:v1, u0:u1] += peak * np.outer(gy, gx)
    return img


class WallRenderer:
    """Renders frames of one wall camera (see the module docstring).

    ``camera``: anything with ``image_size`` (W, H) (a
    :class:`core.system_a.sim.WallCameraTruth`); ``marks``: :class:`WallMarks` or None.
    """

    def __init__(self, camera=None, marks: WallMarks | None = None, look: WallLook = WallLook(),
                 seed: int = 0, image_size=None):
        if look.bits not in (8, 12, 16):
            raise ValueError(f"bits must be 8, 12 or 16, not {look.bits}")
        W, H = tuple(image_size or camera.image_size)
        self.size = (W, H)
        self.look = look
        self.rng = np.random.default_rng(seed)
        fs = look.full_scale
        rng = self.rng
        # albedo: fine grain (correlation ~texture_px) + coarse blotches (~60 px)
        grain = cv2.GaussianBlur(rng.standard_normal((H, W)).astype(np.float32), (0, 0),
                                 look.texture_px)
        grain *= look.texture / max(float(grain.std()), 1e-12)
        small = rng.standard_normal((H // 32 + 2, W // 32 + 2)).astype(np.float32)
        blot = cv2.resize(cv2.GaussianBlur(small, (0, 0), 1.0), (W, H),
                          interpolation=cv2.INTER_CUBIC)
        blot *= look.blotches / max(float(blot.std()), 1e-12)
        self.albedo = (1.0 + grain + blot).astype(np.float32)
        # lighting: a lamp hot-spot off centre and a fall-off towards the edges
        uu, vv = np.meshgrid(np.linspace(-1, 1, W, dtype=np.float32),
                             np.linspace(-1, 1, H, dtype=np.float32))
        lamp = np.exp(-((uu - 0.35) ** 2 + (vv + 0.25) ** 2) / 0.9)
        edge = 1.0 - 0.5 * (uu ** 2 + vv ** 2) / 2
        light = (1.0 - look.lighting) + look.lighting * lamp * edge
        light /= light.mean()
        # marks are part of the wall's reflectance (painted or retro-reflective dots, a
        # dark plumb line and string): they brighten or darken the laser spots too
        if marks is not None:
            rel = 1.0 / look.wall_level
            for dots, as_line in marks.lines:
                if as_line and len(dots) >= 2:
                    line = np.zeros((H, W), np.uint8)
                    pts = np.round(np.asarray(dots, float) * 16).astype(np.int32)
                    cv2.polylines(line, [pts.reshape(-1, 1, 2)], False, 255, 1, cv2.LINE_AA, 4)
                    self.albedo *= 1.0 - look.line_depth * line.astype(np.float32) / 255
                self.albedo += rel * _gauss_kernel_image((H, W), dots, look.dot_sigma_px,
                                                         look.dot_peak)
            self.albedo += rel * _gauss_kernel_image((H, W), marks.features,
                                                     look.mark_sigma_px, look.mark_peak)
        self.light = light.astype(np.float32)
        wall = fs * look.wall_level * light * self.albedo
        #: the noise-free wall image (DN, float32): what a perfect static background is
        self.wall = wall.astype(np.float32)
        self.bank = np.empty((look.n_noise, H, W), look.dtype)
        shot = np.sqrt(np.maximum(self.wall, 0) * (fs / look.full_well))
        sd = np.sqrt(shot ** 2 + (look.read_noise * fs) ** 2).astype(np.float32)
        for k in range(look.n_noise):
            f = self.wall + sd * rng.standard_normal((H, W), dtype=np.float32)
            np.clip(np.rint(f), 0, fs, out=f)
            self.bank[k] = f
        self._normals = rng.standard_normal(1 << 16).astype(np.float32)

    # ------------------------------------------------------------------ one frame
    def render(self, k: int, uv, cov, peak, out: np.ndarray | None = None,
               held: tuple | None = None) -> np.ndarray:
        """Frame ``k``: bank frame ``k mod n_noise`` with spots at ``uv`` (S, 2) px,
        image covariances ``cov`` (S, 2, 2) px², peaks ``peak`` (S,) (fraction of full
        scale above the wall; NaN or ≤ 0 = not drawn, e.g. a blocked beam).  Writes into
        ``out`` (H, W) of the bank's dtype when given, and returns the frame.

        ``held``: what ``out`` holds already, when it is a frame this renderer drew (the
        :attr:`drawn` of that call).  If that frame used the same bank frame, only its
        spots' rectangles are restored from the bank instead of copying the whole frame:
        a twin writing into a ring whose slot count is a multiple of ``n_noise`` copies
        a few thousand pixels a frame, not a megapixel.  The frame is the same, bit for
        bit.  After the call :attr:`drawn` describes ``out`` (bank frame, rectangles)."""
        look = self.look
        b = k % look.n_noise
        bank = self.bank[b]
        if out is None:
            out = bank.copy()
        elif held is not None and held[0] == b and held[2] is self.bank and out.shape == bank.shape:
            for v0, v1, u0, u1 in held[1]:
                out[v0:v1, u0:u1] = bank[v0:v1, u0:u1]
        else:
            np.copyto(out, bank)
        uv = np.asarray(uv, float).reshape(-1, 2)
        cov = np.asarray(cov, float).reshape(-1, 2, 2)
        peak = np.broadcast_to(np.asarray(peak, float), (len(uv),))
        rects = []
        for s in range(len(uv)):
            if not (np.isfinite(peak[s]) and peak[s] > 0 and np.all(np.isfinite(uv[s]))):
                continue
            r = self._draw(out, uv[s], cov[s], peak[s])
            if r is not None:
                rects.append(r)
        #: what the last :meth:`render` left in its ``out``: (bank frame, spot rectangles
        #: (v0, v1, u0, u1), the bank array itself — a rebuilt bank never matches)
        self.drawn = (b, tuple(rects), self.bank)
        return out

    def _draw(self, out, c, S, peak):
        """Draw one spot into ``out``; returns the rectangle written (v0, v1, u0, u1) or None."""
        look = self.look
        fs = look.full_scale
        W, H = self.size
        Si = np.linalg.inv(S)
        h = int(np.ceil(4.5 * np.sqrt(max(S[0, 0], S[1, 1]))))
        iu, iv = int(round(c[0])), int(round(c[1]))
        u0, u1, v0, v1 = max(iu - h, 0), min(iu + h + 1, W), max(iv - h, 0), min(iv + h + 1, H)
        if u0 >= u1 or v0 >= v1:
            return None
        dx = (np.arange(u0, u1, dtype=np.float32) - np.float32(c[0]))[None, :]
        dy = (np.arange(v0, v1, dtype=np.float32) - np.float32(c[1]))[:, None]
        q = np.float32(Si[0, 0]) * dx * dx + np.float32(2 * Si[0, 1]) * dx * dy + \
            np.float32(Si[1, 1]) * dy * dy
        sig = np.exp(np.float32(-0.5) * q) * np.float32(fs * peak)
        sig *= self.albedo[v0:v1, u0:u1]
        n = sig.size
        o = int(self.rng.integers(0, self._normals.size - n))
        noise = self._normals[o:o + n].reshape(sig.shape)
        patch = out[v0:v1, u0:u1].astype(np.float32)
        patch += sig + np.sqrt(sig * np.float32(fs / look.full_well)) * noise
        np.clip(np.rint(patch), 0, fs, out=patch)
        out[v0:v1, u0:u1] = patch
        return v0, v1, u0, u1

    def render_sequence(self, uv, cov, peak, first: int = 0) -> np.ndarray:
        """Frames ``first …`` for spot tracks ``uv`` (N, S, 2), ``cov`` (N, S, 2, 2),
        ``peak`` (N, S): an (N, H, W) array."""
        uv = np.asarray(uv, float)
        W, H = self.size
        frames = np.empty((len(uv), H, W), self.look.dtype)
        for i in range(len(uv)):
            self.render(first + i, uv[i], cov[i], peak[i], out=frames[i])
        return frames


# --------------------------------------------------------------------------- spot geometry
def beam_spots(sim, wall_index: int, beam_sigma_mm=(10.0, 6.5), peak=(1.4, 0.7),
               samples=None) -> SpotTrack:
    """Image centre, covariance and peak of the two spots of wall ``wall_index`` (0 or 1)
    of a simulated run (:class:`core.system_a.sim.BeamsSimulation`).

    Each laser beam has an elliptical Gaussian cross-section, ``beam_sigma_mm`` (1σ)
    along and across a body-fixed direction perpendicular to the beam (diode lasers are
    elliptical), so a spot's orientation turns with the attitude.  The cross-section is
    projected along the beam onto the wall (oblique incidence stretches it by
    1/cos θ: ``P = I − d nᵀ/(n·d)``), then into the image through the local Jacobian of
    the true camera (perspective + distortion).  ``peak`` (per beam line, fraction of
    full scale above the wall) is for the spot's size at sample 0 and scales with
    1/area (the beam power is fixed); > 1 saturates.  ``samples``: indices (default all).
    """
    w = sim.walls[wall_index]
    spots = (1, 2) if wall_index == 0 else (3, 4)
    idx = np.arange(len(sim.t_s)) if samples is None else np.asarray(samples)
    Cwm = np.swapaxes(sim.R_true[idx], 1, 2)                      # body → world
    N = len(idx)
    uv = np.empty((N, 2, 2))
    cov = np.empty((N, 2, 2, 2))
    pk = np.empty((N, 2))
    for j in range(2):                      # beam line j: spot j+1 on wall 1, j+3 on wall 2
        xy = sim.spots_plane_true[idx, spots[j] - 1]
        uv[:, j] = w.camera.project(xy)
        cov[:, j] = spot_covariance(w.camera, w.R_pw, xy, Cwm, sim.beams_body[j], beam_sigma_mm)
        area = np.sqrt(np.linalg.det(cov[:, j]))
        pk[:, j] = peak[j] * area[0] / area
    return SpotTrack(uv, cov, pk, spots)


def spot_covariance(camera, R_pw, xy, Cwm, beam_body, beam_sigma_mm=(10.0, 6.5)) -> np.ndarray:
    """Image covariance (N, 2, 2) px² of a laser spot at wall-plane points ``xy`` (N, 2)
    mm for body → world rotations ``Cwm`` (N, 3, 3) and the beam's body direction
    ``beam_body`` (3,) — or one per point, (N, 3) — (see :func:`beam_spots`).
    ``camera.project``: plane mm → px; ``R_pw``: plane → world rotation of the wall (its
    third column is the normal)."""
    xy = np.asarray(xy, float)
    b = np.asarray(beam_body, float)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    p_body = np.cross(b, [0.0, 0.0, 1.0])
    p_body /= np.linalg.norm(p_body, axis=-1, keepdims=True)
    d = (Cwm @ b[..., None])[..., 0]
    p = (Cwm @ p_body[..., None])[..., 0]
    q = np.cross(d, p)
    S3 = beam_sigma_mm[0] ** 2 * p[:, :, None] * p[:, None, :] + \
        beam_sigma_mm[1] ** 2 * q[:, :, None] * q[:, None, :]
    n_world = np.asarray(R_pw)[:, 2]
    P = np.eye(3) - d[:, :, None] * n_world[None, None, :] / (d @ n_world)[:, None, None]
    Sw = P @ S3 @ np.swapaxes(P, 1, 2)
    Sp = (R_pw.T @ Sw @ R_pw)[:, :2, :2]                          # plane mm²
    eps = 0.5
    n = len(xy)
    q4 = camera.project(np.concatenate([xy + [eps, 0], xy - [eps, 0],       # one call
                                        xy + [0, eps], xy - [0, eps]]))
    J = np.stack([(q4[:n] - q4[n:2 * n]) / (2 * eps), (q4[2 * n:3 * n] - q4[3 * n:]) / (2 * eps)],
                 axis=-1)                                            # (N, 2, 2) px/mm
    return J @ Sp @ np.swapaxes(J, 1, 2)


def wall_background(camera, wall=None, seed: int = 0, look: WallLook | None = None) -> np.ndarray:
    """The noise-free static wall image (H, W) float32 DN of a camera (with the marks of
    ``wall``, a :class:`core.system_a.sim.WallData`, when given): what
    :attr:`WallRenderer.wall` holds, for renderers of their own."""
    look = look or WallLook(n_noise=1)
    return WallRenderer(camera, wall_marks(wall) if wall is not None else None, look,
                        seed=seed).wall


def covariance(sigma_major: float, sigma_minor: float, angle_rad: float) -> np.ndarray:
    """2×2 image covariance (px²) of an ellipse with the given 1σ axes, the major axis
    at ``angle_rad`` from +u towards +v."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    Rm = np.array([[c, -s], [s, c]])
    return Rm @ np.diag([sigma_major ** 2, sigma_minor ** 2]) @ Rm.T


def render_wall_run(sim, wall_index: int, look: WallLook = WallLook(), seed: int = 0,
                    samples=None, **spot_kw) -> tuple[np.ndarray, SpotTrack, WallRenderer]:
    """Frames of wall ``wall_index`` over a simulated run (all samples, or ``samples``),
    with the spot truth: ``(frames (N, H, W), SpotTrack, renderer)``.  ``spot_kw`` go to
    :func:`beam_spots` (beam size, peaks)."""
    w = sim.walls[wall_index]
    r = WallRenderer(w.camera, wall_marks(w), look, seed=seed + 101 * wall_index)
    tr = beam_spots(sim, wall_index, samples=samples, **spot_kw)
    return r.render_sequence(tr.uv, tr.cov, tr.peak), tr, r


def grabbed_frame(sim, wall_index: int, seed: int = 0, rng=None, clear_px: float = 25.0,
                  read_noise_dn: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """One 8-bit frame of wall ``wall_index`` as the wall-camera twin shows it (the look
    of ``devices.wallcam.wall_renderer``: read noise ``read_noise_dn`` DN, texture seed
    ``seed + 101·wall``) with the two laser spots of a sample of the sweep (drawn by
    ``rng``) that keeps them ``clear_px`` from every feature mark — the frame an operator
    grabs for the nine-point wizard — and the marks' exact centres ``(9, 2)`` px."""
    w = sim.walls[wall_index]
    marks = wall_marks(w)
    look = WallLook(bits=8, read_noise=read_noise_dn / 255.0, n_noise=1)
    r = WallRenderer(w.camera, marks, look, seed=seed + 101 * wall_index)
    tr = beam_spots(sim, wall_index)
    rng = np.random.default_rng(seed) if rng is None else rng
    for k in rng.permutation(len(tr.uv)):
        d = np.hypot(*(tr.uv[k][:, None] - marks.features[None]).transpose(2, 0, 1))
        if d.min() > clear_px:
            return r.render(int(k), tr.uv[k], tr.cov[k], tr.peak[k]), marks.features
    return r.render(0, tr.uv[0], tr.cov[0], np.zeros(2)), marks.features


def write_wall_image_files(sim, out, n_frames: int, look: WallLook = WallLook(),
                           seed: int = 0) -> tuple[dict, dict]:
    """Render the first ``n_frames`` samples of a simulated run for both walls and write
    ``wall{1,2}_images.h5`` (the ``detect spots`` input, one per camera) and
    ``truth/spots_images.csv`` (``t,spot,u,v``: the exact centres drawn) into ``out``.

    Returns ``(files, spot_start)``: the paths written and the rig's ``spot_start``
    (each spot's first-frame centre moved by up to ±12 px, as an operator would click it).
    """
    from pathlib import Path

    from core.io.fileio import write_table
    from core.system_a.wallimages import write_wall_images

    out = Path(out)
    (out / "truth").mkdir(parents=True, exist_ok=True)
    idx = np.arange(n_frames)
    t = sim.t_s[idx]
    rng = np.random.default_rng(seed + 7)
    files, start, truth = {}, {}, {}
    for wi, w in enumerate(sim.walls):
        r = WallRenderer(w.camera, wall_marks(w), look, seed=seed + 101 * wi)
        tr = beam_spots(sim, wi, samples=idx)
        frames = (r.render(i, tr.uv[i], tr.cov[i], tr.peak[i]) for i in range(n_frames))
        p = out / f"{w.name}_images.h5"
        write_wall_images(p, frames, t, w.name)
        files[f"{w.name}_images"] = p
        for j, k in enumerate(tr.spots):
            start[str(k)] = (tr.uv[0, j] + rng.uniform(-12, 12, 2)).tolist()
            truth[k] = tr.uv[:, j]
    cols = {"t": np.repeat(t, 4), "spot": np.tile(np.arange(1, 5), n_frames),
            "u": np.stack([truth[k][:, 0] for k in range(1, 5)], 1).ravel(),
            "v": np.stack([truth[k][:, 1] for k in range(1, 5)], 1).ravel()}
    p = out / "truth" / "spots_images.csv"
    write_table(p, cols, comments=["exact spot centres drawn in wall{1,2}_images.h5"])
    files["spots_images_truth"] = p
    return files, start
