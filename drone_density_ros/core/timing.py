"""Real-time timing of the coordinator's commands, and ROS time from the /clock messages.

Plain Python (no ROS): the coordinator node converts messages and clocks at its boundary and
asks :class:`CommandTiming` every timing question of a real-time tick, and
:class:`ClockEstimate` what ROS time it is in the middle of a long callback.

Units. Durations are seconds [s] of ROS time, as the node's parameters give them, unless the
name ends in ``_ns``. Instants of ROS time (a tick's stamp and effective time, the time now,
/clock samples) and the system times of /clock samples (DDS source timestamps) are integer
nanoseconds [ns]: near the wall-clock epoch (1.8e9 s, ROS time without ``use_sim_time``) a
float second has a resolution of about 240 ns.

A tick's stamps are exact on the grid: tick k is stamped ``k dt_ns`` and its commands take effect
at ``k dt_ns + lead_ns``, where ``dt_ns`` is the control period rounded to the nanosecond once and
a lead of whole periods is that many ``dt_ns``; the drones step on the same integer grid.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .prediction import NS_PER_S, seconds_to_ns

__all__ = ['DELIVERY_WALL_S', 'PUBLISH_RESERVE', 'TICK_TOLERANCE', 'CLOCK_WINDOW_S', 's_to_ns', 'ns_to_s', 'whole_periods',
           'Tick', 'CommandTiming', 'ClockEstimate', 'grid_phase_error_ns', 'lockstep_step_complete']

DELIVERY_WALL_S = 0.025
"""Real time: the wall time [s] the default publish margin leaves at least for commands to reach the drones."""

PUBLISH_RESERVE = 0.15
"""Real time: the part of a control period kept for publishing a tick's commands after the solve."""

TICK_TOLERANCE = 1e-6
"""A time this many control periods short of a grid point k dt already belongs to tick k."""

CLOCK_WINDOW_S = 5.0
"""The clock's rate is fitted over the /clock samples of the last this many seconds [s of system time]."""


s_to_ns = seconds_to_ns
"""Seconds -> integer nanoseconds, rounded to the nearest (:func:`.prediction.seconds_to_ns`)."""


def ns_to_s(t_ns: int) -> float:
    """Integer nanoseconds -> seconds (the nearest float: for logs, statistics and durations within a process)."""
    return int(t_ns) / NS_PER_S


def whole_periods(duration_s: float, dt: float) -> int | None:
    """``duration_s`` [s] as a whole number of control periods ``dt`` [s] (to 1e-9 of a period), or None."""
    n = duration_s / dt
    return int(round(n)) if abs(n - round(n)) <= 1e-9 else None


@dataclass(frozen=True)
class Tick:
    """One control tick: when it is, and when its commands take effect.

    The integer times are what is stamped, predicted to and compared; the float ones (the same
    instants, to float resolution) are what the statistics report and the logs show.
    """

    t_s: float
    """The tick's ROS time [s]: ``stamp_ns`` in seconds."""
    stamp_ns: int
    """The tick's stamp [ns of ROS time]: k dt_ns (lock-step: the /clock time)."""
    effective_s: float
    """When its commands take effect [s of ROS time]: ``effective_ns`` in seconds."""
    effective_ns: int
    """The commands' stamp [ns of ROS time]: ``stamp_ns`` plus the command lead."""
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
        Control period [s]; the grid is ``dt_ns``, this rounded to the nanosecond.
    lockstep : bool
        Lock-step: commands take effect at the tick itself.
    command_lead_s, publish_margin_s, max_command_lead_s : float
        The node's parameters [s]; negative: the defaults (two periods, see above, five periods).
        A lead or a longest lead of whole periods is that many ``dt_ns`` exactly.

    Raises
    ------
    ValueError
        In real time, when the publish margin is not below the lead (no tick could be published).
    """

    def __init__(self, dt: float, *, lockstep: bool = False, command_lead_s: float = -1.0, publish_margin_s: float = -1.0,
                 max_command_lead_s: float = -1.0):
        self.dt = float(dt)
        self.dt_ns = seconds_to_ns(self.dt)
        """The control period [ns]: ticks are stamped k dt_ns."""
        self.lead_ns = 0 if lockstep else (2 * self.dt_ns if command_lead_s < 0 else self._periods_ns(command_lead_s))
        """The command lead in force [ns]."""
        self.margin_fixed = publish_margin_s >= 0
        """Whether the margin is a fixed value (the parameter, or grown) rather than the rate-dependent default."""
        self.publish_margin_s = publish_margin_s if self.margin_fixed else 0.5 * self.dt
        """The fixed margin, or the default's lower bound of half a period [s]."""
        self.max_lead_ns = max(self.lead_ns, 5 * self.dt_ns if max_command_lead_s < 0 else self._periods_ns(max_command_lead_s))
        """The longest lead the growth may reach [ns]."""
        self.drone_late: dict[str, int] = {}
        """Late commands each drone reported, by its diagnostics status name."""
        if not lockstep and self.publish_margin_s >= self.lead_s:
            raise ValueError(f"parameter 'publish_margin_s' = {self.publish_margin_s:g}: must be below the command lead "
                             f"({self.lead_s:g} s), or no tick could ever be published")

    def _periods_ns(self, duration_s: float) -> int:
        """A duration [s] in [ns]: that many ``dt_ns`` when it is a whole number of periods, else rounded to the ns."""
        n = whole_periods(duration_s, self.dt)
        return n * self.dt_ns if n is not None else seconds_to_ns(duration_s)

    @property
    def lead_s(self) -> float:
        """The command lead in force [s]."""
        return ns_to_s(self.lead_ns)

    @property
    def max_lead_s(self) -> float:
        """The longest lead the growth may reach [s]."""
        return ns_to_s(self.max_lead_ns)

    # -- ticks -----------------------------------------------------------------------------------------
    def tick_index(self, now_ns: int) -> int:
        """The tick of ROS time ``now_ns`` [ns]: floor(now / dt_ns + :data:`TICK_TOLERANCE`), in integers."""
        per = round(1 / TICK_TOLERANCE)                      # floor((now + dt_ns / per) / dt_ns), exactly
        return (int(now_ns) * per + self.dt_ns) // (self.dt_ns * per)

    def tick(self, k: int) -> Tick:
        """Real-time tick k, at ROS time k dt_ns exactly."""
        return self.tick_at(k * self.dt_ns, k)

    def tick_at(self, stamp_ns: int, index: int | None = None) -> Tick:
        """The tick at ROS time ``stamp_ns`` [ns] (lock-step: the /clock time); its commands take effect the lead later."""
        stamp_ns = int(stamp_ns)
        effective_ns = stamp_ns + self.lead_ns
        return Tick(t_s=ns_to_s(stamp_ns), stamp_ns=stamp_ns, effective_s=ns_to_s(effective_ns), effective_ns=effective_ns,
                    index=index)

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
        if self.lead_ns <= 0:
            return None
        due_ns = min(self.publish_by_ns(tick, rate), tick.stamp_ns + self.dt_ns) - s_to_ns(PUBLISH_RESERVE * self.dt)
        return perf_now + (due_ns - now_ns) * 1e-9 / max(rate, 1e-6)

    def withheld(self, tick: Tick, now_ns: int, rate: float = 1.0) -> bool:
        """Whether a tick finished at ROS time ``now_ns`` [ns] is too late to publish (real time only):
        its commands could not reach every drone before they take effect, so none is sent.
        """
        return self.lead_ns > 0 and now_ns > self.publish_by_ns(tick, rate) + 1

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
        if self.lead_ns + self.dt_ns > self.max_lead_ns:
            return 'at_max'
        self.publish_margin_s = self.margin_s(rate) + self.dt
        self.margin_fixed = True
        self.lead_ns += self.dt_ns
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


def grid_phase_error_ns(due_ns: int, dt_ns: int, phase_ns: int) -> int:
    """How far [ns] a timer's next call ``due_ns`` [ns of ROS time] is from ``phase_ns`` after a point of the grid
    of period ``dt_ns`` (the nearer way round: 0 .. dt_ns / 2), in integers.
    """
    off = (int(due_ns) - int(phase_ns)) % int(dt_ns)
    return min(off, int(dt_ns) - off)


def lockstep_step_complete(stamps_ns, missing, t_ns: int) -> bool:
    """Lock-step: whether every drone has reported its state of time ``t_ns`` [ns] (or later), or is missing.

    The one rule of a completed lock-step step, for the clock (which then advances to ``t_ns``)
    and the coordinator (which then plans the tick of ``t_ns`` at once, without waiting for that
    /clock message: its inputs are exactly these states, so the tick is the same). ``stamps_ns``:
    each drone's latest odometry stamp [ns] or None (none yet); ``missing``: the indices the clock
    no longer waits for.
    """
    return all(i in missing or (s is not None and s >= t_ns) for i, s in enumerate(stamps_ns))
