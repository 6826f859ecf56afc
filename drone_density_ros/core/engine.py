"""Headless lock-step closed loop: the same step the ROS graph runs, without ROS.

Each tick: classify the state the run is judged on (:func:`.metrics.classify`; the true state, or the robust
controller's nominal swarm, :meth:`Engine.judged_states`), call the controller (any
:class:`.controller.Controller`; by default the scenario's, :func:`.controller.make_controller`)
on what the plant lets it observe, apply the first input to the plant, advance the simulated clock
by dt. The plant is the seam for the world the drones fly in (:func:`make_plant`): the exact double
integrator with its physical limits (:class:`ExactPlant`, observed exactly), or under the scenario's
``uncertainty:`` section gusts on the drones and noisy, late, lost odometry
(:class:`.uncertainty.world.UncertainPlant`). Deterministic for a given scenario and seeds.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from .dynamics import DoubleIntegrator
from .metrics import ClosedLoopMargins, ProgressTracker, classify, closed_loop_margins, goal_distances, trajectory_metrics
from .controller import Controller, MPCResult, make_controller
from .reachability import unreachable_reason
from .safety import min_separation
from .scenario import Scenario
from .uncertainty.robust import judged_run
from .uncertainty.world import UncertainPlant

__all__ = ['Engine', 'ExactPlant', 'RunResult', 'make_plant', 'simulate', 'SUMMARY_KEYS']

SUMMARY_KEYS = ('outcome', 'steps', 'sim_time_s', 'min_separation_m', 'min_separation_margin_m', 'fallbacks',
                'step_ms_median', 'step_ms_p95')


@dataclass
class RunResult:
    """A closed-loop run: per-tick records and the summary.

    Attributes
    ----------
    outcome : str
        ``reached``, ``unreachable``, ``deadlock``, ``infeasible`` or ``time_limit`` (:mod:`.metrics`).
    times : array (T+1,)
        Simulated time of each state [s].
    states : array (T+1, N, 6)
        Positions [m] and velocities [m/s].
    inputs : array (T, N, 3)
        Applied inputs [m/s^2].
    step_s : array (T,)
        Wall time of each controller call [s].
    statuses, fallbacks : list of str
        MPC status and fallback kind (or '') per tick.
    iterations, pairs_kept : array (T,)
        Solver iterations and pairs kept after pruning per tick.
    min_separation_m, min_margin_m : array (T+1,)
        Smallest pairwise distance and distance minus r_k + r_l per state [m] (NaN where a
        sample was not observed: the bring-up's supervisor missed a drone's state).
    goal_distance_m : array (T+1, N)
        Distance of each drone to its goal [m].
    margins : ClosedLoopMargins
        Separation and airspace margins at the samples and over every step in continuous time
        (:func:`.metrics.closed_loop_margins`).
    violations : list of (tick, k, l, depth_m)
        Separation violations of the closed loop in continuous time, at any time of step
        ``tick`` (should be empty); ``margins.airspace_violations`` likewise for the airspace.
    clamps : dict
        How often the plant clamped the input or the speed (should be zero).
    wall_time_s : float
        Wall time of the whole run [s].
    coordination : dict or None
        With a coordination layer (the scenario's ``coordination`` section): its account of the run
        (:func:`coordination_record`), also in the summary as ``coordination``; None without one.
    uncertainty : dict or None
        Under an ``uncertainty:`` section (:func:`uncertainty_record`): the tube, the judged tolerances, the
        largest estimate errors, disturbance and deviation from the nominal plan that occurred; also in the
        summary as ``uncertainty``; None without one.
    """

    scenario: Scenario
    outcome: str
    times: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    step_s: np.ndarray
    statuses: list
    fallbacks: list
    iterations: np.ndarray
    pairs_kept: np.ndarray
    min_separation_m: np.ndarray
    min_margin_m: np.ndarray
    goal_distance_m: np.ndarray
    violations: list
    clamps: dict
    wall_time_s: float
    plans: list = field(default_factory=list)
    margins: ClosedLoopMargins | None = None
    coordination: dict | None = None
    uncertainty: dict | None = None

    def _min(self, name: str):
        values = getattr(self.margins, name) if self.margins is not None else np.zeros(0)
        return float(np.nanmin(values)) if values.size and not np.all(np.isnan(values)) else None

    def summary(self) -> dict:
        """The run's summary (the keys of ``simulate --json``)."""
        sc = self.scenario
        step_ms = self.step_s * 1000.0
        metrics = trajectory_metrics(self.states[:, :, :3], sc.radii, sc.dt)
        counts = Counter(self.statuses)
        fb = Counter(f for f in self.fallbacks if f)
        reached_at = float(self.times[-1]) if self.outcome == 'reached' else None
        return {
            'scenario': sc.name, 'n_drones': sc.n, 'solver': sc.mpc.solver, 'horizon': sc.mpc.horizon,
            'terminal': sc.mpc.terminal, 'outcome': self.outcome, 'steps': int(len(self.inputs)),
            'sim_time_s': float(self.times[-1]), 'time_to_goal_s': reached_at,
            'min_separation_m': float(np.nanmin(self.min_separation_m)) if sc.n > 1 else None,   # NaN: not observed
            'min_separation_margin_m': float(np.nanmin(self.min_margin_m)) if sc.n > 1 else None,
            # continuous time: between the samples, from the inputs the plant applied
            'min_separation_margin_ct_m': self._min('separation_ct_m') if sc.n > 1 else None,
            'min_clearance_margin_m': self._min('clearance_m'), 'min_clearance_margin_ct_m': self._min('clearance_ct_m'),
            'violations': len(self.violations),
            'airspace_violations': len(self.margins.airspace_violations) if self.margins is not None else 0,
            'fallbacks': int(sum(fb.values())), 'fallback_kinds': dict(fb),
            'statuses': dict(counts),
            'step_ms_median': float(np.median(step_ms)) if step_ms.size else 0.0,
            'step_ms_p95': float(np.percentile(step_ms, 95)) if step_ms.size else 0.0,
            'step_ms_max': float(step_ms.max()) if step_ms.size else 0.0,
            'step_ms_mean': float(step_ms.mean()) if step_ms.size else 0.0,
            'iterations_mean': float(self.iterations.mean()) if self.iterations.size else 0.0,
            'max_distance_m': metrics['max_distance_m'], 'mean_pairwise_distance_m': metrics['mean_pairwise_distance_m'],
            'mean_step_distance_m': metrics['mean_step_distance_m'], 'jerk_integral_m2ps5': metrics['jerk_integral_m2ps5'],
            'jerk_mean_mps3': metrics['jerk_mean_mps3'],
            'final_goal_distance_max_m': float(self.goal_distance_m[-1].max()),
            'accel_clamps': self.clamps['accel'], 'speed_clamps': self.clamps['speed'],
            'wall_time_s': self.wall_time_s,
            'unreachable_reason': (unreachable_reason(sc.domain, sc.radii, self.states[-1][:, :3], sc.goals)
                                   if self.outcome == 'unreachable' else None),
            **({'coordination': dict(self.coordination)} if self.coordination is not None else {}),
            **({'uncertainty': dict(self.uncertainty)} if self.uncertainty is not None else {}),
        }

    def save_npz(self, path) -> None:
        """Write the per-tick arrays to a compressed ``.npz`` file."""
        np.savez_compressed(path, times=self.times, states=self.states, inputs=self.inputs, step_s=self.step_s,
                            iterations=self.iterations, pairs_kept=self.pairs_kept, min_separation_m=self.min_separation_m,
                            min_margin_m=self.min_margin_m, goal_distance_m=self.goal_distance_m,
                            **({} if self.margins is None else {
                                'min_margin_ct_m': self.margins.separation_ct_m,
                                'min_clearance_m': self.margins.clearance_m,
                                'min_clearance_ct_m': self.margins.clearance_ct_m}),
                            statuses=np.array(self.statuses), fallbacks=np.array(self.fallbacks),
                            radii=self.scenario.radii, goals=self.scenario.goals)


class ExactPlant:
    """The paper's plant: the exact double integrator with its physical limits (:class:`.dynamics.DoubleIntegrator`),
    observed exactly. ``state`` is the true (N, 6) state, ``observe()`` what the controller is given, ``step(u)``
    one period (returns the clamp flags), ``applied`` the accelerations applied over every period [m/s^2].
    """

    def __init__(self, state: np.ndarray, v_max: float, u_max: float, dt: float):
        self.plant = DoubleIntegrator(v_max, u_max, dt)
        self.state = np.array(state, dtype=float)
        self.applied: list[np.ndarray] = []

    def observe(self) -> np.ndarray:
        """The true (N, 6) state: observed exactly."""
        return self.state

    def step(self, u: np.ndarray):
        """Apply inputs (N, 3) [m/s^2] for one period; returns the clamp flags (accel, speed)."""
        self.applied.append(np.asarray(u, dtype=float))
        self.state, u_over, v_over = self.plant.step(self.state, u)
        return u_over, v_over


def make_plant(scenario: Scenario):
    """The plant of ``scenario``: :class:`ExactPlant`, or :class:`.uncertainty.world.UncertainPlant` when its
    ``uncertainty:`` section declares any uncertainty.
    """
    if scenario.uncertainty.enabled:
        return UncertainPlant(scenario.initial_state, scenario.v_max, scenario.u_max, scenario.dt, scenario.uncertainty,
                              travel=scenario.goals - scenario.starts)
    return ExactPlant(scenario.initial_state, scenario.v_max, scenario.u_max, scenario.dt)


class Engine:
    """Step-by-step closed loop of one scenario; :func:`simulate` runs it to the end.

    The ROS graph runs exactly this sequence, split across nodes: the coordinator calls
    :meth:`control`, each drone simulator applies :meth:`plant_step` to its own state.
    """

    def __init__(self, scenario: Scenario, controller: Controller | None = None, plant=None):
        self.scenario = scenario
        self.controller = controller if controller is not None else make_controller(scenario)
        self.plant = plant if plant is not None else make_plant(scenario)
        self.goals = scenario.goals.copy()
        self.run = judged_run(scenario)
        self.tracker = ProgressTracker(self.goals, self.run, scenario.dt)
        self.state = self.plant.state.copy()
        self.t = 0.0
        self.tick = 0
        self.no_plan_streak = 0
        self.tracker.update(self.judged_states())

    def judged_states(self) -> np.ndarray:
        """(N, 6): the states the run is judged on: the true ones, or the nominal swarm's of a controller that
        flies one (:class:`.uncertainty.robust.RobustController`: the true drones are within its tube).
        """
        nominal = getattr(self.controller, 'judged_states', None)
        return self.state if nominal is None else nominal

    def outcome(self) -> str | None:
        """The outcome decided now, or None."""
        return classify(self.judged_states(), self.goals, self.t, self.run, self.tracker, self.no_plan_streak,
                        self.scenario.domain, self.scenario.radii)

    def control(self) -> MPCResult:
        """Call the controller for what the plant lets it observe of the current state."""
        res = self.controller.solve(self.plant.observe(), self.goals)
        self.no_plan_streak = 0 if res.verified else self.no_plan_streak + 1
        if res.coordination is not None:
            self.tracker.credit(res.coordination['moves_completed'])
        return res

    def plant_step(self, u: np.ndarray):
        """Apply inputs (N, 3) for one period; returns the clamp flags (accel, speed)."""
        u_over, v_over = self.plant.step(u)
        self.state = self.plant.state
        self.tick += 1
        self.t = self.tick * self.scenario.dt
        self.tracker.update(self.judged_states())
        return u_over, v_over


def simulate(scenario: Scenario, keep_plans: bool = False, on_tick=None, controller: Controller | None = None,
             plant=None) -> RunResult:
    """Run ``scenario`` in lock-step until its outcome is decided (simulated time only).

    ``on_tick(engine, result)`` is called after every controller call (progress display);
    ``controller`` replaces the scenario's own (:func:`.controller.make_controller`), ``plant`` the
    scenario's plant (:func:`make_plant`; e.g. one whose disturbances an adversary chooses).
    """
    eng = Engine(scenario, controller, plant)
    sc = scenario
    states, inputs, step_s, statuses, fallbacks, iters, kept, plans = [eng.state.copy()], [], [], [], [], [], [], []
    clamps = Counter(accel=0, speed=0)
    t_start = time.perf_counter()
    outcome = eng.outcome()
    layer = None
    deviation = np.zeros(2)       # largest true ||p - p_nom||, ||v - v_nom|| at the ticks (robust controller)
    while outcome is None:
        res = eng.control()
        if sc.uncertainty.enabled:
            gap = eng.state - res.plan_states[:, 0]
            deviation = np.maximum(deviation, [np.linalg.norm(gap[:, :3], axis=1).max(),
                                               np.linalg.norm(gap[:, 3:], axis=1).max()])
        if res.coordination is not None:
            layer = coordination_record(res.coordination, layer)
        u_over, v_over = eng.plant_step(res.u0)
        clamps['accel'] += int(u_over.sum())
        clamps['speed'] += int(v_over.sum())
        states.append(eng.state.copy())
        inputs.append(res.u0)
        step_s.append(res.solve_time_s)
        statuses.append(res.status)
        fallbacks.append(res.fallback or '')
        iters.append(res.iterations)
        kept.append(res.pairs_kept)
        if keep_plans:
            plans.append(res.plan_states[:, :, :3])
        if on_tick is not None:
            on_tick(eng, res)
        outcome = eng.outcome()
    st = np.array(states)
    u = np.array(inputs).reshape(-1, sc.n, 3)
    distances = goal_distances(st[:, :, :3], sc.goals)
    seps = [min_separation(s[:, :3], sc.radii) for s in st]
    applied = np.array(eng.plant.applied).reshape(-1, sc.n, 3)
    margins = closed_loop_margins(st, applied, sc.radii, sc.domain, sc.dt,
                                  u_max=None if sc.uncertainty.enabled else sc.u_max)
    return RunResult(
        scenario=sc, outcome=outcome, times=np.arange(len(st)) * sc.dt, states=st,
        inputs=u, step_s=np.array(step_s), statuses=statuses, fallbacks=fallbacks,
        iterations=np.array(iters), pairs_kept=np.array(kept),
        min_separation_m=np.array([s[0] for s in seps]), min_margin_m=np.array([s[1] for s in seps]),
        goal_distance_m=distances, violations=margins.pair_violations,
        clamps=dict(clamps), wall_time_s=time.perf_counter() - t_start, plans=plans, margins=margins,
        coordination=layer, uncertainty=uncertainty_record(eng, deviation, distances) if sc.uncertainty.enabled else None)


def uncertainty_record(eng: Engine, deviation: np.ndarray, goal_distance_m: np.ndarray) -> dict:
    """A run's account of its uncertainty: whether the controller was robust, its tube (:mod:`.uncertainty.tube`),
    the tolerances the run was judged by, the largest estimate errors and disturbance that occurred, the largest
    true deviation from the plan at the ticks (for the robust controller: from the nominal swarm, <= z_p, z_v)
    and the ticks whose estimates left the bounds (``tube_exceeded``).
    """
    from .uncertainty.robust import tube_for

    from .uncertainty.tube import estimate_error_bounds
    from .uncertainty.wave import drone_arrivals

    sc, plant, u = eng.scenario, eng.plant, eng.scenario.uncertainty
    try:
        tube = tube_for(sc).to_dict()
    except ValueError:
        tube = None
    applied, commanded = np.array(plant.applied), np.array(plant.commanded)
    # how far from its goal a true drone may be when the run counts it arrived: the tube of the robust
    # controller's nominal swarm, or the estimate error of the trusting one
    slack = (tube or {}).get('z_p', 0.0) if u.robust else estimate_error_bounds(
        u.accel_disturbance_max, u.position_noise_m, u.velocity_noise_mps, u.max_age_s(sc.dt))[0]
    return {
        'robust': bool(sc.uncertainty.robust), 'tube': tube,
        'goal_tolerance_m': float(eng.run.goal_tolerance_m), 'rest_speed_mps': float(eng.run.rest_speed_mps),
        'estimate_error_max_m': float(plant.estimate_error[:, :, 0].max(initial=0.0)),
        'estimate_error_max_mps': float(plant.estimate_error[:, :, 1].max(initial=0.0)),
        'disturbance_max_mps2': float(np.linalg.norm(applied - commanded, axis=-1).max(initial=0.0)) if applied.size else 0.0,
        'deviation_max_m': float(deviation[0]), 'deviation_max_mps': float(deviation[1]),
        'tube_exceeded': int(eng.controller.counters.get('tube_exceeded', 0)),
        'arrival_tolerance_m': float(sc.run.goal_tolerance_m + slack),
        'drone_arrival_s': drone_arrivals(goal_distance_m, sc.run.goal_tolerance_m + slack, sc.dt),
    }


def coordination_record(tick: dict, so_far: dict | None) -> dict:
    """The run's account of the coordination layer after one more tick (``MPCResult.coordination``): plans
    found, failed plan attempts, stalled flights, the planning wall time summed over the run [s], the last
    attempt's reason (why the last search ended as it did) and the plan steps flown.
    """
    return {'plans': int(tick['plans']), 'failed_plans': int(tick['failed_plans']), 'stalls': int(tick['stalls']),
            'plan_s': (so_far or {}).get('plan_s', 0.0) + float(tick['plan_s']), 'reason': str(tick['reason']),
            'moves_completed': int(tick['moves_completed']), 'last_mode': str(tick['mode'])}
