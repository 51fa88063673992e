"""``posemeter report``, ``posemeter export`` and ``posemeter replay``: recorded sessions."""

from __future__ import annotations

import argparse
import sys

from core.cli.registry import Command
from core.io.errors import InputError
from core.io.fileio import read_json

REPORT_HELP = """\
Summarise a recorded session on stdout: session facts, the papers' tables
(attitude error per axis: mean, 1σ, max |e|, RMS in arcminutes, raw and with the
fixed reference misalignment removed; position RMSE per axis and relative error δ),
and the calibration residuals.

With -o REPORT.html: also a self-contained HTML report with the plots embedded
(position and attitude against time, errors against the reference, histograms,
calibration residuals). With -o DIR (any other name): the same plots as PNG files
plus summary.txt in DIR.

A file that is not a posemeter session, or is truncated or corrupt: exit 2.
An interrupted session (no end marker) is reported with a warning on stderr.
"""

EXPORT_HELP = """\
Export a session's series for spreadsheets and other tools.
  -o OUT.csv   one group (choose with --section/--group when there are several);
               results groups carry ref_* and err_* columns when a reference exists
  -o OUT.json  one JSON object with every selected group, the units and statistics
  -o DIR       one CSV per group: DIR/<section>_<group>.csv
Angles are written in degrees, errors in arcminutes, positions in mm, time in s.
"""

REPLAY_HELP = """\
Run a recorded session through its pipeline again, offline, and write the result as
a new session that records what it was derived from (path, uuid, SHA-256). With
--calibration NAME=FILE.json the named calibration record is replaced (re-processing
after a better calibration). Prints the replay speed and the new statistics.
"""


def _read(path: str, streams: bool | str = False):
    from core.session.reader import read_session

    return read_session(path, streams=streams)


def _add_report(p: argparse.ArgumentParser) -> None:
    p.add_argument("session", metavar="SESSION.h5", help="recorded session file")
    p.add_argument("-o", "--output", metavar="REPORT",
                   help="REPORT.html (self-contained HTML) or a directory for PNG files")
    p.add_argument("--format", choices=("html", "png"),
                   help="force the report format (default: from the REPORT name)")


def _run_report(args: argparse.Namespace) -> int:
    from core.session.report import build_model, summary_text, write_report

    s = _read(args.session, streams="1d")
    if not s.complete:
        print(f"posemeter: warning: {args.session}: session is incomplete (no end marker; the "
              "recording was interrupted); reporting the data up to the last flush",
              file=sys.stderr)
    sys.stdout.write(summary_text(s, build_model(s)))
    if args.output:
        files = write_report(s, args.output, args.format)
        print(f"report written: {', '.join(files) if len(files) < 4 else args.output}"
              f"{'' if len(files) < 4 else f' ({len(files)} files)'}")
    return 0


def _add_export(p: argparse.ArgumentParser) -> None:
    p.add_argument("session", metavar="SESSION.h5", help="recorded session file")
    p.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="OUT.csv, OUT.json or a directory")
    p.add_argument("--section", action="append",
                   choices=("results", "reference", "residuals", "streams"),
                   help="section(s) to export (default: results, reference, residuals)")
    p.add_argument("--group", help="only this group (e.g. attitude)")


def _run_export(args: argparse.Namespace) -> int:
    from core.session.export import export_session

    s = _read(args.session, streams=bool(args.section and "streams" in args.section))
    files = export_session(s, args.output, sections=args.section, group=args.group)
    print(f"exported {len(files)} file{'s' if len(files) != 1 else ''}: " + ", ".join(files))
    return 0


def _add_replay(p: argparse.ArgumentParser) -> None:
    p.add_argument("session", metavar="SESSION.h5", help="recorded session file")
    p.add_argument("-o", "--output", required=True, metavar="NEW.h5",
                   help="the derived session to write (must not exist)")
    p.add_argument("--calibration", action="append", default=[], metavar="NAME=FILE.json",
                   help="replace the session's calibration NAME by the record in FILE.json "
                        "(repeatable)")
    p.add_argument("--note", default="", help="operator note stored in the new session")


def _run_replay(args: argparse.Namespace) -> int:
    from pathlib import Path

    from core.session.replay import replay
    from core.session.report import build_model, summary_text

    cals = {}
    for item in args.calibration:
        name, sep, file = item.partition("=")
        if not sep or not name or not file:
            raise InputError(f"--calibration {item!r}: give NAME=FILE.json")
        cals[name] = read_json(file)
    if Path(args.output).exists():
        raise InputError("exists; a replay writes a new session, name a file that does not "
                         "exist", args.output)
    prov = {"operator_note": args.note} if args.note else {}
    r = replay(args.session, args.output, calibrations=cals, provenance=prov)
    speed = f"{r.speedup:.0f}x real time" if r.data_seconds > 0 else "no time axis"
    print(f"replayed {args.session} -> {r.path}: {r.n_samples} result samples, "
          f"{r.data_seconds:.2f} s of data in {r.replay_seconds:.3f} s ({speed})")
    s = _read(r.path, streams="1d")
    sys.stdout.write(summary_text(s, build_model(s)))
    return 0


COMMANDS = [
    Command(("report",), "summarise a recorded session (tables on stdout; -o HTML or PNG plots)",
            _add_report, _run_report, description=REPORT_HELP),
    Command(("export",), "export a session's series to CSV or JSON", _add_export, _run_export,
            description=EXPORT_HELP),
    Command(("replay",), "re-process a recorded session offline (optionally with other "
            "calibrations) into a new, derived session", _add_replay, _run_replay,
            description=REPLAY_HELP),
]
