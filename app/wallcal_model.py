"""The nine-point wall calibration as data (no Qt): what the wizard's widgets show.

:class:`WallCalModel` holds the inputs of one calibration — the image, the surveyed
features (id, X, Y mm, line labels) with the pixels the operator placed (u, v px, NaN
until placed), the points of extra collinear sets, the check points — and the result
of the last run.  Every change of an input bumps :attr:`WallCalModel.revision`; a
result is *valid* only for the revision it was computed from, so a stale residual table
or a Save of an outdated calibration cannot happen.

The steps of the wizard ask :meth:`WallCalModel.blocked` why they cannot go on yet
(``None``: they can).  :func:`mark_test` decides whether a click landed on a feature
mark (contrast and shape of the spot), :meth:`WallCalModel.expected_uv` predicts where
the features not yet placed are (a provisional affine map from three placed points, a
homography from four), :meth:`WallCalModel.suspect` names the point to look at when a
calibration fails or fits badly (leave-one-out homography residual), and
:meth:`WallCalModel.straightness` gives each collinear set's residuals from a straight
line after the calibrated distortion is removed.

A half-done calibration is saved and reloaded as a project file (JSON:
:meth:`WallCalModel.to_project` / :meth:`WallCalModel.from_project`); a CAMERA.json written
by the wizard carries the same ``inputs`` and reloads the same way.

Readers and chain are the core's (one place for each format and step):
:func:`core.system_a.files.read_survey`, ``read_collinear``, ``read_check`` and
:func:`core.system_a.chain.calibrate_wall` (see :meth:`WallCalModel.run`).  Pixels are SYSTEM.md's: (0, 0) the centre of the top-left
pixel.

Length (over 400 lines): the wizard's state, its validation (blocked, mark test,
suspect point, straightness) and the project file share one revisioned record; the
estimators themselves are the core's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.system_a.planecal import MIN_FEATURES, parse_lines

MIN_SET_POINTS = 4          # a collinear set needs four points for a cross ratio
#: a mark is accepted when its peak stands this many noise σ above the local background
MIN_SNR = 8.0
#: ... and is at least this fraction as bright as the features already placed (a dim
#: plumb-line or string mark is not a feature)
MIN_REL_AMPLITUDE = 0.6
#: ... and its width (RMS radius, px) is within these bounds (a blob, not an edge or noise)
WIDTH_PX = (0.7, 6.0)
PROJECT_KIND = "posemeter-wallcal-project"
#: a feature this far (px) from where the others put it, and this many times farther
#: than is typical, is named after a calibration (a failed one names the farthest anyway)
SUSPECT_PX = 5.0
SUSPECT_RATIO = 5.0


@dataclass(frozen=True)
class Mark:
    """What :func:`mark_test` found at a click: refined position (px), peak above the
    background (grey levels), the noise σ there, RMS radius (px), and why it is refused
    (``None``: a mark)."""

    u: float
    v: float
    amplitude: float
    noise: float
    width: float
    refused: str | None = None


def mark_test(img, u: float, v: float, half: int = 6,
              reference_amplitude: float | None = None) -> Mark:
    """Refine a click at ``(u, v)`` px (:func:`app.wallimage.refine_click`) and test the
    spot there: peak contrast ≥ :data:`MIN_SNR` σ of the window's noise (MAD of the
    window border), RMS radius within :data:`WIDTH_PX`, and — given the amplitude of the
    marks already accepted — at least :data:`MIN_REL_AMPLITUDE` of it."""
    from app.wallimage import refine_click
    a = np.asarray(img, float)
    H, W = a.shape[:2]
    ru, rv = refine_click(a, u, v, half=half)
    iu, iv = int(round(ru)), int(round(rv))
    x0, x1 = max(0, iu - half), min(W, iu + half + 1)
    y0, y1 = max(0, iv - half), min(H, iv + half + 1)
    win = a[y0:y1, x0:x1]
    if win.size < 9:
        return Mark(ru, rv, 0.0, 0.0, 0.0, "too close to the image border")
    border = np.concatenate([win[0], win[-1], win[1:-1, 0], win[1:-1, -1]])
    bg = float(np.median(border))
    noise = max(1.4826 * float(np.median(np.abs(border - bg))), 0.5)   # MAD → σ; ≥ ½ LSB
    w = np.clip(win - bg, 0, None)
    amp = float(win.max() - bg)
    s = w.sum()
    width = 0.0
    if s > 0:
        yy, xx = np.mgrid[y0:y1, x0:x1]
        width = float(np.sqrt((w * ((xx - ru) ** 2 + (yy - rv) ** 2)).sum() / s / 2.0))
    why = None
    if amp < MIN_SNR * noise:
        why = (f"no mark here: contrast {amp:.0f} grey levels is {amp / noise:.1f} σ of the "
               f"noise (needs {MIN_SNR:g} σ)")
    elif not WIDTH_PX[0] <= width <= WIDTH_PX[1]:
        why = (f"not a dot: its radius is {width:.1f} px (a mark is {WIDTH_PX[0]:g}–"
               f"{WIDTH_PX[1]:g} px)")
    elif reference_amplitude and amp < MIN_REL_AMPLITUDE * reference_amplitude:
        why = (f"too faint for a feature mark: {amp:.0f} grey levels against "
               f"{reference_amplitude:.0f} for the marks placed (a line point? use the "
               "collinear-point mode for those)")
    return Mark(ru, rv, amp, noise, width, why)


@dataclass
class CollinearPoint:
    label: str
    u: float
    v: float
    X: float = float("nan")
    Y: float = float("nan")


@dataclass
class WallCalModel:
    """The inputs and result of one wall calibration (see the module docstring)."""

    image_path: str = ""
    image_size: tuple[int, int] | None = None       # (W, H) px
    ids: list[str] = field(default_factory=list)
    xy: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))
    lines: list[tuple[str, ...]] = field(default_factory=list)
    uv: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))
    amplitude: np.ndarray = field(default_factory=lambda: np.empty(0))
    collinear: list[CollinearPoint] = field(default_factory=list)
    check: tuple[np.ndarray, np.ndarray] | None = None
    check_source: str = ""
    revision: int = 0
    result: object | None = None        # core.system_a.planecal.PlaneCalibration
    result_revision: int = -1
    inputs: dict | None = None          # what the result was computed from
    error: str | None = None

    # ------------------------------------------------------------------ changes
    def touch(self) -> None:
        """An input changed: the result (if any) no longer describes the inputs."""
        self.revision += 1

    @property
    def result_valid(self) -> bool:
        return self.result is not None and self.result_revision == self.revision

    def set_image(self, size: tuple[int, int], path: str) -> None:
        self.image_size = (int(size[0]), int(size[1]))
        self.image_path = path
        self.touch()

    def set_survey(self, ids, xy, lines=None) -> None:
        n = len(ids)
        self.ids = [str(i) for i in ids]
        self.xy = np.asarray(xy, float).reshape(n, 2).copy()
        self.lines = [parse_lines(x) for x in (lines if lines is not None else [""] * n)]
        self.uv = np.full((n, 2), np.nan)
        self.amplitude = np.full(n, np.nan)
        self.touch()

    def set_uv(self, i: int, uv, amplitude: float = float("nan")) -> None:
        """Feature ``i``'s pixels (``None`` or NaN: not placed)."""
        self.uv[i] = (np.nan, np.nan) if uv is None else np.asarray(uv, float)
        self.amplitude[i] = amplitude if uv is not None else np.nan
        self.touch()

    def clear_clicks(self) -> None:
        self.uv[:] = np.nan
        self.amplitude[:] = np.nan
        self.touch()

    def add_collinear(self, p: CollinearPoint, index: int | None = None) -> int:
        i = len(self.collinear) if index is None else index
        self.collinear.insert(i, p)
        self.touch()
        return i

    def remove_collinear(self, index: int) -> CollinearPoint:
        p = self.collinear.pop(index)
        self.touch()
        return p

    def set_check(self, uv, xy, source: str) -> None:
        self.check = (np.asarray(uv, float), np.asarray(xy, float))
        self.check_source = source
        self.touch()

    # ------------------------------------------------------------------ queries
    @property
    def placed(self) -> np.ndarray:
        return np.all(np.isfinite(self.uv), 1) if len(self.uv) else np.zeros(0, bool)

    def usable(self) -> np.ndarray:
        return self.placed & np.all(np.isfinite(self.xy), 1) if len(self.xy) else self.placed

    def next_unplaced(self, after: int = -1) -> int | None:
        todo = np.flatnonzero(~self.placed)
        if not len(todo):
            return None
        later = todo[todo > after]
        return int(later[0] if len(later) else todo[0])

    def reference_amplitude(self) -> float | None:
        a = self.amplitude[np.isfinite(self.amplitude)]
        return float(np.median(a)) if len(a) else None

    def collinear_sets(self) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """``[(label, uv (n, 2), xy (n, 2))]`` in the order the labels first appear."""
        sets: dict[str, list] = {}
        for p in self.collinear:
            sets.setdefault(p.label, []).append((p.u, p.v, p.X, p.Y))
        return [(k, np.array(v)[:, :2], np.array(v)[:, 2:]) for k, v in sets.items()]

    def blocked(self, step: str) -> str | None:
        """Why ``step`` (``image``, ``features``, ``sets``, ``check``, ``calibrate``,
        ``save``) cannot go on, in the operator's words; ``None`` when it can."""
        if step == "image":
            return None if self.image_size else "open an image or render a simulated wall"
        if step == "features":
            if not self.ids:
                return "import the surveyed features (id, X, Y) or render a simulated wall"
            n = int(self.usable().sum())
            if n < MIN_FEATURES:
                nxt = self.next_unplaced()
                return (f"{n} of {len(self.ids)} features placed; at least {MIN_FEATURES} are "
                        "needed" + (f" — click {self.ids[nxt]}" if nxt is not None else ""))
            return None
        if step == "sets":
            for lab, uv, xy in self.collinear_sets():
                if len(uv) < MIN_SET_POINTS:
                    return (f"collinear set {lab!r} has {len(uv)} point(s); a set needs "
                            f"{MIN_SET_POINTS} (or delete it)")
                if not np.all(np.isfinite(xy)):
                    return f"collinear set {lab!r}: type the tape-measured X, Y of every point"
            return None
        if step == "check":
            return None
        if step == "calibrate":
            for s in ("image", "features", "sets"):
                why = self.blocked(s)
                if why:
                    return why
            return None
        if step == "save":
            if self.result is None:
                return "calibrate first"
            if not self.result_valid:
                return "the inputs changed since the calibration: calibrate again"
            return None
        raise ValueError(f"unknown step {step!r}")

    # ------------------------------------------------------------------ helpers for the view
    def expected_uv(self) -> np.ndarray | None:
        """Where every feature should be (n, 2) px, from the placed ones through a provisional
        map of the surveyed X, Y: a homography (DLT) once four of them are in general
        position (no three on a line), an affine map before; ``None`` with fewer than 3
        placed or all on one line (distortion is ignored: a guide, not a measurement)."""
        ok = self.usable()
        return None if ok.sum() < 3 else _provisional(self.xy[ok], self.uv[ok], self.xy)

    def suspect(self) -> tuple[str, float, float] | None:
        """The placed feature least consistent with the others: ``(id, e, rest)``.  Each
        point in turn is left out and the provisional map fitted to the others; the suspect
        is the one whose removal leaves the others most consistent (smallest RMS residual
        ``rest``, px), ``e`` its distance (px) from where they put it.  Lens distortion
        alone leaves a px or so; a click on the wrong mark tens.  ``None`` with fewer than
        :data:`MIN_FEATURES` placed."""
        ok = np.flatnonzero(self.usable())
        if len(ok) < MIN_FEATURES:
            return None
        best = None
        for k in ok:
            rest = ok[ok != k]
            p = _provisional(self.xy[rest], self.uv[rest], self.xy[ok])
            if p is None:
                continue
            d = np.hypot(*(p - self.uv[ok]).T)
            r = float(np.sqrt(np.mean(d[ok != k] ** 2)))
            e = float(d[ok == k][0])
            if best is None or (r, -e) < (best[2], -best[1]):
                best = (self.ids[k], e, r)
        return best

    def outlier(self) -> tuple[str, float] | None:
        """:meth:`suspect` when it stands out — over :data:`SUSPECT_PX` from where the
        others put it and :data:`SUSPECT_RATIO` × their own RMS — else ``None``."""
        s = self.suspect()
        if s is None or not (s[1] > SUSPECT_PX and s[1] > SUSPECT_RATIO * s[2]):
            return None
        return s[0], s[1]

    def straightness(self, method: str | None = None) -> list[tuple[str, int, float, float]]:
        """Per collinear set (the features' line labels and the extra sets): label, points,
        RMS and max distance (px) of the points, undistorted by the model ``method`` (the
        one used by default), from their best straight line (total least squares).  Empty
        without a valid result."""
        if not self.result_valid:
            return []
        mp = self.result.mappings.get(method) if method else self.result.mapping
        if mp is None:
            mp = self.result.mapping
        sets = list(self.inputs["features"].collinear_sets()) + list(self.inputs["extra_sets"])
        out = []
        for s in sets:
            p = mp.undistort(np.asarray(s.uv, float))
            c = p - p.mean(0)
            _, _, Vt = np.linalg.svd(c, full_matrices=False)
            d = np.abs(c @ Vt[1])
            out.append((s.label, len(p), float(np.sqrt(np.mean(d * d))), float(d.max())))
        return out

    # ------------------------------------------------------------------ calibration
    def calibration_inputs(self) -> dict:
        """What :func:`core.system_a.planecal.calibrate_plane` needs; ``ValueError`` with
        the reason when a step is not complete."""
        from core.system_a.crossratio import CollinearSet
        from core.system_a.planecal import Features
        why = self.blocked("calibrate")
        if why:
            raise ValueError(why)
        ok = self.usable()
        feats = Features(np.array(self.ids, dtype=str)[ok], self.uv[ok].copy(),
                         self.xy[ok].copy(), tuple(ls for ls, k in zip(self.lines, ok) if k))
        extra = [CollinearSet(lab, uv, xy) for lab, uv, xy in self.collinear_sets()]
        return {"features": feats, "image_size": self.image_size, "extra_sets": extra,
                "check": self.check}

    @staticmethod
    def run(inputs: dict):
        """The calibration of :meth:`calibration_inputs` through the System A chain
        (:func:`core.system_a.chain.calibrate_wall`, as ``posemeter calibrate plane``);
        pure, so it runs on a worker thread."""
        from core.system_a.chain import calibrate_wall
        return calibrate_wall(inputs["features"], inputs["image_size"],
                              extra_sets=inputs["extra_sets"], check=inputs["check"])

    def summary(self) -> str:
        """The valid result's summary, :func:`core.system_a.chain.format_calibration`
        (what ``calibrate plane`` prints), plus the point to look at when one stands out."""
        if not self.result_valid:
            return ""
        from core.system_a.chain import format_calibration
        rec = self.result.record
        text = format_calibration(rec, f"mapping: {rec['mapping']} — {rec['mapping_reason']}")
        worst = self.outlier()
        if worst is not None:
            text += (f"\nlook at {worst[0]}: {worst[1]:.1f} px from where the other points "
                     "put it")
        return text

    def accept(self, result, inputs: dict, revision: int) -> None:
        self.result, self.inputs, self.result_revision, self.error = result, inputs, revision, None

    def fail(self, message: str) -> str:
        """Record a failed calibration; returns the message with the point to look at."""
        self.result, self.result_revision = None, -1
        s = self.suspect()
        if s is not None:
            message += (f" — look at {s[0]}: " + (
                f"it is {s[1]:.1f} px from where the other points put it (they agree "
                f"within {s[2]:.1f} px RMS without it)"))
        self.error = message
        return message

    # ------------------------------------------------------------------ files
    def read_survey(self, path: str) -> None:
        """``id,X,Y[,lines][,u,v]`` (mm, px) through :func:`core.system_a.files.read_survey`;
        raises :class:`core.io.errors.InputError`."""
        from core.system_a.files import read_survey
        self.apply_survey(*read_survey(path))

    def apply_survey(self, ids, xy, lines, uv) -> None:
        """A survey as :func:`core.system_a.files.read_survey` returns it; ``uv`` are the
        pixels already extracted elsewhere (NaN: not yet)."""
        self.set_survey(ids, xy, lines)
        self.uv[:] = uv

    def read_collinear(self, path: str) -> None:
        """COLLINEAR.csv (:func:`core.system_a.files.read_collinear`), added to the sets."""
        from core.system_a.files import read_collinear
        sets = read_collinear(path)
        for s in sets:
            for (u, v), (X, Y) in zip(s.uv, s.xy):
                self.collinear.append(CollinearPoint(s.label, float(u), float(v),
                                                     float(X), float(Y)))
        self.touch()

    def read_check(self, path: str) -> None:
        """CHECK.csv (:func:`core.system_a.files.read_check`)."""
        from core.system_a.files import read_check
        uv, xy = read_check(path)
        self.set_check(uv, xy, path)

    def to_project(self) -> dict:
        """The inputs as a JSON-able dict (a half-done calibration; no result)."""
        return {"kind": PROJECT_KIND, "version": 1, "image": self.image_path,
                "image_size": list(self.image_size) if self.image_size else None,
                "features": [{"id": i, "X": _j(x), "Y": _j(y), "lines": ";".join(ls),
                              "u": _j(u), "v": _j(v)}
                             for i, (x, y), ls, (u, v) in zip(self.ids, self.xy, self.lines,
                                                              self.uv)],
                "collinear": [{"set": p.label, "u": p.u, "v": p.v, "X": _j(p.X), "Y": _j(p.Y)}
                              for p in self.collinear],
                "check": None if self.check is None else {
                    "source": self.check_source, "uv": self.check[0].tolist(),
                    "xy": self.check[1].tolist()}}

    @classmethod
    def from_project(cls, d: dict, where: str = "project") -> "WallCalModel":
        """A model from :meth:`to_project`'s dict, or from a CAMERA.json the wizard wrote
        (its ``inputs``); ``ValueError`` naming ``where`` when it is neither."""
        if d.get("kind") == "plane-camera":
            inp = d.get("inputs")
            if not isinstance(inp, dict):
                raise ValueError(f"{where}: a CAMERA.json without the wizard's inputs "
                                 "(written by `posemeter calibrate plane`?): nothing to reload")
            size = d.get("image_size")
            d = {"image": inp.get("image", ""), "image_size": size,
                 "features": inp.get("features", []), "collinear": inp.get("collinear", []),
                 "check": None}
        elif d.get("kind") != PROJECT_KIND:
            raise ValueError(f"{where}: not a wall-calibration project (kind "
                             f"{d.get('kind')!r}, expected {PROJECT_KIND!r} or 'plane-camera')")
        m = cls()
        try:
            f = d.get("features", [])
            m.set_survey([r["id"] for r in f], [[_f(r["X"]), _f(r["Y"])] for r in f],
                         [r.get("lines", "") for r in f])
            m.uv[:] = [[_f(r.get("u")), _f(r.get("v"))] for r in f] if f else m.uv
            m.collinear = [CollinearPoint(str(r["set"]), float(r["u"]), float(r["v"]),
                                          _f(r.get("X")), _f(r.get("Y")))
                           for r in d.get("collinear") or []]
            c = d.get("check")
            if c:
                m.check = (np.asarray(c["uv"], float).reshape(-1, 2),
                           np.asarray(c["xy"], float).reshape(-1, 2))
                m.check_source = str(c.get("source", ""))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{where}: damaged project: {exc}") from None
        m.image_path = str(d.get("image") or "")
        if d.get("image_size"):
            m.image_size = (int(d["image_size"][0]), int(d["image_size"][1]))
        m.touch()
        return m


def _collinear3(a, b, c, tol: float = 0.02) -> bool:
    """Three points (nearly) on a line: the triangle's height under ``tol`` × its longest
    side."""
    ab, ac, bc = b - a, c - a, c - b
    L = max(np.hypot(*ab), np.hypot(*ac), np.hypot(*bc), 1e-12)
    return abs(ab[0] * ac[1] - ab[1] * ac[0]) / L < tol * L


def _general_position(xy) -> bool:
    """Some four of the points have no three on a line (a homography is determined)."""
    from itertools import combinations
    xy = np.asarray(xy, float)
    for quad in combinations(range(len(xy)), 4):
        if not any(_collinear3(*xy[list(t)]) for t in combinations(quad, 3)):
            return True
    return False


def _provisional(xy, uv, at) -> np.ndarray | None:
    """The plane points ``at`` mapped to pixels by the homography of ``xy → uv`` (or the
    affine map, when the points do not determine one); ``None`` when all are on a line."""
    xy, uv, at = (np.asarray(a, float) for a in (xy, uv, at))
    if len(xy) < 3 or all(_collinear3(xy[0], xy[1], c) for c in xy[2:]) and \
            np.hypot(*(xy[1] - xy[0])) > 0:
        return None
    if len(xy) >= 4 and _general_position(xy):
        from core.geometry.homography import apply, dlt
        return apply(dlt(xy, uv), at)
    M, *_ = np.linalg.lstsq(np.c_[xy, np.ones(len(xy))], uv, rcond=None)
    return np.c_[at, np.ones(len(at))] @ M


def _num(x) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")


def _f(x) -> float:
    return float("nan") if x is None else float(x)


def _j(x) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None
