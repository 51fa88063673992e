"""Property-based tests per reader (issue 10): mutated valid files through the real
commands (``main`` in-process).  Every outcome is one of two (``fuzzkit.judge``): exit 2
with one ``posemeter: error:`` line and nothing written, or success with exactly the
output of the unmutated file.  Neutral variants (BOM, CRLF, blank and comment lines,
reordered or extra columns, quoting, unknown keys) must give the same output.

Inputs come from ``simulate far`` (survey CSV and GSI, OBS.csv, INTRINSICS.json, a
calibrated RIG.json, line signals) and ``simulate near`` (area images).  Example counts
are kept small so that each test takes a few seconds.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os

import h5py
import numpy as np
import pytest
from fuzzkit import Workdir, chdir_run, judge
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from app.cli import main

FUZZ = settings(max_examples=int(os.environ.get("FUZZ_EXAMPLES", 60)), deadline=None,
                derandomize=not os.environ.get("FUZZ_EXAMPLES"),
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])


@pytest.fixture(scope="module")
def far(tmp_path_factory):
    """The far simulator's files, a calibrated rig, and the baseline outputs."""
    d = tmp_path_factory.mktemp("far")
    assert main(["simulate", "far", "-o", str(d), "--no-session"]) == 0
    assert main(["calibrate", "linecams", str(d / "points.csv"), str(d / "OBS.csv"),
                 "--intrinsics", str(d / "INTRINSICS.json"), "-o", str(d / "RIG.json")]) == 0
    sig = np.load(d / "signals_1L.npy")[:40]
    with h5py.File(d / "signals.h5", "w") as f:
        f.create_dataset("signals", data=sig, chunks=(8, sig.shape[1]), fletcher32=True)
    files = {n: (d / n).read_bytes() for n in ("points.csv", "points.gsi", "OBS.csv",
                                                "verify_obs.csv", "INTRINSICS.json", "RIG.json",
                                                "signals.h5")}
    base = {}
    for key, argv in BASE_ARGV.items():
        with Workdir(files) as w:
            old = os.getcwd()
            os.chdir(w)
            try:
                assert main(argv) == 0
            finally:
                os.chdir(old)
            base[key] = (w / "out.csv").read_bytes()
    return files, base


BASE_ARGV = {
    "points_csv": ["points", "points.csv", "-o", "out.csv"],
    "points_gsi": ["points", "points.gsi", "-o", "out.csv"],
    "locate": ["locate", "RIG.json", "verify_obs.csv", "-o", "out.csv"],
    "peaks": ["detect", "peaks", "signals.h5", "-o", "out.csv"],
    "calibrate": ["calibrate", "linecams", "points.csv", "OBS.csv", "--intrinsics",
                  "INTRINSICS.json", "-o", "out.csv"],
}


def check(files, base_key, argv, mutated: dict[str, bytes], capfd, baseline=None):
    """Run ``argv`` with ``mutated`` files replacing the originals and judge the outcome."""
    with Workdir({**files, **mutated}) as w:
        code, err, caught = chdir_run(w, argv, capfd)
        outcome = judge(code, err, caught, w / "out.csv",
                        baseline if baseline is not None else None, set(files) | set(mutated),
                        w)
        event(outcome)
        return outcome, code, err


# --------------------------------------------------------------------------- CSV tables

NUMERIC_HOSTILE = ["", "nan", "NaN", "inf", "-Infinity", "1e308", "-1e308", "1e999",
                   "669,067886339", "abc", "1.2.3", "0x10", "1e", "--1", "²", "١٢", "½",
                   "1_000", " ", "\u00a01", '"1', "1\x00"]
TEXT_HOSTILE = ["", ",", '"', "\x00", "a,b"]


def _csv_rows(text: str):
    lines = text.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln and not ln.startswith("#"))
    return lines[:start], lines[start].split(","), [ln.split(",") for ln in lines[start + 1:]]


@st.composite
def neutral_csv(draw, text: str) -> str:
    """A variant of a plain CSV that every reader must read the same."""
    comments, header, rows = _csv_rows(text)
    order = draw(st.permutations(range(len(header))))
    extra = draw(st.booleans())
    quote = draw(st.booleans())
    h = [header[i] for i in order] + (["note"] if extra else [])
    body = []
    for k, r in enumerate(rows):
        cells = [r[i] for i in order] + ([f"x{k}"] if extra else [])
        if quote:
            cells = [f'"{c}"' for c in cells]
        body.append(",".join(cells))
    lines = comments + ["# a comment the reader skips"] * draw(st.integers(0, 2)) + \
        [",".join(h)] + body
    if draw(st.booleans()):
        at = draw(st.integers(len(comments) + 1, len(lines)))
        lines.insert(at, "")
    eol = draw(st.sampled_from(["\n", "\r\n"]))
    bom = "\ufeff" if draw(st.booleans()) else ""
    return bom + eol.join(lines) + eol


@st.composite
def hostile_csv(draw, text: str, numeric: set[str]) -> str:
    """One hostile change to a plain CSV: a cell replaced by garbage, a field added or
    removed, a row doubled, the header damaged."""
    comments, header, rows = _csv_rows(text)
    rows = [list(r) for r in rows]
    kind = draw(st.sampled_from(["cell", "cell", "cell", "extra", "missing", "double",
                                 "header"]))
    k = draw(st.integers(0, len(rows) - 1))
    if kind == "cell":
        j = draw(st.integers(0, len(header) - 1))
        pool = NUMERIC_HOSTILE if header[j] in numeric else TEXT_HOSTILE
        rows[k][j] = draw(st.sampled_from(pool))
    elif kind == "extra":
        rows[k].insert(draw(st.integers(0, len(rows[k]))), draw(st.sampled_from(["", "1", "x"])))
    elif kind == "missing":
        del rows[k][draw(st.integers(0, len(rows[k]) - 1))]
    elif kind == "double":
        rows.insert(k, list(rows[k]))
    else:
        j = draw(st.integers(0, len(header) - 1))
        header = list(header)
        header[j] = draw(st.sampled_from(["", header[(j + 1) % len(header)], header[j] + "x"]))
    out = comments + [",".join(header)] + [",".join(r) for r in rows]
    return "\n".join(out) + "\n"


def _reread(text: str) -> str:
    """The file as a CSV reader sees it (to skip mutations that cancel out)."""
    return json.dumps(list(csv.reader(io.StringIO(text))))


@FUZZ
@given(data=st.data())
def test_points_csv_mutated(far, capfd, data):
    files, base = far
    text = files["points.csv"].decode()
    if data.draw(st.booleans()):
        mutated = data.draw(neutral_csv(text))
        outcome, _, err = check(files, "points_csv", BASE_ARGV["points_csv"],
                                {"points.csv": mutated.encode()}, capfd, base["points_csv"])
        assert outcome == "same", err
    else:
        mutated = data.draw(hostile_csv(text, {"X", "Y", "Z"}))
        check(files, "points_csv", BASE_ARGV["points_csv"], {"points.csv": mutated.encode()},
              capfd, base["points_csv"])


@FUZZ
@given(data=st.data())
def test_obs_csv_mutated(far, capfd, data):
    files, base = far
    text = files["verify_obs.csv"].decode()
    if data.draw(st.booleans()):
        mutated = data.draw(neutral_csv(text))
        outcome, _, err = check(files, "locate", BASE_ARGV["locate"],
                                {"verify_obs.csv": mutated.encode()}, capfd, base["locate"])
        assert outcome == "same", err
    else:
        mutated = data.draw(hostile_csv(text, {"u"}))
        # a doubled row or a dropped camera changes which points are solvable: only
        # the contract's two outcomes are required, with the baseline where it succeeds
        check(files, "locate", BASE_ARGV["locate"], {"verify_obs.csv": mutated.encode()},
              capfd, base["locate"])


# --------------------------------------------------------------------------- GSI

GSI_DATA_HOSTILE = ["0000000000000A12", "000000000000\u00b2000", "0000000000001٣00",
                    "000000000000012", "00000000000000123", "0000000000001 23",
                    "000000000000-123", "0000000000001.23", "000000000000012\x00"]


@st.composite
def mutated_gsi(draw, text: str) -> tuple[str, bool]:
    """``(text, neutral)``: a GSI export with one change."""
    lines = text.splitlines()
    kind = draw(st.sampled_from(["data", "data", "unit", "sign", "index", "drop_word",
                                 "double", "truncate", "blank", "crlf"]))
    k = draw(st.integers(0, len(lines) - 1))
    words = lines[k].split(" ")
    j = draw(st.integers(0, len(words) - 1))
    w = words[j]
    star = w.startswith("*")
    body = w[1:] if star else w
    if kind in ("blank", "crlf"):
        if kind == "blank":
            lines.insert(k, " " * draw(st.integers(0, 3)))
            return "\n".join(lines) + "\n", True
        return "\r\n".join(lines) + "\r\n", True
    if kind == "data" and not body.startswith(("11", "71")):    # ids and codes are text
        body = body[:7] + draw(st.sampled_from(GSI_DATA_HOSTILE))   # none is 8 or 16 digits
    elif kind == "unit" and not body.startswith("11"):
        body = body[:5] + draw(st.sampled_from(["9", "2", "x", "٣"])) + body[6:]
    elif kind == "sign":
        body = body[:6] + draw(st.sampled_from(["*", " ", "0", "±"])) + body[7:]
    elif kind == "index":
        body = draw(st.sampled_from(["8", "x1", "٨١", "1"])) + body[2:]
    elif kind == "drop_word" and not body.startswith("11"):
        del words[j]
        lines[k] = " ".join(words)
        return "\n".join(lines) + "\n", False
    elif kind == "double":
        lines.insert(k, lines[k])
        return "\n".join(lines) + "\n", False
    elif kind == "truncate":
        cut = draw(st.integers(0, len(text) - 1))
        return text[:cut], False
    words[j] = ("*" if star else "") + body
    lines[k] = " ".join(words)
    return "\n".join(lines) + "\n", False


@FUZZ
@given(data=st.data())
def test_gsi_mutated(far, capfd, data):
    files, base = far
    text = files["points.gsi"].decode()
    mutated, neutral = data.draw(mutated_gsi(text))
    # a cut at the end of a line (or a changed angle-only block, which carries no point)
    # can leave the points as they were; any other cut that succeeds has fewer points
    cut_ok = not neutral and text.startswith(mutated) and mutated != text
    with Workdir({**files, "points.gsi": mutated.encode()}) as w:
        code, err, caught = chdir_run(w, BASE_ARGV["points_gsi"], capfd)
        if cut_ok and code == 0:
            assert not caught and all(ln.startswith("posemeter: ") for ln in err)
            got = (w / "out.csv").read_bytes()
            assert base["points_gsi"].startswith(got), "a cut file gave other points"
            event("cut, fewer points")
            return
        outcome = judge(code, err, caught, w / "out.csv", base["points_gsi"],
                        set(files), w)
        event(outcome)
        if neutral:
            assert outcome == "same", err


# --------------------------------------------------------------------------- JSON records

JSON_HOSTILE = [None, [], {}, "x", True, math.nan, math.inf, -math.inf, 1e308, -1e308,
                [[1, 2], [3]], {"a": None}]


def _paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, prefix + (i,))


def _set(obj, path, value, delete=False):
    if not path:
        return value
    obj = json.loads(json.dumps(obj))
    node = obj
    for p in path[:-1]:
        node = node[p]
    if delete and isinstance(node, dict):
        del node[path[-1]]
    elif delete:
        node.pop(path[-1])
    else:
        node[path[-1]] = value
    return obj


@st.composite
def mutated_json(draw, text: str) -> tuple[str, bool]:
    obj = json.loads(text)
    paths = list(_paths(obj))
    kind = draw(st.sampled_from(["value", "value", "value", "delete", "unknown", "deep",
                                 "truncate"]))
    if kind == "deep":
        n = draw(st.sampled_from([10_000, 100_000]))
        return '{"cameras": ' + "[" * n + "]" * n + "}", False
    if kind == "truncate":
        return text[:draw(st.integers(0, len(text.rstrip()) - 1))], False
    path = draw(st.sampled_from(paths[1:]))
    if kind == "unknown":
        # keys of a record, not of a name-keyed map (a key inside "cameras" is a camera)
        node_paths = [p for p in paths if isinstance(_get(obj, p), dict)
                      and not (p and p[-1] == "cameras")]
        p = draw(st.sampled_from(node_paths))
        return json.dumps(_set(obj, p + ("zz_unknown_key",), draw(st.sampled_from(JSON_HOSTILE))),
                          indent=1), True
    if kind == "delete":
        return json.dumps(_set(obj, path, None, delete=True), indent=1), False
    return json.dumps(_set(obj, path, draw(st.sampled_from(JSON_HOSTILE))), indent=1), False


def _get(obj, path):
    for p in path:
        obj = obj[p]
    return obj


@FUZZ
@given(data=st.data())
def test_rig_json_mutated(far, capfd, data):
    files, base = far
    mutated, neutral = data.draw(mutated_json(files["RIG.json"].decode()))
    outcome, _, err = check(files, "locate", BASE_ARGV["locate"],
                            {"RIG.json": mutated.encode()}, capfd, base["locate"])
    if neutral:
        assert outcome == "same", err


@settings(FUZZ, max_examples=40)
@given(data=st.data())
def test_intrinsics_json_mutated(far, capfd, data):
    files, base = far
    mutated, neutral = data.draw(mutated_json(files["INTRINSICS.json"].decode()))
    outcome, code, err = check(files, "calibrate", BASE_ARGV["calibrate"],
                               {"INTRINSICS.json": mutated.encode()}, capfd, base["calibrate"])
    if neutral:
        assert outcome == "same", err


# --------------------------------------------------------------------------- HDF5 arrays


def _h5(kind: str, sig: np.ndarray, draw) -> bytes:
    import tempfile
    fd, name = tempfile.mkstemp(suffix=".h5")
    os.close(fd)
    try:
        with h5py.File(name, "w") as f:
            if kind == "group":
                f.create_group("signals")
            elif kind == "dangling":
                f["signals"] = h5py.SoftLink("/missing")
            elif kind == "external":
                f["signals"] = h5py.ExternalLink("elsewhere.h5", "/signals")
            elif kind == "dtype":
                f["signals"] = draw(st.sampled_from([
                    sig.astype("S4"), sig.astype(bool), sig.astype(np.complex64),
                    np.zeros(len(sig), dtype=[("a", "i4"), ("b", "f4")])]))
            elif kind == "shape":
                f["signals"] = draw(st.sampled_from([
                    sig[0], sig[None], sig[:0], sig[:, :2], np.zeros((0, 0)), np.float64(3.0)]))
            elif kind == "nonfinite":
                a = sig.astype(np.float32)
                a[draw(st.integers(0, len(a) - 1)), draw(st.integers(0, a.shape[1] - 1))] = \
                    draw(st.sampled_from([np.nan, np.inf, -np.inf]))
                f["signals"] = a
            elif kind == "as_float":
                f["signals"] = sig.astype(draw(st.sampled_from([np.float32, np.float64,
                                                                np.int32])))
        with open(name, "rb") as fh:
            return fh.read()
    finally:
        os.unlink(name)


@FUZZ
@given(data=st.data())
def test_signals_h5_mutated(far, capfd, data):
    files, base = far
    good = files["signals.h5"]
    kind = data.draw(st.sampled_from(["group", "dangling", "external", "dtype", "shape",
                                      "nonfinite", "as_float", "truncate", "flip"]))
    with h5py.File(io.BytesIO(good), "r") as f:
        sig = f["signals"][()]
    if kind == "truncate":
        mutated = good[:data.draw(st.integers(0, len(good) - 1))]
    elif kind == "flip":
        # a byte of the stored data (Fletcher-32 checksummed): a flip in the metadata can
        # make another valid file (a changed type or shape), which no reader can tell
        with h5py.File(io.BytesIO(good), "r") as f:
            ds = f["signals"]
            spans = [(c.byte_offset, c.size) for c in
                     (ds.id.get_chunk_info(i) for i in range(ds.id.get_num_chunks()))]
        off, size = data.draw(st.sampled_from(spans))
        b = bytearray(good)
        b[off + data.draw(st.integers(0, size - 1))] ^= data.draw(st.integers(1, 255))
        mutated = bytes(b)
    else:
        mutated = _h5(kind, sig, data.draw)
    outcome, _, err = check(files, "peaks", BASE_ARGV["peaks"], {"signals.h5": mutated},
                            capfd, base["peaks"])
    if kind == "as_float":      # the same numbers in another type: the same peaks
        assert outcome == "same", err



# --------------------------------------------------------------------------- session records


@pytest.fixture(scope="module")
def beams_session(tmp_path_factory):
    """A simulated System A session and the report of it."""
    d = tmp_path_factory.mktemp("beams")
    assert main(["simulate", "beams", "-o", str(d)]) == 0
    return d / "session.h5"


SESSION_RECORDS = ("calibrations/wall1", "calibrations/wall2", "config", "statistics")


@settings(FUZZ, max_examples=max(FUZZ.max_examples // 3, 10))
@given(data=st.data())
def test_session_records_mutated(beams_session, capfd, data, tmp_path_factory):
    """A session's JSON records (calibrations, config, statistics) mutated in place:
    ``report`` gives its report or one error line naming the session — never a
    traceback or a library's warning, nothing written; an unknown key changes nothing."""
    record = data.draw(st.sampled_from(SESSION_RECORDS))
    with h5py.File(beams_session, "r") as f:
        text = f["entry/" + record][()].decode()
    mutated, neutral = data.draw(mutated_json(text))
    d = tmp_path_factory.mktemp("rec")
    p = d / "s.h5"
    p.write_bytes(beams_session.read_bytes())
    with h5py.File(p, "a") as f:
        f["entry/" + record][()] = mutated          # in place: the records keep their order
    capfd.readouterr()
    import warnings
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code = main(["report", str(p)])
    out, err = capfd.readouterr()
    err = [ln for ln in err.splitlines() if ln.strip()]
    assert not caught, [str(w.message) for w in caught]
    assert all(ln.startswith("posemeter: ") for ln in err), err
    if code == 0:
        base = _report(beams_session, capfd)
        same = _strip_path(out, p) == _strip_path(base, beams_session)
        # a value the report only displays (sigma_px: null) may show differently
        event("report, same" if same else "report, different")
        if neutral:
            assert same
    else:
        event("error")
        assert code == 2, (code, err)
        assert len(err) == 1 and err[0].startswith(f"posemeter: error: {p}"), err
    assert sorted(x.name for x in d.iterdir()) == ["s.h5"]


_REPORTS: dict = {}


def _report(path, capfd) -> str:
    if path not in _REPORTS:
        capfd.readouterr()
        assert main(["report", str(path)]) == 0
        _REPORTS[path] = capfd.readouterr().out
    return _REPORTS[path]


def _strip_path(text: str, path) -> str:
    return text.replace(str(path), "SESSION")
