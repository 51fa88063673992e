"""``posemeter simulate beams|far|near|segmented -o DIR [--seed N]``: one table, one handler.

Every kind writes a complete input set for the other commands (and its truth) to DIR and,
unless ``--no-session``, the whole simulated run as ``DIR/session.h5``.  A row of
:data:`KINDS` says how: the kind's own options, the simulator (options → simulation),
the writer of the input set and the session recorder.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from core.cli import argtypes as at
from core.cli.common import output_dir
from core.cli.near import DEFAULT_SIGMA
from core.cli.registry import Command
from core.far.sim import simulate_far, write_far_simulation
from core.io.errors import InputError
from core.near.files import write_near_simulation
from core.near.sim import simulate_near
from core.segmented.files import write_segmented_simulation
from core.segmented.sim import simulate_segmented
from core.session.pipeline_beams import record_beams_simulation
from core.session.pipeline_far import record_far_simulation
from core.session.pipeline_near import record_near_simulation
from core.session.pipeline_segmented import record_segmented_simulation
from core.system_a.sim import BeamsRigConfig, simulate_beams, write_beams_simulation


@dataclass(frozen=True)
class SimulateKind:
    """One row of the ``simulate`` table.

    ``add_options(parser)`` adds the kind's own options; ``simulate(args)`` checks them
    and returns the simulation; ``write(sim, dir)`` writes the input set and returns the
    files written (a list, or a dict of them); ``record(path, sim, provenance=...)``
    writes the session."""

    name: str
    help: str
    add_options: Callable[[argparse.ArgumentParser], None]
    simulate: Callable[[argparse.Namespace], Any]
    write: Callable[[Any, Path], list]
    record: Callable[..., Any]


def _non_negative(args, name: str, what: str = "pixels") -> None:
    v = getattr(args, name)
    if not (v >= 0 and np.isfinite(v)):
        raise InputError(f"--{name.replace('_', '-')} is {v}; a non-negative number of {what} "
                         "is needed")


# --------------------------------------------------------------------------- beams (System A)
def _beams_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--exact", action="store_true", help="no noise at all (exact data)")
    p.add_argument("--dropout", type=at.float_range(0.0, 1.0, hi_open=True), default=0.0,
                   help="probability that a spot is not extracted in a frame (default 0)")
    p.add_argument("--images", type=at.nonnegative_int, default=0, metavar="N",
                   help="also render the wall cameras' first N frames (wall{1,2}_images.h5, "
                        "~1.3 MB per frame and camera, for detect spots; default 0)")


def beams_config(args):
    """The :class:`core.system_a.sim.BeamsRigConfig` of ``--exact`` / ``--dropout`` /
    ``--images``."""
    if not 0 <= args.dropout < 1:
        raise InputError(f"--dropout {args.dropout} must be in [0, 1)")
    n_img = getattr(args, "images", 0)
    n_samples = BeamsRigConfig().n_samples
    if not 0 <= n_img <= n_samples:
        raise InputError(f"--images {n_img}: 0-{n_samples} frames (the sweep's samples) is needed")
    cfg = BeamsRigConfig(dropout=args.dropout, n_images=n_img)
    return cfg.exact() if args.exact else cfg


def _beams(args):
    return simulate_beams(args.seed, beams_config(args))


# --------------------------------------------------------------------------- near (System B)
def _near_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--frames", type=at.positive_int, default=600, help="frames per distance (default 600)")
    p.add_argument("--distances", default="1000,3000", metavar="MM,...",
                   help="target distances in mm (default 1000,3000)")
    p.add_argument("--sigma", type=at.nonnegative_float, default=DEFAULT_SIGMA, metavar="PX",
                   help=f"centroid noise 1σ in px (default {DEFAULT_SIGMA})")
    p.add_argument("--images", type=at.nonnegative_int, default=12, help="LED images to render (default 12)")


def _parse_distances(text: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise InputError(f"--distances {text!r}: comma-separated numbers of mm are needed") from None
    if not vals or any(not (500.0 <= v <= 6000.0) for v in vals):
        raise InputError(f"--distances {text!r}: each distance must be within 500–6000 mm "
                         "(the near segment's range)")
    return vals


def _near(args):
    if args.frames < 1 or args.images < 0:
        raise InputError("--frames must be ≥ 1 and --images ≥ 0")
    _non_negative(args, "sigma")
    return simulate_near(args.seed, distances_mm=_parse_distances(args.distances),
                         frames_per_distance=args.frames, centroid_sigma_px=args.sigma,
                         n_images=args.images)


# --------------------------------------------------------------------------- segmented
def _segmented_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--duration", type=at.positive_float, default=80.0, help="approach duration in s (default 80)")
    p.add_argument("--sigma", type=at.nonnegative_float, default=DEFAULT_SIGMA, metavar="PX",
                   help=f"area-camera centroid noise 1σ in px (default {DEFAULT_SIGMA})")
    p.add_argument("--line-sigma", type=at.nonnegative_float, default=0.1, metavar="PX",
                   help="line-camera peak noise 1σ in px (default 0.1)")
    p.add_argument("--survey-frame", action="store_true",
                   help="survey the far segment in a frame rotated and shifted from the area "
                        "camera's (writes survey_to_camera_true.json instead of "
                        "survey_to_camera.json; estimate it with 'calibrate frames')")
    p.add_argument("--recorded", action="store_true",
                   help="what hardware records: rings really switched (dark frames), inner "
                        "ring unseen beyond 8 m, dropped frames and missed peaks")


def _segmented(args):
    if not (10.0 <= args.duration <= 3600.0):
        raise InputError(f"--duration {args.duration}: 10–3600 s is needed")
    _non_negative(args, "sigma")
    _non_negative(args, "line_sigma")
    return simulate_segmented(args.seed, duration_s=args.duration, centroid_sigma_px=args.sigma,
                              line_sigma_px=args.line_sigma, survey_frame=args.survey_frame,
                              recorded=args.recorded)


#: the simulated rigs, in the order of ``posemeter simulate --help``
KINDS = (
    SimulateKind("beams", "simulated System A rig: inputs and truth", _beams_options, _beams,
                 write_beams_simulation, record_beams_simulation),
    SimulateKind("far", "simulated far-segment rig: inputs and truth", lambda p: None,
                 lambda args: simulate_far(args.seed), write_far_simulation,
                 record_far_simulation),
    SimulateKind("near", "simulated near rig (1280x720, 50°, 280 mm ring, 1 m and 3 m)",
                 _near_options, _near, write_near_simulation, record_near_simulation),
    SimulateKind("segmented", "simulated approach 35 m → 1 m through the hand-over at 5 m",
                 _segmented_options, _segmented, write_segmented_simulation,
                 record_segmented_simulation),
)


def add_common_options(p: argparse.ArgumentParser) -> None:
    """``-o DIR``, ``--seed`` and ``--no-session``: every kind has them (and ``demo``)."""
    p.add_argument("-o", "--output", required=True, metavar="DIR",
                   help="output directory (created if needed)")
    p.add_argument("--seed", type=at.seed, default=0, help="random seed (default 0)")
    p.add_argument("--no-session", action="store_true",
                   help="do not write DIR/session.h5 (the run recorded as a session)")


def _relative(path, d: Path) -> str:
    try:
        return str(Path(path).relative_to(d))
    except ValueError:
        return str(path)


def simulate(kind: SimulateKind, args: argparse.Namespace) -> int:
    """The one ``simulate`` handler: options → simulation → input set (+ session)."""
    sim = kind.simulate(args)
    d = output_dir(args.output)
    written = kind.write(sim, d)
    files = [_relative(f, d) for f in (written.values() if isinstance(written, dict) else written)]
    if not args.no_session:
        kind.record(d / "session.h5", sim, provenance={"seed": str(args.seed)})
        files.append("session.h5")
    print(f"simulate {kind.name} (seed {args.seed}): wrote {len(files)} files to {d}: "
          f"{', '.join(files)}")
    return 0


def _command(kind: SimulateKind) -> Command:
    def add(p: argparse.ArgumentParser) -> None:
        add_common_options(p)
        kind.add_options(p)

    return Command(("simulate", kind.name), kind.help, add, lambda args: simulate(kind, args))


COMMANDS = [_command(k) for k in KINDS]
