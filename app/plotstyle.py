"""The look every live plot of the application shares (dashboard and device panels)."""

from __future__ import annotations

import pyqtgraph as pg


def plot_widget(title: str, left: str, bottom: str = "time since start (s)"
                ) -> tuple[pg.PlotWidget, pg.PlotItem]:
    """A white plot with its title, axis labels (the unit is in the label, so the axes get no
    SI prefix: no "ks" after 1000 s, no "+1.7e9") and a light grid; returns widget and item."""
    w = pg.PlotWidget()
    w.setBackground("w")
    p = w.getPlotItem()
    p.setTitle(title, color="#222", size="11pt")
    p.setLabel("left", left)
    p.setLabel("bottom", bottom)
    for side in ("left", "bottom"):
        p.getAxis(side).enableAutoSIPrefix(False)
    p.showGrid(x=True, y=True, alpha=0.25)
    return w, p
