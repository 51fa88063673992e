"""The session sink hands the recorder one append per group per gathering, in order."""

from __future__ import annotations

import numpy as np

from core.session import SessionRecorder, read_session
from devices.base import Frame
from devices.recorder import SessionSink, _merged


def _item(group, t, extra=None):
    cols = {"t": list(t), "x": np.asarray(t, float) * 2}
    if extra:
        cols.update(extra)
    return ("streams", group, cols, None, 16 * len(t), None)


def test_batches_of_a_group_are_joined_in_order_and_odd_ones_kept_apart():
    items = [_item("a", [0, 1]), _item("b", [10]), _item("a", [2, 3, 4]), _item("b", [11, 12]),
             _item("a", [5], {"y": [1.0]}),                 # other columns: alone
             _item("a", [6, 7])]
    out = _merged(items)
    groups = [(g, list(c["t"])) for _, g, c, _, _ in out]
    # a batch that cannot join ends the run of its group: the rows keep their order
    assert groups == [("a", [0, 1, 2, 3, 4]), ("b", [10, 11, 12]), ("a", [5]), ("a", [6, 7])]
    np.testing.assert_array_equal(out[0][2]["x"], np.arange(5) * 2.0)
    bad = ("streams", "a", {"t": [0, 1], "x": [1.0]}, None, 24, None)   # lengths differ
    out = _merged([_item("a", [0]), bad, _item("a", [1])])
    # the bad one joins nothing and nothing joins it (the recorder refuses it alone)
    assert [len(c["t"]) for _, _, c, _, _ in out] == [1, 2, 1]
    assert len(out[1][2]["x"]) == 1


def test_every_line_reaches_the_file_in_order(tmp_path):
    p = tmp_path / "s.h5"
    rec = SessionRecorder(p, "toy", flush_interval=0.05)
    sink = SessionSink(rec, gather_s=0.01)
    rng = np.random.default_rng(0)
    lines = rng.integers(0, 4096, (800, 2048)).astype(np.uint16)
    for k in range(0, 800, 8):
        sink([Frame("1L", i, 0.0, i / 2000, "line", lines[i], {"strobe": i % 4})
              for i in range(k, k + 8)])
        if k % 80 == 0:
            sink([Frame("tilt", k, 0.0, k / 2000, "tilt", np.array([0.1, 0.2]))])
    sink.close()
    rec.close()
    assert sink.error is None and sink.stats["queued_rows"] == 810
    s = read_session(p)
    np.testing.assert_array_equal(s.streams["line_1L"]["signal"], lines)
    np.testing.assert_array_equal(s.streams["line_1L"]["frame"], np.arange(800))
    np.testing.assert_array_equal(s.streams["line_1L"]["strobe"], np.arange(800) % 4)
    assert s.n_samples["streams/tilt_tilt"] == 10
