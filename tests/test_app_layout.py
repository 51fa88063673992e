"""The window stays usable down to 1024×640 and scrolls below (issue 14, item 5): at
640×420 the header labels overlapped, the plots collapsed to 30 px strips and the wizard's
image to 70 px."""

import pytest

pytest.importorskip("pytestqt")
from PySide6.QtWidgets import QLabel, QScrollArea  # noqa: E402


@pytest.fixture
def win(qtbot):
    from app.main import MainWindow
    w = MainWindow()
    qtbot.addWidget(w)
    yield w
    w.shutdown()


def _show(qtbot, w, size):
    w.resize(*size)
    w.show()
    qtbot.waitExposed(w)
    qtbot.wait(50)


def _not_clipped(label: QLabel) -> bool:
    return label.width() >= label.sizeHint().width() - 1


def test_1024_by_640_fits_without_scroll_bars_and_nothing_collapses(win, qtbot):
    w = win
    _show(qtbot, w, (1024, 640))
    assert w.size().toTuple() == (1024, 640)          # the window may be this small
    scroll = w.centralWidget()
    assert isinstance(scroll, QScrollArea)
    assert not scroll.horizontalScrollBar().isVisible()
    assert not scroll.verticalScrollBar().isVisible()
    d = w.dashboard
    # the longest texts the header shows, side by side, none clipped or overlapping
    d.segment.setText("Active segment: NEAR — area camera, inner ring")
    d.range_label.setText("last range Z = 18.25 m (stopped)")
    d.lag_label.setText("latency — (stopped)")
    qtbot.wait(50)
    labels = (d.segment, d.range_label, d.lag_label)
    for a in labels:
        assert _not_clipped(a), a.text()
    for a, b in zip(labels, labels[1:]):
        assert a.geometry().right() < b.geometry().left()
    for p in (d.w_pos, d.w_perr, d.w_perr_z, d.w_att, d.w_aerr):
        assert p.height() >= 80
    assert d.w_pos.height() >= 150 and d.w_att.height() >= 150
    w.tabs.setCurrentWidget(w.wizard)
    qtbot.wait(50)
    assert w.wizard.imview.view.height() >= 300 and w.wizard.imview.view.width() >= 300
    assert w.wizard.b_next.isVisible() and w.wizard.b_next.geometry().right() <= \
        w.wizard.width()
    w.tabs.setCurrentWidget(w.report)
    qtbot.wait(50)
    assert w.report.view.height() >= 300


def test_a_smaller_window_scrolls_instead_of_collapsing(win, qtbot):
    from app.main import MIN_CONTENT
    w = win
    _show(qtbot, w, (640, 420))
    scroll = w.centralWidget()
    assert scroll.horizontalScrollBar().isVisible() and scroll.verticalScrollBar().isVisible()
    assert w.tabs.width() >= MIN_CONTENT[0] and w.tabs.height() >= MIN_CONTENT[1]
    for p in (w.dashboard.w_pos, w.dashboard.w_att):
        assert p.height() >= 80
    w.tabs.setCurrentWidget(w.wizard)
    qtbot.wait(50)
    assert w.wizard.imview.view.height() >= 200
