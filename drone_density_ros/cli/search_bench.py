"""``bench --search``: the coordination layer's search on fixed swaps, timed (wall time, successors a second).

Each case is one call of the layer's planner (:class:`..core.coordination.layer.JointPlanner`: roadmaps, LaCAM over
PIBT, smoothing, the flight-time estimate) from a scenario's starts to its goals, the drones at rest, with a 90 s
flight limit: from the [0,5]^3 example to the capacity experiment's frontier, where the searches run out of budget.
The same cases, with their outcomes stored, are the regression test of the search
(``test/test_coordination_search.py``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from pathlib import Path

__all__ = ['SEARCH_CASES', 'run_search', 'run_search_bench']

CONFIG = Path(__file__).resolve().parents[2] / 'config'


def _cube(side_m: float, radius_m: float, count: int, v_max: float, u_max: float, seed: int = 0) -> dict:
    return {'domain': {'type': 'cube', 'side': side_m}, 'v_max': v_max, 'u_max': u_max, 'dt': 0.1,
            'drones': {'count': count, 'generator': 'antipodal', 'radius': radius_m, 'seed': seed},
            'mpc': {'horizon': 5}, 'coordination': {'method': 'mapf'}}


SEARCH_CASES = [
    # (label, scenario (a config file or a scenario dict), the search's seed, its budget of successors)
    ('cube5_n6', {'config': 'paper_cube5_n6.yaml'}, 0, 20000),
    ('cube5_n8', {'config': 'paper_cube5_n8.yaml'}, 1, 20000),
    ('cube9_r1.5_n12', _cube(9.0, 1.5, 12, 2.5, 1.0), 0, 20000),
    ('cube8_n24', _cube(8.0, 1.0, 24, 5.0, 5.0), 0, 20000),
    ('cube9_r1.5_n16_budget', _cube(9.0, 1.5, 16, 5.0, 3.0), 0, 300),
]
"""The searches: (label, scenario, seed, max_successors). The capacity experiment's antipodal swaps at H = 5 (its
generator, seed 0), the layer's default settings but the budget."""

FRONTIER_CASES = [
    ('cube9_r1.5_n16_full', _cube(9.0, 1.5, 16, 5.0, 3.0), 0, 20000),
    ('cube9_r1.5_n17_full', _cube(9.0, 1.5, 17, 5.0, 3.0, seed=1), 0, 20000),
]
"""Full-budget searches at the capacity experiment's frontier ([0,9]^3, r = 1.5 m, U = 3, V = 5): ``--frontier``."""


def scenario_of(spec: dict):
    """The scenario of a case: a config file (with the layer) or a scenario dict."""
    from ..core.scenario import load_scenario, scenario_from_dict

    if 'config' in spec:
        return load_scenario(CONFIG / spec['config']).replace(coordination={'method': 'mapf'})
    return scenario_from_dict({'name': 'search_case', **spec})


def run_search(spec: dict, seed: int, max_successors: int) -> dict:
    """One planner call from the scenario's starts to its goals, at rest, with a 90 s flight limit: each attempt's
    [status, nodes, moves], the plan's shape and the SHA-256 of its positions' bytes (None without one), the flight
    estimate [s] (None when not estimated), and the wall time [s] and successors tried.
    """
    from ..core.controller import make_controller

    sc = scenario_of(spec)
    planner = make_controller(sc).planner
    planner = dataclasses.replace(planner, settings=dataclasses.replace(planner.settings, max_successors=max_successors))
    t0 = time.perf_counter()
    out = planner(sc.starts, sc.goals, seed, None, 90.0)
    wall_s = time.perf_counter() - t0
    plan = None if out.positions is None else {
        'shape': list(out.positions.shape), 'sha256': hashlib.sha256(out.positions.tobytes()).hexdigest()}
    return {'attempts': [[a['status'], a['nodes'], a['steps']] for a in out.attempts], 'plan': plan,
            'flight_s': None if out.flight_s != out.flight_s else out.flight_s,
            'wall_s': wall_s, 'successors': sum(a.get('successors', 0) for a in out.attempts), 'n': sc.n}


def run_search_bench(frontier: bool = False, repeats: int = 1) -> list[dict]:
    """Time every case (and the frontier's with ``frontier``) ``repeats`` times; prints a row per run."""
    from ..core.coordination import pibt  # noqa: F401 -- compiled (or loaded from numba's cache) before timing

    cases = SEARCH_CASES + (FRONTIER_CASES if frontier else [])
    run_search(*cases[0][1:])                                 # warm-up: the kernel compiled or loaded
    rows = []
    print(f"{'case':<24} {'N':>3} {'wall s':>8} {'successors':>10} {'ms/succ':>8}  outcome")
    for label, spec, seed, budget in cases:
        for _ in range(repeats):
            got = run_search(spec, seed, budget)
            found = got['plan'] is not None
            outcome = f"plan of {got['plan']['shape'][0] - 1} moves" if found else 'no plan: ' + ', '.join(
                a[0] for a in got['attempts'])
            per = 1000.0 * got['wall_s'] / max(got['successors'], 1)
            print(f"{label:<24} {got['n']:>3} {got['wall_s']:>8.2f} {got['successors']:>10} {per:>8.3f}  {outcome}",
                  flush=True)
            rows.append({'case': label, **got})
    return rows
