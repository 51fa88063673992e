"""Session records of the wrong JSON type (issue 10) are one error line naming the
session file, in every command that reads sessions."""

from __future__ import annotations

import shutil

import h5py
import pytest

from core.cli.main import main


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    out = {}
    for kind in ("beams", "segmented"):
        d = tmp_path_factory.mktemp(kind)
        assert main(["simulate", kind, "-o", str(d)]) == 0
        out[kind] = d / "session.h5"
    return out


@pytest.mark.parametrize("kind,record,text,command", [
    ("beams", "calibrations/wall2", "null", ["report"]),
    ("beams", "calibrations/wall2", "null", ["export", "-o", "{out}/e.csv"]),
    ("segmented", "calibrations/line_rig", "[]", ["track", "-o", "{out}/t.csv"]),
    ("beams", "config", "42", ["replay", "-o", "{out}/r.h5"]),
    ("segmented", "config", '"rig"', ["report"]),
    ("segmented", "statistics", "[1, 2]", ["report"]),
    ("beams", "calibrations/wall1", "[" * 100_000 + "]" * 100_000, ["report"]),
])
def test_session_records_of_the_wrong_json_type_are_bad_input(sessions, tmp_path, capsys, kind,
                                                              record, text, command):
    p = tmp_path / "bad.h5"
    shutil.copy(sessions[kind], p)
    with h5py.File(p, "a") as f:
        del f["entry/" + record]
        f["entry/" + record] = text
    argv = [command[0], str(p)] + [a.format(out=tmp_path) for a in command[1:]]
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"posemeter: error: {p}: "), err
    assert record.split("/")[-1] in err[0]
    assert sorted(x.name for x in tmp_path.iterdir()) == ["bad.h5"]
