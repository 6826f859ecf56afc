"""The coordination layer: a :class:`~..controller.Controller` that changes where the MPC steers, never what is applied.

The joint MPC looks H steps ahead; in dense symmetric swaps every drone's shortest way runs through
the others and the swarm stalls, though the airspace has room (the paper's Section 6: "outer drones
make room for inner ones"). :class:`CoordinatedController` wraps the MPC and, each tick:

1. watches progress with the run's own deadlock definition (:class:`..metrics.ProgressTracker`) on the
   shorter ``coordination.stall_window_s`` and its own threshold ``coordination.stall_progress_m``, and against
   the run's time limit (:meth:`..metrics.ProgressTracker.behind_time`: at the window's rate the swarm would need
   more than ``coordination.behind_factor`` times the time left to arrive; a jammed swarm that creeps faster than
   the stall threshold counts as stalled);
2. when the swarm stalls and its conflicts are real (:meth:`CoordinatedController.conflicting`: some pair
   would come closer than r_i + r_j + margin if every drone flew straight to its goal, all arriving
   together -- a slow final approach is no coordination problem, and a plan there only adds its clock's
   waits), or at the start (``engage: start``, or ``auto`` when Theorem 5's test finds more
   conflicts than the horizon's budget kappa(H)), plans a joint discrete motion from the
   drones' positions to their goals on a lattice over the admissible centres (:mod:`.roadmap`) with
   LaCAM over PIBT (:mod:`.lacam`), coarse lattice first; pairs keep r_i + r_j + the MPC's separation
   margin along every move, in continuous time; the plan found is made straighter and shorter where the
   moves that result obey the same rule (``shortcut``, :func:`.smoothing.smooth`);
3. flies the plan on one clock (:mod:`.schedule`): each drone's goal handed to the MPC is a point a
   little ahead of the plan clock on its own path, and the clock waits for a drone that falls off its
   path; at the end of the plan the drones are at their goals (the plan's last vertices are the goals
   themselves) and the MPC has the true goals again. With the goals, the MPC gets the plan's tracking law
   as the reference of its first input (:meth:`.schedule.LockstepSchedule.tracking_inputs`,
   :attr:`..controller.Tick.input_reference`): a PD law toward the plan clock's reference with its velocity,
   after the plan toward its end (the goals) until the goals change, a drone is frozen or a new plan is taken.
   Its cost pulls the first input toward it; a short horizon, whose own cost barely moves a drone toward a
   goal one lattice step ahead (at H = 1 the position's leverage on the input is dt^2 / 2), then flies the
   plan at its speed. Without a plan the reference is none: the MPC alone is the paper's;
4. replans from where the drones are when, the clock standing still, the drones make no progress toward
   where they are sent for a stall window (the same deadlock definition); after k failed plans in a row
   (none found, or the flight stalled) the next waits 2^k - 1 stall windows longer.

The inner controller (with its certified safety filter) decides every input, so safety is the MPC's,
unchanged; the layer only changes the goals and the input reference it is given. Where the guarantee of
arrival ends: a plan exists on the lattice or the search ran out of budget (:mod:`.lacam`), and the MPC is
assumed to bring the drones along the plan when it leaves them room (the moves are short, and the plan keeps
pairs a buffer farther apart than the MPC does); when it does not, the execution stalls and the layer replans.
What it did is counted in ``counters`` (``coordination_plans``, ``coordination_no_plan``,
``coordination_stalled``) and reported per tick in ``MPCResult.coordination``. Deterministic for a given
scenario and ``mpc.seed`` in lock-step (no deadline: the plan is made inside the tick). In real time (a
deadline given) the search runs in a process of its own beside the ticks (mode ``planning``, the MPC steering
to the true goals meanwhile; the same search with the same seed, so the same plan) and its plan is flown from
where the drones are when it arrives.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from .. import bounds as B
from ..controller import ControllerWrapper, MPCResult
from ..dynamics import DoubleIntegrator
from ..metrics import ProgressTracker
from ..segments import origin_distance
from .lacam import plan_moves
from .roadmap import Roadmap
from .schedule import LockstepSchedule, flight_time_s
from .settings import CoordinationSettings
from .smoothing import smooth

__all__ = ['CoordinatedController', 'PlanOutcome', 'buffered_need']


def buffered_need(need: np.ndarray, buffer_m: float, goal_gap: np.ndarray) -> np.ndarray:
    """The distance (N, N) [m] a plan keeps between pairs: ``need`` (r_i + r_j + margin) plus ``buffer_m``, cut for a pair
    whose goals are closer (``goal_gap`` (N, N) [m]) to what its goals allow: min(need + buffer, goal gap).

    Under the move rule (:mod:`.lacam`) a pair may come no closer than min(its plan distance, where it is), so a
    pair whose goals are closer than its plan distance could never arrive: with one buffer for all pairs, every
    antipodal swap of drones packed at r_i + r_j + margin had no plan at any buffer > 0, and the search spent its
    whole budget before saying so (the [0,5]^3 swaps of N = 4 to 7: 25-90 s per attempt; with the cut, plans in
    0.1-3 s). The cut goes below ``need`` too: goals are validated at r_i + r_j + the scenario's margin, and a
    controller may plan with a larger one (the setpoint contract's room for its certificates, 0.22 m at the
    default scenario's numbers, more than the 2.206 m its closest goals are apart); the pair then keeps its goal
    distance (>= r_i + r_j) in the plan, and the MPC's goal funnel (:data:`..mpc.FUNNEL_FRACTION`) lets it close in.
    """
    return np.minimum(need + float(buffer_m), goal_gap)


@dataclasses.dataclass
class PlanOutcome:
    """One planning attempt: the plan's configurations (T+1, N, 3) [m] (None when no plan), what each lattice gave,
    its wall time [s] and its estimated flight time [s].
    """

    positions: np.ndarray | None
    attempts: list
    wall_s: float
    flight_s: float = float('nan')

    """The plan's estimated flight time [s] (:func:`.schedule.flight_time_s`; inf: beyond the limit the search was
    given, nan: not estimated)."""

    @property
    def reason(self) -> str:
        """Why there is no plan (empty when there is one)."""
        if self.positions is not None:
            return ''
        return '; '.join(f'buffer {a["buffer_m"]:g} m, lattice {a["step_m"]:.3f} m: {a["status"]} ({a["reason"]})'
                         for a in self.attempts)


@dataclasses.dataclass(frozen=True)
class JointPlanner:
    """The search of one plan (module docstring, step 2): plain data and a call, so that it can run in another
    process (the real-time path, :class:`_PlanningProcess`) and give there what it gives inline.

    Attributes
    ----------
    domain : Domain
        The airspace.
    clearance_m : float
        Lattice points keep r_max + the MPC's airspace margin [m] from the boundary.
    need : array (N, N)
        r_i + r_j + the MPC's separation margin [m], before the buffer.
    settings : CoordinationSettings
        Lattices, buffers, budget, shortcut, the schedule's tolerance and speed fraction.
    plant : DoubleIntegrator
        The drones' limits and period, for the plan's flight time (:func:`.schedule.flight_time_s`).
    """

    domain: object
    clearance_m: float
    need: np.ndarray
    settings: CoordinationSettings
    plant: DoubleIntegrator

    def __call__(self, positions: np.ndarray, goals: np.ndarray, seed: int, velocities: np.ndarray | None = None,
                 flight_limit_s: float = 0.0) -> PlanOutcome:
        """A joint discrete plan from ``positions`` (N, 3) to ``goals`` (N, 3) [m], coarse lattice first, and its
        flight time from there at ``velocities`` (N, 3) [m/s] (None: at rest) when ``flight_limit_s`` [s] > 0
        (inf beyond it).
        """
        t0 = time.perf_counter()
        n = len(positions)
        attempts = []
        if n > 1:
            pair_min = float(self.need[np.triu_indices(n, 1)].min())
            private = np.vstack([positions, goals])
            owners = np.concatenate([np.arange(n), np.arange(n)])
            roadmaps = {}                               # per division: the same lattice for every buffer
            goal_gap = np.linalg.norm(goals[:, None, :] - goals[None, :, :], axis=-1)
            for buffer in self.settings.buffers_m:
                need = buffered_need(self.need, buffer, goal_gap)
                for division in self.settings.lattice_divisions:
                    if division not in roadmaps:
                        roadmaps[division] = Roadmap.build(self.domain, self.clearance_m, pair_min / division,
                                                           private, owners)
                    rm = roadmaps[division]
                    g0 = len(rm.points) - 2 * n
                    res = plan_moves(rm, g0 + np.arange(n), g0 + n + np.arange(n), need,
                                     seed=seed, max_successors=self.settings.max_successors)
                    attempts.append({'buffer_m': buffer, 'step_m': rm.step_m, 'status': res.status,
                                     'reason': res.reason, 'steps': res.steps, 'nodes': res.nodes,
                                     'successors': res.successors})
                    if res.configurations is not None:
                        pos = rm.points[np.array(res.configurations)]           # (T+1, N, 3)
                        if self.settings.shortcut:
                            pos = smooth(pos, need)
                        return PlanOutcome(pos, attempts, time.perf_counter() - t0,
                                           self._flight_s(pos, positions, velocities, flight_limit_s))
        return PlanOutcome(None, attempts, time.perf_counter() - t0)

    def _flight_s(self, plan: np.ndarray, positions: np.ndarray, velocities: np.ndarray | None, limit_s: float) -> float:
        """The plan's flight time [s] from ``positions`` at ``velocities`` (:func:`.schedule.flight_time_s`), nan when
        ``limit_s`` is 0.
        """
        if not limit_s > 0:
            return float('nan')
        v = np.zeros_like(positions) if velocities is None else np.asarray(velocities, float)
        s = self.settings
        return flight_time_s(plan, np.hstack([positions, v]), self.plant, s.track_tolerance_m,
                             s.track_speed_fraction * self.plant.v_max, limit_s)


def _serve_searches(conn) -> None:
    """The planning process's loop: (job id, planner, its arguments) in, (job id, outcome or the exception) out,
    until the pipe closes.
    """
    while True:
        try:
            job, planner, args = conn.recv()
        except (EOFError, OSError):
            return
        try:
            out = planner(*args)
        except Exception as exc:                       # noqa: BLE001 -- reported to the layer as a failed search
            out = exc
        conn.send((job, out))


class _Search:
    """A search submitted to the planning process: :meth:`done` without waiting, then :meth:`result`."""

    def __init__(self, process: _PlanningProcess, job: int):
        self.process, self.job, self._out = process, job, None

    def done(self) -> bool:
        """Whether the outcome is here (or the process died: then the outcome is that error)."""
        if self._out is None:
            self._out = self.process.collect(self.job)
        return self._out is not None

    def result(self) -> PlanOutcome:
        """The outcome; raises what the search raised, or RuntimeError when the process died."""
        if isinstance(self._out, BaseException):
            raise self._out
        return self._out


class _PlanningProcess:
    """Real time: one search at a time in a process of its own, so that it neither takes the interpreter from the
    ticks nor waits for them; the second core does the search. (In a thread of the coordinator the default
    [0,5]^3 swap under the setpoint contract had its ticks late for 19 s while the search ran, 88 of 593 withheld;
    in the process, 0-1 of about 500.) The process is ``spawn``ed at the first search (nothing of the parent's
    threads or DDS state is copied), kept for the next ones, and daemonic: a coordinator that exits does not wait
    for a search under way (a ``concurrent.futures`` pool would, up to a minute).
    """

    def __init__(self):
        self._proc = None
        self._conn = None
        self._job = 0

    def submit(self, planner: JointPlanner, *args) -> _Search:
        """Start ``planner(*args)`` in the planning process (started now if it is not running)."""
        if self._proc is None or not self._proc.is_alive():
            import multiprocessing

            ctx = multiprocessing.get_context('spawn')
            self._conn, child = ctx.Pipe()
            self._proc = ctx.Process(target=_serve_searches, args=(child,), name='coordination-planner', daemon=True)
            self._proc.start()
            child.close()
        self._job += 1
        self._conn.send((self._job, planner, args))
        return _Search(self, self._job)

    def collect(self, job: int):
        """The outcome of ``job`` if it has arrived (older jobs' outcomes are dropped), the error if the process
        died, else None.
        """
        try:
            while self._conn.poll():
                got, out = self._conn.recv()
                if got == job:
                    return out
        except (EOFError, OSError):
            pass
        if not self._proc.is_alive():
            code = self._proc.exitcode
            self.close()
            return RuntimeError(f'the planning process ended (exit code {code})')
        return None

    def close(self) -> None:
        """Stop the process (a search under way is abandoned)."""
        if self._proc is not None:
            if self._proc.is_alive():
                self._proc.terminate()
            self._conn.close()
        self._proc, self._conn = None, None


class CoordinatedController(ControllerWrapper):
    """The coordination layer over a controller (see the module docstring).

    Parameters
    ----------
    inner : JointMPC
        The controller that decides the inputs (its ``problem`` gives radii, airspace and margins).
    settings : CoordinationSettings
        The scenario's ``coordination:`` section.
    run : RunSettings
        The run's settings (the progress threshold of a stall).
    seed : int
        Seed of the planner's tie-breaks.
    """

    def __init__(self, inner, settings: CoordinationSettings, run, seed: int = 0):
        self.inner = inner
        self.settings = settings
        self.seed = int(seed)
        p = inner.problem
        self.radii = np.asarray(p.radii, float)
        self.domain = p.domain
        self.dt = float(p.dt)
        self.need = self.radii[:, None] + self.radii[None, :] + float(p.separation_margin_m)   # before the buffer
        self.clearance_m = float(self.radii.max()) + float(p.airspace_margin_m) if self.radii.size else 0.0
        self.planner = JointPlanner(self.domain, self.clearance_m, self.need, settings,
                                    DoubleIntegrator(float(p.v_max), float(p.u_max), self.dt))
        self._process = _PlanningProcess()
        self._searching = False
        self._stall_run = dataclasses.replace(run, deadlock_window_s=settings.stall_window_s,
                                              deadlock_progress_m=settings.stall_progress_m)
        self.stall_ticks = max(1, int(round(settings.stall_window_s / self.dt)))
        self.time_limit_s = float(run.time_limit_s)
        self.reset()

    # -- the Controller interface (counters, infeasible_streak, problem, safety_filter: the inner one's) -------------
    def reset(self) -> None:
        """Forget the plan, the progress and the inner controller's state."""
        self.inner.reset()
        self.goals: np.ndarray | None = None
        self.goals_call = 0                             # the call at which the goals were set
        self.tracker: ProgressTracker | None = None
        self.schedule: LockstepSchedule | None = None
        self.arrival: LockstepSchedule | None = None    # the completed plan: its tracking law holds the goals
        self._pending = None                            # real time: (the search under way, the goals then)
        self.exec_tracker: ProgressTracker | None = None
        self.calls = 0
        self.plans = 0
        self.moves_completed = 0
        self.last_reason = ''
        self.failures = 0                               # plans in a row that failed (the back-off)
        self.next_plan_call = 0                         # no plan before this call

    def solve(self, states: np.ndarray, goals: np.ndarray, frozen: np.ndarray | None = None,
              deadline_s: float | None = None) -> MPCResult:
        """One tick: decide the goals handed to the inner controller, then call it (see the module docstring)."""
        t0 = time.perf_counter()
        x = np.asarray(states, float)
        g = np.asarray(goals, float)
        if self.goals is None or g.shape != self.goals.shape or not np.array_equal(g, self.goals):
            self.goals = g.copy()
            self.goals_call = self.calls
            self.tracker = ProgressTracker(g, self._stall_run, self.dt)
            self.schedule = self.arrival = None
        pos = x[:, :3] if x.ndim == 2 and x.shape[1:] == (6,) and np.all(np.isfinite(x)) else None
        any_frozen = frozen is not None and bool(np.any(frozen))
        plan_s = 0.0
        if pos is not None and not any_frozen:
            self.tracker.update(pos)
            first = self.calls == 0 and self._engage_at_start(x, g)
            if self.schedule is not None:
                self.exec_tracker.update(pos)
            stalled_exec = self.schedule is not None and self.exec_tracker.deadlocked()
            if stalled_exec:                            # the flight stalled: the MPC alone again, then a new plan
                self.counters['coordination_stalled'] += 1
                self.schedule = None
                self._back_off()
            stalled = self.schedule is None and (self.tracker.deadlocked() or
                                                 self.tracker.behind_time(self.time_left_s, self.settings.behind_factor))
            if stalled and not first and not self.conflicting(pos, g):
                self.counters['coordination_stall_without_conflict'] += 1
                self.tracker.reset(g)                   # the MPC goes on alone; a new window before asking again
                stalled = False
            if self._pending is None and self.calls >= self.next_plan_call and (first or stalled):
                if deadline_s is None:                  # lock-step: plan now (deterministic)
                    plan_s = self._take(self.plan(pos, g, x[:, 3:]))
                else:                                   # real time: plan beside the ticks, the MPC steering meanwhile
                    self._plan_in_background(pos, g, x[:, 3:])
            if self._pending is not None and self._pending[0].done():
                search, goals_then = self._pending
                self._pending = None
                outcome = self._outcome_of(search)
                if np.array_equal(goals_then, g):
                    plan_s = self._take(outcome)
        elif any_frozen and self.schedule is not None:
            self.schedule = None                        # a drone held as an obstacle: its plan no longer holds
            self.counters['coordination_dropped_frozen'] += 1
        if any_frozen:
            self.arrival = None
        targets, mode = g, ('planning' if self._pending is not None else 'mpc')
        if self.schedule is not None and pos is not None:
            targets, completed = self.schedule.targets(pos)
            if self.exec_tracker is None or not np.array_equal(targets, self.exec_tracker.goals):
                # the clock moved: the stall window of the execution starts again at the new targets
                self.exec_tracker = ProgressTracker(targets, self._stall_run, self.dt)
                self.exec_tracker.update(pos)
            self.moves_completed += completed
            mode = 'executing'
            if self.schedule.complete:
                self.arrival, self.schedule = self.schedule, None
                self.failures = 0
                self.tracker.reset(g)
                targets, mode = g, 'released'
        followed = self.schedule if self.schedule is not None else self.arrival   # the arrival: its end, the goals
        uref = followed.tracking_inputs(x, self.inner.problem.u_max) if followed is not None and pos is not None else None
        self.calls += 1
        res = self.inner.solve(states, targets, frozen, deadline_s, input_reference=uref)
        res.coordination = {'mode': mode, 'targets': np.array(targets, float), 'plans': self.plans,
                            'reason': self.last_reason, 'plan_s': plan_s,
                            'moves_completed': self.moves_completed,
                            'stalls': int(self.counters['coordination_stalled']),
                            'failed_plans': int(self.counters['coordination_no_plan']),
                            'step': float(self.schedule.clock) if self.schedule is not None else 0.0,
                            'steps': int(self.schedule.steps) if self.schedule is not None else 0}
        res.solve_time_s = time.perf_counter() - t0
        return res

    @property
    def time_left_s(self) -> float:
        """Simulated time [s] left of the run's time limit, counted from the tick the goals were set (one call per
        control period).
        """
        return self.time_limit_s - (self.calls - self.goals_call) * self.dt

    def _back_off(self) -> None:
        """A plan failed (none found, or its flight stalled): the next attempt waits 2^k - 1 stall windows more
        (k failures in a row), so a swarm the layer cannot help does not spend its run searching.
        """
        self.failures += 1
        self.next_plan_call = self.calls + self.stall_ticks * (2 ** min(self.failures, 10) - 1)

    def _take(self, outcome: PlanOutcome) -> float:
        """Fly ``outcome``'s plan (or go on without one); returns its planning wall time [s]."""
        too_slow = outcome.positions is not None and outcome.flight_s > self._flight_limit_s
        if outcome.positions is None or too_slow:
            self.counters['coordination_plan_too_slow' if too_slow else 'coordination_no_plan'] += 1
            self._back_off()
            self.schedule = None
        else:
            self.plans += 1
            self.counters['coordination_plans'] += 1
            self.arrival = None
            s = self.settings
            self.schedule = LockstepSchedule(outcome.positions, s.track_tolerance_m,
                                             s.track_speed_fraction * self.inner.problem.v_max, self.dt)
        self.last_reason = self._too_slow_reason(outcome) if too_slow else outcome.reason
        self.exec_tracker = None
        self.tracker.reset(self.goals)
        return outcome.wall_s

    def _too_slow_reason(self, outcome: PlanOutcome) -> str:
        """Why a plan found is not flown: its estimated flight [s] against the limit (an estimate of inf stopped at
        the limit: the flight takes longer, by how much is not known).
        """
        steps, limit, left = len(outcome.positions) - 1, self._flight_limit_s, self.time_left_s
        if np.isfinite(outcome.flight_s):
            return (f'the plan found ({steps} steps) would take {outcome.flight_s:.1f} s to fly, more than {limit:.1f} s '
                    f'of the {left:.1f} s left')
        return (f'the plan found ({steps} steps) would take more than {limit:.1f} s to fly (its estimate stops there), '
                f'of the {left:.1f} s left')

    @property
    def searching(self) -> bool:
        """Whether :meth:`plan` is running (lock-step: the search inside the tick, bounded by its budget)."""
        return self._searching

    @property
    def _flight_limit_s(self) -> float:
        """The longest flight [s] a plan may take to be flown: ``flight_time_fraction`` of the time left (inf: any)."""
        fraction = self.settings.flight_time_fraction
        return fraction * max(self.time_left_s, 0.0) if fraction > 0 else float('inf')

    def _search_args(self, positions: np.ndarray, goals: np.ndarray, velocities: np.ndarray | None) -> tuple:
        """The planner's arguments for the next search: its seed, and the flight limit (0: no estimate)."""
        limit = self._flight_limit_s
        return (positions, goals, self.seed + self.plans, velocities, limit + self.dt if np.isfinite(limit) else 0.0)

    def plan(self, positions: np.ndarray, goals: np.ndarray, velocities: np.ndarray | None = None) -> PlanOutcome:
        """The next plan's search from ``positions`` to ``goals`` (N, 3) [m], here and now (:class:`JointPlanner`),
        with its flight time from ``velocities`` (N, 3) [m/s] (None: at rest); :attr:`searching` while it runs.
        """
        self._searching = True
        try:
            return self.planner(*self._search_args(positions, goals, velocities))
        finally:
            self._searching = False

    def _plan_in_background(self, positions: np.ndarray, goals: np.ndarray, velocities: np.ndarray) -> None:
        """Real time: the search in the planning process (:class:`_PlanningProcess`), so a tick never waits for it."""
        search = self._process.submit(self.planner, *self._search_args(positions.copy(), goals.copy(), velocities.copy()))
        self._pending = (search, goals.copy())
        self.schedule = None

    def _outcome_of(self, search: _Search) -> PlanOutcome:
        """A finished search's outcome; a planning process that failed (killed, out of memory) is a failed plan with
        its reason, and the next search starts a new process.
        """
        try:
            return search.result()
        except Exception as exc:                       # noqa: BLE001 -- any failure of the search process
            return PlanOutcome(None, [{'buffer_m': 0.0, 'step_m': 0.0, 'status': 'error',
                                       'reason': f'the planning process failed: {type(exc).__name__}: {exc}'}], 0.0)

    def _engage_at_start(self, states: np.ndarray, goals: np.ndarray) -> bool:
        """``engage``: plan at the first tick (``start``; ``auto`` when Delta(G) > kappa(H), Theorem 5)."""
        mode = self.settings.engage
        if mode != 'auto':
            return mode == 'start'
        p = self.inner.problem
        r = float(self.radii.max()) if self.radii.size else 0.0
        graph = B.conflict_graph(states[:, :3], goals, self.radii, p.v_max, p.horizon, p.dt)
        return B.horizon_infeasible(graph, B.kappa(p.horizon, p.dt, r, p.v_max, p.u_max))

    def conflicting(self, positions: np.ndarray, goals: np.ndarray) -> bool:
        """Whether some pair i < j would come closer than r_i + r_j + margin if every drone flew the straight
        segment from ``positions`` to ``goals`` (N, 3) [m], all starting and arriving together.

        The difference of two such motions moves at constant velocity from p_i - p_j to g_i - g_j, so its least
        norm is :func:`..segments.origin_distance` (exact; the lock-step part of the planner's move rule,
        :mod:`.lacam`, held to the full r_i + r_j + margin). When no pair conflicts, that straight lock-step
        motion keeps every pair apart without help, and a stall is the MPC's slow approach, not a jam.
        """
        n = len(positions)
        if n < 2:
            return False
        i, j = np.triu_indices(n, 1)
        d0, d1 = positions[i] - positions[j], goals[i] - goals[j]
        # a pair whose goals (or current places) are closer than need is held to that distance, as by the planner
        allowed = np.minimum(self.need[i, j], np.minimum(np.linalg.norm(d0, axis=1), np.linalg.norm(d1, axis=1)))
        return bool(np.any(origin_distance(d0, d1) < allowed - 1e-9))
