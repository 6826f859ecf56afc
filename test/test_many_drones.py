"""Many drones (issue 16): the pair computations on KD-tree candidates are the all-pairs ones on a subset.

Above ``CANDIDATE_MIN_DRONES`` the plan and step checks, the pruning, the closed-loop minima and the
controller's reports go over candidate pairs. Property tests: no pair outside the candidates can
violate (random and adversarial plans, pairs placed just outside the bound and driven at each other
at full speed), the verdict, violations and minima equal the all-pairs ones, and at N = 1000 nothing of
the size of all pairs times the steps is allocated.
"""

import tracemalloc
import types

import numpy as np
import pytest

import drone_density_ros.core.metrics as metrics
from drone_density_ros.core.config_checks import ConfigError
from drone_density_ros.core.domain import cube
from drone_density_ros.core.limits import MAX_DRONES, MAX_HORIZON, check_drone_count, expect_horizon
from drone_density_ros.core.mpc import JointMPC
from drone_density_ros.core.pairs import CANDIDATE_MIN_DRONES, PairGeometry, candidate_pairs, pair_positions
from drone_density_ros.core.prediction import rollout
from drone_density_ros.core.safety import (SEPARATION_TOL_M, check_plan, min_separation, pair_margins_over_steps,
                                           pairs_that_can_matter, plan_pairs, plan_reach, step_margins)
from drone_density_ros.core.scenario import scenario_from_dict

V, U, DT = 2.5, 3.0, 0.1
N = 3 * CANDIDATE_MIN_DRONES // 2


def limit_norm(a, bound):
    """``a`` (..., 3) scaled down to norms <= bound."""
    n = np.linalg.norm(a, axis=-1, keepdims=True)
    return a * np.minimum(1.0, bound / np.maximum(n, 1e-300))


def all_pairs(n):
    return np.stack(np.triu_indices(n, 1), axis=1)


def random_plan(rng, n, side, horizon, radii=None):
    """Drones anywhere in [0, side]^3 (overlaps allowed), random speeds <= V and inputs <= U."""
    x = np.zeros((n, 6))
    x[:, :3] = rng.uniform(0.0, side, (n, 3))
    x[:, 3:] = limit_norm(rng.normal(size=(n, 3)) * V, V)
    u = limit_norm(rng.normal(size=(n, horizon, 3)) * U, U)
    r = np.ones(n) if radii is None else radii
    return x, u, r


def adversarial_plan(rng, n, horizon, delta):
    """Pairs set ``delta`` [m] outside the candidate bound ||c_k - c_l|| = r_k + r_l + R_k + R_l, flying at each
    other at full speed and accelerating at each other (the plan's own R from :func:`plan_reach`), far apart
    from the other pairs; with ``delta`` < 0 they are inside it and many collide."""
    r = rng.uniform(0.3, 1.5, n)
    x = np.zeros((n, 6))
    u = np.zeros((n, horizon, 3))
    for k in range(0, n - 1, 2):
        e = rng.normal(size=3)
        e /= np.linalg.norm(e)
        side = np.cross(e, rng.normal(size=3))
        side /= np.linalg.norm(side)
        x[k, 3:], x[k + 1, 3:] = V * e, -V * e
        # accelerate toward the other drone, partly sideways (both the same way: the approach stays head-on)
        mix = rng.uniform(0.8, 1.0, (horizon, 1))
        u[k] = limit_norm(U * (mix * e + (1 - mix) * side), U)
        u[k + 1] = limit_norm(U * (-mix * e + (1 - mix) * side), U)
    reach = plan_reach(rollout(x, u, DT), u, DT)        # translation invariant: from a start at the origin
    for k in range(0, n - 1, 2):
        e = x[k, 3:] / np.linalg.norm(x[k, 3:])
        base = 100.0 * k * np.array([1.0, 0.0, 0.0])
        x[k, :3] = base
        x[k + 1, :3] = base + e * (r[k] + r[k + 1] + reach[k] + reach[k + 1] + delta)
    return x, u, r


FAR = cube(10.0 ** 5)


def reference_check(x, u, r, need=None, domain=FAR):
    """The all-pairs check: the exact margins of every pair over every step (no candidates, no pair left out),
    with check_plan's other constraints (speed, input, airspace) from a check on no pairs."""
    traj = rollout(x, u, DT)
    ai, aj = np.triu_indices(len(r), 1)
    req = r[ai] + r[aj] if need is None else np.minimum(need, r[ai] + r[aj])
    least = float(pair_margins_over_steps(traj, u, ai, aj, req, DT).min(initial=np.inf))
    rest = check_plan(x, u, r, domain, V, U, DT, pairs=np.zeros((0, 2), int))
    return types.SimpleNamespace(ok=rest.ok and least >= -SEPARATION_TOL_M, min_separation_margin_m=least)


@pytest.mark.parametrize('seed', range(6))
def test_a_check_on_given_pairs_drops_only_pairs_that_cannot_matter(seed):
    """check_plan on a given pair list (the braking QP's checks) checks only the pairs that can come within their
    need or hold the least margin (safety.pairs_that_can_matter): the same verdict and least margin as all of
    them, on random and adversarial plans (pairs driven at each other just outside and inside the reach bound),
    and every dropped pair's exact margin is positive."""
    rng = np.random.default_rng(40 + seed)
    if seed < 3:
        x, u, r = random_plan(rng, N, [6.0, 12.0, 30.0][seed], horizon=[1, 5, 12][seed])
    else:
        x, u, r = adversarial_plan(rng, N, [3, 5, 12][seed - 3], delta=[1e-6, -0.5, 1e-3][seed - 3])
    pairs = all_pairs(N)
    need = (r[pairs[:, 0]] + r[pairs[:, 1]]) * rng.uniform(0.7, 1.0, len(pairs))
    traj = rollout(x, u, DT)
    i, j, d = pairs_that_can_matter(traj, u, pairs[:, 0], pairs[:, 1], need, DT)
    assert len(i) < len(pairs)                                # something is dropped ...
    kept = np.zeros(len(pairs), bool)
    kept[pair_positions(i, j, N)] = True
    exact = pair_margins_over_steps(traj, u, pairs[:, 0], pairs[:, 1], need, DT).min(axis=1)
    assert np.all(exact[~kept] > 0.0)                          # ... only pairs that cannot violate
    assert exact.min() == exact[kept].min()                    # ... nor hold the least margin
    chk = check_plan(x, u, r, FAR, V, U, DT, pairs=pairs, need=need)
    ref = reference_check(x, u, r, need)
    assert chk.ok == ref.ok
    assert chk.min_separation_margin_m == pytest.approx(ref.min_separation_margin_m, abs=1e-12)


def assert_candidates_hold_every_violation(x, u, r, need=None):
    """Exact margins of all pairs: the pairs outside the bound (extra 0) keep a positive one, those outside
    the checked candidates (extra: the least margin at the start) too, and hold no smaller one; check_plan's
    verdict and minimum are the all-pairs ones. Returns the margins and which pairs the bound leaves out."""
    traj = rollout(x, u, DT)
    ai, aj = np.triu_indices(len(r), 1)
    req = r[ai] + r[aj] if need is None else np.minimum(need, r[ai] + r[aj])
    margins = pair_margins_over_steps(traj, u, ai, aj, req, DT).min(axis=1)
    outside = {}
    for name, (i, j) in (('bound', candidate_pairs(x[:, :3], r, plan_reach(traj, u, DT)).T),
                         ('checked', plan_pairs(traj, u, r, DT, need))):
        out = np.ones(len(ai), bool)
        out[pair_positions(i, j, len(r))] = False
        outside[name] = out
        assert np.all(margins[out] > 0.0), (name, margins[out].min())
    assert margins.min() == margins[~outside['checked']].min()       # the least margin is checked
    chk = check_plan(x, u, r, FAR, V, U, DT, need=need)
    ref = reference_check(x, u, r, need)
    assert chk.ok == ref.ok
    assert chk.min_separation_margin_m == pytest.approx(ref.min_separation_margin_m, abs=1e-12)
    return margins, outside['bound']


@pytest.mark.parametrize('seed', range(6))
def test_random_plans_no_pair_outside_the_candidates_violates_and_the_verdict_is_the_all_pairs_one(seed):
    rng = np.random.default_rng(seed)
    side = [6.0, 12.0, 30.0][seed % 3]                       # crowded (most pairs collide) to sparse
    radii = rng.uniform(0.2, 2.0, N) if seed % 2 else None
    x, u, r = random_plan(rng, N, side, horizon=[1, 5, 12][seed % 3], radii=radii)
    assert_candidates_hold_every_violation(x, u, r)
    ai, aj = np.triu_indices(N, 1)
    need = (r[ai] + r[aj]) * rng.uniform(0.5, 1.0, len(ai))       # relaxed pairs (frozen drones)
    assert_candidates_hold_every_violation(x, u, r, need)


@pytest.mark.parametrize('seed', range(4))
def test_adversarial_pairs_just_outside_the_bound_never_violate(seed):
    rng = np.random.default_rng(100 + seed)
    horizon = [1, 3, 5, 12][seed]
    x, u, r = adversarial_plan(rng, N, horizon, delta=1e-6)
    margins, outside = assert_candidates_hold_every_violation(x, u, r)
    driven = pair_positions(np.arange(0, N - 1, 2), np.arange(1, N, 2), N)
    assert np.all(outside)                                   # the bound leaves every pair out ...
    assert margins[driven].max() < 0.05                      # ... and the driven ones come within 5 cm: nearly tight
    # just inside the bound they are candidates, and the check finds the collisions
    x, u, r = adversarial_plan(rng, N, horizon, delta=-0.5)
    margins, outside = assert_candidates_hold_every_violation(x, u, r)
    assert not outside[driven].any() and margins[driven].max() < -0.4
    assert check_plan(x, u, r, FAR, V, U, DT).min_separation_margin_m < -0.4


def test_the_reach_bounds_every_point_of_the_continuous_plan():
    rng = np.random.default_rng(7)
    x, u, _ = random_plan(rng, 200, 10.0, horizon=6)
    u[:50] = U * np.cross(x[:50, None, 3:], rng.normal(size=(50, 6, 3)))       # inputs across the motion
    u = limit_norm(u, U)
    traj = rollout(x, u, DT)
    reach = plan_reach(traj, u, DT)
    t = np.linspace(0.0, DT, 401)[None, None, :, None]
    p = traj[:, :-1, None, :3] + traj[:, :-1, None, 3:] * t + 0.5 * u[:, :, None] * t * t
    far = np.linalg.norm(p - x[:, None, None, :3], axis=-1).max(axis=(1, 2))
    assert np.all(far <= reach + 1e-12)
    assert np.all(reach - far <= 0.125 * U * DT * DT + 1e-12)


def test_candidate_pairs_are_exactly_those_within_the_rule_in_triangle_order():
    rng = np.random.default_rng(8)
    c = rng.uniform(0.0, 20.0, (300, 3))
    c[1] = c[0]                                              # coincident drones
    r, reach = rng.uniform(0.2, 1.5, 300), rng.uniform(0.0, 2.0, 300)
    cand = candidate_pairs(c, r, reach, extra=0.3)
    i, j = np.triu_indices(300, 1)
    rule = np.linalg.norm(c[i] - c[j], axis=1) <= r[i] + r[j] + reach[i] + reach[j] + 0.3
    assert np.array_equal(pair_positions(cand[:, 0], cand[:, 1], 300), np.flatnonzero(rule))
    assert np.array_equal(pair_positions(i, j, 300), np.arange(len(i)))
    c[5] = np.nan                                            # no bound: in no pair
    assert not np.any(candidate_pairs(c, r, reach) == 5)


@pytest.mark.parametrize('seed', range(4))
def test_min_separation_from_the_tree_is_the_all_pairs_one(seed):
    rng = np.random.default_rng(seed)
    n = [N, 200, 500, N][seed]
    p = rng.uniform(0.0, [5.0, 20.0, 40.0, 300.0][seed], (n, 3))
    r = rng.uniform(0.1, 3.0, n) if seed % 2 else np.full(n, 1.0)
    p[3] = p[7]                                              # a tie and coincident drones
    if seed == 3:
        p[10] = p[11] + [1e-3, 0, 0]                          # mixed radii: the closest pair is not the least margin
        r[12] = 50.0
    i, j = np.triu_indices(n, 1)
    d = np.linalg.norm(p[i] - p[j], axis=1)
    m = d - (r[i] + r[j])
    k = int(np.argmin(m))
    assert min_separation(p, r) == (float(d.min()), float(m[k]), (int(i[k]), int(j[k])))


@pytest.mark.parametrize('seed', range(3))
def test_step_margins_on_candidates_equal_the_all_pairs_margins(seed):
    rng = np.random.default_rng(seed)
    x, u, r = random_plan(rng, N, [6.0, 12.0, 40.0][seed], horizon=1, radii=rng.uniform(0.3, 1.5, N))
    nxt = rollout(x, u, DT)[:, 1]
    dom = cube(40.0)
    m = step_margins(x, u[:, 0], nxt, r, dom, DT)
    i, j = np.triu_indices(N, 1)
    need = r[i] + r[j]
    ct = pair_margins_over_steps(np.stack([x, nxt], axis=1), u, i, j, need, DT)[:, 0]
    end = np.linalg.norm(nxt[i, :3] - nxt[j, :3], axis=1) - need
    assert m.separation_m == float(end.min())
    assert m.separation_ct_m == float(ct.min())
    bad = np.flatnonzero(ct < -SEPARATION_TOL_M)
    assert m.pair_violations == [(int(i[b]), int(j[b]), float(-ct[b])) for b in bad]


@pytest.mark.parametrize('seed', range(3))
def test_pruning_on_candidates_keeps_the_same_pairs(seed):
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.3, 1.5, N) if seed else np.ones(N)
    pairs = PairGeometry(r, 0)
    x, _, _ = random_plan(rng, N, [8.0, 14.0, 25.0][seed], horizon=1)
    # adversarial: pairs head-on at full speed, just inside and just outside the reach of the pruning rule
    for k, delta in zip(range(0, 20, 2), (1e-7, -1e-7) * 5):
        e = np.array([1.0, 0.0, 0.0])
        x[k, 3:], x[k + 1, 3:] = V * e, -V * e
        h_dt = 5 * DT
        x[k + 1, :3] = x[k, :3] + e * (r[k] + r[k + 1] + 2 * (h_dt * V + 0.5 * U * h_dt ** 2) + 0.02 + delta)
    for horizon, margin in ((5, 0.02), (1, 0.0), (12, 0.3)):
        kept = pairs.kept(x, horizon, DT, U, margin)
        hdt = DT * np.arange(1, horizon + 1)
        i, j = pairs.index[:, 0], pairs.index[:, 1]
        free = x[i, None, :3] - x[j, None, :3] + hdt[None, :, None] * (x[i, None, 3:] - x[j, None, 3:])
        gap = np.linalg.norm(free, axis=-1) - U * hdt ** 2 - pairs.need[:, None] - margin
        assert np.array_equal(kept, np.flatnonzero(gap.min(axis=1) <= 1e-9))


def test_trajectory_metrics_in_chunks_are_the_same_numbers(monkeypatch):
    rng = np.random.default_rng(3)
    pos = rng.uniform(0.0, 10.0, (37, 12, 3))
    r = rng.uniform(0.5, 1.0, 12)
    whole = metrics.trajectory_metrics(pos, r, DT)
    monkeypatch.setattr(metrics, 'TRAJECTORY_CHUNK', 150)               # two samples of 66 pairs per chunk
    chunked = metrics.trajectory_metrics(pos, r, DT)
    for key in whole:
        assert chunked[key] == pytest.approx(whole[key], rel=1e-13), key
    for key in ('min_distance_m', 'max_distance_m', 'min_separation_margin_m'):
        assert chunked[key] == whole[key]


def _cube_scenario(n, seed=0):
    side = round(8.0 * (n / 25) ** (1 / 3), 1)        # the density of 25 drones in [0,8]^3
    return scenario_from_dict({'name': f'random_n{n}', 'domain': {'type': 'cube', 'side': side}, 'v_max': V,
                               'u_max': U, 'dt': DT, 'drones': {'count': n, 'radius': 1.0, 'generator': 'random',
                                                                'seed': seed},
                               'mpc': {'horizon': 5}, 'run': {'time_limit_s': 1.0}})


def test_a_tick_of_many_drones_reports_the_all_pairs_minimum_and_active_pairs():
    sc = _cube_scenario(N)
    mpc = JointMPC.from_scenario(sc)
    res = None
    x = sc.initial_state
    for _ in range(3):                                       # a few ticks: the drones get going and close
        res = mpc.solve(x, sc.goals)
        x = res.plan_states[:, 1]
    traj = res.plan_states
    i, j = np.triu_indices(N, 1)
    d = np.linalg.norm(traj[i, 1:, :3] - traj[j, 1:, :3], axis=-1)
    assert res.min_predicted_separation_m == float(d.min())
    margin = d - mpc.pairs.need[:, None]
    hit = np.argwhere(margin <= 1e-4 + SEPARATION_TOL_M)
    assert res.active['separation'] == [(int(i[p]), int(j[p]), int(h) + 1) for p, h in hit]
    ref = reference_check(res.plan_states[:, 0], res.plan_inputs, sc.radii, domain=sc.domain)
    assert res.verified == ref.ok
    assert res.min_predicted_margin_m == pytest.approx(ref.min_separation_margin_m, abs=1e-12)


def test_at_a_thousand_drones_no_array_of_all_pairs_times_steps_is_allocated():
    """All pairs of N = 1000 over H = 5 steps are 0.5 million x 5 x 3 doubles, 60 MB per array."""
    rng = np.random.default_rng(5)
    n, side, horizon = 1000, 27.4, 5
    x, u, r = random_plan(rng, n, side, horizon)
    dom = cube(side)
    pairs = PairGeometry(r, 0)
    nxt = rollout(x, u[:, :1], DT)[:, 1]
    cand = candidate_pairs(x[:, :3], r, np.zeros(n))                   # the scipy import outside the trace
    assert len(cand)
    peaks = {}
    for name, call in (('check_plan', lambda: check_plan(x, u, r, dom, V, U, DT)),
                       ('kept', lambda: pairs.kept(x, horizon, DT, U, 0.023)),
                       ('step_margins', lambda: step_margins(x, u[:, 0], nxt, r, dom, DT)),
                       ('min_separation', lambda: min_separation(x[:, :3], r))):
        tracemalloc.start()
        call()
        peaks[name] = tracemalloc.get_traced_memory()[1] / 2 ** 20
        tracemalloc.stop()
    assert max(peaks.values()) < 40.0, peaks


def test_the_limits_are_the_memory_derived_ones():
    check_drone_count(MAX_DRONES, 'drones.count')
    with pytest.raises(ConfigError, match=rf'at most {MAX_DRONES} \(.*GiB'):
        check_drone_count(MAX_DRONES + 1, 'drones.count')
    assert expect_horizon(MAX_HORIZON, 'mpc.horizon') == MAX_HORIZON
    with pytest.raises(ConfigError, match=rf'must be <= {MAX_HORIZON}, got {MAX_HORIZON + 1} \(.*GiB'):
        expect_horizon(MAX_HORIZON + 1, 'mpc.horizon')
    assert MAX_DRONES >= 1000


def test_many_drones_with_a_long_horizon_are_refused_before_placing_them():
    """The two limits are measured one at a time; the coupling bounds their product (N = 100, H = 40: > 8 GiB)."""
    spec = {'name': 'x', 'domain': {'type': 'cube', 'side': 12.7}, 'v_max': V, 'u_max': U, 'dt': DT,
            'drones': {'count': 100, 'radius': 1.0, 'generator': 'random'}, 'mpc': {'horizon': 13}}
    with pytest.raises(ConfigError, match=r'^mpc\.horizon: 13 steps with 100 drones .* at most H = 12 here$'):
        scenario_from_dict(spec)
    sc = scenario_from_dict({**spec, 'mpc': {'horizon': 12}})
    with pytest.raises(ConfigError, match=r'^mpc\.horizon: 40 steps with 100 drones'):
        sc.replace(mpc={'horizon': 40})                          # the command-line overrides' path
    with pytest.raises(ConfigError, match=r'^mpc\.horizon: 6 steps with 1000 drones .* at most H = 5 here$'):
        scenario_from_dict({**spec, 'domain': {'type': 'cube', 'side': 27.4}, 'mpc': {'horizon': 6},
                            'drones': {'count': 1000, 'radius': 1.0, 'generator': 'random'}})
    assert scenario_from_dict({**spec, 'domain': {'type': 'cube', 'side': 8.0}, 'mpc': {'horizon': 40},
                               'drones': {'count': 25, 'radius': 1.0}}).mpc.horizon == 40


def test_bench_scaling_prints_and_writes_time_against_n_with_the_nominal_share(tmp_path):
    """``bench --scaling``, run as a user runs it: a table row per (back-end, generator, N), the growth line, and
    scaling.json / scaling.png in --out; per run the median tick, the nominal solves' share of the time (the
    back-end's part of every controller call, the rest being checks and the safety filter), 0 violations."""
    import json
    import subprocess

    from rostest_util import exe
    res = subprocess.run([exe('bench'), '--scaling', '4', '--scaling', '9', '--ticks', '4', '--backends', 'fast',
                          '--generators', 'random', '--out', str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    rows = [line.split() for line in res.stdout.splitlines() if line.startswith('fast ')]
    assert [(r[1], r[2]) for r in rows] == [('random', '4'), ('random', '9')]
    assert 'growth of the median per tick, fast random: N^' in res.stdout
    records = json.loads((tmp_path / 'scaling.json').read_text())
    assert [r['n'] for r in records] == [4, 9]
    for r, row in zip(records, rows):
        assert r['ticks'] == 4 and r['violations'] == 0 and r['airspace_violations'] == 0
        assert 0.0 < r['nominal_share'] <= 1.0 and 0.0 < r['nominal_median_ms'] <= r['max_ms']
        assert row[8] == f"{r['nominal_share']:.0%}"
    assert (tmp_path / 'scaling.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_path_lengths_sum_each_drones_sampled_steps():
    """path_lengths: one drone around three sides of a unit square (3 m), one still (0 m), one along a diagonal
    (sqrt 3 m in two steps)."""
    from drone_density_ros.cli.side_by_side import path_lengths

    p = np.zeros((4, 3, 3))
    p[:, 0] = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]
    p[:, 2] = [[0, 0, 0], [0.5, 0.5, 0.5], [1, 1, 1], [1, 1, 1]]
    assert path_lengths(p) == pytest.approx([3.0, 0.0, np.sqrt(3.0)])
    assert path_lengths(p[:1]).tolist() == [0.0, 0.0, 0.0]


def test_bench_side_by_side_runs_each_backend_to_its_outcome_on_the_same_scenarios(tmp_path):
    """``bench --side-by-side``, run as a user runs it: per (N, generator) a row for each back-end, on the same
    scenario (the --scaling density), run to its outcome; side_by_side.json in --out. A drone that reached its goal
    flew at least the straight distance to it, so a reached run's path over straight is >= 1; 0 violations."""
    import json
    import subprocess

    from rostest_util import exe
    res = subprocess.run([exe('bench'), '--side-by-side', '--only', '3', '--backends', 'fast,distributed',
                          '--generators', 'antipodal', '--out', str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    rows = [line.split() for line in res.stdout.splitlines() if line.split()[:1] == ['3']]
    assert [(r[2], r[3]) for r in rows] == [('antipodal', 'fast'), ('antipodal', 'distributed')]
    records = json.loads((tmp_path / 'side_by_side.json').read_text())
    assert [(r['n'], r['solver'], r['generator']) for r in records] == [(3, 'fast', 'antipodal'),
                                                                        (3, 'distributed', 'antipodal')]
    for r, row in zip(records, rows):
        assert r['outcome'] == row[4] and r['violations'] == 0 and r['airspace_violations'] == 0
        assert r['steps'] > 0 and r['step_ms_median'] <= r['step_ms_p95']
        if r['outcome'] == 'reached':
            assert r['path_over_straight'] >= 1.0 and r['time_to_goal_s'] == pytest.approx(r['steps'] * 0.1)
    bad = subprocess.run([exe('bench'), '--side-by-side', '--backends', 'fast,nope'], capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode == 2 and '--backends' in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
