"""The report's plots, as PNG bytes (one :class:`Figure` per plot).

Plots use matplotlib's object API (``Figure`` + the Agg canvas, no pyplot state):
it makes static, print-quality figures headless and deterministic, which is what a
report needs; pyqtgraph is kept for the live GUI, where speed matters and its
exporters would need a Qt application.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np

from core.io.errors import InputError
from core.session import layout as L
from core.session.reader import Session
from core.session.report.analysis import ReportModel, build_model, residual_stats
from core.session.report.model import fixed as _f
from core.session.statistics import Comparison


@dataclass(frozen=True)
class Figure:
    name: str       # file stem
    title: str
    caption: str
    png: bytes


def _mpl():
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure as MplFigure
    except ImportError:
        raise InputError("HTML and PNG reports need matplotlib; install posemeter[report] "
                         "(the text summary works without it)") from None
    return MplFigure, FigureCanvasAgg


def _png(fig) -> bytes:
    _, Canvas = _mpl()
    Canvas(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


COLORS = {"meas": "#1f77b4", "ref": "#9a9a9a", "raw": "#ff7f0e", "aligned": "#1f77b4"}
#: the reference is drawn wide and grey under the measurement, so both stay visible
REF_STYLE = dict(color=COLORS["ref"], lw=4.0, alpha=0.6, solid_capstyle="round")


def _time_axis(t) -> tuple[np.ndarray, str]:
    """Times (s) for a plot's x axis and its label: seconds since the first sample, with
    that sample's UTC time in the label, when ``t`` is absolute (Unix time; matplotlib
    would print "+1.797e9" as an offset); ``t`` unchanged otherwise."""
    t = np.asarray(t, float)
    if not len(t) or not np.isfinite(t[0]) or abs(t[0]) < 1e8:
        return t, "time / s"
    import datetime as _dt
    t0 = float(t[0])
    when = _dt.datetime.fromtimestamp(t0, _dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
    return t - t0, f"time since {when} / s"


def _segment_shading(ax, c: Comparison, t=None) -> None:
    if c.segment is None:
        return
    t = c.t if t is None else t
    labels = np.unique(c.segment)
    palette = ["#f0f0ff", "#fff3e0", "#e8f5e9", "#fce4ec"]
    for k, lab in enumerate(labels):
        on = c.segment == lab
        edges = np.flatnonzero(np.diff(np.r_[0, on.astype(int), 0]))
        for a, b in zip(edges[::2], edges[1::2]):
            ax.axvspan(t[a], t[b - 1], color=palette[k % len(palette)], lw=0,
                       label=f"segment {lab}" if a == edges[0] else None, zorder=0)


def _time_panels(c: Comparison, names, ylabel: str, curves, title: str, *, zero: bool = False,
                 titles=None, legend: bool = True) -> bytes:
    """One panel per axis against time, the segments shaded; ``curves``: (values (n, k),
    plot keywords) drawn in order; ``ylabel`` is formatted with the axis name."""
    MplFigure, _ = _mpl()
    fig = MplFigure(figsize=(9, 2.2 * len(names) + 0.6), layout="constrained")
    axs = fig.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0]
    t, t_label = _time_axis(c.t)
    for i, a in enumerate(names):
        for y, kw in curves:
            axs[i].plot(t, y[:, i], **kw)
        if zero:
            axs[i].axhline(0, color="k", lw=0.6)
        _segment_shading(axs[i], c, t)
        axs[i].set_ylabel(ylabel.format(a))
        if titles:
            axs[i].set_title(titles[i], fontsize=9, loc="left")
        axs[i].grid(alpha=0.3)
    if legend:
        axs[0].legend(loc="upper right", fontsize=8)
    axs[-1].set_xlabel(t_label)
    fig.suptitle(title)
    return _png(fig)


def _histograms(errors, color: str, xlabels, titles, title: str) -> bytes:
    """One histogram per axis of ``errors`` (n, k), side by side; non-finite values left out."""
    MplFigure, _ = _mpl()
    fig = MplFigure(figsize=(9, 2.8), layout="constrained")
    axs = fig.subplots(1, errors.shape[1], squeeze=False)[0]
    for i in range(errors.shape[1]):
        e = errors[:, i][np.isfinite(errors[:, i])]
        if len(e):
            axs[i].hist(e, bins=min(50, max(5, len(e) // 20)), color=color, alpha=0.85)
        if titles:
            axs[i].set_title(titles[i], fontsize=9)
        axs[i].set_xlabel(xlabels[i])
        axs[i].grid(alpha=0.3)
    axs[0].set_ylabel("samples")
    fig.suptitle(title)
    return _png(fig)


def _against_time(c: Comparison, names, meas, ref, unit: str, mk: dict, key: str,
                  what: str, caption: str) -> Figure:
    """The measured series over the reference, against time."""
    png = _time_panels(c, names, "{} / " + unit,
                       [(ref, dict(label="reference", **REF_STYLE)),
                        (meas, dict(color=COLORS["meas"], label="measured", **mk))],
                       f"{what} against time ({c.label})")
    return Figure(f"{key}_{c.key}", f"{what} against time — {c.label}", caption, png)


def _figures_for(c: Comparison, t: dict) -> list[Figure]:
    """Plots of one comparison; a secondary reference (``g_*``) gets only its error plot."""
    figs = []
    primary = c.reference_group == c.group
    mk = dict(lw=0.9) if len(c.t) > 200 else dict(lw=0.9, marker=".", ms=3)
    if c.axes and primary:
        figs.append(_against_time(
            c, c.axes, np.rad2deg(c.att_meas), np.rad2deg(c.att_ref), "°", mk, "attitude",
            "Attitude", "Measured attitude angles (thin blue) over the reference (wide grey). "
            "Angles in degrees, order pitch, yaw, roll."))
    if c.axes:
        png = _time_panels(c, c.axes, "{} error / ′",
                           [(c.err_raw, dict(color=COLORS["raw"], label="raw", alpha=0.8, **mk)),
                            (c.err_aligned, dict(color=COLORS["aligned"],
                                                 label="alignment removed", **mk))],
                           f"Attitude error against the reference ({c.label})", zero=True)
        figs.append(Figure(f"attitude_error_{c.key}", f"Attitude error — {c.label}",
                           "Measured minus reference, in arcminutes (1′ = 1/60°), raw (orange) and "
                           "after removing the fixed misalignment between the reference and the "
                           "measuring frame (blue). Compare seed 000 Fig. 9.", png))
    if c.axes and primary:
        st = t["attitude"]["aligned"]
        png = _histograms(c.err_aligned, COLORS["aligned"], ["error / ′"] * len(c.axes),
                          [f"{a}: mean {_f(st[a]['mean'])}′, 1σ {_f(st[a]['std'])}′"
                           for a in c.axes],
                          f"Attitude error histograms, alignment removed ({c.label})")
        figs.append(Figure(f"attitude_hist_{c.key}", f"Attitude error histograms — {c.label}",
                           "Distribution of the attitude errors after alignment removal.", png))
    if c.pos_meas is not None and primary:
        figs.append(_against_time(
            c, L.POSITION, c.pos_meas, c.pos_ref, "mm", mk, "position", "Position",
            "Measured position (thin blue) over the reference (wide grey), in mm. "
            "Shaded bands mark the active segment where recorded."))
    if c.pos_meas is not None:
        d = c.pos_meas - c.pos_ref
        rmse = t.get("position", {}).get("rmse_mm", {})
        png = _time_panels(c, L.POSITION, "{} error / mm", [(d, dict(color=COLORS["meas"], **mk))],
                           f"Position error against the reference ({c.label})", zero=True,
                           titles=[f"{a}: RMSE {_f(rmse.get(a, float('nan')), 2)} mm"
                                   for a in L.POSITION], legend=False)
        figs.append(Figure(f"position_error_{c.key}", f"Position error — {c.label}",
                           "Measured minus reference position per axis, in mm (compare seed 001 "
                           "Fig. 13).", png))
    if c.pos_meas is not None and primary:
        png = _histograms(d, COLORS["meas"], [f"{a} error / mm" for a in L.POSITION], None,
                          f"Position error histograms ({c.label})")
        figs.append(Figure(f"position_hist_{c.key}", f"Position error histograms — {c.label}",
                           "Distribution of the position errors per axis.", png))
    return figs


def _unreferenced_figures(s: Session, groups: list[str]) -> list[Figure]:
    MplFigure, _ = _mpl()
    figs = []
    for g in groups:
        cols = s.results[g]
        if "t" not in cols:
            continue
        names = [n for n in (*L.POSITION, *L.ANGLES) if n in cols]
        if not names:
            continue
        fig = MplFigure(figsize=(9, 1.9 * len(names) + 0.6), layout="constrained")
        axs = fig.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0]
        t, t_label = _time_axis(cols["t"])
        for ax, n in zip(axs, names):
            y = np.asarray(cols[n], float)
            unit = s.unit("results", g, n)
            if n in L.ANGLES and unit in L.ANGLE_UNITS:
                y, unit = np.rad2deg(y * L.ANGLE_UNITS[unit]), "°"
            ax.plot(t, y, lw=0.9)
            ax.set_ylabel(f"{n} / {unit}")
            ax.grid(alpha=0.3)
        axs[-1].set_xlabel(t_label)
        fig.suptitle(f"Results against time ({g}, no reference recorded)")
        figs.append(Figure(f"results_{g}", f"Results — {g}",
                           "Recorded results; the session holds no reference for them.", _png(fig)))
    return figs


def _residual_figures_plot(s: Session) -> list[Figure]:
    MplFigure, _ = _mpl()
    figs = []
    for g, cols in s.residuals.items():
        rows = list(residual_stats(cols, s, g))
        if not rows:
            continue
        axis = L.axis_name(cols)
        x = np.asarray(cols[axis]) if np.issubdtype(np.asarray(cols[axis]).dtype, np.number) \
            else np.arange(len(cols[axis]))
        fig = MplFigure(figsize=(9, 2.2 * len(rows) + 0.6), layout="constrained")
        axs = fig.subplots(len(rows), 1, sharex=True, squeeze=False)[:, 0]
        for ax, (name, u, _n, _mean, rms, _mx) in zip(axs, rows):
            v = np.asarray(cols[name], float)
            if v.ndim > 1:
                v = np.linalg.norm(v.reshape(len(v), -1), axis=1)
            ax.plot(x, v, marker="o", ms=3, lw=0.8)
            ax.axhline(0, color="k", lw=0.6)
            ax.axhspan(-rms, rms, color="#1f77b4", alpha=0.08, label=f"±RMS {rms:.3g} {u}")
            ax.set_ylabel(f"{name} / {u}")
            ax.legend(loc="upper right", fontsize=8)
            ax.grid(alpha=0.3)
        axs[-1].set_xlabel(axis)
        fig.suptitle(f"Calibration residuals ({g})")
        desc = s.descriptions.get(f"residuals/{g}")
        figs.append(Figure(f"residuals_{g}", f"Calibration residuals — {g}",
                           (f"{desc[0].upper()}{desc[1:]}. " if desc else "")
                           + "Residual of each calibration or verification point (compare seed 000 "
                           "Fig. 8: wall reconstruction errors; seed 001 Fig. 13: X, Y, Z "
                           "reconstruction errors of the line-camera calibration points).",
                           _png(fig)))
    return figs


#: raw-data figures: at most this many stream groups, and lines per waterfall
RAW_GROUPS = 4
RAW_LINES = 400


def _raw_figures(s: Session) -> list[Figure]:
    """A look at the raw data: a camera frame, or a line signal and a waterfall of lines.

    Reads only the few rows it shows (the streams themselves stay on disk)."""
    import h5py

    MplFigure, _ = _mpl()
    figs = []
    wide = [(k.split("/")[1], k.split("/")[2], sh) for k, sh in s.stream_shapes.items()
            if len(sh) >= 2 and int(np.prod(sh[1:])) >= 256 and sh[0] > 0]
    try:
        f = h5py.File(s.path, "r", locking=False)
    except OSError:
        return figs
    with f:
        # image-point streams (u, v per point): where the points travel on the sensor
        uv_groups = [g for g in dict.fromkeys(k.split("/")[1] for k in s.stream_shapes)
                     if f"streams/{g}/u" in s.stream_shapes and f"streams/{g}/v" in
                     s.stream_shapes and s.stream_shapes[f"streams/{g}/u"] ==
                     s.stream_shapes[f"streams/{g}/v"]]
        for g in uv_groups[:RAW_GROUPS]:
            u = np.asarray(f[f"entry/streams/{g}/u"][()], float)
            v = np.asarray(f[f"entry/streams/{g}/v"][()], float)
            u, v = u.reshape(len(u), -1), v.reshape(len(v), -1)
            fig = MplFigure(figsize=(9, 6), layout="constrained")
            ax = fig.subplots()
            for k in range(u.shape[1]):
                ax.plot(u[:, k], v[:, k], ".", ms=2, label=f"point {k + 1}")
            ax.invert_yaxis()              # image convention: v down
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_xlabel("u / px")
            ax.set_ylabel("v / px")
            ax.grid(alpha=0.3)
            ax.legend(loc="upper right", fontsize=8, markerscale=4)
            fig.suptitle(f"Raw data: image points of streams/{g}")
            desc = s.descriptions.get(f"streams/{g}")
            figs.append(Figure(f"raw_{g}", f"Raw data — {g}",
                               (f"{desc[0].upper()}{desc[1:]}. " if desc else "")
                               + "Every recorded image position of each point over the session "
                               "(image coordinates, v down).", _png(fig)))
        for g, name, sh in wide[:RAW_GROUPS]:
            ds = f[f"entry/streams/{g}/{name}"]
            unit = s.unit("streams", g, name) or "-"
            if not np.issubdtype(ds.dtype, np.number):
                continue
            if len(sh) == 3:          # images (N, H, W)
                img = ds[0]
                fig = MplFigure(figsize=(9, 9 * sh[1] / sh[2] + 0.8), layout="constrained")
                ax = fig.subplots()
                im = ax.imshow(img, cmap="gray", interpolation="nearest")
                fig.colorbar(im, ax=ax, label=unit, shrink=0.8)
                ax.set_xlabel("u / px")
                ax.set_ylabel("v / px")
                fig.suptitle(f"Raw data: first frame of streams/{g}")
                figs.append(Figure(f"raw_{g}", f"Raw data — {g}",
                                   f"The first recorded frame of {g} ({sh[1]}×{sh[2]} px, "
                                   f"{sh[0]} frames recorded).", _png(fig)))
            elif len(sh) == 2:        # lines (N, pixels)
                n = min(sh[0], RAW_LINES)
                block = ds[:n].astype(float)
                k = int(np.argmax(block.max(axis=1) - np.median(block, axis=1)))
                fig = MplFigure(figsize=(9, 6), layout="constrained")
                a1, a2 = fig.subplots(2, 1, height_ratios=[1, 1.4])
                a1.plot(block[k], lw=0.8)
                a1.set_ylabel(f"{name} / {unit}")
                a1.set_title(f"line {k}: the strongest of the first {n}", fontsize=9, loc="left")
                a1.grid(alpha=0.3)
                a1.set_xlim(0, sh[1] - 1)
                im = a2.imshow(block, aspect="auto", cmap="viridis", interpolation="nearest")
                a2.set_xlabel("pixel")
                a2.set_ylabel("line (row)")
                fig.colorbar(im, ax=a2, label=unit)
                fig.suptitle(f"Raw data: streams/{g}")
                figs.append(Figure(f"raw_{g}", f"Raw data — {g}",
                                   f"One raw line (top) and the first {n} lines as an image "
                                   "(bottom, one row per line): the LED images are the bright "
                                   f"peaks. {sh[0]} lines of {sh[1]} px recorded.", _png(fig)))
    return figs


def figures(s: Session, model: ReportModel | None = None) -> list[Figure]:
    """Every plot of the report, as PNG bytes."""
    m = model or build_model(s)
    out = []
    for c in m.comparisons:
        out += _figures_for(c, m.tables[c.key])
    out += _unreferenced_figures(s, [g for g in s.results
                                     if g not in {c.group for c in m.comparisons}])
    out += _residual_figures_plot(s)
    out += _raw_figures(s)
    return out
