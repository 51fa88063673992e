"""Dashboard plots stay right after the ring buffers wrap (issue 14, item 1).

The rings are small here (50 rows) and wrapped many times while the widget paints
between refresh and the next data: the curves must hold exactly the rows handed at the
last refresh, in time order, whatever arrived since."""

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from app.dashboard import Dashboard  # noqa: E402
from app.livedata import RingBuffer, break_gaps  # noqa: E402
from app.qtbridge import Bridge  # noqa: E402

T0 = 1.7973524e9          # a device time stamp on the host's epoch (s)


def _far(t):
    k = len(t)
    pos = np.column_stack([t - T0, -(t - T0), 10000 + (t - T0)])
    nan = np.full((k, 3), np.nan)
    err = np.column_stack([np.full(k, 0.5), np.full(k, -0.5), np.full(k, 120.0)])
    return {"segment": "far", "t": t, "pos": pos, "att": nan, "pos_err": err,
            "att_err_tilt": nan, "att_err_truth": nan}


def _near(t):
    k = len(t)
    s = _far(t)
    s.update(segment="near", att=np.full((k, 3), 0.01), att_err_tilt=np.full((k, 3), 1e-4),
             att_err_truth=np.full((k, 3), 1e-4))
    return s


@pytest.fixture
def dash(qtbot):
    d = Dashboard(Bridge(), simulated=True, capacity=50)
    qtbot.addWidget(d)
    d.resize(1100, 700)
    d.show()
    d.clear(t_start=T0)
    d.running = True
    return d


def test_curves_hold_the_refreshed_rows_after_many_wraps(dash):
    d, n = dash, 0
    for _ in range(40):                       # 40 × 14 rows through a 50-row ring: 11 wraps
        t = T0 + (n + np.arange(7)) * 0.01
        n += 7
        d.add_sample(_far(t))
        d.refresh()
        shown = d.pos.view().copy()
        t = T0 + (n + np.arange(7)) * 0.01
        n += 7
        d.add_sample(_far(t))                 # data arrive before the next paint
        d.grab()                              # paint (clip to view, downsampling)
        for j, c in enumerate(d.c_pos):
            x, y = c.xData, c.yData
            assert np.all(np.diff(x) > 0), "time not increasing along the curve"
            assert np.array_equal(x, shown[:, 0]) and np.array_equal(y, shown[:, 1 + j])
            xd, yd = c.getData()              # what is drawn after clipping/downsampling
            assert np.all(np.diff(xd) >= 0)
    assert d.pos.total == n and d.pos.n == 50


def test_time_axis_seconds_since_start_and_no_si_prefix(dash, qtbot):
    d = dash
    t = T0 + 2000.0 + np.arange(20) * 0.05      # 2000 s into the run
    d.add_sample(_far(t))
    d.refresh()
    d.grab()
    x = d.c_pos[0].xData
    assert x[0] == pytest.approx(2000.0) and x[-1] < 2001.0
    for w in (d.w_pos, d.w_perr, d.w_perr_z, d.w_att, d.w_aerr):
        ax = w.getPlotItem().getAxis("bottom")
        # the X, Y error plot shares the label of the Z error plot right under it
        assert ax.autoSIPrefixScale == 1.0 and ("since start (s)" in ax.labelText
                                                or w is d.w_perr and ax.labelText == "")
        assert "k" not in ax.labelUnitPrefix
    # the tooltip gives the absolute time: the origin is the Start press
    assert d.t_origin == T0


def test_xy_and_z_errors_on_separate_axes(dash):
    d = dash
    d.add_sample(_far(T0 + np.arange(30) * 0.02))
    d.refresh()
    d.w_perr.getPlotItem().vb.autoRange()
    d.w_perr_z.getPlotItem().vb.autoRange()
    (_, _), (y0, y1) = d.w_perr.getPlotItem().vb.viewRange()
    (_, _), (z0, z1) = d.w_perr_z.getPlotItem().vb.viewRange()
    assert y1 < 5 and y0 > -5                 # ±0.5 mm readable
    assert z0 < 120 < z1


def test_no_line_across_a_gap(dash):
    d = dash
    d.add_sample(_near(T0 + np.arange(10) * 0.04))
    d.add_sample(_near(T0 + 70 + np.arange(10) * 0.04))     # 70 s later (far in between)
    d.refresh()
    y = d.c_att[0].yData
    assert np.isnan(y).sum() == 1 and len(y) == 21
    assert d.c_att[0].opts["connect"] == "finite"


def test_samples_arriving_out_of_time_order_do_not_draw_back(dash):
    """Seen in the 10-minute run: the far pipeline delivered 40–78 s before the near one
    delivered 40–52 s, and the position curve ran back from 78 s to 40 s across the plot."""
    d = dash
    d.add_sample(_far(T0 + np.arange(12) * 0.5))              # 0 … 5.5 s
    d.add_sample(_near(T0 + 2.0 + np.arange(6) * 0.25))       # 2 … 3.25 s, arriving later
    d.refresh()
    x = d.c_pos[0].xData
    assert len(x) >= 18 and np.all(np.diff(x) >= 0)           # drawn in time order
    y = d.c_pos[0].yData
    ok = np.isfinite(y)
    assert np.all(np.diff(x[ok]) <= 1.0)                      # no segment longer than GAP_S


def test_break_gaps_keeps_time_sorted():
    r = np.column_stack([[0, 1, 5, 6, 20.0], [1, 2, 3, 4, 5.0]])
    b = break_gaps(r, 2.0)
    assert b.shape == (7, 2) and np.all(np.diff(b[:, 0]) >= 0)
    assert np.isnan(b[:, 1]).sum() == 2


def test_snapshot_is_a_copy():
    rb = RingBuffer(4, 1)
    rb.extend(np.arange(4.0)[:, None])
    s, v = rb.snapshot(), rb.view()
    rb.extend([[9.0]])
    assert s[:, 0].tolist() == [0, 1, 2, 3] and v[0, 0] == 9.0    # the view was rewritten


def test_stopped_dashboard_does_not_count_latency(dash):
    d = dash
    import time
    t = time.time() - np.arange(5)[::-1] * 0.01
    d.add_sample(_far(t))
    d.refresh()
    assert d.lag_label.text().startswith("latency ") and "stopped" not in d.lag_label.text()
    d.running = False
    d.refresh()
    assert d.lag_label.text() == "latency — (stopped)"
    assert "(stopped)" in d.range_label.text() and d.range_label.text().startswith("last range")


def test_a_segment_in_fault_is_shown_with_its_cause_and_cleared_at_start(dash, qtbot):
    """Issue 11: the pipelines' health (solved fraction, fault, likely cause) reaches the
    dashboard through the bridge; a healthy segment shows its fraction, a fault its cause."""
    d = dash
    ok = {"segment": "far", "solved": 198, "expected": 200, "fraction": 0.99, "fault": False,
          "cause": ""}
    bad = {"segment": "near", "solved": 12, "expected": 200, "fraction": 0.06, "fault": True,
           "cause": "swapped LED ids or a wrong camera file"}
    d.add_health(ok)
    assert "far: 99 % solved" in d.health_label.text() and "FAULT" not in d.health_label.text()
    d.add_health(bad)
    text = d.health_label.text()
    assert "NEAR segment FAULT: 6 % solved (12 of 200)" in text
    assert "swapped LED ids" in text and text.count("FAULT") == 1     # far is healthy
    d.add_health(dict(bad, solved=190, fault=False, cause=""))   # recovered
    assert "FAULT" not in d.health_label.text()
    d.add_health(bad)
    d.clear(t_start=T0)                                         # a new Start forgets it
    assert d.health_label.text() == ""


def test_health_posted_on_the_bridge_reaches_the_dashboard(qtbot):
    b = Bridge()
    d = Dashboard(b, simulated=True, capacity=50)
    qtbot.addWidget(d)
    b.post("health", {"segment": "far", "solved": 3, "expected": 150, "fraction": 0.02,
                      "fault": True, "cause": "target outside the line cameras' field"},
           key="far", latest=True)
    qtbot.waitUntil(lambda: "FAR segment FAULT" in d.health_label.text(), timeout=2000)
    d.grab().save("/tmp/dash_health.png")


def test_a_long_fault_text_keeps_the_header_one_line_at_1024(qtbot):
    """At 1024×640 a wrapped fault text had become a tall column that squeezed the plots
    (h14b's drive): the header keeps one line's height, the whole text is in the tooltip."""
    b = Bridge()
    d = Dashboard(b, simulated=True, capacity=50)
    qtbot.addWidget(d)
    d.resize(1024, 600)
    d.show()
    qtbot.waitExposed(d)
    h0 = d.health_label.height()
    cause = "LED strobe order (outer.json \"strobe\"), a wrong rig.json, or the outer ring " * 3
    d.add_health({"segment": "far", "solved": 3, "expected": 150, "fraction": 0.02,
                  "fault": True, "cause": cause})
    qtbot.wait(50)
    assert "FAR segment FAULT" in d.health_label.text()
    assert d.health_label.height() <= max(h0, 2 * d.health_label.fontMetrics().height())
    assert cause.strip() in d.health_label.toolTip().replace("\n", " ")
    assert "device fault" in d.health_label.toolTip()
    assert d.width() <= 1024


def _assert_linked_ranges(d):
    """Every plot shows the time range pyqtgraph's link to the position plot gives it
    (lined up on screen with it): placing it again changes nothing."""
    master = d.w_pos.getPlotItem().vb
    for w in (d.w_perr, d.w_perr_z, d.w_att, d.w_aerr):
        vb = w.getPlotItem().vb
        before = tuple(vb.viewRange()[0])
        vb.linkedViewChanged(master, 0)
        assert tuple(vb.viewRange()[0]) == pytest.approx(before, abs=1e-9), w


def _paints_per_plot(d, qtbot, frames):
    """Paint events of each of the five plots' viewports while ``frames()`` runs."""
    from PySide6.QtCore import QEvent, QObject

    plots = (d.w_pos, d.w_perr, d.w_perr_z, d.w_att, d.w_aerr)
    count = {id(w.viewport()): 0 for w in plots}

    class Watch(QObject):
        def eventFilter(self, obj, ev):        # noqa: N802 - Qt's name
            if ev.type() == QEvent.Paint and id(obj) in count:
                count[id(obj)] += 1
            return False

    watch = Watch()
    for w in plots:
        w.viewport().installEventFilter(watch)
    frames()
    for w in plots:
        w.viewport().removeEventFilter(watch)
    return list(count.values())


def test_a_frame_whose_time_range_moves_paints_every_plot_once(dash, qtbot):
    """pyqtgraph applies a new range while painting, which asks for a second paint: the
    frames where the time axis stepped painted all five plots twice (issue 13's longest
    GUI stalls).  The new transforms are applied before the paint (LiveCurves.apply)."""
    from PySide6.QtWidgets import QApplication

    d = dash
    d.resize(1280, 760)
    qtbot.waitExposed(d)
    n = 0

    def frame():
        nonlocal n
        t = T0 + (n + np.arange(4)) * 0.05
        n += 4
        d.add_sample(_near(t))
        d.refresh()
        QApplication.processEvents()

    for _ in range(5):
        frame()
    moved = []
    for _ in range(30):
        x_before = d.live.drawn_x
        paints = _paints_per_plot(d, qtbot, frame)
        if d.live.drawn_x != x_before:
            moved.append(paints)
    assert moved, "the time axis never stepped"
    for paints in moved:
        assert paints == [1] * 5, paints


def test_value_axes_widen_and_never_narrow(dash, qtbot):
    """A value axis narrowing when its labels got shorter re-laid the plot out and
    painted it again in the same frame; it keeps its widest width (plotstyle.steady_axes)."""
    from PySide6.QtWidgets import QApplication

    d = dash
    ax = d.w_perr.getPlotItem().getAxis("left")
    widths = []
    # short labels, long ones alone in the ring (50 rows) — longer than the room every
    # value axis has from the start (LABEL_ROOM): "-5000.002" at a thousandth's spacing —
    # then short ones alone again: the range shrinks
    runs = [(0, 0.5)] + [(-5000, 0.002)] * 3 + [(0, 0.5)] * 3
    for k, (off, amp) in enumerate(runs):
        t = T0 + k + np.arange(20) * 0.01
        s = _far(t)
        e = off + amp * np.sin(np.arange(20))       # X and Y errors on this axis
        s["pos_err"] = np.column_stack([e, e, np.zeros(20)])
        d.add_sample(s)
        d.refresh()
        for _ in range(3):                    # paint (text measured), lay out, paint
            d.grab()
            QApplication.processEvents()
        widths.append(ax.width())
    assert widths[3] > widths[0]              # widened for "-5000.002"
    (_, _), (y0, y1) = d.w_perr.getPlotItem().vb.viewRange()
    assert y1 - y0 < 10 and y0 > -10          # the short labels are back on screen
    assert widths[4:] == [widths[3]] * 3


def test_the_first_data_do_not_widen_the_value_axes(dash, qtbot):
    """Every value axis has room for the usual labels before any data (LABEL_ROOM): the
    first frames after Start widened them all, each re-laid its plot out and painted it
    again — a GUI-thread stall of 60-130 ms at Start on a loaded 2-core machine."""
    from PySide6.QtWidgets import QApplication

    d = dash
    qtbot.waitExposed(d)
    axes = [w.getPlotItem().getAxis(side) for w in (d.w_pos, d.w_perr, d.w_perr_z, d.w_att,
                                                    d.w_aerr) for side in ("left", "right")
            if w.getPlotItem().getAxis(side).isVisible()]
    before = [ax.width() for ax in axes]
    d.add_sample(_far(T0 + np.arange(40) * 0.02))
    d.add_sample(_near(T0 + 0.8 + np.arange(40) * 0.02))
    d.refresh()
    for _ in range(3):
        d.grab()
        QApplication.processEvents()
    drawn = [c.yData for c in d.c_pos + d.c_perr + d.c_att]
    assert all(len(y) for y in drawn)            # every plot got data, and labels
    assert [ax.width() for ax in axes] == before


def test_a_sliced_frame_draws_one_plot_per_turn_of_the_event_loop(dash, qtbot):
    """The window's frames (refresh(sliced=True)): the position plot at once, the other
    plots at the next turns of the event loop, timers handled in between (the GUI
    thread is never held for a whole frame), each plot painted once, and in the end
    the same curves as a frame drawn at once."""
    from PySide6.QtCore import QTimer
    from PySide6.QtWidgets import QApplication

    d = dash
    qtbot.waitExposed(d)
    d.add_sample(_near(T0 + np.arange(40) * 0.02))
    d.refresh()
    for _ in range(5):          # the first data widen the axes: laid out and painted again
        QApplication.processEvents()
        qtbot.wait(10)
    order = []
    draw_aerr = d._draw_aerr

    def traced(a):
        order.append("attitude error plot")
        draw_aerr(a)

    d._draw_aerr = traced
    d.add_sample(_near(T0 + 0.8 + np.arange(40) * 0.02))     # the time axis steps
    x_pos = d.c_pos[0].xData.copy()

    def frame():
        QTimer.singleShot(0, lambda: order.append("a timer"))
        d.refresh(sliced=True)
        assert len(d.c_pos[0].xData) > len(x_pos)            # the position plot: now
        assert len(d.c_att[0].xData) == 40                   # the attitude plot: not yet
        qtbot.waitUntil(lambda: not d._pending, timeout=2000)
        QApplication.processEvents()

    paints = _paints_per_plot(d, qtbot, frame)
    assert order == ["a timer", "attitude error plot"]
    assert paints == [1] * 5
    assert np.array_equal(d.c_att[0].xData, d.att.view()[:, 0])   # the ring's 50 rows
    _assert_linked_ranges(d)                                 # one time range again
    sliced = [c.yData.copy() for c in d.c_pos + d.c_perr + d.c_att + d.c_aerr]
    d._stale |= {"pos", "att", "tilt"}
    d.refresh()                                              # the same frame at once
    at_once = [c.yData for c in d.c_pos + d.c_perr + d.c_att + d.c_aerr]
    assert all(np.array_equal(u, v, equal_nan=True) for u, v in zip(sliced, at_once))


def test_time_range_follows_the_position_ring_when_the_others_reach_further_back(dash):
    """Seen in an 8-minute run: the attitude ring (near passes only) still held samples
    from minute one while the position ring (every sample) held the last 100 s; the time
    axis spanned them all and the position curves filled the right fifth of the plots."""
    d = dash                                   # rings of 50 rows
    d.add_sample(_near(T0 + np.arange(40) * 0.02))           # 0 – 0.8 s: both rings
    d.add_sample(_far(T0 + 1.0 + np.arange(200) * 0.05))     # 1 – 11 s: position only
    d.add_tilt({"t": T0 + np.arange(50) * 0.01, "pitch": np.zeros(50), "roll": np.zeros(50)})
    d.refresh()
    x0, x1 = d.w_pos.getPlotItem().vb.viewRange()[0]
    p_first, p_last = d.pos.view()[0, 0], d.pos.view()[-1, 0]
    assert p_first > 8.0                       # the position ring wrapped: its last 50 rows
    assert p_first - 0.5 <= x0 <= p_first     # the axis starts at them, not at 0 s
    assert x1 >= p_last
    _assert_linked_ranges(d)                  # one time range for every plot


def test_plots_one_above_the_other_show_a_time_at_the_same_screen_x(dash, qtbot):
    """The position plot's view is narrower than the attitude plot's under it (its right
    Z axis): a sliced frame gives each its time range as pyqtgraph's link does, lined up
    on screen, so a moment sits at the same x in both."""
    from PySide6.QtCore import QPointF
    from PySide6.QtWidgets import QApplication

    d = dash
    qtbot.waitExposed(d)
    for k in range(6):
        d.add_sample(_near(T0 + k * 0.4 + np.arange(20) * 0.02))
        d.refresh(sliced=True)
        qtbot.waitUntil(lambda: not d._pending, timeout=2000)
        QApplication.processEvents()

    def screen_x(w, t):
        vb = w.getPlotItem().vb
        return w.mapToGlobal(w.mapFromScene(vb.mapViewToScene(QPointF(t, 0.0)))).x()

    wp, wa = d.w_pos.getPlotItem().vb, d.w_att.getPlotItem().vb
    assert wp.sceneBoundingRect().width() < wa.sceneBoundingRect().width() - 10
    for t in (0.5, 1.5, 2.2):
        assert abs(screen_x(d.w_pos, t) - screen_x(d.w_att, t)) <= 1


def test_a_segment_whose_ring_is_off_says_so_not_its_last_figure(dash):
    d = dash
    d.add_health({"segment": "far", "solved": 200, "expected": 200, "fraction": 1.0,
                  "fault": False, "cause": "", "idle": True})
    d.add_health({"segment": "near", "solved": 150, "expected": 200, "fraction": 0.75,
                  "fault": False, "cause": "", "idle": False})
    assert d.health_label.text() == "far: ring off  near: 75 % solved"
    d.add_health({"segment": "far", "solved": 0, "expected": 200, "fraction": 0.0,
                  "fault": True, "cause": "x", "idle": True})        # idle wins: no FAULT
    assert "FAULT" not in d.health_label.text()
