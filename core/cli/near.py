"""System B near segment and the segmented tracker on the command line.

``pose``, ``detect blobs``, ``simulate near``, ``simulate segmented``, ``track``
(``INTERFACES.md``, "System B — near segment"; ``docs/near_segment.md``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from core.cli.registry import Command
from core.io.errors import InputError
from core.io.fileio import read_table, write_json, write_table
from core.near.observations import read_observations  # noqa: F401  (pose, track)

DEFAULT_SIGMA = 0.03


def warn(msg: str) -> None:
    print(f"posemeter: warning: {msg}", file=sys.stderr)




def _status_summary(status) -> str:
    from core.near.pnp import STATUS
    counts = np.bincount(status, minlength=len(STATUS))
    return ", ".join(f"{c} {STATUS[k]}" for k, c in enumerate(counts) if k and c)


# --------------------------------------------------------------------------- pose
def _add_pose(p: argparse.ArgumentParser) -> None:
    p.add_argument("camera", metavar="CAMERA.json", help="pinhole camera: K, dist, image_size")
    p.add_argument("target", metavar="TARGET.json", help='target points {"points": {name: [X, Y, 0]}}')
    p.add_argument("obs", metavar="OBS.csv", help="observations frame,point,u,v (pixels as observed)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv",
                   help="frame,X,Y,Z,pitch,yaw,roll (+ quality columns)")
    p.add_argument("--method", choices=("lm", "linear"), default="lm",
                   help="lm: linear start then Levenberg–Marquardt (default); linear: eq. 15–18 only")
    p.add_argument("--sigma", type=float, default=DEFAULT_SIGMA, metavar="PX",
                   help=f"centroid noise 1σ in px for covariance and ambiguity test (default {DEFAULT_SIGMA})")
    p.add_argument("--details", action="store_true",
                   help="also write the other planar candidate (alt_*) and the linear start "
                        "(linear_*) of every frame")
    p.add_argument("--independent", action="store_true",
                   help="frames are unrelated (no continuity rule for ambiguous frames)")
    p.add_argument("--reference", metavar="REF.csv",
                   help="tilt sensor (t,pitch,roll) or turntable (t,pitch,yaw,roll) file: print "
                        "per-axis errors after zero-offset estimation (needs a t column in OBS.csv)")
    p.add_argument("--max-lag", type=float, default=0.0, metavar="S",
                   help="with --reference: also estimate the reference clock's lag within "
                        "±S seconds (default 0: clocks taken as synchronous)")


def _run_pose(args: argparse.Namespace) -> int:
    from core.geometry.camera import load_camera
    from core.geometry.rotation import matrix_to_euler
    from core.near.pnp import OK, STATUS, load_target, solve_planar_pose

    if not (args.sigma > 0 and np.isfinite(args.sigma)):
        raise InputError(f"--sigma is {args.sigma}; a positive number of pixels is needed")
    camera = load_camera(args.camera)
    target = load_target(args.target)
    ref = None
    if args.reference:
        from core.near.reference import load_reference
        ref = load_reference(args.reference)
    frames, uv, times = read_observations(args.obs, target)
    res = solve_planar_pose(camera, target, uv, sigma_px=args.sigma, method=args.method,
                            track=not args.independent)
    ok = res.ok
    if not ok.any():
        first = int(np.flatnonzero(~ok)[0])
        raise InputError(f"no frame could be solved (frame {frames[first]}: "
                         f"{STATUS[res.status[first]]}; {_status_summary(res.status)}); "
                         "each frame needs at least 4 observed target points, not collinear, "
                         "with the target in front of the camera", args.obs)
    if not ok.all():
        warn(f"{int((~ok).sum())} of {len(ok)} frames left out ({_status_summary(res.status)})")
    deg = np.degrees
    sd = res.sd
    cols = {"frame": frames[ok]}
    if times is not None:
        cols["t"] = times[ok]
    e = res.euler[ok]
    cols.update({"X": res.t[ok, 0], "Y": res.t[ok, 1], "Z": res.t[ok, 2],
                 "pitch": deg(e[:, 0]), "yaw": deg(e[:, 1]), "roll": deg(e[:, 2]),
                 "rms_px": res.rms_px[ok], "n_points": res.n_points[ok]})
    if args.method == "lm":
        cols.update({"ambiguous": res.ambiguous[ok].astype(int),
                     "sd_pitch": deg(sd[ok, 0]), "sd_yaw": deg(sd[ok, 1]), "sd_roll": deg(sd[ok, 2]),
                     "sd_X": sd[ok, 3], "sd_Y": sd[ok, 4], "sd_Z": sd[ok, 5]})
        if args.details:
            ea = matrix_to_euler(res.alt_R[ok])
            cols.update({"alt_rms_px": res.alt_rms_px[ok], "alt_pitch": deg(ea[:, 0]),
                         "alt_yaw": deg(ea[:, 1]), "alt_roll": deg(ea[:, 2]),
                         "alt_X": res.alt_t[ok, 0], "alt_Y": res.alt_t[ok, 1],
                         "alt_Z": res.alt_t[ok, 2],
                         "linear_X": res.linear_t[ok, 0], "linear_Y": res.linear_t[ok, 1],
                         "linear_Z": res.linear_t[ok, 2],
                         "linear_pitch": deg(res.linear_euler[ok, 0]),
                         "linear_yaw": deg(res.linear_euler[ok, 1]),
                         "linear_roll": deg(res.linear_euler[ok, 2]),
                         "linear_rms_px": res.linear_rms_px[ok]})
    summary = None
    if ref is not None:
        if times is None:
            raise InputError("--reference needs measurement times: add a t column (s) to "
                             "OBS.csv", args.obs)
        from core.near.reference import compare, format_comparison
        if not (args.max_lag >= 0 and np.isfinite(args.max_lag)):
            raise InputError(f"--max-lag is {args.max_lag}; a non-negative number of seconds "
                             "is needed")
        c = compare(times[ok], e, ref, max_lag=args.max_lag)
        summary = format_comparison(c, f"errors against {args.reference} after zero-offset "
                                       "estimation (arcmin)")
        if args.max_lag > 0:
            summary += f"\nreference lag estimated: {1000 * c.lag:.1f} ms"
    write_table(args.output, cols)
    n_amb = int(res.ambiguous[ok].sum())
    print(f"{int(ok.sum())} frames solved, median RMS reprojection "
          f"{np.median(res.rms_px[ok]):.4f} px, {n_amb} ambiguous")
    if summary:
        print(summary)
    assert OK == 0
    return 0


# --------------------------------------------------------------------------- detect blobs
class _H5Frames:
    """Frames of an HDF5 dataset ``images`` read in blocks (the file may exceed memory)."""

    def __init__(self, path: Path, block: int = 64):
        import h5py
        self.path, self.block = path, block
        try:
            self.file = h5py.File(path, "r")
        except OSError as exc:
            raise InputError(f"not a readable HDF5 file ({exc})", str(path)) from None
        if "images" not in self.file:
            self.file.close()
            raise InputError("no dataset 'images'; an HDF5 file with a dataset 'images' "
                             "of shape (frames, H, W) is needed", str(path))
        self.ds = self.file["images"]
        if self.ds.ndim != 3 or self.ds.dtype.kind not in "uif":
            shape, dtype = list(self.ds.shape), self.ds.dtype
            self.file.close()
            raise InputError(f"dataset 'images' has shape {shape} and type {dtype}; "
                             "numbers of shape (frames, H, W) are needed", str(path))

    def __len__(self) -> int:
        return int(self.ds.shape[0])

    def __iter__(self):
        for i in range(0, len(self), self.block):
            arr = self.ds[i:i + self.block]
            if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
                raise InputError("dataset 'images' holds NaN or infinite values", str(self.path))
            yield from arr

    def close(self) -> None:
        self.file.close()


def load_images(paths):
    """HDF5 file with dataset ``images`` (F, H, W) (read in blocks), or one or more
    PNG/TIFF files; returns a sized iterable of 2-D frames (close it when done if it has
    a ``close``)."""
    paths = list(paths)
    first = Path(paths[0])
    if not first.exists():
        raise InputError("file not found; give an HDF5 file with a dataset 'images' or "
                         "image files", str(first))
    if len(paths) == 1 and first.suffix.lower() in (".h5", ".hdf5", ".hdf"):
        return _H5Frames(first)
    import cv2
    out = []
    for p in paths:
        if not Path(p).exists():
            raise InputError("file not found", str(p))
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise InputError("not a readable image (PNG/TIFF expected)", str(p))
        if img.ndim == 3:
            img = cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2GRAY)
        if out and img.shape != out[0].shape:
            raise InputError(f"image size {img.shape[::-1]} differs from the first image's "
                             f"{out[0].shape[::-1]}; all images must have one size", str(p))
        out.append(img)
    return out


def _add_blobs(p: argparse.ArgumentParser) -> None:
    p.add_argument("images", nargs="+", metavar="IMAGES",
                   help="an HDF5 file with a dataset 'images' (frames, H, W), or PNG/TIFF files")
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv",
                   help="frame,u,v,area,intensity (one row per blob)")
    p.add_argument("--k-sigma", type=float, default=6.0, help="threshold in background noise σ")
    p.add_argument("--min-contrast", type=float, default=20.0, help="minimum threshold above background (grey levels)")
    p.add_argument("--min-area", type=int, default=2, help="smallest blob (px above threshold)")
    p.add_argument("--max-area", type=int, default=5000, help="largest blob (px)")
    p.add_argument("--max-elongation", type=float, default=3.0, help="largest axis ratio of a spot")
    p.add_argument("--identify", metavar="NAMES",
                   help="also name the four ring LEDs (comma-separated, e.g. I1,I2,I3,I4: +X, +Y, "
                        "−X, −Y of the target) and write only them, with a 'point' column, so the "
                        "output is an OBS.csv for 'pose'")


def _run_blobs(args: argparse.Namespace) -> int:

    if args.min_area < 1 or args.max_area < args.min_area:
        raise InputError("--min-area must be ≥ 1 and --max-area ≥ --min-area")
    names = None
    if args.identify:
        names = [n.strip() for n in args.identify.split(",")]
        if len(names) != 4 or any(not n for n in names) or len(set(names)) != 4:
            raise InputError(f"--identify {args.identify!r}: four distinct comma-separated "
                             "names are needed")
    images = load_images(args.images)
    try:
        return _detect_all(args, images, names)
    finally:
        if hasattr(images, "close"):
            images.close()


def _detect_all(args, images, names) -> int:
    from core.io.progress import Progress
    from core.near.blobs import BlobParams, detect_frame, identify_ring

    params = BlobParams(k_sigma=args.k_sigma, min_contrast=args.min_contrast,
                        min_area=args.min_area, max_area=args.max_area,
                        max_elongation=args.max_elongation)
    rows, frames, point = [], [], []
    prev = None
    with Progress("detecting blobs", len(images)) as prog:
        for f, img in enumerate(images):
            b = detect_frame(np.asarray(img), params)
            if names is None:
                rows.append(b)
                frames.append(np.full(len(b), f))
            else:
                ring = identify_ring(b[:, :2], previous=prev)
                found = np.isfinite(ring[:, 0])
                prev = ring if found.all() else None
                for k in np.flatnonzero(found):
                    j = int(np.argmin(np.linalg.norm(b[:, :2] - ring[k], axis=1)))
                    rows.append(b[j:j + 1])
                    frames.append(np.array([f]))
                    point.append(names[k])
            prog.update(f + 1)
    r = np.concatenate(rows) if rows else np.zeros((0, 4))
    fr = np.concatenate(frames).astype(int) if frames else np.zeros(0, int)
    if len(r) == 0:
        raise InputError("no blob found in any image; LED spots brighter than the threshold "
                         "are needed (see --k-sigma, --min-contrast)", args.images[0])
    cols = {"frame": fr}
    if names is not None:
        cols["point"] = np.array(point)
    cols.update({"u": r[:, 0], "v": r[:, 1], "area": r[:, 2], "intensity": r[:, 3]})
    write_table(args.output, cols)
    print(f"{len(r)} blobs in {len(set(fr.tolist()))} of {len(images)} frames")
    return 0


# --------------------------------------------------------------------------- simulate near
def _add_sim_near(p: argparse.ArgumentParser) -> None:
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output directory (created)")
    p.add_argument("--no-session", action="store_true",
                   help="do not write DIR/session.h5 (the run recorded as a session)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--frames", type=int, default=600, help="frames per distance (default 600)")
    p.add_argument("--distances", default="1000,3000", metavar="MM,...",
                   help="target distances in mm (default 1000,3000)")
    p.add_argument("--sigma", type=float, default=DEFAULT_SIGMA, metavar="PX",
                   help=f"centroid noise 1σ in px (default {DEFAULT_SIGMA})")
    p.add_argument("--images", type=int, default=12, help="LED images to render (default 12)")


def _out_dir(path) -> Path:
    d = Path(path)
    if d.exists() and not d.is_dir():
        raise InputError("exists and is not a directory; an output directory is needed", str(d))
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the output directory ({exc.strerror})", str(d)) from None
    return d


def _write_h5_images(path: Path, images, frames) -> None:
    import os
    import tempfile

    import h5py
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as f:
            f.create_dataset("images", data=images, compression="gzip", compression_opts=1)
            f.create_dataset("frames", data=frames)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_near_set(sim, d: Path) -> list[str]:
    """Write a :class:`core.near.sim.NearSimulation` as the near commands' input files."""
    deg = np.degrees
    write_json(d / "camera.json", sim.camera.as_json())
    from core.near.pnp import target_json
    write_json(d / "target.json", target_json(sim.target, "ids"))
    F, n = sim.uv.shape[:2]
    fr = np.repeat(np.arange(F), n)
    names = np.tile(np.array(sim.target.names), F)
    write_table(d / "obs.csv", {"frame": fr, "point": names, "u": sim.uv[..., 0].ravel(),
                                "v": sim.uv[..., 1].ravel(), "t": np.repeat(sim.time, n)})
    write_table(d / "truth.csv", {"frame": np.arange(F), "t": sim.time, "X": sim.t[:, 0],
                                  "Y": sim.t[:, 1], "Z": sim.t[:, 2],
                                  "pitch": deg(sim.euler[:, 0]), "yaw": deg(sim.euler[:, 1]),
                                  "roll": deg(sim.euler[:, 2]), "distance": sim.distance_mm})
    write_table(d / "tilt.csv", {"t": sim.tilt_time, "pitch": deg(sim.tilt[:, 0]),
                                 "roll": deg(sim.tilt[:, 1])},
                comments=[f"tilt sensor: zero offset pitch {deg(sim.tilt_offset[0]):.4f} deg, "
                          f"roll {deg(sim.tilt_offset[1]):.4f} deg (truth), noise "
                          f"{deg(sim.tilt_sigma):.4f} deg 1 sigma"])
    files = ["camera.json", "target.json", "obs.csv", "truth.csv", "tilt.csv"]
    if len(sim.images):
        _write_h5_images(d / "images.h5", sim.images, sim.image_frames)
        k = len(sim.image_frames)
        write_table(d / "images_truth.csv", {
            "frame": np.repeat(np.arange(k), n), "sim_frame": np.repeat(sim.image_frames, n),
            "point": np.tile(np.array(sim.target.names), k),
            "u": sim.uv_true[sim.image_frames, :, 0].ravel(),
            "v": sim.uv_true[sim.image_frames, :, 1].ravel()})
        files += ["images.h5", "images_truth.csv"]
    return files


def _record_session(module: str, function: str, d: Path, sim, args) -> list[str]:
    """Write ``DIR/session.h5`` through the session layer (contract: ``simulate`` records
    the whole simulated run); skipped, with a note, where the session layer is absent."""
    import importlib
    if getattr(args, "no_session", False):
        return []
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name and (exc.name == module or module.startswith(exc.name)):
            warn("session layer not available; DIR/session.h5 not written")
            return []
        raise
    getattr(mod, function)(d / "session.h5", sim,
                           provenance={"command": " ".join(args.command_words),
                                       "seed": str(args.seed)})
    return ["session.h5"]


def _parse_distances(text: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise InputError(f"--distances {text!r}: comma-separated numbers of mm are needed") from None
    if not vals or any(not (500.0 <= v <= 6000.0) for v in vals):
        raise InputError(f"--distances {text!r}: each distance must be within 500–6000 mm "
                         "(the near segment's range)")
    return vals


def _run_sim_near(args: argparse.Namespace) -> int:
    from core.near.sim import simulate_near

    if args.frames < 1 or args.images < 0:
        raise InputError("--frames must be ≥ 1 and --images ≥ 0")
    if not (args.sigma >= 0 and np.isfinite(args.sigma)):
        raise InputError(f"--sigma is {args.sigma}; a non-negative number of pixels is needed")
    dists = _parse_distances(args.distances)
    sim = simulate_near(args.seed, distances_mm=dists, frames_per_distance=args.frames,
                        centroid_sigma_px=args.sigma, n_images=args.images)
    d = _out_dir(args.output)
    files = write_near_set(sim, d)
    args.command_words = ["simulate", "near"]
    files += _record_session("core.session.pipeline_near", "record_near_simulation", d, sim, args)
    print(f"wrote {', '.join(files)} to {d}")
    return 0


# --------------------------------------------------------------------------- simulate segmented
def _add_sim_seg(p: argparse.ArgumentParser) -> None:
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output directory (created)")
    p.add_argument("--no-session", action="store_true",
                   help="do not write DIR/session.h5 (the run recorded as a session)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--duration", type=float, default=80.0, help="approach duration in s (default 80)")
    p.add_argument("--sigma", type=float, default=DEFAULT_SIGMA, metavar="PX",
                   help=f"area-camera centroid noise 1σ in px (default {DEFAULT_SIGMA})")
    p.add_argument("--line-sigma", type=float, default=0.1, metavar="PX",
                   help="line-camera peak noise 1σ in px (default 0.1)")
    p.add_argument("--survey-frame", action="store_true",
                   help="survey the far segment in a frame rotated and shifted from the area "
                        "camera's (writes survey_to_camera_true.json instead of "
                        "survey_to_camera.json; estimate it with 'calibrate frames')")
    p.add_argument("--recorded", action="store_true",
                   help="what hardware records: rings really switched (dark frames), inner "
                        "ring unseen beyond 8 m, dropped frames and missed peaks")


def _run_sim_seg(args: argparse.Namespace) -> int:
    from core.segmented.sim import simulate_segmented

    if not (10.0 <= args.duration <= 3600.0):
        raise InputError(f"--duration {args.duration}: 10–3600 s is needed")
    for name in ("sigma", "line_sigma"):
        v = getattr(args, name)
        if not (v >= 0 and np.isfinite(v)):
            raise InputError(f"--{name.replace('_', '-')} is {v}; a non-negative number of "
                             "pixels is needed")
    sim = simulate_segmented(args.seed, duration_s=args.duration, centroid_sigma_px=args.sigma,
                             line_sigma_px=args.line_sigma, survey_frame=args.survey_frame,
                             recorded=args.recorded)
    d = _out_dir(args.output)
    from core.segmented.files import write_segmented_set
    files = write_segmented_set(sim, d)
    args.command_words = ["simulate", "segmented"]
    files += _record_session("core.session.pipeline_segmented", "record_segmented_simulation",
                             d, sim, args)
    print(f"wrote {', '.join(files)} to {d}")
    return 0


# --------------------------------------------------------------------------- track
def _add_track(p: argparse.ArgumentParser) -> None:
    p.add_argument("session", metavar="DIR",
                   help="a segmented SESSION.h5, or a directory as 'simulate segmented' writes "
                        "it (docs/track_files.md): rig.json, outer.json (with \"strobe\"), "
                        "far_obs.csv (id,camera,u,t,counter), far_frames.csv (counter,t), "
                        "camera.json, target.json (with \"ids\"), obs.csv (frame,point,u,v[,t]), "
                        "near_frames.csv (frame,t), survey_to_camera.json; without rig.json and "
                        "far_obs.csv a near-only session (as 'simulate near' writes it)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv",
                   help="one row per epoch: frame,cycle,t,X,Y,Z,pitch,yaw,roll,segment,epoch,"
                        "handover,quality,measured,far_solved,near_solved,sd_*,outer,inner,command")
    p.add_argument("--survey-to-camera", metavar="SURVEY_TO_CAMERA.json",
                   help="the far segment's survey frame → area camera transform (default "
                        "DIR/survey_to_camera.json, or the session's own record)")
    p.add_argument("--handover", type=float, default=5000.0, metavar="MM",
                   help="hand-over range (default 5000)")
    p.add_argument("--band", type=float, default=200.0, metavar="MM",
                   help="hysteresis half-width (default 200: near below 4800, far above 5200)")
    p.add_argument("--confirm", type=int, default=3,
                   help="good samples of the incoming segment before switching (default 3)")
    p.add_argument("--no-filter", action="store_true",
                   help="output each sample's raw measurement instead of the Kalman filter")
    p.add_argument("--recorded", action="store_true",
                   help="the data were recorded with the rings really switched (do not "
                        "apply the tracker's ring commands to them)")
    p.add_argument("--sigma", type=float, default=DEFAULT_SIGMA, metavar="PX",
                   help=f"area-camera centroid noise 1σ (default {DEFAULT_SIGMA})")
    p.add_argument("--line-sigma", type=float, default=0.1, metavar="PX",
                   help="line-camera peak noise 1σ (default 0.1)")
    p.add_argument("--reference", metavar="REF.csv",
                   help="tilt sensor (t,pitch,roll) or turntable file: print the near segment's "
                        "per-axis errors after zero-offset estimation")
    p.add_argument("--truth", metavar="TRUTH.csv",
                   help="print errors against a truth file t,X,Y,Z,pitch,yaw,roll per segment")


def _tracker_config(args):
    from core.segmented.tracker import TrackerConfig

    if not (args.band >= 0 and args.handover > args.band and args.confirm >= 1):
        raise InputError("--handover must exceed --band ≥ 0 and --confirm must be ≥ 1")
    return TrackerConfig(handover_mm=args.handover, band_mm=args.band, confirm=args.confirm,
                         filter=not args.no_filter)


def _chain_input(args):
    """``track``/``calibrate frames`` input: a directory or a recorded session →
    ``(ChainInput, warnings, session or None)``."""
    from core.segmented.files import read_track_dir

    d = Path(args.session)
    s2c = getattr(args, "survey_to_camera", None)
    if d.is_file():
        from core.session import read_session
        from core.session.pipeline_segmented import chain_input_from_session

        s = read_session(d)
        if s.kind != "segmented":
            raise InputError(f"the session is of kind {s.kind!r}; a 'segmented' session (far "
                             "and near segments) is needed", str(d))
        if not s.streams:
            raise InputError("the session holds no raw streams to track", str(d))
        inp = chain_input_from_session(s.streams, s.calibrations, s.config, str(d))
        if s2c:
            from dataclasses import replace

            from core.segmented.frames import load_survey_to_camera
            inp = replace(inp, survey_to_camera=load_survey_to_camera(s2c))
        return inp, [], s
    if not d.is_dir():
        raise InputError("not a directory or a session file; a session directory (see "
                         "'simulate segmented') or a segmented SESSION.h5 is needed", str(d))
    inp, warnings = read_track_dir(d, args.sigma, args.line_sigma, s2c)
    return inp, warnings, None


def _run_track(args: argparse.Namespace) -> int:
    from core.segmented.chain import track

    cfg = _tracker_config(args)
    inp, warnings, session = _chain_input(args)
    if session is not None and args.truth:
        raise InputError("--truth is for session directories; a recorded session holds its "
                         "own reference (see 'posemeter report')", args.session)
    recorded = args.recorded or (session is not None
                                 and not bool(session.config.get("simulate_rings", True)))
    res = track(inp, cfg, recorded=recorded)
    tr, rows = res.track, res.rows
    if not np.any(tr.quality[rows] == 0):
        raise InputError("neither segment measured the target in any epoch; far_obs.csv "
                         "and obs.csv hold no solvable sample", args.session)
    cols = res.table()
    write_table(args.output, cols)
    for w in warnings + list(res.warnings):
        warn(w)
    seg = cols["segment"]
    print(f"{len(rows)} epochs: {int(np.sum(seg == 'far'))} far, {int(np.sum(seg == 'near'))} "
          f"near, {int(cols['handover'].sum())} with both rings lit, "
          f"{int(np.sum(cols['quality'] == 'coast'))} coasting, "
          f"{int(np.sum(cols['quality'] == 'lost'))} lost")
    for name, (k, n) in res.solved.items():
        if n:
            print(f"{name} segment: solved {k} of {n} epochs with its ring lit "
                  f"({100.0 * k / n:.1f} %)")
    for _, t, name in tr.commands:
        print(f"command at t = {t:.3f} s: {name}")
    if args.truth:
        from core.segmented.files import truth_errors
        print(truth_errors(cols, args.truth))
    if args.reference:
        from core.near.reference import compare, format_comparison, load_reference
        ref = load_reference(args.reference)
        near = (seg == "near") & (cols["epoch"] == "near")
        if near.sum() >= 2:
            e = np.radians(np.stack([cols["pitch"], cols["yaw"], cols["roll"]], -1))[near]
            c = compare(cols["t"][near], e, ref)
            print(format_comparison(c, f"near segment against {args.reference} after "
                                       "zero-offset estimation (arcmin)"))
    return 0


# --------------------------------------------------------------------------- calibrate frames
def _add_calibrate_frames(p: argparse.ArgumentParser) -> None:
    p.add_argument("session", metavar="DIR|SESSION.h5",
                   help="a segmented run (as for 'track'), or with --points a directory "
                        "holding camera.json and the area camera's view of a surveyed target")
    p.add_argument("-o", "--output", required=True, metavar="SURVEY_TO_CAMERA.json",
                   help="the transform x_cam = R x_survey + t, its covariance and residuals")
    p.add_argument("--max-range", type=float, default=8000.0, metavar="MM",
                   help="use frames where the target is within this range (default 8000)")
    p.add_argument("--min-range", type=float, default=3000.0, metavar="MM",
                   help="and beyond this range (default 3000; the far rig is calibrated on "
                        "5-35 m and extrapolates poorly much closer)")
    p.add_argument("--sigma", type=float, default=DEFAULT_SIGMA, metavar="PX",
                   help=f"area-camera centroid noise 1σ (default {DEFAULT_SIGMA})")
    p.add_argument("--line-sigma", type=float, default=0.1, metavar="PX",
                   help="line-camera peak noise 1σ (default 0.1)")
    p.add_argument("--points", metavar="POINTS.csv",
                   help="instead: surveyed points id,X,Y,Z (survey frame, mm) of a flat target "
                        "that the area camera sees; with --obs")
    p.add_argument("--obs", metavar="OBS.csv",
                   help="with --points: the area camera's observations frame,point,u,v of "
                        "those points (point = the id in POINTS.csv)")
    p.add_argument("--camera", metavar="CAMERA.json",
                   help="with --points: the area camera (default DIR/camera.json)")


def _run_calibrate_frames(args: argparse.Namespace) -> int:
    from core.segmented.chain import calibrate_frames

    for name in ("sigma", "line_sigma", "max_range", "min_range"):
        v = getattr(args, name)
        if not (v >= 0 and np.isfinite(v)):
            raise InputError(f"--{name.replace('_', '-')} is {v}; a non-negative number is needed")
    if args.points or args.obs:
        est = _frames_from_surveyed_target(args)
    else:
        if not args.max_range > args.min_range:
            raise InputError("--max-range must exceed --min-range")
        args.survey_to_camera = None
        inp, _, _ = _chain_input(args)
        est = calibrate_frames(inp, args.max_range, args.min_range)
    write_json(args.output, est.as_json())
    sr, st = est.sd()
    info = est.info
    print(f"survey_to_camera from {info.get('source')}: {info.get('frames_used')} frames used"
          + (f", {info['frames_rejected']} rejected as outliers" if "frames_rejected" in info
             else ""))
    if "rms_mm" in info:
        print(f"residual RMS {info['rms_mm']:.2f} mm, max {info['max_mm']:.2f} mm, "
              f"chi2/dof {info['chi2_per_dof']:.2f}")
    print("1 sigma: rotation " + ", ".join(f"{x * 60:.2f}'" for x in sr)
          + "; translation " + ", ".join(f"{x:.2f}" for x in st) + " mm")
    return 0


def _frames_from_surveyed_target(args):
    from core.geometry.camera import load_camera
    from core.near.pnp import PlanarTarget
    from core.segmented.frames import estimate_from_surveyed_target

    if not (args.points and args.obs):
        raise InputError("--points and --obs go together (surveyed points and the area "
                         "camera's observations of them)")
    pts = read_table(args.points, ["id", "X", "Y", "Z"], numeric=["X", "Y", "Z"])
    names = [str(n) for n in pts["id"]]
    if len(set(names)) != len(names):
        raise InputError("a point id appears twice; one row per surveyed point is needed",
                         args.points)
    cam_path = args.camera or str(Path(args.session) / "camera.json")
    camera = load_camera(cam_path)
    tgt = PlanarTarget(tuple(names), np.zeros((len(names), 3)))
    _, uv, _ = read_observations(args.obs, tgt)
    X = np.stack([pts["X"], pts["Y"], pts["Z"]], -1)
    return estimate_from_surveyed_target(camera, names, X, uv, sigma_px=args.sigma)


COMMANDS = [
    Command(("pose",), "monocular pose of a planar target (near segment, P4P)", _add_pose, _run_pose,
            description=__doc__ and
            "Monocular pose of a planar target: linear start (seed 001 eq. 15-18) and "
            "Levenberg-Marquardt (eq. 19-24), both planar candidates, covariance.\n"
            "OUT.csv: frame,X,Y,Z,pitch,yaw,roll (t maps target into camera, degrees) plus "
            "rms_px, n_points, ambiguous, sd_* (1 sigma); with --details alt_* (the other "
            "candidate) and linear_* (the linear start)."),
    Command(("detect", "blobs"), "LED centres (intensity-weighted centroids) in area images",
            _add_blobs, _run_blobs),
    Command(("simulate", "near"), "simulated near rig (1280x720, 50°, 280 mm ring, 1 m and 3 m)",
            _add_sim_near, _run_sim_near),
    Command(("simulate", "segmented"), "simulated approach 35 m → 1 m through the hand-over at 5 m",
            _add_sim_seg, _run_sim_seg),
    Command(("track",), "segmented tracker (far above 5 m, near below, hysteresis hand-over)",
            _add_track, _run_track),
    Command(("calibrate", "frames"), "survey frame → area-camera frame (from the hand-over band "
            "or a surveyed target)", _add_calibrate_frames, _run_calibrate_frames),
]
