"""Hostile input at the readers (issue 10): every problem is one InputError naming the
file (and line), never a traceback, never garbage silently accepted."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from core.far.linecam import intrinsics_from_dict, rig_from_dict
from core.io.errors import InputError
from core.io.fileio import atomic_write, read_json, read_table, write_json, write_table


def write(tmp_path, text, name="t.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("body", [
    "a,1,669,067886339,3\n",              # a comma decimal: one field too many
    "a,1,2,3,\n",                          # a trailing separator is a field too
    '"a",1,2,3,4\n',                       # the general (quoted) reader as well
])
def test_a_row_with_more_fields_than_the_header_is_an_error_at_its_line(tmp_path, body):
    p = write(tmp_path, "id,X,Y,Z\nb,1,2,3\n" + body + "c,4,5,6\n")
    with pytest.raises(InputError, match="5 fields, the header has 4") as e:
        read_table(p, ["id", "X", "Y", "Z"], numeric=["X", "Y", "Z"])
    assert e.value.file == str(p) and e.value.line == 3


def test_extra_columns_named_in_the_header_are_still_fine(tmp_path):
    p = write(tmp_path, "id,X,Y,Z,note\nb,1,2,3,x\nc,4,5,6,y\n")
    t = read_table(p, ["id", "X", "Y", "Z"], numeric=["X", "Y", "Z"])
    assert list(t["X"]) == [1.0, 4.0]


def test_deep_json_is_one_clean_error(tmp_path):
    p = write(tmp_path, "[" * 100_000 + "]" * 100_000, "deep.json")
    with pytest.raises(InputError, match="nested") as e:
        read_json(p)
    assert e.value.file == str(p)
    q = write(tmp_path, '{"a": ' + "[" * 100_000 + "]" * 100_000 + "}", "deep2.json")
    with pytest.raises(InputError, match="nested"):
        read_json(q)


def test_output_naming_an_existing_directory_is_bad_input(tmp_path):
    d = tmp_path / "out.csv"
    d.mkdir()
    with pytest.raises(InputError, match="directory") as e:
        write_table(d, {"a": [1]})
    assert e.value.file == str(d)
    with pytest.raises(InputError, match="directory"):
        write_json(d, {"a": 1})
    with pytest.raises(InputError, match="directory"):
        with atomic_write(d, "wb") as fh:
            fh.write(b"x")
    assert d.is_dir() and not list(d.iterdir()) and len(list(tmp_path.iterdir())) == 1


CAM = {"f_px": 2000.0, "u0": 1023.5, "k1": 0.0, "k2": 0.0, "pixels": 2048,
       "R": np.eye(3).tolist(), "t1": 0.0, "t3": 100.0}


@pytest.mark.parametrize("key", ["k1", "k2", "pixels", "f_px", "u0", "R", "t1", "t3"])
def test_a_rig_camera_without_a_required_key_is_an_error(key):
    cam = {k: v for k, v in CAM.items() if k != key}
    with pytest.raises(InputError, match=f"cameras.1L.{key}") as e:
        rig_from_dict({"kind": "line-camera-rig", "cameras": {"1L": cam}}, "RIG.json")
    assert e.value.file == "RIG.json"


@pytest.mark.parametrize("u0,f", [(1e308, 2000.0), (-1e308, 2000.0), (5e4, 2000.0),
                                  (1000.0, 1e308), (1000.0, 1e-300)])
def test_intrinsics_out_of_any_sensor_are_bad_input(u0, f):
    with pytest.raises(InputError, match="u0|f_px") as e:
        intrinsics_from_dict("1L", {"f_px": f, "u0": u0, "k1": 0, "k2": 0, "pixels": 2048},
                             "I.json")
    assert e.value.file == "I.json"


@pytest.mark.parametrize("obj", [[], None, 42, "rig", {"kind": "line-camera-rig", "cameras": []},
                                 {"kind": "line-camera-rig", "cameras": {"1L": None}},
                                 {"kind": "line-camera-rig", "cameras": {"1L": [1, 2]}}])
def test_a_rig_of_the_wrong_json_type_is_bad_input(obj):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(InputError):
            rig_from_dict(obj, "RIG.json")


def test_nan_json_constants_are_refused_where_numbers_are_needed(tmp_path):
    p = write(tmp_path, json.dumps({"cameras": {"1L": {**CAM, "u0": float("nan")}},
                                    "kind": "line-camera-rig"}), "nan.json")
    with pytest.raises(InputError, match="u0"):
        rig_from_dict(read_json(p), str(p))


def test_a_numerical_warning_becomes_the_one_error_line(tmp_path, capfd):
    """Any numpy RuntimeWarning left in a command (overflow at 1e308, an all-NaN slice)
    is bad input: one error line naming the input, exit 2, nothing written."""
    from core.cli.main import main
    from core.cli.registry import Command
    src = tmp_path / "in.csv"
    src.write_text("x\n1e308\n")

    def add(p):
        p.add_argument("file")
        p.add_argument("-o", "--output")

    def run(args):
        x = read_table(args.file, ["x"])["x"]
        y = x * 10.0                                  # overflow
        write_table(args.output, {"y": y})
        return 0

    def nan_slice(args):
        np.nanmax(np.full(3, np.nan))
        return 0
    cmds = [Command(("boom",), "", add, run), Command(("nanslice",), "", add, nan_slice)]
    capfd.readouterr()
    assert main(["boom", str(src), "-o", str(tmp_path / "out.csv")], cmds) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"posemeter: error: {src}: ") and "overflow" in err[0]
    assert not (tmp_path / "out.csv").exists()
    assert main(["nanslice", str(src)], cmds) == 2
    assert "All-NaN" in capfd.readouterr().err
