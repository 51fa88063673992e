"""Far-segment commands: ``calibrate linecams``, ``points``, ``locate``, ``detect peaks``,
``simulate far`` (``INTERFACES.md``, "System B — far segment")."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from core.cli import argtypes as at
from core.cli.common import warn
from core.cli.registry import Command
from core.far.chain import (
    calibrate_linecams,
    match_inputs,
    read_intrinsics,
    read_obs,
    report_lines,
    rig_record,
)
from core.far.linecal import (
    DEFAULT_REFINEMENT,
    REFINEMENTS,
    format_table1,
    format_table2,
)
from core.far.linecam import (
    OK,
    STATUS_TEXT,
    locate,
    observation_matrix,
    rig_from_dict,
)
from core.far.peaks import DEFAULT_ESTIMATOR, ESTIMATORS, find_peaks
from core.far.survey import DUPLICATES, read_points
from core.io.arrays import load_signals
from core.io.errors import InputError
from core.io.fileio import read_json, write_json, write_table
from core.stats import position_stats


def _add_duplicates(p, what: str) -> None:
    p.add_argument("--duplicates", choices=DUPLICATES, default="error",
                   help=f"a point id that appears twice in {what}: error (default), or keep "
                        "the first or the last occurrence (ids restarting at a new station) "
                        "and say what was dropped")


# --------------------------------------------------------------------------- calibrate


def _add_calibrate(p: argparse.ArgumentParser) -> None:
    p.add_argument("points", metavar="POINTS", help="total-station points: CSV id,X,Y,Z or GSI")
    p.add_argument("obs", metavar="OBS.csv", help="observations id,camera,u (px)")
    p.add_argument("--intrinsics", required=True, metavar="INTRINSICS.json")
    p.add_argument("-o", "--output", required=True, metavar="RIG.json")
    p.add_argument("--points-format", choices=("csv", "gsi"), default=None,
                   help="format of POINTS (default: guessed from the content)")
    p.add_argument("--units", choices=("m", "mm"), default=None,
                   help="units of a CSV POINTS file (default: as declared in it, else mm)")
    p.add_argument("--refine", choices=REFINEMENTS, default=DEFAULT_REFINEMENT,
                   help="refinement after the linear eq. (6)-(9) solution: plane = eq. (10), "
                        "image = pixel residuals, joint = all cameras and points with the "
                        f"survey noise (default {DEFAULT_REFINEMENT}: best on check points)")
    p.add_argument("--sigma-px", type=at.positive_float, default=None,
                   help="pixel noise for --refine joint (default: estimated)")
    p.add_argument("--survey-sigma", type=at.nonnegative_float, nargs=2, default=(2.0, 2.0),
                   action=at.NotAllZero, metavar=("MM", "PPM"),
                   help="total-station accuracy (default 2 mm + 2 ppm)")
    _add_duplicates(p, "POINTS")


def _run_calibrate(args) -> int:
    pts = read_points(args.points, args.points_format, args.units, args.duplicates)
    obs = read_obs(args.obs)
    intr = read_intrinsics(args.intrinsics)
    inp = match_inputs(pts, obs, intr, args.obs, args.intrinsics)
    cal = calibrate_linecams(inp, args.refine, args.sigma_px, tuple(args.survey_sigma))
    out = rig_record(cal, pts, inp, args.points)
    write_json(args.output, out)
    if pts.dropped or pts.reduced:
        print(f"posemeter: {pts.summary()}", file=sys.stderr)
    match = inp.match
    if len(match.obs_only) or len(match.survey_only):   # after success: one error line else
        warn(f"id matching: {match.summary()}; unmatched ids are not used")
    for line in report_lines(cal, inp):
        print(line)
    return 0


# --------------------------------------------------------------------------- points


def _add_points(p):
    p.add_argument("file", metavar="FILE", help="total-station export (CSV or Leica GSI-8/16)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv")
    p.add_argument("--format", choices=("csv", "gsi"), default=None,
                   help="input format (default: guessed from the content)")
    p.add_argument("--units", choices=("m", "mm"), default=None,
                   help="units of a CSV file (default: as declared in it, else mm)")
    _add_duplicates(p, "FILE")


def _run_points(args) -> int:
    pts = read_points(args.file, args.format, args.units, args.duplicates)
    write_table(args.output, {"id": pts.ids, "X": pts.xyz[:, 0], "Y": pts.xyz[:, 1],
                              "Z": pts.xyz[:, 2]})
    print(f"posemeter: {pts.summary()}", file=sys.stderr)
    return 0


# --------------------------------------------------------------------------- locate


def _add_locate(p):
    p.add_argument("rig", metavar="RIG.json")
    p.add_argument("obs", metavar="OBS.csv", help="observations id,camera,u (px)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv")
    p.add_argument("--method", choices=("ml", "paper"), default="ml",
                   help="ml: sensitivity-weighted planes + Gauss-Newton on pixels (default); "
                        "paper: eq. (5) least squares")
    p.add_argument("--truth", metavar="POINTS",
                   help="known positions id,X,Y,Z (CSV or GSI): print the Table 2 comparison")


def _run_locate(args) -> int:
    rig = rig_from_dict(read_json(args.rig), args.rig)
    obs = read_obs(args.obs)
    ids, U = observation_matrix(rig, obs["id"], obs["camera"], obs["u"], args.obs, obs.lines)
    res = locate(rig, U, method=args.method)
    ok = res.ok
    if not ok.any():
        codes = np.unique(res.status)
        raise InputError("no point could be located (" + "; ".join(STATUS_TEXT[int(c)]
                         for c in codes) + "); each id needs ≥ 3 cameras whose planes fix all "
                         "three coordinates (both horizontal-angle cameras)", args.obs)
    warnings = []
    if not ok.all():
        parts = [f"{int(np.sum(res.status == c))} {STATUS_TEXT[int(c)]}"
                 for c in np.unique(res.status) if c != OK]
        warnings.append(f"{int(np.sum(~ok))} of {len(ok)} points left out ({'; '.join(parts)})")
    P = res.points[ok]
    write_table(args.output, {"id": ids[ok], "X": P[:, 0], "Y": P[:, 1], "Z": P[:, 2],
                              "n_cams": res.n_cams[ok], "residual_px": res.residual_px[ok],
                              "sigma_mm_per_px": res.sigma_mm_per_px[ok]})
    if args.truth:
        truth = read_points(args.truth)
        pos = {pid: i for i, pid in enumerate(truth.ids)}
        have = np.array([i in pos for i in ids[ok]], bool)
        if not have.any():
            raise InputError("none of the located ids is in the truth file", args.truth)
        if not have.all():
            warnings.append(f"{int(np.sum(~have))} located ids are not in {args.truth}")
        T = truth.xyz[[pos[i] for i in ids[ok][have]]]
        print(format_table2(ids[ok][have], P[have], T))
        print(format_table1(position_stats(P[have], T), "summary (RMSE and δ over these points)"))
    for w in warnings:
        warn(w)
    return 0


# --------------------------------------------------------------------------- detect peaks


def _add_peaks(p):
    p.add_argument("signals", metavar="SIGNALS", help=".npy or HDF5 (dataset 'signals')")
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv")
    p.add_argument("--estimator", choices=ESTIMATORS, default=DEFAULT_ESTIMATOR,
                   help=f"sub-pixel estimator (default {DEFAULT_ESTIMATOR}: Gaussian fit)")
    p.add_argument("--min-snr", type=at.positive_float, default=8.0,
                   help="peaks lower than this many noise σ above background are no LED")
    p.add_argument("--full-scale", "--saturation", dest="full_scale", type=at.positive_float,
                   default=None, metavar="LEVEL",
                   help="the ADC's full scale (e.g. 4095): a frame whose maximum reaches it is "
                        "saturated (saturation is also read from the signal: a run of equal "
                        "samples at the frame's maximum)")


def _run_peaks(args) -> int:
    a = load_signals(args.signals)
    if not args.min_snr > 0:
        raise InputError(f"--min-snr is {args.min_snr}; a positive number is needed")
    pk = find_peaks(a, args.estimator, args.min_snr, full_scale=args.full_scale)
    write_table(args.output, {"frame": pk.frame, "u": pk.u, "amplitude": pk.amplitude,
                              "saturated": pk.saturated.astype(int), "snr": pk.snr})
    nsat = int(pk.saturated.sum())
    msg = f"posemeter: {len(pk)} of {len(a)} frames hold a peak"
    if nsat:
        msg += f", {nsat} saturated (flagged in column 'saturated')"
    print(msg, file=sys.stderr)
    return 0


COMMANDS = [
    Command(("calibrate", "linecams"), "extrinsic calibration of line cameras from surveyed points",
            _add_calibrate, _run_calibrate),
    Command(("points",), "import total-station points (CSV or Leica GSI-8/16) to id,X,Y,Z mm",
            _add_points, _run_points),
    Command(("locate",), "3-D points from line-camera observations", _add_locate, _run_locate),
    Command(("detect", "peaks"), "sub-pixel peaks of line-CCD signals", _add_peaks, _run_peaks),
]
