"""Is the controller keeping up? A rolling verdict over the last control periods, for the coordinator.

In real time every control period should produce one tick whose commands go out on time. A tick
can miss in three ways: it never ran (the timer fired late and the period was skipped), it
finished too late and was withheld, or it ran out of time and cut its optional work short (the
braking QP that certifies a new plan: the verified backup went out instead). None of them is
unsafe -- the drones fly their last certified plan -- but a controller that misses often is not
steering the swarm any more, and on a machine shared with other work that is what the user must
be told. :class:`LoadMonitor` counts the misses over the last ``window`` periods and calls the
controller *overloaded* while more than ``fraction`` of them missed.
"""

from __future__ import annotations

from collections import deque

import numpy as np

__all__ = ['LoadMonitor', 'OVERLOAD_WINDOW', 'OVERLOAD_FRACTION']

OVERLOAD_WINDOW = 20
"""Control periods the verdict looks back over (2 s at 10 Hz)."""

OVERLOAD_FRACTION = 0.1
"""More than this fraction of them missed: overloaded."""


class LoadMonitor:
    """Rolling count of missed control periods (module docstring).

    Parameters
    ----------
    period_s : float
        The control period [s] (for the message).
    window, fraction :
        :data:`OVERLOAD_WINDOW`, :data:`OVERLOAD_FRACTION`.
    """

    def __init__(self, period_s: float, window: int = OVERLOAD_WINDOW, fraction: float = OVERLOAD_FRACTION):
        self.period_s, self.window, self.fraction = float(period_s), int(window), float(fraction)
        self.slots: deque = deque(maxlen=self.window)     # per period: (missed, why) -- why in skipped/withheld/cut
        self.solve_s: deque = deque(maxlen=self.window)
        self.last_index: int | None = None
        self.overloaded = False
        self.periods_missed = 0

    def record(self, index: int, withheld: bool, cut_short: bool, solve_s: float) -> str | None:
        """A tick of control period ``index`` ran: it was ``withheld`` (too late to publish) or ``cut_short`` (its
        deadline stopped optional work), its solve took ``solve_s`` [s]. Periods skipped since the last tick count
        as missed. Returns ``'overloaded'`` or ``'recovered'`` when the verdict changes, else None.
        """
        if self.last_index is not None and index > self.last_index + 1:
            for _ in range(min(index - self.last_index - 1, self.window)):
                self.slots.append('skipped')
            self.periods_missed += index - self.last_index - 1
        if self.last_index is None or index > self.last_index:
            self.last_index = index
        why = 'withheld' if withheld else ('cut' if cut_short else None)
        self.slots.append(why)
        self.periods_missed += why is not None
        self.solve_s.append(float(solve_s))
        now = len(self.slots) >= min(self.window, 5) and self.missed_fraction() > self.fraction
        if now == self.overloaded:
            return None
        self.overloaded = now
        return 'overloaded' if now else 'recovered'

    def missed_fraction(self) -> float:
        """Fraction of the last periods that missed."""
        return sum(s is not None for s in self.slots) / max(len(self.slots), 1)

    def message(self) -> str:
        """One line: how many of the last periods missed, how, and the solve times against the period."""
        kinds = {k: sum(s == k for s in self.slots) for k in ('skipped', 'withheld', 'cut')}
        p95 = float(np.percentile(list(self.solve_s), 95)) if self.solve_s else 0.0
        missed = sum(kinds.values())
        return (f'{missed} of the last {len(self.slots)} control periods missed ({kinds["skipped"]} skipped, '
                f'{kinds["withheld"]} withheld, {kinds["cut"]} cut short); solve p95 {p95 * 1e3:.0f} ms of a '
                f'{self.period_s * 1e3:.0f} ms period')
