"""System B near segment on the command line: ``pose`` and ``detect blobs``
(``INTERFACES.md``, "System B — near segment"; ``docs/near_segment.md``)."""

from __future__ import annotations

import argparse

import numpy as np

from core.cli import argtypes as at
from core.cli.common import warn
from core.cli.registry import Command
from core.geometry.attitude import Attitude, Pose
from core.io.errors import InputError
from core.io.fileio import write_table
from core.near.files import load_images, read_observations

DEFAULT_SIGMA = 0.03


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
    p.add_argument("--sigma", type=at.positive_float, default=DEFAULT_SIGMA, metavar="PX",
                   help=f"centroid noise 1σ in px for covariance and ambiguity test (default {DEFAULT_SIGMA})")
    p.add_argument("--details", action="store_true",
                   help="also write the other planar candidate (alt_*) and the linear start "
                        "(linear_*) of every frame")
    p.add_argument("--independent", action="store_true",
                   help="frames are unrelated (no continuity rule for ambiguous frames)")
    p.add_argument("--reference", metavar="REF.csv",
                   help="tilt sensor (t,pitch,roll) or turntable (t,pitch,yaw,roll) file: print "
                        "per-axis errors after zero-offset estimation (needs a t column in OBS.csv)")
    p.add_argument("--max-lag", type=at.nonnegative_float, default=0.0, metavar="S",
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
    cols.update({**Pose(res.t[ok], Attitude(e)).columns(degrees=True),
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



def _add_blobs(p: argparse.ArgumentParser) -> None:
    p.add_argument("images", nargs="+", metavar="IMAGES",
                   help="an HDF5 file with a dataset 'images' (frames, H, W), or PNG/TIFF files")
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv",
                   help="frame,u,v,area,intensity (one row per blob)")
    p.add_argument("--k-sigma", type=at.positive_float, default=6.0, help="threshold in background noise σ")
    p.add_argument("--min-contrast", type=at.nonnegative_float, default=20.0, help="minimum threshold above background (grey levels)")
    p.add_argument("--min-area", type=at.positive_int, default=2, help="smallest blob (px above threshold)")
    p.add_argument("--max-area", type=at.positive_int, default=5000, help="largest blob (px)")
    p.add_argument("--max-elongation", type=at.float_range(1.0, 1e6), default=3.0, help="largest axis ratio of a spot")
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
]
