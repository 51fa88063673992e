"""Attitude from two laser-beam vectors (seed 000 §3, eq. 5–14).

Spots ``P1 … P4`` in world mm: beam line 1 runs from spot 1 to spot 3, beam line 2
from spot 2 to spot 4.  Their world directions ``A_w1``, ``A_w2`` (eq. 7) and the
body-frame directions ``A_m1``, ``A_m2`` (known from the installation) satisfy
``A_wj = C_wm A_mj`` (eq. 8), ``C_wm`` body → world.  The attitude is
``C_mw = C_wmᵀ`` (world → body) and its Euler angles (SYSTEM.md convention).

Methods
-------
``paper``:   ``C_mw = (D_w D_m⁻¹)⁻¹`` with ``D = [A1 A2 B]`` (eq. 12–14), kept exactly as
             the paper writes it, hence not orthogonal under noise.
``optimal``: the rotation minimising ``Σ w_j |A_wj − C A_mj|²`` (Wahba's problem for two
             vectors), in closed form: it maps the body normal ``A_m1 × A_m2`` onto the
             world normal and splits the in-plane mismatch in proportion to the
             weights.  Weights default to the squared spot separations (a longer
             beam chord fixes its direction better).

All functions are vectorised over samples (leading axis ``N``).
"""

from __future__ import annotations

import numpy as np

from core.io.errors import InputError

METHODS = ("optimal", "paper")


def _unit(v, axis=-1):
    n = np.linalg.norm(v, axis=axis, keepdims=True)
    return v / n, n[..., 0]


def check_body_beams(beams, file: str | None = None) -> np.ndarray:
    """Validate and normalise the ``(2, 3)`` body-frame beam directions."""
    b = np.asarray(beams, float)
    if b.shape != (2, 3):
        raise InputError(f"'beams' must be two 3-vectors [[ax, ay, az], [bx, by, bz]], got "
                         f"shape {list(b.shape)}", file)
    if not np.all(np.isfinite(b)):
        raise InputError("'beams' holds NaN or infinite values", file)
    n = np.linalg.norm(b, axis=1)
    if np.any(n < 1e-12):
        raise InputError("a beam direction has zero length; two non-zero vectors are needed", file)
    u = b / n[:, None]
    s = np.linalg.norm(np.cross(u[0], u[1]))
    if s < np.sin(np.deg2rad(0.5)):
        raise InputError(f"the beam lines are parallel (angle {np.rad2deg(np.arcsin(min(s, 1))):.3g}°); "
                         "attitude needs two beams at an angle (the paper uses 25°)", file)
    return u


def beam_directions(spots) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World beam directions from ``(N, 4, 3)`` spots (eq. 7).

    Returns ``A_w1 (N,3)``, ``A_w2 (N,3)`` and the chord lengths ``(N, 2)`` mm.
    """
    P = np.asarray(spots, float)
    a1, l1 = _unit(P[:, 2] - P[:, 0])
    a2, l2 = _unit(P[:, 3] - P[:, 1])
    return a1, a2, np.stack([l1, l2], -1)


def attitude_paper(aw1, aw2, body) -> np.ndarray:
    """Eq. (12–14): ``C_mw = (D_w D_m⁻¹)⁻¹`` for ``(N, 3)`` world directions; ``(N, 3, 3)``."""
    am1, am2 = body[0], body[1]
    bm = np.cross(am1, am2)
    bm /= np.linalg.norm(bm)
    bw, _ = _unit(np.cross(aw1, aw2))
    Dw = np.stack([aw1, aw2, bw], axis=-1)          # columns A_w1, A_w2, B_w
    Dm = np.column_stack([am1, am2, bm])
    Cwm = Dw @ np.linalg.inv(Dm)
    return np.linalg.inv(Cwm)


def attitude_optimal(aw1, aw2, body, weights=None) -> np.ndarray:
    """Weighted two-vector Wahba solution ``C_mw`` (world → body), closed form; ``(N, 3, 3)``.

    ``weights``: ``(N, 2)`` or ``(2,)`` positive weights of beams 1 and 2 (equal by default).
    """
    am1, am2 = body[0], body[1]
    aw1, aw2 = np.asarray(aw1, float), np.asarray(aw2, float)
    nm = np.cross(am1, am2)
    nm /= np.linalg.norm(nm)
    nw, _ = _unit(np.cross(aw1, aw2))
    # frames with first axis on beam 1 and third on the plane normal
    Fm = np.column_stack([am1, np.cross(nm, am1), nm])
    Fw = np.stack([aw1, np.cross(nw, aw1), nw], axis=-1)
    # C1 = Fw Fmᵀ maps A_m1 → A_w1 exactly; beam 2 then misses by angle y in the plane
    d2 = np.array([am2 @ Fm[:, 0], am2 @ Fm[:, 1]])            # body beam 2 in-plane coords
    e2 = np.stack([np.einsum("ni,ni->n", aw2, Fw[..., 0]),
                   np.einsum("ni,ni->n", aw2, Fw[..., 1])], -1)  # world beam 2 in-plane coords
    y = np.arctan2(e2[:, 1], e2[:, 0]) - np.arctan2(d2[1], d2[0])
    if weights is None:
        w1 = w2 = 1.0
    else:
        w = np.broadcast_to(np.asarray(weights, float), (len(aw1), 2))
        w1, w2 = w[:, 0], w[:, 1]
    phi = np.arctan2(w2 * np.sin(y), w1 + w2 * np.cos(y))       # optimal in-plane turn
    c, s = np.cos(phi), np.sin(phi)
    # rotate C1 about the world normal by phi: in the Fw frame that is Rz(phi)
    Rz = np.zeros((len(aw1), 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s, s, c, 1.0
    Cwm = Fw @ Rz @ Fm.T
    return np.swapaxes(Cwm, -1, -2)


def attitude(spots, beams, method: str = "optimal", weights: str | None = "chord") -> np.ndarray:
    """World → body rotation ``(N, 3, 3)`` from ``(N, 4, 3)`` world spots (mm).

    ``beams``: body directions of beam lines 1 and 2 (normalised here).
    ``weights``: for ``optimal``, ``"chord"`` (squared spot separations) or ``None``.
    """
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; use one of {', '.join(METHODS)}")
    body = check_body_beams(beams)
    aw1, aw2, chord = beam_directions(spots)
    if method == "paper":
        return attitude_paper(aw1, aw2, body)
    w = chord**2 if weights == "chord" else None
    return attitude_optimal(aw1, aw2, body, w)


def degenerate_samples(spots, min_chord_mm: float = 1.0, min_angle_deg: float = 0.5) -> np.ndarray:
    """Boolean mask of samples whose spots give no attitude (coincident spots, parallel
    world beams, or non-finite coordinates)."""
    P = np.asarray(spots, float)
    bad = ~np.all(np.isfinite(P.reshape(len(P), -1)), axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        aw1, aw2, chord = beam_directions(np.where(np.isfinite(P), P, 0.0))
        s = np.linalg.norm(np.cross(aw1, aw2), axis=-1)
    bad |= np.any(~(chord >= min_chord_mm), axis=1)
    bad |= ~(s >= np.sin(np.deg2rad(min_angle_deg)))
    return bad
