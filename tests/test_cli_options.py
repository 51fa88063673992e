"""Every option value is validated while the command line is parsed (issue 10): no
``nan``/``inf`` anywhere, no negative noise, no zero count; the usage line and one
error line naming the option, exit 2, nothing read or written."""

from __future__ import annotations

import argparse

import pytest

from app.cli import COMMANDS
from core.cli import argtypes as at
from core.cli.main import build_parser


def _commands():
    """``(words, option action)`` of every numeric option of every command."""
    out = []

    def walk(parser, words):
        for act in parser._actions:
            if isinstance(act, argparse._SubParsersAction):
                for name, sub in act.choices.items():
                    walk(sub, words + [name])
            elif act.option_strings and act.type is not None:
                out.append((tuple(words), act))
    walk(build_parser(COMMANDS), [])
    return out


OPTIONS = _commands()


def test_no_option_uses_a_bare_float_or_int():
    bare = [f"{' '.join(w)} {a.option_strings[0]}" for w, a in OPTIONS if a.type in (float, int)]
    assert not bare, f"options parsed with float()/int() accept nan/inf: {bare}"
    assert len(OPTIONS) >= 30


def _run(argv, capsys):
    from app.cli import main
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main(argv)
    return e.value.code, capsys.readouterr().err


@pytest.mark.parametrize("words,act", OPTIONS, ids=[f"{' '.join(w)} {a.option_strings[0]}"
                                                     for w, a in OPTIONS])
@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e999"])
def test_every_numeric_option_refuses_non_finite_values(words, act, value, capsys, tmp_path):
    n = act.nargs if isinstance(act.nargs, int) else 1
    argv = list(words) + [act.option_strings[0]] + [value] * n
    code, err = _run(argv, capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert lines[0].startswith("usage:") and "Traceback" not in err
    assert f"argument {act.option_strings[0]}" in lines[-1].replace("/", " ") or \
        any(f"argument {o}" in lines[-1] for o in act.option_strings)
    assert lines[-1].count("error:") == 1


@pytest.mark.parametrize("argv,option", [
    (["calibrate", "plane", "f.csv", "--image-size", "640", "480", "-o", "c.json",
      "--center", "nan", "nan"], "--center"),
    (["calibrate", "linecams", "p.csv", "o.csv", "--intrinsics", "i.json", "-o", "r.json",
      "--survey-sigma", "nan", "2"], "--survey-sigma"),
    (["calibrate", "linecams", "p.csv", "o.csv", "--intrinsics", "i.json", "-o", "r.json",
      "--survey-sigma", "0", "0"], "--survey-sigma"),
    (["calibrate", "linecams", "p.csv", "o.csv", "--intrinsics", "i.json", "-o", "r.json",
      "--survey-sigma", "-1", "-1"], "--survey-sigma"),
    (["track", "d", "-o", "t.csv", "--sigma", "nan"], "--sigma"),
    (["track", "d", "-o", "t.csv", "--line-sigma", "nan"], "--line-sigma"),
    (["track", "d", "-o", "t.csv", "--line-sigma", "0"], "--line-sigma"),
    (["track", "d", "-o", "t.csv", "--confirm", "0"], "--confirm"),
    (["detect", "peaks", "s.npy", "-o", "p.csv", "--min-snr", "-3"], "--min-snr"),
    (["detect", "peaks", "s.npy", "-o", "p.csv", "--full-scale", "0"], "--full-scale"),
    (["simulate", "far", "-o", "d", "--seed", "-1"], "--seed"),
    (["simulate", "beams", "-o", "d", "--dropout", "1"], "--dropout"),
    (["detect", "blobs", "x.h5", "-o", "b.csv", "--min-area", "0"], "--min-area"),
    (["points", "x.gsi", "-o", "p.csv", "--duplicates", "any"], "--duplicates"),
    (["calibrate", "plane", "f.csv", "--image-size", "0", "480", "-o", "c.json"], "--image-size"),
])
def test_named_bad_values_from_the_issue(argv, option, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, err = _run(argv, capsys)
    assert code == 2 and f"argument {option}" in err.strip().splitlines()[-1]
    assert list(tmp_path.iterdir()) == []


def test_argtypes_accept_good_values():
    assert at.positive_float("1e-3") == 1e-3 and at.finite_float("-2.5") == -2.5
    assert at.nonnegative_float("0") == 0.0 and at.positive_int("3") == 3
    assert at.float_range(0, 1, hi_open=True)("0.5") == 0.5 and at.seed("0") == 0
    for f, bad in ((at.positive_float, "0"), (at.nonnegative_float, "-1e-9"),
                   (at.positive_int, "1.5"), (at.int_at_least(2), "1"), (at.finite_float, "x")):
        with pytest.raises(argparse.ArgumentTypeError):
            f(bad)
