"""A segment's health while acquiring: the solved fraction of its recent epochs.

The acquisition pipelines (``devices.pipeline``) count, per segment, the epochs where the
segment should see the target (far: line-camera frames whose strobe slot is lit; near:
area-camera frames where LEDs were found) and how many it solved.  A segment that solves
fewer than :data:`core.segmented.chain.MIN_SOLVED` of its last ``window`` such epochs is
in *fault* — what the dashboard shows, with the likely cause (the same rule and wording
as ``posemeter track``'s warning).  Plain data, no Qt.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from core.segmented.chain import MIN_SOLVED

CAUSES = {
    "far": "LED strobe order (outer.json \"strobe\"), a wrong rig.json, or the outer ring "
           "dark / out of the line cameras' fields",
    "near": "LED ids swapped (target.json \"ids\"), a wrong camera file, or the inner ring "
            "dark / out of view",
}


@dataclass(frozen=True)
class SegmentHealth:
    """``segment`` far|near; over the last ``expected`` epochs where it should see the
    target it solved ``solved``; ``fault`` when ``fraction`` < ``MIN_SOLVED`` (with at
    least ``min_epochs`` epochs seen); ``cause`` the likely causes when in fault."""

    segment: str
    solved: int
    expected: int
    fault: bool
    cause: str = ""
    #: its ring dark: the last ``idle_after`` batches held no epoch where it should see
    #: the target (the far segment under the hand-over range, the near one above it);
    #: never in fault meanwhile, whatever its last epochs were
    idle: bool = False

    @property
    def fraction(self) -> float:
        return self.solved / self.expected if self.expected else float("nan")

    def as_dict(self) -> dict:
        return {"segment": self.segment, "solved": self.solved, "expected": self.expected,
                "fraction": self.fraction, "fault": self.fault, "cause": self.cause,
                "idle": self.idle}


class HealthMonitor:
    """Rolling solved fraction of one segment over its last ``window`` epochs."""

    def __init__(self, segment: str, window: int = 200, min_epochs: int = 20,
                 idle_after: int = 10):
        self.segment = segment
        self.window = int(window)
        self.min_epochs = int(min_epochs)
        self.idle_after = int(idle_after)
        self._ok: deque[bool] = deque(maxlen=self.window)
        self._empty = 0                      # batches in a row without an epoch

    def add(self, solved) -> None:
        """One batch: its epochs where the segment should see the target, ``solved`` one
        bool each (none: its ring was dark for the whole batch)."""
        self._ok.extend(bool(s) for s in solved)
        self._empty = self._empty + 1 if len(solved) == 0 else 0

    def health(self) -> SegmentHealth:
        n = len(self._ok)
        k = int(sum(self._ok))
        idle = self._empty >= self.idle_after
        fault = not idle and n >= self.min_epochs and k < MIN_SOLVED * n
        return SegmentHealth(self.segment, k, n, fault, CAUSES[self.segment] if fault else "",
                             idle)
