"""The one definition of "reached", "deadlock" and the run outcome, plus trajectory metrics.

Used by the headless engine, the ROS coordinator, monitor and swarm bring-up, and the bag
analysis alike.

Definitions (all times are *simulated* seconds, never wall-clock):

* **reached**: every drone within ``goal_tolerance_m`` of its goal and slower than
  ``rest_speed_mps``.
* **progress** over a window W: with b_i(t) = min_{s <= t} ||p_i(s) - goal_i|| each drone's
  best distance to its goal so far, progress(t) = sum_i [b_i(t - W) - b_i(t)] [m]: how much
  closer the swarm got, counting only new best approaches (oscillation earns nothing).
* **deadlock** at t: not reached, t >= W, and progress(t) < ``deadlock_progress_m``; with a coordination
  layer, a move its plan completes counts as progress too (:meth:`ProgressTracker.credit`): the window
  starts again.
* **unreachable**: geometry forbids the swap (:mod:`.reachability`): some pair's start and goal lie in
  different components of the pair's configuration space, so no controller can reach the goals; decided
  at once, with the reason from :func:`.reachability.unreachable_reason`.
* **infeasible**: the controller produced no verified plan for ``INFEASIBLE_TICKS``
  consecutive ticks (it is braking blind).
* **time_limit**: t >= ``time_limit_s`` without any of the above.
* **controller_lost** (the ROS graph only, decided by the monitor): the controller's per-tick
  statistics (``coordinator/stats``) stopped for good. They are *missing* when, since the last one,
  ``timeout_s`` of wall time (1 s) have passed and the controller owes ticks: ROS time is at least
  :data:`CONTROLLER_TIMEOUT_TICKS` control periods past the last tick's time, or past it at all
  while ROS time stands still for ``timeout_s`` (a stopped clock is a fault too: in lock-step the
  clock moves on after the controller's tick and then waits for the next; a real-time clock that
  stops stops the controller's timer). A lock-step clock standing still at the last tick's time is
  the clock waiting for a drone (``sim_clock`` declares it missing and goes on), not a missing
  controller. They are *lost* when they stay missing ``lost_after_s`` of wall time (2 s) longer;
  statistics that resume before then clear the fault. Wall time because a stopped ROS clock
  measures nothing (:class:`ControllerWatch`). A heartbeat (``coordinator/heartbeat``: the
  controller inside a tick's budgeted search, in lock-step) counts as statistics for the silence,
  not as a tick.
* **clock_stopped** (the ROS graph only, decided by the monitor): ROS time has stood still at the
  controller's last tick, or one control period before it, for ``clock_stopped_s`` of wall time (15 s by
  default; a lock-step controller plans the next tick as soon as the drones' states of it are in, before
  the clock's message of it, :func:`.timing.lockstep_step_complete`, and never further ahead): the controller owes
  nothing, and the clock does not move on (a lock-step clock that died, hung, or waits for drones
  that never answer -- ``sim_clock`` gives up on a silent drone after its ``lockstep_timeout_s``, 5 s --
  or a simulator's clock paused). A clock that stops anywhere else owes the controller ticks: that is
  the *missing* controller above. :meth:`ControllerWatch.clock_stopped_for`.

* **drones_lost** (the ROS graph only, decided by the monitor): no drone reports any more -- in lock-step the
  clock has declared every drone missing (none answered within its ``lockstep_timeout_s``), in real time the
  newest odometry of any drone is ``drones_lost_s`` of ROS time old (5 s by default). Nothing flies that the run
  could judge: not a deadlock, not a time limit (before 2026-12-24 the monitor, having no drone to evaluate,
  decided nothing and a lock-step run went on for ever).

``controller_lost``, ``clock_stopped`` and ``drones_lost`` are the graph's faults (:data:`FAULT_OUTCOMES`): a run
that ends so failed, whatever its drones did.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from .dynamics import clamp_norm
from .prediction import seconds_to_ns
from .reachability import unreachable_pairs
from .safety import step_margins
from .scenario import RunSettings

__all__ = ['OUTCOMES', 'FAULT_OUTCOMES', 'INFEASIBLE_TICKS', 'CONTROLLER_TIMEOUT_TICKS', 'ControllerWatch', 'stale_drones',
           'goal_distances',
           'is_reached', 'ProgressTracker', 'classify',
           'jerk_series', 'trajectory_metrics', 'ClosedLoopMargins', 'closed_loop_margins']

OUTCOMES = ('reached', 'unreachable', 'deadlock', 'infeasible', 'time_limit', 'controller_lost', 'clock_stopped',
            'drones_lost')
FAULT_OUTCOMES = ('controller_lost', 'clock_stopped', 'drones_lost')
"""Outcomes that say the graph failed (the module docstring)."""
INFEASIBLE_TICKS = 10
"""Consecutive ticks without a verified plan that end a run as ``infeasible`` (1 s at 10 Hz)."""
CONTROLLER_TIMEOUT_TICKS = 5
"""Control periods of ROS time without statistics that (with the wall-time timeout) make the controller missing."""


class ControllerWatch:
    """Whether the controller's statistics stopped: ``controller_lost`` (see the module docstring).

    Call :meth:`heard` with every statistics message and :meth:`state` regularly (it also follows
    whether ROS time moves), with the wall time [s] of a monotonic clock and ROS times [ns].

    Parameters
    ----------
    dt : float
        Control period [s].
    timeout_s, lost_after_s : float
        Wall time [s] without statistics (the controller owing ticks) before they are missing, and
        missing before lost.
    """

    def __init__(self, dt: float, timeout_s: float = 1.0, lost_after_s: float = 2.0):
        self.owed_ns = int(round(CONTROLLER_TIMEOUT_TICKS * dt * 1e9))
        self.dt_ns = seconds_to_ns(dt)                    # the control grid [ns], as the nodes round it
        self.timeout_s, self.lost_after_s = float(timeout_s), float(lost_after_s)
        self.last: tuple[float, int] | None = None        # (wall time [s] of arrival, the tick's ROS time [ns])
        self.missing_since: float | None = None           # wall time [s] they became missing
        self.ros: tuple[int, float] | None = None         # (ROS time [ns], wall time [s] it last changed)

    @property
    def last_tick_ns(self) -> int | None:
        """ROS time [ns] of the tick whose statistics came last, None before any."""
        return None if self.last is None else self.last[1]

    def heard(self, wall_s: float, tick_ns: int) -> None:
        """Statistics of the tick at ROS time ``tick_ns`` [ns] arrived at wall time ``wall_s`` [s]."""
        self.last = (float(wall_s), int(tick_ns))
        self.missing_since = None

    def alive(self, wall_s: float) -> None:
        """The controller says at wall time ``wall_s`` [s] that it is inside a tick's long, self-bounded work (the
        coordination layer's search in lock-step, where ROS time waits for it): its silence counts from now; the
        ticks it owes stay owed (no tick is credited).
        """
        if self.last is not None:
            self.last = (float(wall_s), self.last[1])
            self.missing_since = None

    def silence(self, wall_s: float, ros_ns: int) -> tuple[float, float, bool]:
        """(wall time [s] since the last statistics, ROS time [s] past the last tick, whether ROS time stands
        still); zeros before any statistics.
        """
        if self.last is None:
            return 0.0, 0.0, False
        stopped = self.ros is not None and self.ros[0] == ros_ns and wall_s - self.ros[1] >= self.timeout_s
        return wall_s - self.last[0], (ros_ns - self.last[1]) * 1e-9, stopped

    def clock_stopped_for(self, wall_s: float, ros_ns: int) -> float:
        """Wall time [s] that ROS time ``ros_ns`` [ns] has stood still at the controller's last tick, or one control
        period before it (a lock-step tick planned before the clock's message of it), since that tick's statistics
        (nothing owed: the clock is what stopped, ``clock_stopped`` in the module docstring), as of the last
        :meth:`state` call; 0 when it moves, stands anywhere else, or before any statistics.
        """
        if self.last is None or self.ros is None or self.ros[0] != ros_ns or ros_ns not in (self.last[1],
                                                                                            self.last[1] - self.dt_ns):
            return 0.0
        # from the later of: the clock reaching this time, the tick's statistics (a long tick is the controller's)
        return max(0.0, float(wall_s) - max(self.ros[1], self.last[0]))

    def state(self, wall_s: float, ros_ns: int) -> str:
        """``waiting`` (no statistics yet), ``ok``, ``missing`` or ``lost`` at wall time ``wall_s`` [s], ROS time
        ``ros_ns`` [ns].
        """
        if self.ros is None or self.ros[0] != ros_ns:
            self.ros = (int(ros_ns), float(wall_s))
        if self.last is None:
            return 'waiting'
        silent_s, _, stopped = self.silence(wall_s, ros_ns)
        owed = ros_ns - self.last[1]
        if silent_s < self.timeout_s or not (owed >= self.owed_ns or (owed > 0 and stopped)):
            self.missing_since = None
            return 'ok'
        if self.missing_since is None:
            self.missing_since = float(wall_s)
        return 'lost' if wall_s - self.missing_since >= self.lost_after_s else 'missing'


def stale_drones(stamps, timeout) -> np.ndarray:
    """Which drones' latest states are stale: older than ``timeout`` than the newest state of
    any drone (a bool mask). Stamps and timeout in one unit: integer nanoseconds of ROS time
    (the nodes: compared exactly) or seconds.

    Relative to the newest stamp, not to the reader's clock: a consumer that falls behind
    (a busy controller whose queued odometry is not taken yet) sees every state equally old,
    which is its own lag, not a silent drone; a drone that stops publishing falls behind
    the others and is caught after ``timeout``.
    """
    t = np.asarray(stamps)
    return (t.max() - t > timeout) if t.size else np.zeros(0, bool)


def goal_distances(positions: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """||p_i - goal_i|| per drone [m]."""
    return np.linalg.norm(np.asarray(positions, float)[..., :3] - np.asarray(goals, float), axis=-1)


def is_reached(states: np.ndarray, goals: np.ndarray, run: RunSettings) -> bool:
    """Every drone within the goal tolerance and below the rest speed."""
    x = np.asarray(states, float)
    return bool(np.all(goal_distances(x[:, :3], goals) <= run.goal_tolerance_m)
                and np.all(np.linalg.norm(x[:, 3:6], axis=1) <= run.rest_speed_mps))


class ProgressTracker:
    """Progress toward the goals over a sliding window (see the module docstring).

    Feed it one configuration per tick with :meth:`update`; :meth:`progress` is the swarm's
    progress over the last ``window_s`` and :meth:`deadlocked` applies the definition.
    """

    def __init__(self, goals: np.ndarray, run: RunSettings, dt: float):
        self.run = run
        self.dt = float(dt)
        self.window_ticks = max(1, int(round(run.deadlock_window_s / dt)))
        self.plan_steps = 0                     # the coordination layer's plan steps credited so far (never reset)
        self.reset(goals)

    def reset(self, goals: np.ndarray) -> None:
        """Start over (e.g. when goals change)."""
        self.goals = np.asarray(goals, float).copy()
        self.best: np.ndarray | None = None
        self.history: deque = deque(maxlen=self.window_ticks + 1)

    def update(self, positions: np.ndarray) -> None:
        """Record the configuration of one tick."""
        d = goal_distances(np.asarray(positions, float)[:, :3], self.goals)
        self.best = d if self.best is None else np.minimum(self.best, d)
        self.history.append(float(self.best.sum()))

    def credit(self, plan_steps) -> None:
        """Progress the goal distances do not show: the coordination layer's plan clock passed steps
        (``plan_steps``, its count since the start of the run, :attr:`.controller.MPCResult.coordination`; a
        detour around others is progress toward the goals though it is no new best approach). When the count
        grew, the window starts again from here, so a deadlock needs a full window with neither. Anything but an
        int (no layer, a foreign report) is ignored.
        """
        if not isinstance(plan_steps, int) or isinstance(plan_steps, bool) or plan_steps <= self.plan_steps:
            return
        self.plan_steps = plan_steps
        if self.history:
            last = self.history[-1]
            self.history.clear()
            self.history.append(last)

    @property
    def elapsed_s(self) -> float:
        """Simulated time covered by the history [s]."""
        return (len(self.history) - 1) * self.dt

    def progress(self) -> float:
        """sum_i [b_i(t - W) - b_i(t)] over the window (or since the start, if shorter) [m]."""
        if len(self.history) < 2:
            return float('inf')
        return self.history[0] - self.history[-1]

    def deadlocked(self) -> bool:
        """Full window elapsed and progress below ``deadlock_progress_m``."""
        return len(self.history) > self.window_ticks and self.progress() < self.run.deadlock_progress_m

    def behind_time(self, time_left_s: float, factor: float = 1.0) -> bool:
        """Full window elapsed and the swarm, progressing at the window's rate, would need more than ``factor``
        times ``time_left_s`` [s] to close the distance left: factor * progress / W * time_left < sum_i b_i(t) (b_i
        the best distance so far [m]). ``factor`` <= 0: never.

        The run's time limit seen from the progress rate: a swarm that creeps faster than the deadlock threshold
        but would still end at the time limit (the [0,5]^3 N = 8 swaps at H = 1 of the horizon sweep: 0.3-1 m per
        3 s summed over 8 drones, 28 m to go).
        """
        if factor <= 0.0 or len(self.history) <= self.window_ticks:
            return False
        rate_mps = self.progress() / max(self.elapsed_s, 1e-12)
        return float(factor) * rate_mps * max(float(time_left_s), 0.0) < self.history[-1]


def classify(states: np.ndarray, goals: np.ndarray, t: float, run: RunSettings, tracker: ProgressTracker,
             no_plan_streak: int, airspace=None, radii: np.ndarray | None = None) -> str | None:
    """The outcome decided at time t [s], or None while the run continues (order: reached,
    unreachable, infeasible, deadlock, time limit). ``airspace`` and ``radii`` [m] given, a swap that
    geometry forbids (:func:`.reachability.unreachable_pairs`, from the current positions to the goals)
    is ``unreachable`` at once, not a deadlock later.
    """
    if is_reached(states, goals, run):
        return 'reached'
    if airspace is not None and unreachable_pairs(airspace, radii, np.asarray(states)[:, :3], goals):
        return 'unreachable'
    if no_plan_streak >= INFEASIBLE_TICKS:
        return 'infeasible'
    if tracker.deadlocked():
        return 'deadlock'
    if t >= run.time_limit_s - 1e-9:
        return 'time_limit'
    return None


def jerk_series(positions: np.ndarray, dt: float) -> np.ndarray:
    """Jerk, the third time derivative of position, by third finite differences [m/s^3].

    positions: (T, N, 3) sampled every dt; returns (T - 3, N, 3). For the double integrator
    with piecewise-constant inputs this equals (u(t+1) - u(t)) / dt.
    """
    p = np.asarray(positions, float)
    if len(p) < 4:
        return np.zeros((0,) + p.shape[1:])
    return np.diff(p, n=3, axis=0) / dt ** 3


TRAJECTORY_CHUNK = 1 << 20
"""Pair-samples whose distances :func:`trajectory_metrics` takes at once (about 80 MB of temporaries)."""


def trajectory_metrics(positions: np.ndarray, radii: np.ndarray, dt: float) -> dict:
    """Paper-style metrics of a trajectory (T, N, 3).

    Returns min/max/mean pairwise centre distance [m] over all pairs and samples, the mean
    distance flown per step [m], the jerk integral sum ||j||^2 dt over drones and time
    [m^2/s^5], the mean jerk norm [m/s^3], and the minimum separation margin [m].

    The pair distances are taken a few samples at a time (at most :data:`TRAJECTORY_CHUNK`
    pair-samples, one chunk for short runs of few drones): the same values, in memory that
    does not grow with the run (1000 drones: 0.5 million pairs per sample).
    """
    p = np.asarray(positions, float)
    t, n = p.shape[0], p.shape[1]
    out = {}
    if n > 1:
        i, j = np.triu_indices(n, 1)
        r = np.asarray(radii, float)
        need = r[i] + r[j]
        rows = max(1, TRAJECTORY_CHUNK // len(i))
        low, high, least, total = np.inf, -np.inf, np.inf, 0.0
        for s in range(0, t, rows):
            d = np.linalg.norm(p[s:s + rows, i] - p[s:s + rows, j], axis=-1)
            low, high = min(low, float(d.min())), max(high, float(d.max()))
            least = min(least, float((d - need).min()))
            total = float(d.mean()) if rows >= t else total + float(d.sum())
        out.update(min_distance_m=low, max_distance_m=high,
                   mean_pairwise_distance_m=total if rows >= t else total / (t * len(i)),
                   min_separation_margin_m=least)
    else:
        out.update(min_distance_m=float('inf'), max_distance_m=0.0, mean_pairwise_distance_m=0.0,
                   min_separation_margin_m=float('inf'))
    steps = np.linalg.norm(np.diff(p, axis=0), axis=-1) if t > 1 else np.zeros((0, n))
    out['mean_step_distance_m'] = float(steps.mean()) if steps.size else 0.0
    jk = jerk_series(p, dt)
    jn = np.linalg.norm(jk, axis=-1)
    out['jerk_integral_m2ps5'] = float((jn ** 2).sum() * dt)
    out['jerk_mean_mps3'] = float(jn.mean()) if jn.size else 0.0
    return out


@dataclass
class ClosedLoopMargins:
    """Separation and airspace of a closed-loop trajectory, at the samples and in continuous time.

    Attributes
    ----------
    separation_m, clearance_m : array (T+1,)
        Smallest pair margin ||p_k - p_l|| - (r_k + r_l) and ball clearance - r_k at each
        sample [m] (NaN where a sample was not observed).
    separation_ct_m, clearance_ct_m : array (T,)
        The same over each whole step between samples (continuous time) [m].
    pair_violations : list of (step, k, l, depth_m)
        Pairs closer than r_k + r_l during step ``step`` (from sample step - 1 to step).
    airspace_violations : list of (step, k, depth_m)
        Safety balls leaving the airspace during a step.
    """

    separation_m: np.ndarray
    separation_ct_m: np.ndarray
    clearance_m: np.ndarray
    clearance_ct_m: np.ndarray
    pair_violations: list
    airspace_violations: list


def closed_loop_margins(states: np.ndarray, inputs: np.ndarray | None, radii: np.ndarray, domain, dt: float,
                        u_max: float | None = None, observed: np.ndarray | None = None,
                        steps_ok: np.ndarray | None = None) -> ClosedLoopMargins:
    """:class:`ClosedLoopMargins` of states (T+1, N, 6) [m, m/s] under ``inputs`` (T, N, 3) [m/s^2].

    The input of each step is what the plant applied: the commanded one clamped to ``u_max``
    (as :class:`.dynamics.DoubleIntegrator` does) or, with ``inputs`` None, the constant
    acceleration between the samples, (v_{k+1} - v_k) / dt (exact when the plant held one
    input over the step, an average otherwise). ``observed`` (T+1,) bool marks samples whose
    states were all seen (the bring-up's supervisor may miss some): steps touching another
    are NaN and count no violation. ``steps_ok`` (T,) bool marks the steps that span exactly ``dt`` (the
    supervisor's ticks when no period was skipped): the others are not checked in continuous time (NaN, no
    violation), since a motion reconstructed over ``dt`` between samples further apart is not the motion flown
    and can invent a violation or hide one; their end samples still are. :func:`.safety.step_margins` on every step.
    """
    st = np.asarray(states, float)
    t_steps = len(st) - 1
    ok = np.ones(len(st), bool) if observed is None else np.asarray(observed, bool)
    if inputs is None:
        acc = (st[1:, :, 3:] - st[:-1, :, 3:]) / dt
    else:
        acc = np.asarray(inputs, float).reshape(t_steps, st.shape[1], 3)
        if u_max is not None:
            acc = clamp_norm(acc, u_max * (1.0 + 1e-9))[0]
    nan = float('nan')
    sep, clear = np.full(len(st), nan), np.full(len(st), nan)
    sep_ct, clear_ct = np.full(t_steps, nan), np.full(t_steps, nan)
    pairs, air = [], []
    if len(st) and ok[0]:
        first = step_margins(st[0], np.zeros_like(st[0, :, 3:]), st[0], radii, domain, dt)
        sep[0], clear[0] = first.separation_m, first.clearance_m
    for k in range(t_steps):
        if not ok[k + 1]:
            continue
        m = step_margins(st[k], acc[k], st[k + 1], radii, domain, dt)
        sep[k + 1], clear[k + 1] = m.separation_m, m.clearance_m
        if not ok[k] or (steps_ok is not None and not steps_ok[k]):
            continue
        sep_ct[k], clear_ct[k] = m.separation_ct_m, m.clearance_ct_m
        pairs += [(k + 1, a, b, d) for a, b, d in m.pair_violations]
        air += [(k + 1, a, d) for a, d in m.airspace_violations]
    return ClosedLoopMargins(sep, sep_ct, clear, clear_ct, pairs, air)
