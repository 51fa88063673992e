"""State of the total-station page, System B's line-camera calibration step (no Qt).

The page (:mod:`app.surveypage`) shows this model and turns the operator's actions into
calls of it.  Every step uses the chain ``posemeter calibrate linecams`` uses
(:mod:`core.far.chain`): points from :func:`core.far.survey.read_points` (CSV, Leica
GSI-8/16, polar reduction, the duplicates policy), observations ``id,camera,u`` from
:func:`core.far.chain.read_obs`, INTRINSICS.json from
:func:`core.far.chain.read_intrinsics`, matching (:func:`core.far.chain.match_inputs`),
the calibration (:func:`core.far.chain.calibrate_linecams`) and the RIG.json record
(:func:`core.far.chain.rig_record`) — so the page's RIG.json is the CLI's.

Steps: ``points`` → ``obs`` (observations + intrinsics, matched) → ``calibrate`` →
``residuals`` → ``view`` → ``save``; :meth:`SurveyCalModel.blocked` says why the
operator cannot go past one (``None``: they can).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

STEPS = (("points", "1. Survey points"), ("obs", "2. Observations"),
         ("calibrate", "3. Calibrate"), ("residuals", "4. Residuals"),
         ("view", "5. Points and cameras"), ("save", "6. Save RIG.json"))
#: the worst points marked in the residual table
N_WORST = 5
#: the paper's goal for the relative error δ (seed 001 §5.1), percent
GOAL_DELTA_PERCENT = 0.5


def _msg(exc: Exception) -> str:
    """One line: the InputError's ``file:line: what is wrong and what is needed``."""
    return " ".join(str(exc).split())


@dataclass(frozen=True)
class CoverageRow:
    """One id of the match table: surveyed XYZ (NaN when not surveyed), ``u`` per camera
    (NaN: not seen), whether it calibrates and why not."""

    id: str
    xyz: np.ndarray
    u: np.ndarray
    used: bool
    reason: str


class Cancelled(Exception):
    """Raised from the progress callback to stop a calibration (Cancel)."""


class SurveyCalModel:
    def __init__(self):
        self.points = None            # core.far.survey.SurveyPoints
        self.points_path = ""
        self.points_error: str | None = None
        self.obs = None               # core.io.fileio.Table id,camera,u
        self.obs_path = ""
        self.obs_error: str | None = None
        self.intr: dict | None = None  # name -> LineIntrinsics
        self.intr_path = ""
        self.intr_error: str | None = None
        self.inputs = None            # core.far.chain.LinecamInputs
        self.match_error: str | None = None
        self.camera_problems: list[str] = []
        self.refine = None            # None: the CLI's default
        self.revision = 0             # bumped whenever an input changes
        self.result = None            # core.far.linecal.RigCalibration
        self.result_revision = -1
        self.error: str | None = None
        self.saved_path: str | None = None

    # ------------------------------------------------------------------ inputs
    def _changed(self) -> None:
        self.revision += 1
        self.saved_path = None
        self._match()

    def load_points(self, path, fmt: str | None = None, duplicates: str = "error") -> str | None:
        """Read the total-station file; the one-line error, or None."""
        from core.far.survey import read_points
        from core.io.errors import InputError
        self.points_path = str(path)
        try:
            self.points = read_points(str(path), fmt, duplicates=duplicates)
            self.points_error = None
        except InputError as exc:
            self.points, self.points_error = None, _msg(exc)
        self._changed()
        return self.points_error

    def load_obs(self, path) -> str | None:
        """Read the line-camera observations ``id,camera,u``; the one-line error, or None."""
        from core.far.chain import read_obs
        from core.io.errors import InputError
        self.obs_path = str(path)
        try:
            self.obs, self.obs_error = read_obs(str(path)), None
        except InputError as exc:
            self.obs, self.obs_error = None, _msg(exc)
        self._changed()
        return self.obs_error

    def load_intrinsics(self, path) -> str | None:
        """Read INTRINSICS.json; the one-line error, or None."""
        from core.far.chain import read_intrinsics
        from core.io.errors import InputError
        self.intr_path = str(path)
        try:
            self.intr, self.intr_error = read_intrinsics(str(path)), None
        except InputError as exc:
            self.intr, self.intr_error = None, _msg(exc)
        self._changed()
        return self.intr_error

    def set_refine(self, refine: str | None) -> None:
        if refine != self.refine:
            self.refine = refine
            self.revision += 1
            self.saved_path = None

    def _match(self) -> None:
        """Match survey, observations and intrinsics (when all three are read) and check
        each camera's points as the calibration will (≥ 7, not coplanar)."""
        from core.far.chain import match_inputs
        from core.far.linecal import check_geometry
        from core.io.errors import InputError
        self.inputs, self.match_error, self.camera_problems = None, None, []
        if self.points is None or self.obs is None or self.intr is None:
            return
        try:
            inp = match_inputs(self.points, self.obs, self.intr, self.obs_path, self.intr_path)
        except InputError as exc:
            self.match_error = _msg(exc)
            return
        self.inputs = inp
        if not len(inp.ids):
            self.match_error = (f"no observed id is in the survey ({inp.match.summary()}); "
                                "the ids of the observations must be the surveyed points' ids")
            return
        for c, name in enumerate(inp.cameras):
            m = np.isfinite(inp.U[:, c])
            try:
                check_geometry(inp.S[m], name)
            except InputError as exc:
                self.camera_problems.append(_msg(exc))

    # ------------------------------------------------------------------ steps
    @property
    def result_valid(self) -> bool:
        return self.result is not None and self.result_revision == self.revision

    def blocked(self, step: str) -> str | None:
        """Why the operator cannot go past ``step`` (None: they can)."""
        if step == "points":
            if self.points_error:
                return self.points_error
            if self.points is None:
                return "open the total-station file (CSV id,X,Y,Z or Leica GSI)"
            return None
        if step == "obs":
            why = self.blocked("points")
            if why:
                return why
            for err in (self.obs_error, self.intr_error):
                if err:
                    return err
            if self.obs is None:
                return "open the line-camera observations (id,camera,u)"
            if self.intr is None:
                return "open the cameras' INTRINSICS.json"
            if self.match_error:
                return self.match_error
            if self.camera_problems:
                return self.camera_problems[0]
            return None
        if step == "calibrate":
            why = self.blocked("obs")
            if why:
                return why
            if self.error and not self.result_valid:
                return f"the calibration failed: {self.error}"
            if not self.result_valid:
                return ("the inputs changed since the calibration: calibrate again"
                        if self.result is not None else "calibrate to go on")
            return None
        if step in ("residuals", "view", "save"):
            return self.blocked("calibrate")
        raise KeyError(step)

    # ------------------------------------------------------------------ match table
    def coverage(self) -> list[CoverageRow]:
        """Every surveyed point (in the survey's order), then the observed ids the survey
        does not have; which cameras saw each and why a point does not calibrate."""
        if self.points is None:
            return []
        cams = list(self.intr) if self.intr is not None else []
        obs_u: dict[str, np.ndarray] = {}
        if self.obs is not None:
            for pid, cam, u in zip(self.obs["id"], self.obs["camera"], self.obs["u"]):
                row = obs_u.setdefault(str(pid), np.full(len(cams), np.nan))
                if cam in cams:
                    row[cams.index(cam)] = u
        rows = []
        for pid, xyz in zip(self.points.ids, self.points.xyz):
            u = obs_u.get(str(pid), np.full(len(cams), np.nan))
            n = int(np.isfinite(u).sum())
            if self.obs is None:
                used, why = False, "no observations read yet"
            elif n == 0:
                used, why = False, "not observed by any camera (not in the observations)"
            else:
                used, why = True, (f"seen by {n} camera(s)" + (
                    "; calibrates them, but fewer than 3 cameras cannot reconstruct it for "
                    "Table 1" if n < 3 else ""))
            rows.append(CoverageRow(str(pid), np.asarray(xyz, float), u, used, why))
        surveyed = set(map(str, self.points.ids))
        for pid, u in obs_u.items():
            if pid not in surveyed:
                rows.append(CoverageRow(pid, np.full(3, np.nan), u, False,
                                        "observed but not in the survey (id not surveyed)"))
        return rows

    def match_summary(self) -> str:
        if self.inputs is None:
            return ""
        inp = self.inputs
        per = ", ".join(f"{n} {int(np.isfinite(inp.U[:, c]).sum())}"
                        for c, n in enumerate(inp.cameras))
        return f"{inp.match.summary()}; points per camera: {per}"

    # ------------------------------------------------------------------ calibration
    def calibration_job(self):
        """``(inputs, refine, revision)`` for :meth:`run`; ValueError with the reason when
        the inputs are not complete."""
        why = self.blocked("obs")
        if why:
            raise ValueError(why)
        return self.inputs, self.refine, self.revision

    @staticmethod
    def run(inputs, refine, progress=None, cancelled=None):
        """The calibration (on a worker thread): :func:`core.far.chain.calibrate_linecams`;
        ``cancelled()`` true at a stage boundary raises :class:`Cancelled`."""
        from core.far.chain import calibrate_linecams

        def step(done, total, what):
            if cancelled is not None and cancelled():
                raise Cancelled()
            if progress is not None:
                progress(done, total, what)
        return calibrate_linecams(inputs, refine, progress=step)

    def accept(self, cal, revision: int) -> None:
        self.result, self.result_revision, self.error = cal, revision, None
        self.saved_path = None

    def fail(self, msg: str) -> str:
        self.result, self.result_revision = None, -1
        self.error = " ".join(str(msg).split("\n")[0].split())
        return self.error

    def report_lines(self) -> list[str]:
        """What ``calibrate linecams`` prints for this calibration."""
        from core.far.chain import report_lines
        return report_lines(self.result, self.inputs) if self.result_valid else []

    def residuals(self) -> dict:
        """Per calibration point (seed 001 Table 1 is over these): surveyed and
        reconstructed XYZ, their difference, ``δ`` (percent), the cameras that saw the
        point and the RMS of its image residuals (px); NaN where not reconstructed."""
        cal, inp = self.result, self.inputs
        S, P = np.asarray(cal.surveyed, float), np.asarray(cal.located, float)
        d = P - S
        with np.errstate(invalid="ignore"):
            delta = 100 * np.linalg.norm(d, axis=1) / np.linalg.norm(S, axis=1)
            du = cal.rig.project(S) - inp.U
            img = np.sqrt(np.nanmean(du ** 2, axis=1))
        return {"ids": np.asarray(cal.ids).astype(str), "surveyed": S, "located": P,
                "d": d, "dist": np.linalg.norm(d, axis=1), "delta_percent": delta,
                "n_cams": np.isfinite(inp.U).sum(axis=1), "image_rms_px": img}

    def worst(self, k: int = N_WORST) -> np.ndarray:
        """Indices of the ``k`` points with the largest δ (reconstructed ones only)."""
        r = self.residuals()
        dl = r["delta_percent"]
        ok = np.flatnonzero(np.isfinite(dl))
        return ok[np.argsort(-dl[ok], kind="stable")[:k]]

    def camera_poses(self) -> dict:
        """For the view: each calibrated camera's position and viewing direction (world).

        A line camera fixes only the line ``r1·C + t1 = 0, r3·C + t3 = 0`` (its centre
        along the cylinder axis ``r2`` is unobservable, t2); the position drawn is the point
        of that line nearest to the point nearest all cameras' lines (the head)."""
        rig = self.result.rig
        C0 = np.array([-(c.t1 * c.R[0] + c.t3 * c.R[2]) for c in rig.cameras])
        D = np.array([c.R[1] / np.linalg.norm(c.R[1]) for c in rig.cameras])
        A = np.zeros((3, 3))
        b = np.zeros(3)
        for c0, dd in zip(C0, D):
            Pm = np.eye(3) - np.outer(dd, dd)
            A += Pm
            b += Pm @ c0
        head = np.linalg.lstsq(A, b, rcond=None)[0]
        pos = np.array([c0 + dd * (dd @ (head - c0)) for c0, dd in zip(C0, D)])
        return {"names": list(rig.names), "position": pos,
                "view": np.array([c.R[2] for c in rig.cameras]), "axis": D, "head": head}

    def record(self) -> dict:
        """The RIG.json object, as ``calibrate linecams`` writes it."""
        from core.far.chain import rig_record
        why = self.blocked("save")
        if why:
            raise ValueError(f"nothing to save: {why}")
        return rig_record(self.result, self.points, self.inputs, self.points_path)

    def save(self, path) -> str:
        """Write RIG.json atomically (:func:`core.io.fileio.write_json`)."""
        from core.io.fileio import write_json
        write_json(path, self.record())
        self.saved_path = str(path)
        return self.saved_path

    def step_summary(self, step: str) -> str:
        """One line for each step's status in the step list."""
        if step == "points" and self.points is not None:
            return f"{len(self.points)} points from {Path(self.points_path).name}"
        if step == "obs" and self.inputs is not None:
            return self.match_summary()
        return ""
