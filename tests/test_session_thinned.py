"""Streams thinned by design (``line_every``, ``image_every``) are recorded with their
factor and reported as thinned: only real losses count as missing (issue 13)."""

import numpy as np

from core.session import SessionRecorder, read_session
from core.session.report import stream_rows, summary_text
from devices.base import Frame
from devices.recorder import SessionSink


def _lines(counters, name="1L"):
    return [Frame(name, int(c), 1000.0 + c / 2000, 1000.0 + c / 2000, "line",
                  np.full(64, c % 4000, np.uint16), {"strobe": int(c % 5)}) for c in counters]


def _images(counters, name="area"):
    return [Frame(name, int(c), 1000.0 + c / 60, 1000.0 + c / 60, "image",
                  np.zeros((8, 12), np.uint8)) for c in counters]


def _record(tmp_path, lines, images, line_every, image_every):
    path = tmp_path / "thin.h5"
    rec = SessionRecorder(path, "acquisition")
    sink = SessionSink(rec, image_every=image_every, line_every=line_every)
    for k in range(0, len(lines), 37):           # batches that do not line up with K
        sink(lines[k:k + 37])
    for k in range(0, len(images), 5):
        sink(images[k:k + 5])
    sink.close()
    rec.close()
    return read_session(path, streams="1d")


def test_thinned_streams_are_not_losses(tmp_path):
    s = _record(tmp_path, _lines(range(1000)), _images(range(120)), 10, 6)
    assert s.record_every == {"streams/line_1L": 10, "streams/image_area": 6}
    assert np.all(np.diff(s.streams["line_1L"]["frame"]) == 10)
    rows = {r["group"]: r for r in stream_rows(s)}
    assert rows["line_1L"]["rows"] == 100 and rows["line_1L"]["missing_frames"] == 0
    assert rows["image_area"]["rows"] == 20 and rows["image_area"]["missing_frames"] == 0
    text = summary_text(s)
    assert "every 10th frame recorded, 0 of those missing" in text
    assert "every 6th frame recorded, 0 of those missing" in text
    assert "frames missing" not in text.split("Raw streams")[1].split("Key figures")[0]


def test_real_losses_in_a_thinned_stream_are_counted(tmp_path):
    lost = set(range(200, 260)) | {500}          # 60 device frames, then one more
    s = _record(tmp_path, _lines(c for c in range(1000) if c not in lost),
                _images(range(60)), 10, 6)
    rows = {r["group"]: r for r in stream_rows(s)}
    # of the frames that would have been kept: 200..250 (6) and 500 (1)
    assert rows["line_1L"]["missing_frames"] == 7


def test_unthinned_stream_reports_gaps_as_before(tmp_path):
    s = _record(tmp_path, _lines(c for c in range(300) if c != 100), _images(range(12)), 1, 1)
    assert s.record_every == {}
    rows = {r["group"]: r for r in stream_rows(s)}
    assert rows["line_1L"]["missing_frames"] == 1
    assert "1 frames missing" in summary_text(s)
