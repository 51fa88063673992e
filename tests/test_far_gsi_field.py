"""Total-station files as they come from the field (issue 10): point ids restarting
at a new station (``duplicates``), polar observations reduced to coordinates
(INTERFACES.md, ``points``), ASCII-only GSI words, coordinates outside any hall."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.far.survey import DUPLICATES, read_points, read_points_csv, read_points_gsi
from core.io.errors import InputError

#: mm per data unit of a GSI length word, by its unit digit (Leica GSI manual)
MM = {"0": 1.0, "1": 0.3048, "6": 0.1, "7": 0.03048, "8": 0.01}
#: the angles of the hand-computed blocks, written in every GSI angle unit
#: (2 gon 1e-5, 3 decimal degrees 1e-5, 4 DDDMMSSs, 5 mil 1e-4)
ANGLES_DEG = (90.0, 45.0, 22.5, 101.5125)
ANGLE_DATA = {
    "2": ("10000000", "05000000", "02500000", "11279167"),     # gon (101.5125° = 112.79167 gon)
    "3": ("09000000", "04500000", "02250000", "10151250"),
    "4": ("09000000", "04500000", "02230000", "10130450"),     # 101°30'45.0"
    "5": ("16000000", "08000000", "04000000", "18046667"),     # mil (1804.6667)
}
#: the angle unit's resolution in degrees (the gon and mil data above are rounded)
ANGLE_RES_DEG = {"2": 0.9e-5, "3": 1e-5, "4": 1 / 36000, "5": 360 / 6400 * 1e-4}


def w16(wi: str, unit: str, n: int, info: str = "..") -> str:
    """A GSI-16 word with index ``wi``, unit digit ``unit`` and integer data ``n``."""
    return f"{wi}{info}{'0' if len(info) == 2 else ''}{unit}{'-' if n < 0 else '+'}{abs(n):016d}"


def a16(wi: str, unit: str, data: str) -> str:
    return f"{wi}.32{unit}+{data.rjust(16, '0')}"


def pid16(p: str, block: int = 1) -> str:
    return f"11{block:04d}+{p.rjust(16, '0')}"


def write(tmp_path, text, name="field.gsi"):
    p = tmp_path / name
    p.write_bytes(text.encode())
    return p


# --------------------------------------------------------------------------- ids restarting


def restarting_export(n1=383, n2=316) -> tuple[str, np.ndarray]:
    """A GSI-8 coordinate export (unit 0) numbering its points 1…n1, then again 1…n2
    after a new station setup (word 71 carries another code)."""
    rng = np.random.default_rng(4)
    xyz = np.round(rng.uniform(1000, 90000, (n1 + n2, 3)))
    lines = []
    for k in range(n1 + n2):
        pid = k + 1 if k < n1 else k - n1 + 1
        code = "STN1" if k < n1 else "STN2"
        words = [f"11{(k + 1) % 10000:04d}+{pid:08d}", f"71....+{code.rjust(8, '0')}"]
        words += [f"{wi}..00+{int(v):08d}" for wi, v in zip(("81", "82", "83"), xyz[k])]
        lines.append(" ".join(words))
    return "\r\n".join(lines) + "\r\n", xyz


def test_ids_restarting_at_a_new_station_are_refused_naming_the_option(tmp_path):
    text, _ = restarting_export()
    p = write(tmp_path, text)
    with pytest.raises(InputError) as e:
        read_points(p)
    msg = str(e.value)
    assert "duplicate point id '1'" in msg and "line 1" in msg and e.value.line == 384
    assert "--duplicates first" in msg and "last" in msg
    assert DUPLICATES == ("error", "first", "last")


@pytest.mark.parametrize("keep", ["first", "last"])
def test_duplicates_first_or_last_keeps_that_occurrence_and_says_what_was_dropped(tmp_path, keep):
    text, xyz = restarting_export()
    pts = read_points(write(tmp_path, text), duplicates=keep)
    assert len(pts) == 383
    assert len(set(pts.ids)) == 383
    pos = {int(i): k for k, i in enumerate(pts.ids)}
    if keep == "first":
        want = xyz[:383]
        assert list(pts.lines) == list(range(1, 384))
    else:
        want = np.concatenate([xyz[383:], xyz[316:383]])
        assert list(pts.lines) == list(range(317, 700))      # the kept rows in file order
    got = pts.xyz[[pos[i] for i in range(1, 384)]]
    np.testing.assert_array_equal(got, want)
    assert len(pts.dropped) == 316 and pts.dropped[0] == "1"
    s = pts.summary()
    assert f"--duplicates {keep}" in s and "dropped 316" in s and "1, 2, 3" in s


def test_duplicates_option_on_csv_and_unknown_value(tmp_path):
    p = write(tmp_path, "id,X,Y,Z\na,1,2,3\nb,4,5,6\na,7,8,9\n", "d.csv")
    with pytest.raises(InputError, match="--duplicates"):
        read_points(p)
    np.testing.assert_array_equal(read_points(p, duplicates="last").xyz, [[4, 5, 6], [7, 8, 9]])
    assert list(read_points(p, duplicates="last").ids) == ["b", "a"]
    np.testing.assert_array_equal(read_points(p, duplicates="first").xyz, [[1, 2, 3], [4, 5, 6]])
    with pytest.raises(ValueError):
        read_points(p, duplicates="any")


# --------------------------------------------------------------------------- polar reduction


def expected_polar(station, hi, hz_deg, v_deg, sd, ht):
    """The reduction of INTERFACES.md, written out: HD = SD sin V, X = Xs + HD sin Hz,
    Y = Ys + HD cos Hz, Z = Zs + hi + SD cos V − ht."""
    hz, v = math.radians(hz_deg), math.radians(v_deg)
    hd = sd * math.sin(v)
    return (station[0] + hd * math.sin(hz), station[1] + hd * math.cos(hz),
            station[2] + hi + sd * math.cos(v) - ht)


@pytest.mark.parametrize("length", sorted(MM))
@pytest.mark.parametrize("angle", sorted(ANGLE_DATA))
def test_polar_blocks_reduce_to_the_hand_computed_coordinates(tmp_path, angle, length):
    f = MM[length]
    A = ANGLE_DATA[angle]
    st_n, hi_n = (1_000_000, 2_000_000, 100_000), 15_000
    blocks = [
        # orientation sighting to the backsight: zero distance, skipped
        " ".join([pid16("BS", 1), a16("21", angle, A[0]), a16("22", angle, A[0]),
                  w16("31", length, 0)]),
        # the station setup: 84/85/86 and the instrument height 88
        " ".join([pid16("ST1", 2)] + [w16(wi, length, n) for wi, n in
                                      zip(("84", "85", "86"), st_n)] + [w16("88", length, hi_n)]),
        " ".join([pid16("P1", 3), a16("21", angle, A[0]), a16("22", angle, A[0]),
                  w16("31", length, 500_000), w16("87", length, 13_000)]),
        " ".join([pid16("P2", 4), a16("21", angle, A[1]), a16("22", angle, A[1]),
                  w16("31", length, 100_000), w16("87", length, 13_000)]),
        " ".join([pid16("P3", 5), a16("22", angle, A[3]), a16("21", angle, A[2]),
                  w16("31", length, 250_000)]),                       # no 87: ht = 0
        # horizontal distance 32 instead of the slope distance
        " ".join([pid16("P4", 6), a16("21", angle, A[2]), a16("22", angle, A[3]),
                  w16("32", length, 300_000), w16("87", length, 2_000)]),
        # neither coordinates nor a distance: skipped
        " ".join([pid16("P5", 7), a16("21", angle, A[1]), a16("22", angle, A[1])]),
    ]
    pts = read_points_gsi(write(tmp_path, "\n".join("*" + b for b in blocks) + "\n"))
    station = [n * f for n in st_n]
    hi = hi_n * f
    deg = dict(zip(A, ANGLES_DEG))
    want = [expected_polar(station, hi, deg[A[0]], deg[A[0]], 500_000 * f, 13_000 * f),
            expected_polar(station, hi, deg[A[1]], deg[A[1]], 100_000 * f, 13_000 * f),
            expected_polar(station, hi, deg[A[2]], deg[A[3]], 250_000 * f, 0.0)]
    v4 = math.radians(deg[A[3]])
    want.append(expected_polar(station, hi, deg[A[2]], deg[A[3]], 300_000 * f / math.sin(v4),
                               2_000 * f))
    assert list(pts.ids) == ["P1", "P2", "P3", "P4"]
    assert list(pts.lines) == [3, 4, 5, 6]
    # exact in gon and degrees where the data are exact; else within the angle resolution
    tol = 1e-9 if angle in "34" else 600_000 * f * math.radians(ANGLE_RES_DEG[angle])
    np.testing.assert_allclose(pts.xyz, want, atol=max(tol, 1e-9), rtol=0)
    assert pts.reduced == 4 and pts.skipped == 2 and pts.orientation == 1 and pts.stations == 1
    s = pts.summary()
    assert "4 reduced from polar observations" in s and "1 station" in s
    assert "orientation" in s


def test_polar_exact_values_in_gon_with_a_station_and_without(tmp_path):
    # hand-computed: Hz = 100 gon (east), V = 100 gon (level), SD = 50 m, hi 1.5 m, ht 1.3 m
    # from the station (100, 200, 10) m → (150, 200, 10.2) m; and Hz = V = 50 gon, SD 10 m
    # → HD = 7.0710678… m, X = Xs + 5 m, Y = Ys + 5 m, Z = Zs + hi + 7.0710678… − ht.
    text = ("*110001+00000000000000S1 84..00+0000000000100000 85..00+0000000000200000 "
            "86..00+0000000000010000 88..00+0000000000001500\n"
            "*110002+00000000000000P1 21.322+0000000010000000 22.322+0000000010000000 "
            "31..00+0000000000050000 87..00+0000000000001300\n"
            "*110003+00000000000000P2 21.322+0000000005000000 22.322+0000000005000000 "
            "31..00+0000000000010000 87..00+0000000000001300\n")
    pts = read_points_gsi(write(tmp_path, text))
    np.testing.assert_allclose(pts.xyz, [[150000, 200000, 10200],
                                         [105000, 205000, 10200 + 10000 * math.sqrt(0.5)]],
                               atol=1e-9, rtol=0)
    # no station block: the origin, and hi from the block's own word 88
    text2 = ("110002+000000P1 21.322+10000000 22.322+10000000 31..00+00050000 87..00+00001300 "
             "88..00+00001500\n110003+000000P2 21.322+30000000 22.322+10000000 31..00+00002000\n")
    pts2 = read_points_gsi(write(tmp_path, text2, "nostation.gsi"))
    np.testing.assert_allclose(pts2.xyz, [[50000, 0, 200], [-2000, 0, 0]], atol=1e-9, rtol=0)
    assert pts2.stations == 0 and "from the origin" in pts2.summary()


@pytest.mark.parametrize("block,what", [
    ("110002+000000P1 22.322+10000000 31..00+00050000", "horizontal angle"),
    ("110002+000000P1 21.322+10000000 31..00+00050000", "zenith angle"),
    ("21.322+10000000 22.322+10000000 31..00+00050000", "point id"),
    ("110002+000000P1 21.320+10000000 22.322+10000000 31..00+00050000", "angle unit"),
    ("110002+000000P1 21.322+10000000 22.322+10000000 31..02+00050000", "length unit"),
    ("110002+000000P1 21.324+10070000 22.324+09000000 31..00+00050000", "minutes"),
    ("110002+000000P1 21.322+10000000 22.322+10000000 31..00-00050000", "negative"),
    ("110002+000000P1 21.322+10000000 22.322+00000000 32..00+00050000", "zenith"),
    ("110001+000000S1 84..00+00001000 85..00+00001000", "86"),
])
def test_bad_polar_blocks_are_bad_input_at_their_line(tmp_path, block, what):
    p = write(tmp_path, "110001+0000A101 21.324+17920000\n" + block + "\n")
    with pytest.raises(InputError, match=what) as e:
        read_points_gsi(p)
    assert e.value.line == 2


def test_only_orientation_sightings_are_still_refused(tmp_path):
    p = write(tmp_path, "110001+000000BS 21.322+10000000 22.322+10000000 31..00+00000000\n")
    with pytest.raises(InputError, match="no block with coordinates") as e:
        read_points_gsi(p)
    assert "1 orientation" in str(e.value)


# --------------------------------------------------------------------------- ASCII and range


@pytest.mark.parametrize("word", ["81..08-000\u00b2000000034904", "81..08-000\u0663000000034904",
                                  "8\u00b9..08-0000000000034904", "81..08-0000000000\uff13034904"])
def test_non_ascii_digits_are_bad_input_not_a_traceback(tmp_path, word):
    text = (f"*110001+0000000000000P14 {word} 82..08-0000000000000123 "
            "83..08+0000000000100000\n")
    with pytest.raises(InputError, match="ASCII|GSI word") as e:
        read_points_gsi(write(tmp_path, text))
    assert e.value.line == 1


def test_coordinates_far_outside_any_hall_are_bad_input_at_their_line(tmp_path):
    p = write(tmp_path, "id,X,Y,Z\na,1,2,3\nb,1e300,2,3\n", "far.csv")
    with pytest.raises(InputError, match="outside") as e:
        read_points_csv(p)
    assert e.value.line == 3
    q = write(tmp_path, "id,X,Y,Z\na,1,2,3\nb,1,-10000001,3\n", "far2.csv")
    with pytest.raises(InputError, match="Y") as e:
        read_points_csv(q)
    assert e.value.line == 3
    assert len(read_points_csv(write(tmp_path, "id,X,Y,Z\na,9999999,-9999999,0\n", "ok.csv"))) == 1
    g = write(tmp_path, "*110001+0000000000000P14 81..00+9999999999999999 "
                        "82..00+0000000000000123 83..00+0000000000000000\n")
    with pytest.raises(InputError, match="outside") as e:
        read_points_gsi(g)
    assert e.value.line == 1
    # a polar observation 20 km away is outside too
    h = write(tmp_path, "110002+000000P1 21.322+10000000 22.322+10000000 31..00+20000000\n",
              "polar_far.gsi")
    with pytest.raises(InputError, match="outside") as e:
        read_points_gsi(h)
    assert e.value.line == 1
