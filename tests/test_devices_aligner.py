"""The aligner's nearest-frame attachment (bisected, issue 13): the same frame a full
scan picks — the one closest in device time within the tolerance, a tie to the later —
however far the sets lag the nearest device's newest frames."""

import random

from devices.aligner import Aligner
from devices.base import Frame


def _set(a, t):
    return a._make(1, {"A": Frame("A", 1, t, t, "line", None),
                       "B": Frame("B", 1, t, t, "line", None)}, True)


def _reference(frames, t, tol):
    best = None
    for g in frames:                        # oldest first: ">=" lets a later tie win
        d = g.t_device - t
        if abs(d) <= tol and (best is None or abs(d) <= abs(best[1])):
            best = (g, d)
    return best


def test_nearest_matches_a_full_scan():
    rng = random.Random(3)
    a = Aligner(["A", "B"], ["n"], nearest_tol_s=0.1, history=64)
    for _ in range(2000):
        dq = a._recent["n"]
        dq.clear()
        t0 = rng.uniform(0, 10)
        ts = sorted({round(t0 + rng.uniform(-2, 2), 6) for _ in range(rng.randint(0, 80))})
        for i, x in enumerate(ts):
            dq.append(Frame("n", i, x, x, "image", None))
        t = rng.choice(ts) if ts and rng.random() < 0.2 else t0 + rng.uniform(-2.5, 2.5)
        s = _set(a, t)
        ref = _reference(list(dq), t, 0.1)
        if ref is None:
            assert "n" not in s.nearest
        else:
            assert s.nearest["n"] is ref[0] and s.dt["n"] == ref[1]


def test_a_set_lagging_a_whole_history_is_attached_or_not_in_one_step():
    a = Aligner(["A", "B"], ["cam"], nearest_tol_s=0.02, history=64)
    dt = 1 / 64                              # camera frames at 64 fps (exact in binary),
    for k in range(64):                      # 1 s ahead of the set
        t = 101.0 + k * dt
        a._recent["cam"].append(Frame("cam", k, t, t, "image", None))
    assert "cam" not in _set(a, 100.0).nearest           # older than every frame by > tol
    s = _set(a, 101.0 + 10.25 * dt)
    assert s.nearest["cam"].counter == 10 and s.dt["cam"] == -0.25 * dt
    s = _set(a, 101.0 + 10.5 * dt)                        # halfway: the later frame
    assert s.nearest["cam"].counter == 11


class _FullScan(Aligner):
    """The aligner with the full scan of pending sets in every expire (the reference)."""

    def expire(self):
        self._ordered = False
        return super().expire()


def test_expire_prefix_equals_a_full_scan():
    """Boards that lag, drop frames, deliver out of order and go silent: the sets
    emitted (and when) are the same as with a full scan of the pending sets."""
    rng = random.Random(5)
    for _ in range(40):
        a, b = Aligner(["1L", "1R", "2L"], window_s=0.05), _FullScan(["1L", "1R", "2L"],
                                                                       window_s=0.05)
        lag = {n: rng.randint(0, 30) for n in a.sync}
        silent = rng.choice([None, "2L"])
        frames = []
        for c in range(400):
            for n in a.sync:
                if rng.random() < 0.03 or (n == silent and c > 200):
                    continue                      # lost, or the board went silent
                frames.append((c + lag[n] + rng.random() * 3, Frame(n, c, c / 2000, c / 2000,
                                                                      "line", None)))
        frames.sort(key=lambda x: x[0])          # arrival order: lags and jitter
        got, ref = [], []
        for k in range(0, len(frames), 17):      # dispatches of 17 frames
            batch = [f for _, f in frames[k:k + 17]]
            for al, out in ((a, got), (b, ref)):
                out += [(s.counter, s.complete) for s in al.feed(batch)]
                out += [(s.counter, s.complete, "x") for s in al.expire()]
        assert got == ref
