"""Validated, unit-carrying device parameters.

A driver declares its parameters once as a tuple of :class:`Param` (name, unit,
default, range or choices); :class:`Params` holds the current values and checks
every change, raising :class:`core.io.errors.InputError` with what is wrong and what
is allowed.  Units are part of the name's documentation (``exposure_us`` is in
microseconds, ``line_rate_hz`` in hertz) and of ``describe()``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

from core.io.errors import InputError


@dataclass(frozen=True)
class Param:
    """One parameter: ``kind`` is ``float``, ``int``, ``str`` or ``bool``.

    ``lo``/``hi`` bound numbers (inclusive); ``choices`` lists the allowed values
    of a string or number; ``optional`` allows ``None`` (meaning "leave the
    device's own setting").
    """

    name: str
    unit: str
    default: Any
    kind: type = float
    lo: float | None = None
    hi: float | None = None
    choices: tuple = ()
    optional: bool = False
    doc: str = ""

    def validate(self, value: Any, where: str = "") -> Any:
        label = f"{where}.{self.name}" if where else self.name
        if value is None:
            if self.optional:
                return None
            raise InputError(f"{label} is required ({self._allowed()})")
        if self.kind is bool:
            if not isinstance(value, bool):
                raise InputError(f"{label} must be true or false, got {value!r}")
            return value
        if self.kind in (int, float):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise InputError(f"{label} must be a number in {self.unit or 'no unit'} "
                                 f"({self._allowed()}), got {value!r}")
            if self.kind is int:
                if float(value) != int(value):
                    raise InputError(f"{label} must be a whole number ({self._allowed()}), "
                                     f"got {value!r}")
                value = int(value)
            else:
                value = float(value)
                if not math.isfinite(value):
                    raise InputError(f"{label} must be finite ({self._allowed()}), got {value!r}")
            if (self.lo is not None and value < self.lo) or (self.hi is not None and value > self.hi):
                raise InputError(f"{label} = {value:g} {self.unit} is out of range; "
                                 f"{self._allowed()}")
        elif self.kind is str:
            if not isinstance(value, str):
                raise InputError(f"{label} must be a string ({self._allowed()}), got {value!r}")
        if self.choices and value not in self.choices:
            raise InputError(f"{label} = {value!r} is not allowed; {self._allowed()}")
        return value

    def _allowed(self) -> str:
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.lo is not None or self.hi is not None:
            lo = "-inf" if self.lo is None else f"{self.lo:g}"
            hi = "inf" if self.hi is None else f"{self.hi:g}"
            return f"allowed {lo} to {hi} {self.unit}".rstrip()
        return f"a {self.kind.__name__}"


class Params:
    """Current values of a driver's parameters, validated on every change."""

    def __init__(self, spec: Iterable[Param], values: Mapping[str, Any] | None = None,
                 where: str = ""):
        self.spec = {p.name: p for p in spec}
        self.where = where
        self._values = {name: p.default for name, p in self.spec.items()}
        if values:
            self.update(values)

    def update(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """Validate every value first, then apply all (all or nothing); returns them."""
        unknown = sorted(set(values) - set(self.spec))
        if unknown:
            raise InputError(f"{self.where + ': ' if self.where else ''}unknown parameter "
                             f"{unknown[0]!r}; known: {', '.join(sorted(self.spec))}")
        checked = {k: self.spec[k].validate(v, self.where) for k, v in values.items()}
        self._values.update(checked)
        return checked

    def __getitem__(self, name: str) -> Any:
        return self._values[name]

    def __contains__(self, name: str) -> bool:
        return name in self._values

    def as_dict(self) -> dict[str, Any]:
        return dict(self._values)

    def describe(self) -> list[dict[str, Any]]:
        """Name, unit, value, default and allowed range of every parameter (for a GUI form)."""
        return [{"name": p.name, "unit": p.unit, "value": self._values[p.name],
                 "default": p.default, "lo": p.lo, "hi": p.hi, "choices": list(p.choices),
                 "doc": p.doc} for p in self.spec.values()]
