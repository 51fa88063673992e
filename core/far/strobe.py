"""Telling the outer LEDs apart by their strobe phase (seed 001 §3.1).

The target's controller lights one outer LED per camera frame in a fixed cycle,
the *pattern* (LED index per slot, ``-1`` for a slot with every LED dark).  The
slot of a frame is ``(counter − offset) mod period`` where ``counter`` is the
camera's frame counter (gaps from dropped frames do not matter).  The dark slot
is the synchronisation mark: under the right offset it is never lit.

* A missing or occluded LED costs only its own frames: its slot is simply unlit.
* A **phase slip** (controller and camera counters out of step) shows as a lit
  frame in the expected dark slot.  The frames since the last confirmed dark slot
  are then labelled unknown, the slip is reported, and the phase is found again
  from the next complete double cycle (two cycles with every LED lit: the only
  unlit slot is then the dark one, beyond doubt); no frame is labelled unless it
  lies between two confirmed dark slots of the same offset.  Without a given
  ``offset`` the first lock needs such a double cycle too (with an LED dead from
  the start, give the offset).

While an LED is occluded, a slip that moves the dark slot onto that LED's slot
cannot be seen from timing alone.  Given the peak positions ``u``, each LED's
track must also be continuous: a label whose image jumps by a sizeable fraction of
the ring's image is such a slip; labels are dropped from the last complete double
cycle before the jump until the next one; after a long occlusion (the LED's own
motion unknown) a label whose image sits on another LED's track at that moment is
such a slip too.  The same check catches a one-frame
glitch that misses the dark slot.  ``docs/far_segment.md`` discusses the cases.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

DEFAULT_PATTERN = (0, 1, 2, 3, -1)


@dataclass(frozen=True, eq=False)
class StrobeResult:
    """``led`` ``(F,)``: LED index of each frame, −1 for dark or unknown frames;
    ``offset`` ``(F,)`` the phase offset in force (−1 where unknown); ``slips``:
    ``(frame index, old offset, new offset)`` for every detected slip (new = −1 when
    no consistent offset could be found afterwards); ``unknown`` lit frames that
    could not be labelled."""

    led: np.ndarray
    offset: np.ndarray
    slips: list[tuple[int, int, int]] = field(default_factory=list)
    unknown: int = 0


def _check_pattern(pattern) -> np.ndarray:
    p = np.asarray(pattern, dtype=int)
    if p.ndim != 1 or len(p) < 2:
        raise ValueError("the strobe pattern needs at least two slots")
    if not np.any(p == -1):
        raise ValueError("the strobe pattern needs a dark slot (-1) to detect phase slips")
    return p


def estimate_offset(counter, lit, pattern) -> int | None:
    """The unique offset under which no lit frame falls in a dark slot and at least
    one dark slot is seen unlit; None when there is none or more than one."""
    p = _check_pattern(pattern)
    c = np.asarray(counter, dtype=np.int64)
    lit = np.asarray(lit, dtype=bool)
    P = len(p)
    good = []
    for o in range(P):
        dark = p[(c - o) % P] == -1
        if not np.any(lit & dark) and np.any(~lit & dark):
            good.append(o)
    return good[0] if len(good) == 1 else None


def identify(counter, lit, pattern=DEFAULT_PATTERN, offset: int | None = None,
             window_cycles: int = 3, u=None, jump_fraction: float = 0.15) -> StrobeResult:
    """Label each frame with its LED (see the module docstring).

    ``counter`` ``(F,)`` increasing frame counters; ``lit`` ``(F,)`` whether a peak
    was found in the frame; ``offset`` the known phase (estimated from the first
    frames when None); ``window_cycles`` how many cycles after a slip are used to
    find the new phase.  ``u`` ``(F,)`` or ``(F, C)`` (optional) the peak positions
    (of one camera, or of the ``C`` synchronised cameras that share this counter and
    strobe, NaN where a camera saw nothing; then ``lit`` is "seen by any"): each LED's
    track must then be continuous — a label whose ``u`` jumps by more than
    ``jump_fraction`` of the spread of the LEDs' images in its cycle (and 4× its
    usual motion per cycle) is a slip that timing could not see (while an LED is
    occluded); labels are dropped from the last complete cycle (every LED lit)
    before the jump until the next complete cycle fixes the phase again.
    """
    res = _identify_timing(counter, lit, pattern, offset, window_cycles)
    if u is None:
        return res
    return _check_continuity(np.asarray(counter, np.int64), np.asarray(lit, bool),
                             np.asarray(u, float), _check_pattern(pattern), res,
                             window_cycles, jump_fraction)


def _first_jump(c, led, u, P, jump_fraction) -> tuple[int, int] | None:
    """``(frame, unsafe_from)`` of the first jump of some LED's ``u`` track (one
    camera), or None.  Between two close samples either one may carry the wrong
    label (a lock fooled by a slip next to an occlusion labels the *earlier* one
    wrongly), so labels are unsafe from the earlier; across a long gap the later one
    is the suspect."""
    lab = np.flatnonzero((led >= 0) & np.isfinite(u))
    if lab.size < 2:
        return None
    # spread of the LED images per cycle (a scale for "a different LED")
    cyc = c // P
    spread = np.zeros(len(c))
    for k in np.unique(cyc[lab]):
        m = lab[cyc[lab] == k]
        spread[m] = np.ptp(u[m]) if m.size > 1 else 0.0
    first_bad = None
    for k in np.unique(led[lab]):
        idx = lab[led[lab] == k]
        close = np.diff(c[idx]) <= 2 * P
        jump = np.abs(np.diff(u[idx]))
        motion = np.median(jump[close]) if close.any() else 0.0
        scale = np.maximum(spread[idx[1:]], spread[idx[:-1]])
        big = (scale > 0) & (jump > jump_fraction * scale) & (jump > 4.0 * motion)
        bad = close & big
        # across a long gap (the LED occluded) the track's own motion is unknown, but a
        # label whose u sits on another LED's track of the same moment is that LED
        for i in np.flatnonzero(~close & big):
            j = idx[i + 1]
            near = lab[(led[lab] != k) & (np.abs(c[lab] - c[j]) <= 2 * P) & (lab != j)]
            tol = 0.5 * jump_fraction * scale[i] + 4.0 * motion
            if near.size and np.any(np.abs(u[near] - u[j]) <= tol):
                bad[i] = True
        bad = np.flatnonzero(bad)
        if bad.size:
            i = int(bad[0])
            hit = (int(idx[i + 1]), int(idx[i] if close[i] else idx[i + 1]))
            first_bad = hit if first_bad is None else min(first_bad, hit)
    return first_bad


def _check_continuity(c, lit, u, p, res, window_cycles, jump_fraction) -> StrobeResult:
    """Drop labels after a jump of an LED's ``u`` track and relock on a full cycle."""
    P = len(p)
    led = res.led
    cols = u.reshape(len(c), -1)
    jumps = [_first_jump(c, led, cols[:, k], P, jump_fraction) for k in range(cols.shape[1])]
    jumps = [j for j in jumps if j is not None]
    if not jumps:
        return res
    first_bad = min(j[0] for j in jumps)
    unsafe = min(j[1] for j in jumps)
    # the slip happened after the last complete cycle before the suspect label (a
    # "complete" cycle can itself straddle a slip next to an occlusion, which is why
    # the earlier label of a close pair counts as suspect); labels since then are unsafe
    full = _full_cycles(c, lit, P)
    before = full[full + P <= unsafe]
    start = int(before[-1]) + P if before.size else 0
    dark = int(np.flatnonzero(p == -1)[0])
    led = led.copy()
    off = res.offset.copy()
    # timing slips after `start` are re-derived below (or superseded by this one)
    slips = [x for x in res.slips if x[0] < start] + [(first_bad, int(res.offset[first_bad]), -1)]
    after = full[full >= first_bad]
    relock = None
    if after.size:
        i = int(after[0])
        j = i + int(np.flatnonzero(~lit[i:i + P])[0])
        relock = (i, int((c[j] - dark) % P))
    if relock is None:
        led[start:] = -1
        off[start:] = -1
        return StrobeResult(led, off, sorted(slips), int(np.sum(lit & (led < 0))))
    i0, o = relock
    rest = identify(c[i0:], lit[i0:], p, o, window_cycles, u[i0:], jump_fraction)
    led[start:i0] = -1
    off[start:i0] = -1
    led[i0:] = rest.led
    off[i0:] = rest.offset
    slips[-1] = (first_bad, slips[-1][1], o)
    slips += [(f + i0, a, b) for f, a, b in rest.slips]
    # a timing slip found later in the dropped stretch is superseded by this one
    slips = sorted(set(slips))
    return StrobeResult(led, off, slips, int(np.sum(lit & (led < 0))))


def _full_cycles(c, lit, P) -> np.ndarray:
    """Starts ``i`` of complete cycles that fix the phase beyond doubt: the ``2P``
    consecutive counters from ``i`` hold exactly one unlit frame in each half, at the
    same place (one unlit frame per ``P`` alone can straddle a slip)."""
    n = len(c) - 2 * P + 1
    if n <= 0:
        return np.zeros(0, int)
    unlit = np.concatenate([[0], np.cumsum(~lit)])
    one = (unlit[P:] - unlit[:-P]) == 1                    # window [i, i+P) has one
    contiguous = (c[2 * P - 1:2 * P - 1 + n] - c[:n]) == 2 * P - 1
    first = np.array([np.argmax(~lit[i:i + P]) for i in range(n)]) if n else np.zeros(0, int)
    second = np.array([np.argmax(~lit[i + P:i + 2 * P]) for i in range(n)])
    ok = contiguous & one[:n] & one[P:P + n] & (first == second)
    return np.flatnonzero(ok)


def _identify_timing(counter, lit, pattern, offset, window_cycles) -> StrobeResult:
    """Labels from the timing (dark sync slot) alone."""
    p = _check_pattern(pattern)
    P = len(p)
    c = np.asarray(counter, dtype=np.int64)
    lit = np.asarray(lit, dtype=bool)
    F = len(c)
    if F and np.any(np.diff(c) <= 0):
        raise ValueError("frame counters must increase")
    off = np.full(F, -1, dtype=int)
    slips: list[tuple[int, int, int]] = []

    dark_slot = int(np.flatnonzero(p == -1)[0])

    def find(start):
        """The phase from the first complete double cycle at or after ``start``:
        ``(offset, index it holds from)``, or ``(None, F)``.  Nothing weaker is
        trusted: with an LED dark, several offsets fit the timing, and a window
        that straddles a slip can single out a wrong one."""
        full = _full_cycles(c[start:], lit[start:], P)
        if not full.size:
            return None, F
        i0 = start + int(full[0])
        j = i0 + int(np.argmax(~lit[i0:i0 + P]))
        return int((c[j] - dark_slot) % P), i0

    if offset is not None:
        i, cur = 0, int(offset) % P
    else:
        cur, i = find(0)
    while i < F and cur is not None:
        dark = p[(c[i:] - cur) % P] == -1
        bad = np.flatnonzero(lit[i:] & dark)
        stop = F if not bad.size else i + int(bad[0])
        off[i:stop] = cur
        if stop == F:
            break
        new, i_new = find(stop)
        slips.append((int(stop), int(cur), -1 if new is None else int(new)))
        i, cur = i_new, new
    # keep only frames bracketed by confirmed (unlit) dark slots of the same offset
    led = np.full(F, -1, dtype=int)
    slot = np.where(off >= 0, (c - np.maximum(off, 0)) % P, 0)
    confirmed_dark = (off >= 0) & (p[slot] == -1) & ~lit
    seg_id = np.concatenate([[0], np.cumsum(off[1:] != off[:-1])]) if F else np.zeros(0, int)
    for s in np.unique(seg_id):
        m = np.flatnonzero((seg_id == s) & confirmed_dark)
        if off[seg_id == s][0] < 0 or m.size < 2:
            continue
        inner = np.arange(m[0] + 1, m[-1])
        inner = inner[lit[inner]]
        led[inner] = p[slot[inner]]
    unknown = int(np.sum(lit & (led < 0)))
    return StrobeResult(led, off, slips, unknown)


def ring_centre(points, led, n_leds: int = 4) -> np.ndarray | None:
    """Centre ``(3,)`` mm of the outer ring from strobed LED positions ``points`` (M, 3)
    labelled ``led`` (M,) (0 … n_leds−1): the mean of the LEDs' mean positions (the
    ring is symmetric about its centre, seed 001 §2).  ``None`` unless every LED of
    the ring is present."""
    P = np.asarray(points, float)
    led = np.asarray(led)
    present = np.unique(led)
    if len(present) < n_leds:
        return None
    return np.mean([P[led == k].mean(0) for k in present], axis=0)
