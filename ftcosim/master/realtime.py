"""Real-time pacing: communication points held back to the wall clock.

With a real-time factor ``f``, point ``t_j`` is due ``(t_j - t0) / f`` seconds of wall
time after the run's first step started (``f = 1``: as fast as physical time, ``f = 10``:
ten times faster, ``f = 0.5``: half speed). A point computed before it is due waits until
then; one computed after it is *late* by the difference (a missed deadline). Nothing is
skipped or dropped to catch up: a late point is simply late, and the next ones are due at
their own times, so one slow step does not shift the rest of the run.

What it cannot guarantee: on a general-purpose OS the process can be descheduled at any
moment, ``time.sleep`` wakes up 50-100 us late or more on a loaded machine, and the FMUs'
own time per step is not bounded by anything. The statistics (:meth:`Pacer.statistics`,
in the run's JSON under ``real_time``) say how late points were; a hardware-in-the-loop
set-up needs a real-time kernel and CPU isolation for hard guarantees.
"""
from __future__ import annotations

import bisect
import math
import time
from typing import Any

__all__ = ["Pacer", "check_factor"]

#: Longest single sleep: a stop request (Ctrl-C) is looked at at least this often.
SLICE = 0.1


def check_factor(factor: Any) -> float:
    """The real-time factor as a float, or ValueError saying the rule."""
    if isinstance(factor, bool) or not isinstance(factor, int | float) \
            or not math.isfinite(factor) or factor <= 0:
        raise ValueError(f"real-time factor {factor!r} must be a finite number > 0 "
                         f"(1 = wall-clock speed, 10 = ten times faster)")
    return float(factor)


class Pacer:
    """Holds each communication point back until its wall-clock time."""

    def __init__(self, factor: float, stop: Any = None,
                 clock: Any = time.perf_counter, sleep: Any = time.sleep):
        self.factor = check_factor(factor)
        self.stop = stop
        """A :class:`~ftcosim.master.interrupts.StopFlag`: a stop request ends a wait."""
        self._clock, self._sleep = clock, sleep
        self.t0 = 0.0
        self.wall0: float | None = None
        self.points = 0
        self.late: list[float] = []
        """Lateness [s] of every late point, kept sorted (on-time points are not kept)."""

    def start(self, t0: float) -> None:
        """The first step starts now, from simulation time ``t0``."""
        self.t0 = t0
        self.wall0 = self._clock()

    def wait(self, t: float) -> None:
        """Point ``t`` is computed: wait until it is due, or note how late it is."""
        if self.wall0 is None:
            self.start(self.t0)
        self.points += 1
        due = self.wall0 + (t - self.t0) / self.factor  # type: ignore[operator]
        now = self._clock()
        if now > due:
            bisect.insort(self.late, now - due)
            return
        while now < due and not (self.stop is not None and self.stop.signum):
            self._sleep(min(SLICE, due - now))
            now = self._clock()

    def statistics(self) -> dict[str, Any]:
        """What the run's JSON reports: the factor, points, misses, max and p99 lateness."""
        n, late = self.points, self.late
        return {"factor": self.factor, "points": n, "missed_deadlines": len(late),
                "max_lateness_s": late[-1] if late else 0.0,
                "p99_lateness_s": _percentile(late, n, 0.99)}


def _percentile(late: list[float], n: int, q: float) -> float:
    """The q-quantile (nearest rank) of n values of which all but the sorted ``late`` are 0."""
    if n == 0:
        return 0.0
    rank = math.ceil(q * n)  # 1-based rank of the quantile among all n values
    zeros = n - len(late)
    return 0.0 if rank <= zeros else late[rank - zeros - 1]
