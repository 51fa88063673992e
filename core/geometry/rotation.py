"""Rotations and the project's Euler angles (``SYSTEM.md``, "Rotations and Euler angles").

Convention, binding for the whole project
-----------------------------------------
A rotation matrix ``R`` maps coordinates of a *reference* frame into the *moving or
observing* frame: ``x_frame = R @ x_ref + t``.  Its Euler angles ``(α, β, γ)`` =
``(pitch, yaw, roll)`` are those of seed 001 eq. (11)::

    R = (Rx(α) · Ry(β) · Rz(γ))ᵀ
    r31 = sin β,  r32 = −sin α cos β,  r33 = cos α cos β,
    r21 = −cos β sin γ,  r11 = cos β cos γ

i.e. ``scipy.spatial.transform.Rotation.from_euler("XYZ", [α, β, γ]).as_matrix().T``.
Angles are radians in code; files and screens show degrees in the order
``pitch, yaw, roll``.

All functions broadcast over leading axes: angles ``(..., 3)``, matrices ``(..., 3, 3)``.
"""

from __future__ import annotations

import numpy as np

#: arcminutes per radian
ARCMIN = 180.0 * 60.0 / np.pi

#: below this cos β the decomposition is treated as gimbal lock (roll set to 0)
GIMBAL_EPS = 1e-12


def euler_to_matrix(angles) -> np.ndarray:
    """``(..., 3)`` [pitch α, yaw β, roll γ] in radians → ``(..., 3, 3)`` rotation matrices."""
    a = np.asarray(angles, dtype=float)
    if a.shape[-1] != 3:
        raise ValueError(f"angles must have a last axis of 3, got shape {a.shape}")
    ca, cb, cg = np.cos(a[..., 0]), np.cos(a[..., 1]), np.cos(a[..., 2])
    sa, sb, sg = np.sin(a[..., 0]), np.sin(a[..., 1]), np.sin(a[..., 2])
    R = np.empty(a.shape[:-1] + (3, 3))
    # M = Rx(α) Ry(β) Rz(γ); R = Mᵀ, written out element by element
    R[..., 0, 0] = cb * cg
    R[..., 1, 0] = -cb * sg
    R[..., 2, 0] = sb
    R[..., 0, 1] = ca * sg + sa * sb * cg
    R[..., 1, 1] = ca * cg - sa * sb * sg
    R[..., 2, 1] = -sa * cb
    R[..., 0, 2] = sa * sg - ca * sb * cg
    R[..., 1, 2] = sa * cg + ca * sb * sg
    R[..., 2, 2] = ca * cb
    return R


def matrix_to_euler(R) -> np.ndarray:
    """``(..., 3, 3)`` rotation matrices → ``(..., 3)`` [pitch, yaw, roll] in radians.

    Uses ``atan2`` on the elements of seed 001 eq. (11), which keeps full relative
    precision down to ``cos β`` of a few ulp: a matrix built by
    :func:`euler_to_matrix` at yaw 89.999° round-trips to ~1e-15 rad.  Within
    ``GIMBAL_EPS`` of |β| = 90° only α ± γ is defined; roll is then set to 0 and the
    whole in-plane rotation assigned to pitch.
    Yaw is in [−90°, 90°]; pitch and roll in (−180°, 180°].
    """
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"matrices must have trailing shape (3, 3), got {R.shape}")
    r11, r21, r31 = R[..., 0, 0], R[..., 1, 0], R[..., 2, 0]
    r32, r33 = R[..., 2, 1], R[..., 2, 2]
    cb = np.hypot(r11, r21)
    beta = np.arctan2(r31, cb)
    alpha = np.arctan2(-r32, r33)
    gamma = np.arctan2(-r21, r11)
    lock = cb < GIMBAL_EPS
    if np.any(lock):
        # β = ±90° (sin β = s): with γ = 0, r12 = s·sin α and r22 = cos α
        s = np.sign(r31)
        alpha = np.where(lock, np.arctan2(s * R[..., 0, 1], R[..., 1, 1]), alpha)
        gamma = np.where(lock, 0.0, gamma)
    return np.stack([alpha, beta, gamma], axis=-1)


def nearest_rotation(M) -> np.ndarray:
    """Project ``(..., 3, 3)`` matrices onto SO(3) in the Frobenius sense (SVD, det +1)."""
    M = np.asarray(M, dtype=float)
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    d = np.where(d == 0, 1.0, d)
    U = U.copy()
    U[..., :, 2] *= d[..., None]
    return U @ Vt


def angle_between(R1, R2) -> np.ndarray:
    """Rotation angle (radians) of ``R1ᵀ R2``, computed stably for small angles."""
    D = np.swapaxes(np.asarray(R1, float), -1, -2) @ np.asarray(R2, float)
    # sin from the skew part, cos from the trace: atan2 is accurate at both ends
    s = 0.5 * np.linalg.norm(np.stack([D[..., 2, 1] - D[..., 1, 2],
                                       D[..., 0, 2] - D[..., 2, 0],
                                       D[..., 1, 0] - D[..., 0, 1]], -1), axis=-1)
    c = 0.5 * (np.trace(D, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(s, c)


def rotvec_to_matrix(w) -> np.ndarray:
    """Rodrigues: ``(..., 3)`` rotation vectors (radians) → ``(..., 3, 3)`` active rotations."""
    w = np.asarray(w, dtype=float)
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    K = np.zeros(w.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -w[..., 2], w[..., 1]
    K[..., 1, 0], K[..., 1, 2] = w[..., 2], -w[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -w[..., 1], w[..., 0]
    small = th < 1e-8
    th_safe = np.where(small, 1.0, th)
    A = np.where(small, 1.0 - th ** 2 / 6.0, np.sin(th_safe) / th_safe)
    B = np.where(small, 0.5 - th ** 2 / 24.0, (1.0 - np.cos(th_safe)) / th_safe ** 2)
    return np.eye(3) + A * K + B * (K @ K)


def matrix_to_rotvec(R) -> np.ndarray:
    """Inverse of :func:`rotvec_to_matrix` (angles in [0, π])."""
    R = np.asarray(R, dtype=float)
    v = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                  R[..., 1, 0] - R[..., 0, 1]], -1)
    s = 0.5 * np.linalg.norm(v, axis=-1)
    c = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    th = np.arctan2(s, c)
    small = s < 1e-8
    f = np.where(small, 0.5 + th ** 2 / 12.0, th / (2.0 * np.where(small, 1.0, np.sin(th))))
    out = v * f[..., None]
    near_pi = (c < -0.99) & (s < 1e-6)
    if np.any(near_pi):
        # θ ≈ π: the skew part vanishes; the axis comes from R + I = 2 a aᵀ
        flatR, flat_out = R.reshape(-1, 3, 3), out.reshape(-1, 3)
        flat_th = np.broadcast_to(th, near_pi.shape).reshape(-1)
        for k in np.flatnonzero(near_pi.reshape(-1)):
            B = 0.5 * (flatR[k] + np.eye(3))
            j = int(np.argmax(np.diag(B)))
            flat_out[k] = B[:, j] / np.sqrt(B[j, j]) * flat_th[k]
        out = flat_out.reshape(out.shape)
    return out
