"""Real-time timing of the coordinator's commands, and ROS time from the /clock messages.

Plain Python (no ROS): the coordinator node converts messages and clocks at its boundary and
asks :class:`CommandTiming` every timing question of a real-time tick, and
:class:`ClockEstimate` what ROS time it is in the middle of a long callback.

Units. Durations are seconds [s] of ROS time, as the node's parameters give them, unless the
name ends in ``_ns``. Instants of ROS time that are compared (a tick's stamp and effective
time, the time now, /clock samples) and the system times of /clock samples (DDS source
timestamps) are integer nanoseconds [ns]: near the wall-clock epoch (1.8e9 s, ROS time without
``use_sim_time``) a float second has a resolution of about 240 ns.

The stamps a tick publishes are computed as the coordinator has always stamped them: the
float tick time ``k dt`` (plus the float lead) rounded to the nanosecond, which drones on
their own float grid of ``k dt`` expect; exact grid nanoseconds would differ by up to 256 ns
near the epoch and make a drone there see a command for its current step as late.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

__all__ = ['DELIVERY_WALL_S', 'PUBLISH_RESERVE', 'TICK_TOLERANCE', 'CLOCK_WINDOW_S', 's_to_ns', 'Tick', 'CommandTiming',
           'ClockEstimate']

DELIVERY_WALL_S = 0.025
"""Real time: the wall time [s] the default publish margin leaves at least for commands to reach the drones."""

PUBLISH_RESERVE = 0.15
"""Real time: the part of a control period kept for publishing a tick's commands after the solve."""

TICK_TOLERANCE = 1e-6
"""A time this many control periods short of a grid point k dt already belongs to tick k."""

CLOCK_WINDOW_S = 5.0
"""The clock's rate is fitted over the /clock samples of the last this many seconds [s of system time]."""


def s_to_ns(t: float) -> int:
    """Seconds -> integer nanoseconds, rounded to the nearest (as ROS stamps are made)."""
    return int(round(t * 1e9))


@dataclass(frozen=True)
class Tick:
    """One control tick: when it is, and when its commands take effect.

    The float times are those the statistics report and the controller predicts to; the
    integer ones are what is stamped and compared.
    """

    t_s: float
    """The tick's ROS time [s]: k dt (lock-step: the /clock time)."""
    stamp_ns: int
    """The tick's stamp [ns of ROS time]."""
    effective_s: float
    """When its commands take effect [s of ROS time]: ``t_s`` plus the command lead."""
    effective_ns: int
    """The commands' stamp [ns of ROS time]."""
    index: int | None = None
    """k (real time); None in lock-step, where the tick is the clock's."""


class CommandTiming:
    """The coordinator's real-time timing policy: command lead, publish margin, solve deadline.

    A real-time tick k at ROS time k dt stamps its commands to take effect ``lead_s`` later
    (default two control periods: one to solve, one to deliver). A tick that finishes less
    than the publish margin before then is withheld (every drone carries on along the
    previous certified plan, together). The margin is the ``publish_margin_s`` parameter, or
    by default half a period but at least :data:`DELIVERY_WALL_S` of wall time at the clock's
    rate, always a quarter period short of the lead. When drones report commands that
    reached them late, the lead grows by one period at a time up to ``max_command_lead_s``,
    and the margin grows with it and is fixed from then on. In lock-step there is no lead,
    no margin and no deadline.

    Parameters
    ----------
    dt : float
        Control period [s].
    lockstep : bool
        Lock-step: commands take effect at the tick itself.
    command_lead_s, publish_margin_s, max_command_lead_s : float
        The node's parameters [s]; negative: the defaults (two periods, see above, five periods).

    Raises
    ------
    ValueError
        In real time, when the publish margin is not below the lead (no tick could be published).
    """

    def __init__(self, dt: float, *, lockstep: bool = False, command_lead_s: float = -1.0, publish_margin_s: float = -1.0,
                 max_command_lead_s: float = -1.0):
        self.dt = float(dt)
        self.lead_s = 0.0 if lockstep else (2 * self.dt if command_lead_s < 0 else command_lead_s)
        """The command lead in force [s]."""
        self.margin_fixed = publish_margin_s >= 0
        """Whether the margin is a fixed value (the parameter, or grown) rather than the rate-dependent default."""
        self.publish_margin_s = publish_margin_s if self.margin_fixed else 0.5 * self.dt
        """The fixed margin, or the default's lower bound of half a period [s]."""
        self.max_lead_s = max(self.lead_s, 5 * self.dt if max_command_lead_s < 0 else max_command_lead_s)
        """The longest lead the growth may reach [s]."""
        self.drone_late: dict[str, int] = {}
        """Late commands each drone reported, by its diagnostics status name."""
        if not lockstep and self.publish_margin_s >= self.lead_s:
            raise ValueError(f"parameter 'publish_margin_s' = {self.publish_margin_s:g}: must be below the command lead "
                             f"({self.lead_s:g} s), or no tick could ever be published")
        # dt = p / q, the period as written (its shortest decimal: 0.1 s exactly, not the binary float's
        # 0.1000000000000000055, whose multiples drift 94 ns off the 100 ms grid by 1.7e9 s)
        p, q = Fraction(repr(self.dt)).as_integer_ratio()
        self._tick_num, self._tick_den, self._tick_off = q * 10**6, p * 10**15, p * 10**9

    # -- ticks -----------------------------------------------------------------------------------------
    def tick_index(self, now_ns: int) -> int:
        """The tick of ROS time ``now_ns`` [ns]: floor(now / dt + :data:`TICK_TOLERANCE`), in exact arithmetic
        (dt as written: 0.1 s is exactly 100 ms).
        """
        return (now_ns * self._tick_num + self._tick_off) // self._tick_den

    def tick(self, k: int) -> Tick:
        """Real-time tick k, at ROS time k dt."""
        return self.tick_at(k * self.dt, k)

    def tick_at(self, t_s: float, index: int | None = None) -> Tick:
        """The tick at ROS time ``t_s`` [s] (lock-step: the /clock time)."""
        effective_s = t_s + self.lead_s
        return Tick(t_s=t_s, stamp_ns=s_to_ns(t_s), effective_s=effective_s, effective_ns=s_to_ns(effective_s), index=index)

    # -- margin, deadline, withholding ---------------------------------------------------------------------
    def margin_s(self, rate: float = 1.0) -> float:
        """The publish margin in force [s of ROS time] at the clock's ``rate`` [ROS s per wall s].

        The fixed value as it is; by default half a control period but at least
        :data:`DELIVERY_WALL_S` of wall time at the clock's rate (delivery to the drones takes
        wall time: at 4x real time half a period is 12.5 ms, which separate processes on a
        loaded machine miss), and always a quarter period short of the command lead.
        """
        if self.margin_fixed:
            return self.publish_margin_s
        return min(max(self.publish_margin_s, DELIVERY_WALL_S * rate), self.lead_s - 0.25 * self.dt)

    def publish_by_ns(self, tick: Tick, rate: float = 1.0) -> int:
        """The last ROS time [ns] at which the tick's commands may still be published."""
        return tick.effective_ns - s_to_ns(self.margin_s(rate))

    def solve_deadline(self, tick: Tick, now_ns: int, perf_now: float, rate: float = 1.0) -> float | None:
        """When the tick's optional work (the braking QP that certifies a new plan) must stop, as an
        instant of ``time.perf_counter`` [s]; None without a lead (lock-step: no deadline).

        The earlier of the commands' publication deadline and the next tick's slot (a tick that
        overruns its period makes the timer skip the next one), less :data:`PUBLISH_RESERVE` of a
        period for publishing, converted from ROS time to wall time at the clock's ``rate``.

        Parameters
        ----------
        tick : Tick
            The tick being solved.
        now_ns : int
            ROS time now [ns].
        perf_now : float
            ``time.perf_counter()`` now [s].
        rate : float
            The clock's rate [ROS s per wall s].
        """
        if self.lead_s <= 0:
            return None
        due_ns = min(self.publish_by_ns(tick, rate), tick.stamp_ns + s_to_ns(self.dt)) - s_to_ns(PUBLISH_RESERVE * self.dt)
        return perf_now + (due_ns - now_ns) * 1e-9 / max(rate, 1e-6)

    def withheld(self, tick: Tick, now_ns: int, rate: float = 1.0) -> bool:
        """Whether a tick finished at ROS time ``now_ns`` [ns] is too late to publish (real time only):
        its commands could not reach every drone before they take effect, so none is sent.
        """
        return self.lead_s > 0 and now_ns > self.publish_by_ns(tick, rate) + 1

    # -- lead growth -----------------------------------------------------------------------------------------
    def report_late_commands(self, late: Mapping[str, int], rate: float = 1.0) -> str | None:
        """Take the drones' counts of commands that reached them late (by drone); grow the lead when one grew.

        A late command is dropped by its drone, which then follows an older certified plan than
        the others (not certified together); a longer lead gives the graph more time to deliver.
        The lead only grows (commands must keep increasing stamps), one period at a time up to
        ``max_lead_s``; the margin in force grows by the same period and is fixed from then on.

        Returns
        -------
        str or None
            ``'grown'`` (the lead is one period longer), ``'at_max'`` (a count grew, but the lead
            is at its longest), or None (no count grew).
        """
        grew = False
        for name, n in late.items():
            grew = grew or n > self.drone_late.get(name, 0)
            self.drone_late[name] = max(n, self.drone_late.get(name, 0))
        if not grew:
            return None
        if self.lead_s + self.dt > self.max_lead_s + 1e-9:
            return 'at_max'
        self.publish_margin_s = self.margin_s(rate) + self.dt
        self.margin_fixed = True
        self.lead_s += self.dt
        return 'grown'

    @property
    def late_commands_total(self) -> int:
        """The late commands all drones have reported."""
        return sum(self.drone_late.values())


class ClockEstimate:
    """ROS time now, extrapolated from the /clock messages' publication times.

    With ``use_sim_time`` a node's clock only moves when its executor takes a /clock message,
    which it cannot do in the middle of a long callback, and does late on a busy machine. The
    samples here are (publication system time, ROS time) pairs: the DDS source timestamp of
    each /clock message (this host's system clock) and the time it carries, both [ns]. ROS time
    now is the latest sample's time advanced at the clock's rate, fitted over the samples of the
    last :data:`CLOCK_WINDOW_S` (ignoring the messages of a clock held before it started).

    Parameters
    ----------
    window_s : float
        Fit window [s of system time].
    max_samples : int
        Samples kept; beyond, the older half is dropped.
    """

    def __init__(self, window_s: float = CLOCK_WINDOW_S, max_samples: int = 2000):
        self.window_ns = s_to_ns(window_s)
        self.max_samples = int(max_samples)
        self.samples: list[tuple[int, int]] = []
        """(system time [ns], ROS time [ns]) per /clock message, oldest first."""
        self.rate = 1.0
        """The clock's rate at the last fit [ROS s per system s] (1.0 before any)."""
        self._added = 0
        self._fitted = 0
        self._fit: tuple[int, int | None, float] = (0, None, 0.0)   # (ROS time, its system time or None, rate)

    def add(self, system_ns: int, ros_ns: int) -> None:
        """Take a /clock message: published at system time ``system_ns`` [ns], carrying ROS time ``ros_ns`` [ns]."""
        self.samples.append((int(system_ns), int(ros_ns)))
        self._added += 1
        if len(self.samples) > self.max_samples:
            del self.samples[:self.max_samples // 2]

    def now_ns(self, system_now_ns: int) -> int | None:
        """ROS time [ns] at system time ``system_now_ns`` [ns]; None with fewer than two samples.

        Fits the rate once per new sample (and updates :attr:`rate`). Without two distinct
        samples of a running clock in the window it is the latest running time seen (0 for a
        clock held before it started): the estimate never runs ahead of what was published
        unless the clock was seen to run.
        """
        if len(self.samples) < 2:
            return None
        if self._fitted != self._added:
            self._fitted = self._added
            w = np.array([s[0] for s in self.samples], dtype=np.int64)
            t = np.array([s[1] for s in self.samples], dtype=np.int64)
            keep = (w >= w[-1] - self.window_ns) & (t > t.min())      # not the messages of a clock held before it started
            w, t = w[keep], t[keep]
            if len(w) < 2 or w[-1] - w[0] <= 0 or t[-1] <= t[0]:
                self._fit = (int(t[-1]) if len(t) else 0, None, 0.0)
            else:
                self.rate = float(t[-1] - t[0]) / float(w[-1] - w[0])
                self._fit = (int(t[-1]), int(w[-1]), self.rate)
        t_last, w_last, rate = self._fit
        return t_last if w_last is None else t_last + int(round(rate * (system_now_ns - w_last)))
