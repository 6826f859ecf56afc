"""The paper's per-run metrics of a recorded run, computed with the core's definitions.

Every quantity uses the one definition in :mod:`drone_density_ros.core`: separation and
violations from :mod:`~drone_density_ros.core.safety`, reached / deadlock / outcome and the
trajectory metrics (pairwise distances, step distance, jerk = third derivative of position)
from :mod:`~drone_density_ros.core.metrics`.

Where things come from:

* **trajectory**: the drones' odometry on one time grid. When every drone has a state at the
  same, uniformly spaced stamps (the lock-step graph) those samples are used as they are;
  otherwise the odometry is linearly interpolated onto a uniform grid of the control period
  (the scenario's ``dt``, else the median odometry period) over the time all drones overlap.
* **safety radii**: the scenario (``--scenario`` or the one the recorder stored in the bag),
  else the monitor's ``safety_spheres`` markers (diameter = 2 r), else the ``radius`` key of the
  drones' ``drone_<i>/sim`` diagnostics; without any of these the analysis stops with
  :class:`AnalysisError`.
* **goals**: the last goal recorded on ``/drone_<i>/goal``, else the scenario's.
* **outcome**: the last value of the monitor's ``/monitor/outcome`` when the bag has it
  (``outcome_source`` = ``monitor``); else, with a scenario, classified from the trajectory
  with :func:`core.metrics.classify` exactly as the engine does, tick by tick (``classified``;
  ``running`` if nothing was decided before the recording ended); else ``unknown`` (``none``).
* **MPC steps, solve times, fallbacks**: ``/coordinator/stats`` (one JSON object per tick);
  solve times fall back to ``/coordinator/solve_time_ms``.

Times are ROS (sim) seconds; ``time_to_goal_s`` is measured from the first trajectory sample.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from ..core.metrics import ProgressTracker, classify, closed_loop_margins, is_reached, jerk_series, trajectory_metrics
from ..core.safety import separation_margins, violations
from ..core.scenario import RunSettings, Scenario
from .bag_data import BagData

__all__ = ['AnalysisError', 'Trajectory', 'RunAnalysis', 'build_trajectory', 'resolve_radii', 'analyze_run',
           'violation_events', 'RUN_COLUMNS']

RUN_COLUMNS = ('bag', 'scenario', 'n_drones', 'outcome', 'outcome_source', 'time_to_goal_s', 'steps', 'sim_time_s',
               'min_separation_m', 'min_separation_margin_m', 'max_distance_m', 'mean_pairwise_distance_m',
               'mean_step_distance_m', 'jerk_integral_m2ps5', 'jerk_mean_mps3', 'solve_time_ms_mean', 'solve_time_ms_p95',
               'solve_time_ms_max', 'fallbacks', 'violations', 'min_boundary_clearance_m', 'min_separation_margin_ct_m',
               'min_boundary_clearance_ct_m', 'violations_between_samples', 'airspace_violations')
"""Columns of ``runs.csv`` (one row per run), the paper's per-run metrics."""


class AnalysisError(ValueError):
    """The bag lacks what a metric needs (the message says what and how to supply it)."""


@dataclass
class Trajectory:
    """The swarm on one time grid.

    Attributes
    ----------
    times_s : array (T,)
        Sample times [s of ROS time], uniformly spaced by ``dt``.
    positions, velocities : array (T, N, 3)
        [m], [m/s]; world frame.
    drone_ids : list of int
        Drone index i of each of the N columns.
    dt : float
        Sample period [s].
    resampled : bool
        Whether the odometry was interpolated (False: the recorded samples themselves).
    """

    times_s: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    drone_ids: list
    dt: float
    resampled: bool


@dataclass
class RunAnalysis:
    """Everything :func:`analyze_run` computed.

    Attributes
    ----------
    metrics : dict
        The per-run metrics (``metrics.json``); see :func:`analyze_run`.
    trajectory : Trajectory
        The swarm on its time grid.
    radii : array (N,)
        Safety radii [m] of the trajectory's drones.
    goals : array (N, 3) or None
        Goals [m].
    scenario : Scenario or None
        The scenario used.
    margins : dict of str to array
        Columns of ``margins.csv``, one row per trajectory sample.
    pair_distances : array (T, P)
        ||p_k - p_l|| [m] of every pair (upper triangle order), per sample.
    pairs : list of (int, int)
        Drone ids of each pair column.
    stats : list of dict
        The ``/coordinator/stats`` objects of the bag.
    run_end_s : float or None
        Time [s] of the sample at which the outcome was decided (None: not decided).
    """

    metrics: dict
    trajectory: Trajectory
    radii: np.ndarray
    goals: np.ndarray | None
    scenario: Scenario | None
    margins: dict = field(default_factory=dict)
    pair_distances: np.ndarray | None = None
    pairs: list = field(default_factory=list)
    stats: list = field(default_factory=list)
    run_end_s: float | None = None


def _uniform(stamps_ns: np.ndarray) -> bool:
    """Whether stamps are evenly spaced (within 1 us)."""
    if len(stamps_ns) < 3:
        return True
    d = np.diff(stamps_ns)
    return bool(d.min() > 0 and d.max() - d.min() <= 1000)


def build_trajectory(data: BagData, dt: float | None = None) -> Trajectory:
    """Put every drone's odometry on one uniform time grid (see the module docstring).

    Parameters
    ----------
    data : BagData
        A loaded bag with odometry.
    dt : float, optional
        Grid period [s] (the control period); default: the median odometry period.

    Returns
    -------
    Trajectory
        The samples.

    Raises
    ------
    AnalysisError
        If the drones' odometry never overlaps in time.
    """
    ids = data.drone_ids
    series = [data.odom[i] for i in ids]
    common = series[0].stamps_ns
    for s in series[1:]:
        common = np.intersect1d(common, s.stamps_ns)
    period_ns = None if dt is None else int(round(dt * 1e9))
    spacing_ok = len(common) >= 2 and _uniform(common) and (period_ns is None or abs(int(np.diff(common)[0]) - period_ns) <= 1000)
    lo = max(int(s.stamps_ns[0]) for s in series)
    hi = min(int(s.stamps_ns[-1]) for s in series)
    if len(common) == 1 and lo == hi:
        spacing_ok = True
    if spacing_ok and len(common) and common[0] == lo and common[-1] == hi:
        idx = [np.searchsorted(s.stamps_ns, common) for s in series]
        pos = np.stack([s.positions[k] for s, k in zip(series, idx)], axis=1)
        vel = np.stack([s.velocities[k] for s, k in zip(series, idx)], axis=1)
        step = float(np.diff(common).mean()) * 1e-9 if len(common) > 1 else (dt or 0.1)
        return Trajectory(common * 1e-9, pos, vel, ids, dt or step, False)
    if hi < lo:
        raise AnalysisError('the drones\' odometry never overlaps in time: '
                            + ', '.join(f'drone {i} {s.times_s[0]:.2f}..{s.times_s[-1]:.2f} s' for i, s in zip(ids, series)))
    if period_ns is None:
        diffs = np.concatenate([np.diff(s.stamps_ns) for s in series if len(s.stamps_ns) > 1] or [np.array([100_000_000])])
        period_ns = max(1, int(np.median(diffs)))
    grid = np.arange(lo, hi + 1, period_ns, dtype=np.int64)
    x = grid.astype(float)
    pos = np.stack([np.column_stack([np.interp(x, s.stamps_ns.astype(float), s.positions[:, a]) for a in range(3)])
                    for s in series], axis=1)
    vel = np.stack([np.column_stack([np.interp(x, s.stamps_ns.astype(float), s.velocities[:, a]) for a in range(3)])
                    for s in series], axis=1)
    return Trajectory(grid * 1e-9, pos, vel, ids, period_ns * 1e-9, True)


def resolve_radii(data: BagData, ids: list[int], scenario: Scenario | None) -> tuple[np.ndarray, str]:
    """The safety radii of the drones ``ids`` and where they came from.

    Parameters
    ----------
    data : BagData
        The loaded bag.
    ids : list of int
        Drone indices.
    scenario : Scenario or None
        The scenario to use (first choice).

    Returns
    -------
    radii : array (N,)
        [m].
    source : str
        ``scenario``, ``markers`` or ``diagnostics``.

    Raises
    ------
    AnalysisError
        If the radii are not known, or the scenario has fewer drones than the bag.
    """
    if scenario is not None:
        if max(ids) >= scenario.n:
            raise AnalysisError(f'the bag has drone {max(ids)} but the scenario {scenario.name!r} has only {scenario.n} '
                                'drones: pass the scenario the run used (--scenario FILE)')
        return scenario.radii[ids], 'scenario'
    if all(i in data.marker_radii for i in ids):
        return np.array([data.marker_radii[i] for i in ids]), 'markers'
    found = {}
    for rec in data.diagnostics:
        if rec.name.endswith('/sim') and 'radius' in rec.values:
            try:
                found[rec.name.split('/')[0]] = float(rec.values['radius'])
            except ValueError:
                continue
    if all(f'drone_{i}' in found for i in ids):
        return np.array([found[f'drone_{i}'] for i in ids]), 'diagnostics'
    why = f' ({data.scenario_error})' if data.scenario_error else ''
    raise AnalysisError('the safety radii are unknown: the bag stores no scenario (recorder parameter scenario), no monitor '
                        f'safety_spheres markers and no drone diagnostics with a radius{why}; '
                        'pass the run\'s scenario with --scenario FILE')


def violation_events(times_s: np.ndarray, positions: np.ndarray, radii: np.ndarray, ids: list[int]) -> list[dict]:
    """Separation violations (:func:`core.safety.violations`) grouped into events per pair.

    Parameters
    ----------
    times_s : array (T,)
        Sample times [s].
    positions : array (T, N, 3)
        Positions [m].
    radii : array (N,)
        Safety radii [m].
    ids : list of int
        Drone index of each column.

    Returns
    -------
    list of dict
        One per maximal run of consecutive violating samples of a pair: ``pair`` [i, j] (drone
        ids), ``start_s``, ``end_s``, ``samples``, ``max_depth_m`` (largest r_k + r_l - ||p_k - p_l||)
        and ``time_of_max_s``.
    """
    open_: dict[tuple[int, int], dict] = {}
    events: list[dict] = []
    for k, t in enumerate(times_s):
        now = {}
        for a, b, depth in violations(positions[k], radii):
            now[(a, b)] = depth
        for pair in list(open_):
            if pair not in now:
                events.append(open_.pop(pair))
        for (a, b), depth in now.items():
            ev = open_.get((a, b))
            if ev is None:
                ev = open_[(a, b)] = {'pair': [ids[a], ids[b]], 'start_s': float(t), 'end_s': float(t), 'samples': 0,
                                      'max_depth_m': 0.0, 'time_of_max_s': float(t)}
            ev['end_s'] = float(t)
            ev['samples'] += 1
            if depth > ev['max_depth_m']:
                ev['max_depth_m'], ev['time_of_max_s'] = float(depth), float(t)
    events += list(open_.values())
    return sorted(events, key=lambda e: (e['start_s'], e['pair']))


def _goals(data: BagData, ids: list[int], scenario: Scenario | None) -> tuple[np.ndarray | None, str]:
    """Goals of the drones: recorded last goals, else the scenario's."""
    if all(i in data.goals for i in ids):
        return np.array([data.goals[i].last for i in ids]), 'bag'
    if scenario is not None and max(ids) < scenario.n:
        return scenario.goals[ids], 'scenario'
    return None, 'none'


def _no_plan_streaks(stats: list[dict], times_s: np.ndarray) -> np.ndarray:
    """Consecutive unverified controller ticks strictly before each sample time (the engine's streak)."""
    ticks = sorted((float(s['t']), bool(s.get('verified', True))) for s in stats if isinstance(s.get('t'), (int, float)))
    out = np.zeros(len(times_s), dtype=int)
    streak, j = 0, 0
    for k, t in enumerate(times_s):
        while j < len(ticks) and ticks[j][0] < t - 1e-6:
            streak = 0 if ticks[j][1] else streak + 1
            j += 1
        out[k] = streak
    return out


def _classify(traj: Trajectory, goals: np.ndarray, sc: Scenario, stats: list[dict]) -> tuple[str, float | None]:
    """Outcome and its time [s since the first sample] with the engine's tick-by-tick classification."""
    states = np.concatenate([traj.positions, traj.velocities], axis=2)
    tracker = ProgressTracker(goals, sc.run, traj.dt)
    streaks = _no_plan_streaks(stats, traj.times_s)
    t0 = traj.times_s[0]
    for k in range(len(traj.times_s)):
        tracker.update(states[k])
        decided = classify(states[k], goals, traj.times_s[k] - t0, sc.run, tracker, int(streaks[k]), sc.domain,
                           sc.radii)
        if decided is not None:
            return decided, float(traj.times_s[k] - t0)
    return 'running', None


def _first_reached(traj: Trajectory, goals: np.ndarray, run: RunSettings) -> float | None:
    """Time [s since the first sample] of the first sample at which every drone has reached its goal."""
    states = np.concatenate([traj.positions, traj.velocities], axis=2)
    for k in range(len(traj.times_s)):
        if is_reached(states[k], goals, run):
            return float(traj.times_s[k] - traj.times_s[0])
    return None


def _stats_metrics(data: BagData, stats: list[dict], t_end: float | None) -> dict:
    """Solve-time statistics and fallbacks of the run's controller ticks (or /coordinator/solve_time_ms)."""
    out: dict = {}
    solve = np.array([s['solve_time_ms'] for s in stats if isinstance(s.get('solve_time_ms'), (int, float))], float)
    source = 'coordinator/stats'
    if not solve.size and data.solve_time_ms is not None:
        keep = np.ones(len(data.solve_time_ms.values), bool) if t_end is None else data.solve_time_ms.times_s < t_end - 1e-6
        solve, source = data.solve_time_ms.values[keep], 'coordinator/solve_time_ms'
    if solve.size:
        out.update(solve_time_ms_mean=float(solve.mean()), solve_time_ms_median=float(np.median(solve)),
                   solve_time_ms_p95=float(np.percentile(solve, 95)), solve_time_ms_max=float(solve.max()),
                   solve_time_source=source)
    else:
        out.update(solve_time_ms_mean=None, solve_time_ms_median=None, solve_time_ms_p95=None, solve_time_ms_max=None,
                   solve_time_source='none')
    kinds = Counter(str(s['fallback']) for s in stats if s.get('fallback'))
    out['fallbacks'] = int(sum(kinds.values())) if stats else None
    out['fallback_kinds'] = dict(kinds)
    totals = [s['fallbacks_total'] for s in stats if isinstance(s.get('fallbacks_total'), (int, float))]
    out['fallbacks_total_reported'] = int(totals[-1]) if totals else None
    out['statuses'] = dict(Counter(str(s.get('status')) for s in stats)) if stats else {}
    streaks = [s['infeasible_streak'] for s in stats if isinstance(s.get('infeasible_streak'), (int, float))]
    out['infeasible_streak_max'] = int(max(streaks)) if streaks else None
    margins = [s['min_predicted_margin_m'] for s in stats if isinstance(s.get('min_predicted_margin_m'), (int, float))]
    out['min_predicted_margin_m'] = float(min(margins)) if margins else None
    return out


def _hold(series, times_s: np.ndarray) -> np.ndarray:
    """Sample-and-hold of a recorded series at ``times_s`` (NaN before its first value)."""
    idx = np.searchsorted(series.times_s, times_s + 1e-9, side='right') - 1
    out = np.full(len(times_s), np.nan)
    ok = idx >= 0
    out[ok] = series.values[idx[ok]]
    return out


def _run_end(data: BagData, traj: Trajectory, outcome: str, source: str, decided_at: float | None,
             time_to_goal: float | None) -> float | None:
    """Absolute time [s] of the sample at which the run's outcome was decided (None: not decided)."""
    t0 = float(traj.times_s[0])
    if outcome == 'reached' and time_to_goal is not None:
        return t0 + time_to_goal
    if source == 'classified' and decided_at is not None:
        return t0 + decided_at
    if source == 'monitor' and outcome not in ('running', 'unknown'):
        t_out = next((t for t, o in data.outcome if o == outcome), None)
        if t_out is not None:
            k = int(np.searchsorted(traj.times_s, t_out + 1e-9, side='right')) - 1
            return float(traj.times_s[max(k, 0)])
    return None


def _window(traj: Trajectory, t_end: float | None) -> Trajectory:
    """The samples up to and including t_end [s] (all of them for None)."""
    if t_end is None:
        return traj
    k = int(np.searchsorted(traj.times_s, t_end + 1e-9, side='right'))
    return Trajectory(traj.times_s[:k], traj.positions[:k], traj.velocities[:k], traj.drone_ids, traj.dt, traj.resampled)


def _separation(traj: Trajectory, radii: np.ndarray) -> dict:
    """Smallest centre distance and margin (with pair and time) of a trajectory."""
    ids, pos, n = traj.drone_ids, traj.positions, len(traj.drone_ids)
    if n < 2 or not len(pos):
        return {'min_separation_m': None, 'min_separation_margin_m': None, 'min_separation_pair': None,
                'min_separation_time_s': None}
    i, j = np.triu_indices(n, 1)
    d = np.linalg.norm(pos[:, i] - pos[:, j], axis=-1)
    margins = separation_margins(pos, radii)
    k, p = np.unravel_index(int(np.argmin(margins)), margins.shape)
    return {'min_separation_m': float(d.min()), 'min_separation_margin_m': float(margins.min()),
            'min_separation_pair': [ids[i[p]], ids[j[p]]], 'min_separation_time_s': float(traj.times_s[k])}


def _between_samples(traj: Trajectory, radii: np.ndarray, sc: Scenario | None) -> dict:
    """Separation and airspace in continuous time between the recorded samples (:func:`core.metrics.closed_loop_margins`
    with the constant acceleration between consecutive samples): the smallest margins and the violations
    (steps with a pair closer than r_k + r_l, or a ball outside, at some time). Needs the recorded samples
    themselves (not resampled) and the scenario's airspace; else the keys are None with the reason.
    """
    keys = ('min_separation_margin_ct_m', 'min_boundary_clearance_ct_m', 'violations_between_samples',
            'airspace_violations')
    why = ('resampled odometry' if traj.resampled else 'no scenario (airspace unknown)' if sc is None
           else 'fewer than two samples' if len(traj.times_s) < 2 else None)
    if why is not None:
        return {**dict.fromkeys(keys), 'continuous_time': f'not computed: {why}'}
    states = np.concatenate([traj.positions, traj.velocities], axis=-1)
    cl = closed_loop_margins(states, None, radii, sc.domain, traj.dt)
    finite = cl.separation_ct_m[np.isfinite(cl.separation_ct_m)]
    return {'min_separation_margin_ct_m': float(finite.min()) if finite.size else None,
            'min_boundary_clearance_ct_m': float(np.nanmin(cl.clearance_ct_m)),
            'violations_between_samples': len(cl.pair_violations), 'airspace_violations': len(cl.airspace_violations),
            'continuous_time': 'constant acceleration between consecutive samples'}


def analyze_run(data: BagData, scenario: Scenario | None = None) -> RunAnalysis:
    """Compute the per-run metrics of a loaded bag.

    The run ends at the sample at which its outcome was decided (``run_end_time_s``; the graph may
    record a tick or two more before it stops): the metrics cover the samples up to it and the
    controller ticks before it, as the engine's summary does. ``after_outcome`` reports what the
    bag holds beyond (samples, smallest separation, violations), so nothing recorded is ignored.

    Parameters
    ----------
    data : BagData
        From :func:`~drone_density_ros.analysis.bag_data.load_bag`.
    scenario : Scenario, optional
        The run's scenario; default: the one stored in the bag, if any.

    Returns
    -------
    RunAnalysis
        ``metrics`` holds: ``outcome``, ``outcome_source``, ``time_to_goal_s``, ``steps`` (MPC ticks),
        ``sim_time_s``, ``min_separation_m`` (smallest centre distance [m]), ``min_separation_margin_m``
        (smallest ||p_k - p_l|| - (r_k + r_l) [m]) with its pair and time, ``violations`` (events, see
        :func:`violation_events`), ``violation_samples`` (sample-pair count, like the engine's
        summary), the :func:`core.metrics.trajectory_metrics` (``max_distance_m``,
        ``mean_pairwise_distance_m``, ``mean_step_distance_m``, ``jerk_integral_m2ps5``,
        ``jerk_mean_mps3``) plus ``jerk_max_mps3``, solve-time mean / median / p95 / max [ms],
        fallbacks, ``min_boundary_clearance_m`` (with a domain), the recorded monitor minima and
        ``message_counts``. The margins table and ``pair_distances`` cover the whole recording.

    Raises
    ------
    AnalysisError
        If the safety radii cannot be determined or the odometry does not overlap.
    """
    sc = scenario if scenario is not None else data.scenario
    full = build_trajectory(data, sc.dt if sc is not None else None)
    ids = full.drone_ids
    radii, radii_source = resolve_radii(data, ids, sc)
    goals, goals_source = _goals(data, ids, sc)
    n = len(ids)
    m: dict = {'bag': data.path, 'scenario': sc.name if sc is not None else None,
               'scenario_source': ('argument' if scenario is not None else 'bag') if sc is not None else 'none',
               'n_drones': n, 'drone_ids': ids, 'radii_m': radii.tolist(), 'radii_source': radii_source,
               'goals_source': goals_source, 'start_time_s': float(full.times_s[0]),
               'recording_end_time_s': float(full.times_s[-1]), 'sample_period_s': full.dt, 'resampled': full.resampled}
    # outcome, and the end of the run
    outcomes = [o for _, o in data.outcome]
    time_to_goal = decided_at = None
    if outcomes:
        m['outcome'], m['outcome_source'] = outcomes[-1], 'monitor'
        if outcomes[-1] == 'reached' and goals is not None:
            time_to_goal = _first_reached(full, goals, sc.run if sc is not None else RunSettings())
        if outcomes[-1] == 'reached' and time_to_goal is None:
            t_out = next(t for t, o in data.outcome if o == 'reached')
            time_to_goal = float(t_out - full.times_s[0])
    elif sc is not None and goals is not None:
        m['outcome'], decided_at = _classify(full, goals, sc, data.stats)
        m['outcome_source'] = 'classified'
        time_to_goal = decided_at if m['outcome'] == 'reached' else None
    else:
        m['outcome'], m['outcome_source'] = 'unknown', 'none'
    m['time_to_goal_s'] = time_to_goal
    t_end = _run_end(data, full, m['outcome'], m['outcome_source'], decided_at, time_to_goal)
    traj = _window(full, t_end)
    pos = traj.positions
    m.update(run_end_time_s=float(traj.times_s[-1]), sim_time_s=float(traj.times_s[-1] - traj.times_s[0]),
             samples=int(len(traj.times_s)))
    stats = [s for s in data.stats if t_end is None or not isinstance(s.get('t'), (int, float)) or s['t'] < t_end - 1e-6]
    plan_counts = [int(np.sum(p.times_s < t_end - 1e-6)) if t_end is not None else len(p.times_s) for p in data.plans.values()]
    if stats:
        m['steps'], m['steps_source'] = len(stats), 'coordinator/stats'
    elif plan_counts and max(plan_counts):
        m['steps'], m['steps_source'] = max(plan_counts), 'plans'
    else:
        m['steps'], m['steps_source'] = int(len(traj.times_s) - 1), 'samples'
    # separation and violations (core.safety), trajectory metrics (core.metrics)
    m.update(_separation(traj, radii))
    events = violation_events(full.times_s, full.positions, radii, ids)
    run_events = [e for e in events if t_end is None or e['start_s'] <= t_end + 1e-9]
    m['violations'] = run_events
    m['violation_samples'] = int(sum(e['samples'] for e in run_events))
    m['violation_max_depth_m'] = float(max((e['max_depth_m'] for e in run_events), default=0.0))
    tm = trajectory_metrics(pos, radii, traj.dt)
    for key in ('max_distance_m', 'mean_pairwise_distance_m', 'mean_step_distance_m', 'jerk_integral_m2ps5', 'jerk_mean_mps3'):
        m[key] = tm[key] if n > 1 or key not in ('max_distance_m', 'mean_pairwise_distance_m') else None
    jn = np.linalg.norm(jerk_series(pos, traj.dt), axis=-1)
    m['jerk_max_mps3'] = float(jn.max()) if jn.size else 0.0
    m['max_speed_mps'] = float(np.linalg.norm(traj.velocities, axis=-1).max())
    if goals is not None:
        m['final_goal_distance_max_m'] = float(np.linalg.norm(pos[-1] - goals, axis=-1).max())
    clearance = sc.domain.clearance(full.positions) - radii[None, :] if sc is not None else None
    m['min_boundary_clearance_m'] = float(clearance[:len(pos)].min()) if clearance is not None else None
    m.update(_between_samples(traj, radii, sc))
    m.update(_stats_metrics(data, stats, t_end))
    extra = len(full.times_s) - len(traj.times_s)
    k = len(traj.times_s)
    tail = Trajectory(full.times_s[k:], full.positions[k:], full.velocities[k:], ids, full.dt, full.resampled)
    m['after_outcome'] = {'samples': extra, 'violations': [e for e in events if e not in run_events],
                          'min_separation_m': _separation(tail, radii)['min_separation_m'] if extra else None}
    m['monitor'] = {name: {'min': float(np.nanmin(s.values)), 'last': float(s.values[-1]), 'messages': int(len(s.values))}
                    for name, s in sorted(data.monitor.items()) if len(s.values)}
    m['message_counts'] = dict(sorted(data.message_counts.items()))
    # margins over the whole recording
    i, j = np.triu_indices(n, 1)
    fpos = full.positions
    pair_d = np.linalg.norm(fpos[:, i] - fpos[:, j], axis=-1) if n > 1 else np.zeros((len(fpos), 0))
    table = {'t_s': full.times_s}
    if n > 1:
        margins = separation_margins(fpos, radii)
        closest = np.argmin(margins, axis=1)
        table.update(min_distance_m=pair_d.min(axis=1), min_margin_m=margins.min(axis=1),
                     required_separation_m=(radii[i] + radii[j])[closest],
                     closest_pair=np.array([f'{ids[i[c]]}-{ids[j[c]]}' for c in closest]))
    if clearance is not None:
        table['boundary_clearance_m'] = clearance.min(axis=1)
    if data.stats:
        by_t = {round(float(s['t']), 6): s for s in data.stats if isinstance(s.get('t'), (int, float))}
        table['solve_time_ms'] = np.array([float(by_t[round(float(t), 6)].get('solve_time_ms', np.nan))
                                           if round(float(t), 6) in by_t else np.nan for t in full.times_s])
    for name, s in sorted(data.monitor.items()):
        table[f'monitor_{name}'] = _hold(s, full.times_s)
    pairs = [(ids[a], ids[b]) for a, b in zip(i, j)]
    return RunAnalysis(m, full, radii, goals, sc, table, pair_d, pairs, data.stats, t_end)
