"""Total-station import: CSV with units, Leica GSI-8/GSI-16, id matching."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.far.survey import (
    format_gsi,
    guess_format,
    match_ids,
    read_points,
    read_points_csv,
    read_points_gsi,
)
from core.io.errors import InputError

# a station export as instruments write it: GSI-8 and GSI-16 blocks, angle-only
# measurement blocks between coordinate blocks, words in any order, CRLF
REAL_GSI = (
    "110001+0000A101 21.324+17920000 22.324+09000000 31..00+00012345 \r\n"
    "110002+0000A102 81..00+00012345 82..00-00054321 83..00+00001000 \r\n"
    "83..06+00010005 110003+00000103 81..06-00123456 82..06+00000001 \r\n"
    "*110004+0000000000000P14 21.324+0000000017920000 22.324+0000000009000000 \r\n"
    "*110005+0000000000000P14 81..08+0000000001234567 82..08-0000000000000123 "
    "83..08+0000000000100000 \r\n"
    "\r\n"
    "*82..08+0000000000250000 110006+00000000000000P2 83..08-0000000000003333 "
    "81..08-0000000000999999 \r\n"
)


def write(tmp_path, text, name="pts.gsi"):
    p = tmp_path / name
    p.write_bytes(text.encode())
    return p


def test_real_looking_gsi8_and_gsi16(tmp_path):
    pts = read_points_gsi(write(tmp_path, REAL_GSI))
    # block 1 holds polar observations only: reduced from the origin (Hz 179°20'00",
    # V 90°, SD 12 345 mm); block 4 holds angles only: skipped
    assert list(pts.ids) == ["A101", "A102", "103", "P14", "P2"]
    assert pts.skipped == 1 and pts.reduced == 1
    hz = np.radians(179 + 20 / 60)
    expect = np.array([[12345 * np.sin(hz), 12345 * np.cos(hz), 0.0],
                       [12345.0, -54321.0, 1000.0],          # unit 0: mm
                       [-12345.6, 0.1, 1000.5],              # unit 6: 1/10 mm
                       [12345.67, -1.23, 1000.0],            # unit 8: 1/100 mm
                       [-9999.99, 2500.0, -33.33]])
    assert np.allclose(pts.xyz, expect, atol=1e-9)
    assert list(pts.lines) == [1, 2, 3, 5, 7]
    assert guess_format(write(tmp_path, REAL_GSI)) == "gsi"


@pytest.mark.parametrize("line,what", [
    ("110002+0000A102 81..00+0001234 82..00+00054321 83..00+00001000", "broken GSI word"),
    ("110002+0000A102 81..00*00012345 82..00+00054321 83..00+00001000", "broken GSI word"),
    ("110002+0000A102 81..00+0001234X 82..00+00054321 83..00+00001000", "not a number"),
    ("110002+0000A102 81..00+0000000000012345 82..00+00054321 83..00+00001000", "broken GSI word"),
    ("110002+0000A102 81..03+00012345 82..00+00054321 83..00+00001000", "unit digit"),
    ("110002+0000A102 81..00+00012345 82..00+00054321", "83"),
    ("81..00+00012345 82..00+00054321 83..00+00001000", "no point id"),
    ("110002+0000A102 81..00+00012345 81..00+00012345 82..00+00054321 83..00+00001000", "twice"),
])
def test_broken_gsi_is_bad_input_at_its_line(tmp_path, line, what):
    p = write(tmp_path, "110001+0000A101 21.324+17920000 \n" + line + "\n")
    with pytest.raises(InputError, match=what) as e:
        read_points_gsi(p)
    assert e.value.line == 2 and e.value.file == str(p)


def test_gsi_duplicates_and_angle_only_files(tmp_path):
    dup = ("110001+000000P1 81..00+00000001 82..00+00000002 83..00+00000003\n"
           "110002+000000P1 81..00+00000001 82..00+00000002 83..00+00000003\n")
    with pytest.raises(InputError, match="duplicate point id 'P1'") as e:
        read_points_gsi(write(tmp_path, dup))
    assert e.value.line == 2
    with pytest.raises(InputError, match="no block with coordinates"):
        read_points_gsi(write(tmp_path, "110001+0000A101 21.324+17920000 22.324+09000000\n"))


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(-9e5, 9e5), st.floats(-9e5, 9e5), st.floats(-9e5, 9e5)),
                min_size=1, max_size=8),
       st.booleans(), st.sampled_from(["0", "6", "8"]), st.booleans())
def test_gsi_writer_and_reader_round_trip(tmp_path_factory, xyz, gsi16, unit, angles):
    xyz = np.array(xyz)
    ids = [f"P{i}" for i in range(len(xyz))]
    text = format_gsi(ids, xyz, gsi16=gsi16, unit=unit, angle_blocks=angles)
    p = tmp_path_factory.mktemp("gsi") / "x.gsi"
    p.write_text(text)
    pts = read_points(p)
    res = {"0": 1.0, "6": 0.1, "8": 0.01}[unit]
    assert list(pts.ids) == ids
    assert np.max(np.abs(pts.xyz - xyz)) <= res / 2 + 1e-9
    assert pts.skipped == (len(ids) if angles else 0)


def test_csv_units(tmp_path):
    p = write(tmp_path, "# units: m\nid,X,Y,Z\na,1.5,-2,30.25\nb,0,0,5\n", "m.csv")
    pts = read_points_csv(p)
    assert np.allclose(pts.xyz[0], [1500.0, -2000.0, 30250.0])
    q = write(tmp_path, "id,X,Y,Z,unit\na,1.5,-2,30.25,m\nb,0,0,5,m\n", "u.csv")
    assert np.allclose(read_points_csv(q).xyz[1], [0, 0, 5000.0])
    r = write(tmp_path, "id,X,Y,Z\na,1.5,-2,30.25\n", "plain.csv")
    assert np.allclose(read_points_csv(r).xyz[0], [1.5, -2, 30.25])        # mm by default
    assert np.allclose(read_points_csv(r, units="m").xyz[0], [1500, -2000, 30250])
    assert guess_format(r) == "csv"


@pytest.mark.parametrize("text,what,line", [
    ("id,X,Y,Z,unit\na,1,2,3,m\nb,1,2,3,mm\n", "mixed units", 3),
    ("id,X,Y,Z\na,1,2,3\na,4,5,6\n", "duplicate point id 'a'", 3),
    ("id,X,Y,Z\na,1,2,nan\n", "finite", 2),
    ("id,X,Y,Z\na,1,2,\n", "empty", 2),
    ("id,X,Y\na,1,2\n", "missing column", 1),
    ("# units: furlong\nid,X,Y,Z\na,1,2,3\n", "unknown unit", 1),
])
def test_bad_csv_points(tmp_path, text, what, line):
    with pytest.raises(InputError, match=what) as e:
        read_points_csv(write(tmp_path, text, "bad.csv"))
    assert e.value.line == line


def test_declared_units_must_agree(tmp_path):
    p = write(tmp_path, "# units: m\nid,X,Y,Z\na,1,2,3\n", "m.csv")
    with pytest.raises(InputError, match="declares units m"):
        read_points_csv(p, units="mm")


def test_matching_reports_what_did_not_match():
    m = match_ids(["a", "b", "c"], ["b", "x", "b", "a", "y"])
    assert list(m.matched) == ["b", "a"]
    assert list(m.obs_only) == ["x", "y"]
    assert list(m.survey_only) == ["c"]
    s = m.summary()
    assert "2 points matched" in s and "x, y" in s and "(c)" in s
