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

    @property
    def fraction(self) -> float:
        return self.solved / self.expected if self.expected else float("nan")

    def as_dict(self) -> dict:
        return {"segment": self.segment, "solved": self.solved, "expected": self.expected,
                "fraction": self.fraction, "fault": self.fault, "cause": self.cause}


class HealthMonitor:
    """Rolling solved fraction of one segment over its last ``window`` epochs."""

    def __init__(self, segment: str, window: int = 200, min_epochs: int = 20):
        self.segment = segment
        self.window = int(window)
        self.min_epochs = int(min_epochs)
        self._ok: deque[bool] = deque(maxlen=self.window)

    def add(self, solved) -> None:
        """Epochs where the segment should see the target: ``solved`` one bool each."""
        self._ok.extend(bool(s) for s in solved)

    def health(self) -> SegmentHealth:
        n = len(self._ok)
        k = int(sum(self._ok))
        fault = n >= self.min_epochs and k < MIN_SOLVED * n
        return SegmentHealth(self.segment, k, n, fault, CAUSES[self.segment] if fault else "")
