"""Error statistics as the papers report them.

* Attitude (seed 000 §4.2, seed 001 §5.2): per axis (pitch, yaw, roll) the mean,
  1σ (sample standard deviation), RMS and max |error|, in **arcminutes**.
* Position (seed 001 §5.1, Tables 1–2): RMSE per axis in mm and the relative error
  ``δ = |P − P̄| / |P̄|`` (eq. 25), per point and its max / mean over a set.
* A fixed misalignment between the reference frame (turntable) and the measuring
  frame, estimated from a whole series, so that errors can be reported raw and with
  it removed.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from core.geometry.rotation import ARCMIN, matrix_to_euler, nearest_rotation

AXES = ("pitch", "yaw", "roll")


@dataclass(frozen=True)
class AxisStats:
    """Statistics of one error axis (units as the caller's: arcmin or mm)."""

    mean: float
    std: float      # 1σ, sample standard deviation (ddof=1)
    rms: float
    max_abs: float
    n: int

    def as_dict(self) -> dict:
        return asdict(self)


def axis_stats(err) -> AxisStats:
    """Statistics of a 1-D error series (NaNs are ignored)."""
    e = np.asarray(err, dtype=float).ravel()
    e = e[np.isfinite(e)]
    n = e.size
    if n == 0:
        nan = float("nan")
        return AxisStats(nan, nan, nan, nan, 0)
    return AxisStats(float(e.mean()), float(e.std(ddof=1)) if n > 1 else 0.0,
                     float(np.sqrt(np.mean(e * e))), float(np.max(np.abs(e))), int(n))


def wrap_angle(a) -> np.ndarray:
    """Wrap radians to (−π, π]."""
    a = np.asarray(a, dtype=float)
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def attitude_errors_arcmin(measured, reference) -> np.ndarray:
    """``(N, 3)`` Euler-angle errors (measured − reference) in arcminutes.

    Both inputs are ``(N, 3)`` [pitch, yaw, roll] in radians.
    """
    d = wrap_angle(np.asarray(measured, float) - np.asarray(reference, float))
    return d * ARCMIN


def attitude_table(errors_arcmin) -> dict[str, AxisStats]:
    """Per-axis statistics of ``(N, 3)`` errors in arcminutes."""
    e = np.asarray(errors_arcmin, float)
    return {name: axis_stats(e[:, k]) for k, name in enumerate(AXES)}


def estimate_alignment(R_meas, R_ref, side: str = "right") -> np.ndarray:
    """Fixed rotation ``Q`` that best explains ``R_meas ≈ R_ref · Q`` (``side="right"``)
    or ``R_meas ≈ Q · R_ref`` (``side="left"``), over a whole series.

    ``R_meas`` and ``R_ref`` are ``(N, 3, 3)``.  With ``R = world→body`` matrices, the
    right factor is the world→reference-frame misalignment (turntable base vs world),
    the left factor the body↔reference-platform mounting.  The estimate is the
    chordal L2 mean (maximum likelihood for isotropic small errors):
    ``Q = proj_SO3(Σ R_refᵀ R_meas)``.
    """
    Rm, Rr = np.asarray(R_meas, float), np.asarray(R_ref, float)
    if side == "right":
        S = np.einsum("nji,njk->ik", Rr, Rm)
    elif side == "left":
        S = np.einsum("nij,nkj->ik", Rm, Rr)
    else:
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    return nearest_rotation(S)


def remove_alignment(R_meas, Q, side: str = "right") -> np.ndarray:
    """Undo a misalignment found by :func:`estimate_alignment`."""
    Rm = np.asarray(R_meas, float)
    if side == "right":
        return Rm @ Q.T
    return Q.T @ Rm


def attitude_report(R_meas, R_ref) -> dict:
    """Errors raw and after removing the fixed reference misalignment (right side).

    Returns ``{"raw": {axis: AxisStats}, "aligned": {...}, "alignment": Q,
    "alignment_euler_deg": [...], "errors_raw": (N,3), "errors_aligned": (N,3)}``,
    errors in arcminutes.
    """
    Rm, Rr = np.asarray(R_meas, float), np.asarray(R_ref, float)
    e_raw = attitude_errors_arcmin(matrix_to_euler(Rm), matrix_to_euler(Rr))
    Q = estimate_alignment(Rm, Rr)
    e_al = attitude_errors_arcmin(matrix_to_euler(remove_alignment(Rm, Q)), matrix_to_euler(Rr))
    return {"raw": attitude_table(e_raw), "aligned": attitude_table(e_al), "alignment": Q,
            "alignment_euler_deg": np.rad2deg(matrix_to_euler(Q)),
            "errors_raw": e_raw, "errors_aligned": e_al}


@dataclass(frozen=True)
class PositionStats:
    """Seed 001 Table 1 figures: RMSE per axis (mm) and relative error δ (fraction)."""

    rmse: tuple[float, float, float]
    delta_max: float
    delta_mean: float
    n: int

    def as_dict(self) -> dict:
        return {"rmse_x": self.rmse[0], "rmse_y": self.rmse[1], "rmse_z": self.rmse[2],
                "delta_max": self.delta_max, "delta_mean": self.delta_mean, "n": self.n}


def relative_error(measured, truth) -> np.ndarray:
    """Seed 001 eq. (25): ``δ = |P − P̄| / |P̄|`` per point (fraction, not percent)."""
    m, t = np.asarray(measured, float), np.asarray(truth, float)
    return np.linalg.norm(m - t, axis=-1) / np.linalg.norm(t, axis=-1)


def position_stats(measured, truth) -> PositionStats:
    """RMSE per axis and relative error over a set of ``(N, 3)`` points."""
    m, t = np.asarray(measured, float), np.asarray(truth, float)
    d = m - t
    rmse = tuple(float(x) for x in np.sqrt(np.mean(d * d, axis=0)))
    delta = relative_error(m, t)
    return PositionStats(rmse, float(delta.max()), float(delta.mean()), int(len(d)))


def format_attitude_table(table: dict[str, AxisStats], title: str = "") -> str:
    """The paper's attitude error table as fixed-width text (arcminutes)."""
    lines = [title] if title else []
    lines.append(f"{'axis':<6} {'mean/′':>9} {'1σ/′':>9} {'max|e|/′':>9} {'RMS/′':>9} {'n':>6}")
    for name, s in table.items():
        lines.append(f"{name:<6} {s.mean:9.4f} {s.std:9.4f} {s.max_abs:9.4f} {s.rms:9.4f} {s.n:6d}")
    return "\n".join(lines)
