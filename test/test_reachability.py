"""Geometric reachability (core/reachability.py) against a brute-force flood fill of the pairs' difference space."""

import numpy as np
import pytest
from scipy import ndimage

from drone_density_ros.core.domain import Box, Sphere
from drone_density_ros.core.reachability import unreachable_pairs, unreachable_reason


def flood_same_component(w, rho, d0, d1, h=0.05):
    """Whether d0 and d1 are connected in prod [-w_a, w_a] minus the open ball of radius rho, by labelling a grid of
    cells of size h (6-neighbours) whose centres keep rho; independent of the octant argument."""
    axes = [np.arange(-wa + h / 2, wa, h) for wa in w]
    X, Y, Z = np.meshgrid(*axes, indexing='ij')
    free = X ** 2 + Y ** 2 + Z ** 2 >= rho ** 2
    lab, _ = ndimage.label(free)

    def cell(d):
        idx = tuple(int(np.clip(np.floor((d[a] + w[a]) / h), 0, len(axes[a]) - 1)) for a in range(3))
        assert free[idx], (d, idx)
        return lab[idx]
    return cell(d0) == cell(d1)


def place(d, r, sides):
    """The pair (p_k, p_l) with p_k - p_l = d: p_l in C_l with p_l + d in C_k (the fibre is a box; its middle)."""
    lo = np.maximum(r[1], r[0] - d)
    hi = np.minimum(sides - r[1], sides - r[0] - d)
    p_l = 0.5 * (lo + hi)
    return np.array([p_l + d, p_l])


def sample_outside(rng, w, rho, margin):
    while True:
        d = rng.uniform(-np.asarray(w) + margin, np.asarray(w) - margin)
        if np.linalg.norm(d) >= rho + margin:
            return d


@pytest.mark.parametrize('seed', range(2))
def test_pairs_are_unreachable_exactly_when_the_flood_fill_separates_start_and_goal(seed):
    rng = np.random.default_rng(seed)
    checked = {True: 0, False: 0}
    for _ in range(40):
        sides = rng.uniform(4.0, 7.0, 3)
        r = rng.uniform(0.8, 1.8, 2)
        rho = r.sum()
        w = sides - rho
        if np.any(w <= 0.3) or np.linalg.norm(w) < rho + 0.3:
            continue
        cross = np.sum(w ** 2) - w ** 2 - rho ** 2      # an axis passes iff >= 0: stay clear of the tangent cases
        if np.any(np.abs(cross) < 0.5):
            continue
        box = Box((0.0, 0.0, 0.0), tuple(sides))
        d0, d1 = sample_outside(rng, w, rho, 0.1), sample_outside(rng, w, rho, 0.1)
        starts, goals = place(d0, r, sides), place(d1, r, sides)
        got = bool(unreachable_pairs(box, r, starts, goals))
        want = not flood_same_component(w, rho, d0, d1)
        assert got == want, (sides.tolist(), r.tolist(), d0.tolist(), d1.tolist())
        checked[got] += 1
    assert checked[True] >= 1 and checked[False] >= 1, checked     # both verdicts were exercised


def test_the_paper_example_two_large_drones_in_the_5_m_cube_cannot_swap_and_one_metre_drones_can():
    box = Box((0.0, 0.0, 0.0), (5.0, 5.0, 5.0))
    starts = np.array([[1.6, 1.6, 1.6], [3.4, 3.4, 3.4]])
    reason = unreachable_reason(box, [1.5, 1.5], starts, starts[::-1])
    assert reason.startswith('drones 0 and 1 (r = 1.5 m, 1.5 m) cannot exchange places in this airspace')
    assert unreachable_pairs(box, [1.0, 1.0], starts, starts[::-1]) == []
    assert unreachable_pairs(box, [1.5, 1.5], starts, starts) == []                  # staying put is reachable
    sphere = Sphere((2.5, 2.5, 2.5), 3.0)
    assert unreachable_pairs(sphere, [1.2, 1.2], starts, starts[::-1]) == []         # a shell: always connected


def test_the_engine_ends_an_impossible_swap_at_once_as_unreachable_with_the_reason(tmp_path):
    """Issue 17's example: two r = 1.5 m drones in [0, 5]^3, antipodal: the outcome is ``unreachable`` before any tick
    (not a deadlock a few seconds later), the summary and ``simulate`` say why."""
    import subprocess

    from rostest_util import exe, isolated_env

    from drone_density_ros.core.engine import simulate
    from drone_density_ros.core.scenario import scenario_from_dict

    spec = {'name': 'cube5_r1.5_swap', 'domain': {'type': 'cube', 'side': 5.0}, 'v_max': 2.5, 'u_max': 3.0, 'dt': 0.1,
            'drones': {'count': 2, 'radius': 1.5, 'generator': 'antipodal', 'seed': 0}, 'run': {'time_limit_s': 20.0}}
    res = simulate(scenario_from_dict(spec))
    s = res.summary()
    assert s['outcome'] == 'unreachable' and s['steps'] == 0, s
    assert 'drones 0 and 1 (r = 1.5 m, 1.5 m) cannot exchange places' in s['unreachable_reason']
    one_metre = simulate(scenario_from_dict({**spec, 'drones': {**spec['drones'], 'radius': 1.0}}))
    assert one_metre.outcome == 'reached' and one_metre.summary()['unreachable_reason'] is None
    import yaml
    path = tmp_path / 'swap.yaml'
    path.write_text(yaml.safe_dump(spec))
    run = subprocess.run([exe('simulate'), str(path)], env=isolated_env(), capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and 'outcome     unreachable after 0 steps' in run.stdout, run.stdout + run.stderr
