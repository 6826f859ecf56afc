"""``bench --side-by-side``: the back-ends on the same whole runs -- success, time to the goals, path length,
fallbacks, per-tick time.

Issue 16 asked for the distributed back-end "side by side with the joint back-end on the same scenarios":
``bench --scaling`` times the first ticks only; this runs every scenario to its outcome. The scenarios are
those of ``bench --scaling`` (:func:`.scaling.scaling_scenario`: N drones, r = 1 m, V = 2.5 m/s,
U = 3 m/s^2, H = 5, in a cube of side 8 m (N / 25)^(1/3), the density of the N = 25 benchmark; time
limit 60 s), for N = 7, 25 and 100 by default (``--only N`` picks others: a whole run at N = 1000 takes
hours on this machine, 3-4 s a tick), both generators, each through the headless engine
(:func:`..core.engine.simulate`) with every back-end named in ``--backends``.

Per run: the outcome, the time to the goals [s] (when reached), the path length [m] -- the distance each
drone flew, summed over its sampled positions, averaged over the drones -- and that over the straight
start-to-goal distance (1 = straight lines), the fallbacks, the median and p95 controller time per tick
[ms], and the separation and airspace violations in continuous time (the engine's own check between the
samples).
"""

from __future__ import annotations

import sys

import numpy as np

from .scaling import scaling_scenario, side_for

__all__ = ['DEFAULT_COUNTS', 'path_lengths', 'run_side_by_side']

DEFAULT_COUNTS = (7, 25, 100)
"""The drone counts of a default ``bench --side-by-side``."""


def path_lengths(positions: np.ndarray) -> np.ndarray:
    """The distance each drone flew [m]: sum over the samples (T, N, 3) [m] of ||p(k+1) - p(k)||, per drone (N,)."""
    p = np.asarray(positions, float)
    if len(p) < 2:
        return np.zeros(p.shape[1])
    return np.linalg.norm(np.diff(p, axis=0), axis=-1).sum(axis=0)


def _one(n: int, generator: str, solver: str) -> dict:
    from ..core.engine import simulate

    sc = scaling_scenario(n, generator, solver)
    res = simulate(sc)
    s = res.summary()
    flown = path_lengths(res.states[:, :, :3])
    straight = np.linalg.norm(sc.goals - sc.starts, axis=1)
    moving = straight > 0
    return {'solver': solver, 'generator': generator, 'n': n, 'side_m': side_for(n), 'outcome': s['outcome'],
            'steps': s['steps'], 'time_to_goal_s': s['time_to_goal_s'],
            'path_m_mean': float(flown.mean()), 'path_over_straight': (float(flown[moving].sum() / straight[moving].sum())
                                                                     if moving.any() else None),
            'fallbacks': s['fallbacks'], 'step_ms_median': s['step_ms_median'], 'step_ms_p95': s['step_ms_p95'],
            'violations': s['violations'], 'airspace_violations': s['airspace_violations'],
            'min_separation_margin_ct_m': s['min_separation_margin_ct_m'], 'wall_s': s['wall_time_s']}


def run_side_by_side(counts, solvers, generators, stream=None) -> list:
    """Run every (N, generator, back-end) to its outcome and print one table row each, the back-ends of one
    scenario together; returns the records.
    """
    stream = stream or sys.stdout
    head = (f"{'N':>4} {'side m':>6} {'gen':<10} {'back-end':<12} {'outcome':<11} {'to goal s':>9} {'path m':>7} "
            f"{'/straight':>9} {'fallbacks':>9} {'median ms':>9} {'p95 ms':>8} {'viol':>4}")
    print(head, file=stream)
    print('-' * len(head), file=stream)
    records = []
    for n in counts:
        for gen in generators:
            for solver in solvers:
                r = _one(n, gen, solver)
                records.append(r)
                goal = f"{r['time_to_goal_s']:.1f}" if r['time_to_goal_s'] is not None else '-'
                ratio = f"{r['path_over_straight']:.3f}" if r['path_over_straight'] is not None else '-'
                print(f"{n:>4} {r['side_m']:>6.1f} {gen:<10} {solver:<12} {r['outcome']:<11} {goal:>9} "
                      f"{r['path_m_mean']:>7.2f} {ratio:>9} {r['fallbacks']:>9} {r['step_ms_median']:>9.1f} "
                      f"{r['step_ms_p95']:>8.1f} {r['violations'] + r['airspace_violations']:>4}", file=stream, flush=True)
    return records
