"""``Attitude`` and ``Pose``: frozen values for the project's Euler angles and poses.

An :class:`Attitude` holds ``(..., 3)`` Euler angles ``pitch, yaw, roll`` in radians in the
project's convention (:mod:`core.geometry.rotation`: ``R = (Rx(α) Ry(β) Rz(γ))ᵀ``, the
matrix maps reference coordinates into the moving frame).  Like
``scipy.spatial.transform.Rotation`` it is one object for one or many attitudes
(``len``, indexing, boolean masks), built from and turned into matrices with the
functions of :mod:`core.geometry.rotation`.  :class:`Pose` adds the position ``t_mm``.

Files and sessions keep their columns: :meth:`Attitude.columns` gives the
``{"pitch", "yaw", "roll"}`` mapping that tables, session groups and reports use
(radians, or degrees with ``degrees=True``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from core.geometry.rotation import euler_to_matrix, matrix_to_euler

#: the Euler angles in file order
AXES = ("pitch", "yaw", "roll")


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Attitude:
    """Euler angles ``euler`` ``(..., 3)`` rad: pitch, yaw, roll (NaN: not measured)."""

    euler: np.ndarray

    def __post_init__(self) -> None:
        e = _frozen(self.euler)
        if e.shape[-1:] != (3,):
            raise ValueError(f"Euler angles need a last axis of 3 (pitch, yaw, roll), not "
                             f"shape {e.shape}")
        object.__setattr__(self, "euler", e)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_matrix(cls, R) -> Attitude:
        """From rotation matrices ``(..., 3, 3)`` (reference → moving frame)."""
        return cls(matrix_to_euler(R))

    @classmethod
    def from_euler(cls, pitch, yaw, roll, degrees: bool = False) -> Attitude:
        """From the three angles (arrays broadcast together), radians unless ``degrees``."""
        e = np.stack(np.broadcast_arrays(*(np.asarray(a, float) for a in (pitch, yaw, roll))), -1)
        return cls(np.deg2rad(e) if degrees else e)

    @classmethod
    def from_columns(cls, cols: Mapping, degrees: bool = False) -> Attitude:
        """From a table or session group with ``pitch``, ``yaw``, ``roll`` columns."""
        return cls.from_euler(*(cols[k] for k in AXES), degrees=degrees)

    # ------------------------------------------------------------------ views
    def as_matrix(self) -> np.ndarray:
        """Rotation matrices ``(..., 3, 3)`` (reference → moving frame)."""
        return euler_to_matrix(self.euler)

    @property
    def pitch(self) -> np.ndarray:
        return self.euler[..., 0]

    @property
    def yaw(self) -> np.ndarray:
        return self.euler[..., 1]

    @property
    def roll(self) -> np.ndarray:
        return self.euler[..., 2]

    @property
    def degrees(self) -> np.ndarray:
        """The angles ``(..., 3)`` in degrees."""
        return np.rad2deg(self.euler)

    def columns(self, degrees: bool = False, prefix: str = "") -> dict[str, np.ndarray]:
        """``{prefix+"pitch": ..., prefix+"yaw": ..., prefix+"roll": ...}`` (rad, or degrees)."""
        e = self.degrees if degrees else self.euler
        return {prefix + k: e[..., i] for i, k in enumerate(AXES)}

    # ------------------------------------------------------------------ sequence
    def __len__(self) -> int:
        if self.euler.ndim == 1:
            raise TypeError("a single attitude has no length")
        return len(self.euler)

    def __getitem__(self, index) -> Attitude:
        if self.euler.ndim == 1:
            raise TypeError("a single attitude cannot be indexed")
        return Attitude(self.euler[index])

    @property
    def single(self) -> bool:
        return self.euler.ndim == 1


@dataclass(frozen=True, eq=False)
class Pose:
    """Position ``t_mm`` ``(..., 3)`` (mm) and :class:`Attitude` of a rigid body."""

    t_mm: np.ndarray
    attitude: Attitude

    def __post_init__(self) -> None:
        t = _frozen(self.t_mm)
        if t.shape != self.attitude.euler.shape:
            raise ValueError(f"position shape {t.shape} and attitude shape "
                             f"{self.attitude.euler.shape} differ")
        object.__setattr__(self, "t_mm", t)

    @classmethod
    def from_matrix(cls, R, t_mm) -> Pose:
        return cls(t_mm, Attitude.from_matrix(R))

    def columns(self, degrees: bool = False) -> dict[str, np.ndarray]:
        """``X, Y, Z`` (mm) and ``pitch, yaw, roll`` (rad, or degrees)."""
        t = self.t_mm
        return {"X": t[..., 0], "Y": t[..., 1], "Z": t[..., 2], **self.attitude.columns(degrees)}

    def __len__(self) -> int:
        return len(self.attitude)

    def __getitem__(self, index) -> Pose:
        return Pose(self.t_mm[index], self.attitude[index])
