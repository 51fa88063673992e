"""core.io.fileio: the contract's CSV rules, the C fast path equal to the general reader."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.io import fileio
from core.io.errors import InputError
from core.io.fileio import read_table, write_table

ids = st.text(alphabet="abcXYZ019-_.", min_size=1, max_size=6)
nums = st.floats(-1e9, 1e9, allow_nan=False, allow_infinity=False)


@settings(max_examples=60)
@given(rows=st.lists(st.tuples(ids, nums, nums), min_size=1, max_size=30), decorate=st.booleans())
def test_fast_path_equals_the_general_reader(rows, decorate, tmp_path_factory):
    d = tmp_path_factory.mktemp("csv")
    text = "# a comment\nid,u,extra,v\n" + "".join(f"{a},{u!r},x y,{v!r}\n" for a, u, v in rows)
    if decorate:   # a blank line and a comment in the body: only the general reader copes
        text = text.replace("\n", "\n\n# note\n", 2)
    p = d / "t.csv"
    p.write_text(text)
    t = read_table(p, ["id", "u", "v"], numeric=["u", "v"])
    assert list(t["id"]) == [a for a, _, _ in rows]
    assert np.array_equal(t["u"], [u for _, u, _ in rows])
    assert np.array_equal(t["v"], [v for _, _, v in rows])
    body = [k + 1 for k, ln in enumerate(text.splitlines())
            if ln and not ln.startswith("#") and not ln.startswith("id,")]
    assert list(t.lines) == body


@pytest.mark.parametrize("cell,needle", [("nan", "finite"), ("", "empty"), ("1.2.3", "not a number")])
def test_bad_cell_is_reported_at_its_line(tmp_path, cell, needle):
    p = tmp_path / "t.csv"
    p.write_text("id,u\na,1\nb,2\nc," + cell + "\nd,4\n")
    with pytest.raises(InputError, match=needle) as e:
        read_table(p, ["id", "u"], numeric=["u"])
    assert e.value.line == 4 and e.value.file == str(p)


def test_short_row_and_empty_id_are_reported(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("id,u,v\na,1,2\nb,3\n")
    with pytest.raises(InputError, match="fields") as e:
        read_table(p, ["id", "u", "v"])
    assert e.value.line == 3
    p.write_text("id,u\na,1\n,3\n")
    with pytest.raises(InputError, match="column id is empty") as e:
        read_table(p, ["id", "u"], numeric=["u"])
    assert e.value.line == 3


def test_write_then_read_round_trips_to_12_digits(tmp_path):
    rng = np.random.default_rng(0)
    u = rng.uniform(-1e4, 1e4, 1000)
    p = tmp_path / "o.csv"
    write_table(p, {"id": np.arange(1000), "u": u})
    t = read_table(p, ["id", "u"], integer=["id"])
    assert np.array_equal(t["id"], np.arange(1000))
    assert np.max(np.abs(t["u"] - u) / np.abs(u)) < 1e-11


def test_failed_write_leaves_nothing(tmp_path):
    p = tmp_path / "o.csv"
    with pytest.raises(ValueError):
        write_table(p, {"a": [1, 2], "b": [1]})
    assert not list(tmp_path.iterdir())
    assert fileio.jsonable({"x": np.float64("nan"), "y": (np.int64(2),)}) == {"x": None, "y": [2]}
