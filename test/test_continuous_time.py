"""Safety between the samples: the continuous-time minima, the margins' derivation, worst cases, the closed loop.

The closed-loop checks use ``independent_ct_check`` (its own code, reading the arrays a run
leaves behind); the property tests compare the package's exact minima with dense sampling and
search for worst-case inputs with an optimiser.
"""

import numpy as np
import pytest
from scipy.optimize import minimize, minimize_scalar

import independent_ct_check as ict
from conftest import CONFIG
from drone_density_ros.core.domain import Sphere, cube
from drone_density_ros.core.engine import simulate
from drone_density_ros.core.mpc import JointMPC
from drone_density_ros.core.safety import SEPARATION_TOL_M, check_plan
from drone_density_ros.core.scenario import load_scenario, scenario_from_dict
from drone_density_ros.core.segments import airspace_margin_m, chord_lower_bound, norm_extremes, separation_margin_m
from drone_density_ros.core.config_checks import ConfigError

V, U, DT = 2.5, 3.0, 0.1


def dense(q0, q1, q2, dt, n=2001):
    t = np.linspace(0.0, dt, n)[None, :, None]
    return np.linalg.norm(q0[:, None] + q1[:, None] * t + 0.5 * q2[:, None] * t * t, axis=-1)


def test_exact_extremes_match_dense_sampling_including_degenerate_curves():
    rng = np.random.default_rng(1)
    m = 600
    q0 = rng.normal(size=(m, 3)) * rng.choice([1e-3, 0.3, 2.0], size=(m, 1))
    q1 = rng.normal(size=(m, 3)) * rng.choice([0.0, 1e-8, 0.5, 5.0], size=(m, 1))
    q2 = rng.normal(size=(m, 3)) * rng.choice([0.0, 1e-10, 1.0, 6.0], size=(m, 1))
    # tangent passes: the relative velocity perpendicular to the offset, the closest point inside the step
    q1[:50] = np.cross(q0[:50], rng.normal(size=(50, 3)))
    q0[:50] -= 0.5 * DT * q1[:50]
    low, high = norm_extremes(q0, q1, q2, DT)
    d = dense(q0, q1, q2, DT)
    assert np.all(low <= d.min(axis=1) + 1e-12) and np.all(high >= d.max(axis=1) - 1e-12)
    # the dense grid's best sample, refined by a bounded scalar search around it: the exact value to 1e-9
    grid = np.linspace(0.0, DT, d.shape[1])
    for k in range(m):
        g = int(np.argmin(d[k]))
        lo, hi = grid[max(g - 1, 0)], grid[min(g + 1, len(grid) - 1)]
        f = minimize_scalar(lambda t, k=k: np.linalg.norm(q0[k] + q1[k] * t + 0.5 * q2[k] * t * t), bounds=(lo, hi),
                            method='bounded', options={'xatol': 1e-14})
        assert low[k] == pytest.approx(min(f.fun, d[k].min()), abs=1e-9)
    lb = chord_lower_bound(q0, q0 + q1 * DT + 0.5 * q2 * DT * DT, q2, DT)
    assert np.all(lb <= low + 1e-12)


@pytest.mark.parametrize('domain', [cube(5.0), Sphere((0.0, 0.0, 0.0), 3.1)])
def test_clearance_over_a_step_is_the_exact_minimum(domain):
    rng = np.random.default_rng(2)
    lo, hi = domain.bounding_box
    p0 = rng.uniform(lo, hi, (400, 3))
    v0 = rng.normal(size=(400, 3)) * 2.0
    a = rng.normal(size=(400, 3)) * 3.0
    t = np.linspace(0.0, DT, 2001)[None, :, None]
    fine = domain.clearance(p0[:, None] + v0[:, None] * t + 0.5 * a[:, None] * t * t).min(axis=1)
    exact = domain.clearance_over_step(p0, v0, a, DT)
    assert np.all(exact <= fine + 1e-12) and np.abs(exact - fine).max() < 1e-6


def _ball(z, radius):
    """A point of the closed ball of ``radius`` from any z (radius tanh(|z|) z/|z|): feasible by construction."""
    n = np.linalg.norm(z)
    return np.zeros(3) if n == 0 else radius * np.tanh(n) * z / n


def worst_dip(d, margin, v_max, u_max, dt, seed, starts=10):
    """The smallest continuous-time distance an optimiser finds for two drones whose step ends are >= d + margin
    apart, with speeds <= v_max at both ends and inputs <= u_max: every parameter vector maps to such a step."""
    rng = np.random.default_rng(seed)
    big_d = d + margin

    def step(z):
        v0 = np.array([_ball(z[0:3], v_max), _ball(z[3:6], v_max)])
        a = np.array([_ball(z[6:9], u_max), _ball(z[9:12], u_max)])
        for k in range(2):                                  # scale a drone down until its end speed is <= v_max too
            end = np.linalg.norm(v0[k] + a[k] * dt)
            if end > v_max:
                v0[k], a[k] = v0[k] * v_max / end, a[k] * v_max / end
        q1, q2 = v0[0] - v0[1], a[0] - a[1]
        c = q1 * dt + 0.5 * q2 * dt * dt                    # q_end = q0 + c
        u = z[12:15] / max(np.linalg.norm(z[12:15]), 1e-12)
        # the smallest s >= big_d with ||s u + c|| >= big_d: both ends at least big_d apart
        b_, c_ = 2 * u @ c, c @ c - big_d ** 2
        root = (-b_ + np.sqrt(max(b_ * b_ - 4 * c_, 0.0))) / 2
        q0 = max(big_d, root) * u
        return q0, q1, q2

    def objective(z):
        q0, q1, q2 = step(z)
        return norm_extremes(q0[None], q1[None], q2[None], dt)[0][0]

    best = np.inf
    for _ in range(starts):
        res = minimize(objective, rng.normal(size=15) * 2, method='Nelder-Mead',
                       options={'maxiter': 2500, 'xatol': 1e-9, 'fatol': 1e-13})
        q0, q1, q2 = step(res.x)
        assert min(np.linalg.norm(q0), np.linalg.norm(q0 + q1 * dt + 0.5 * q2 * dt * dt)) >= big_d - 1e-9
        best = min(best, res.fun)
    return best


@pytest.mark.parametrize('d, v_max, u_max, dt', [(2.0, V, U, DT), (0.6, 5.0, 5.0, 0.1), (3.0, 1.0, 1.0, 0.2)])
def test_the_separation_margin_covers_worst_case_steps(d, v_max, u_max, dt):
    """Samples r_k + r_l + m apart keep r_k + r_l in continuous time against inputs an optimiser picks to dip deepest."""
    m = separation_margin_m(d, v_max, u_max, dt)
    assert m == pytest.approx(np.hypot(d + u_max * dt * dt / 4, v_max * dt) - d)
    low = worst_dip(d, m, v_max, u_max, dt, seed=3)
    assert np.isfinite(low) and low >= d - 1e-9, (low, d)
    # and the dip is real: with no margin the same search goes below d
    assert worst_dip(d, 0.0, v_max, u_max, dt, seed=4) < d - 0.2 * m


def test_sample_safe_plans_that_dip_between_the_samples_are_refused():
    """Two drones passing each other: more than 2 m apart at both samples, but 1.9 m at the middle of the step."""
    x = np.array([[3.0 - 0.63, 4.0, 4.0, 12.6, 0.0, 0.0], [3.0, 4.0 + 1.9, 4.0, 0.0, 0.0, 0.0]])
    # drone 0 passes drone 1 at 12.6 m/s (1.26 m in the step; the speed limit is set out of the way here)
    inputs = np.zeros((2, 1, 3))
    big = dict(radii=np.ones(2), domain=cube(8.0), v_max=20.0, u_max=3.0, dt=0.1)
    chk = check_plan(x, inputs, **big)
    ends = np.linalg.norm(chk.trajectory[0, :, :3] - chk.trajectory[1, :, :3], axis=-1)
    assert ends.min() > 2.0 + 1e-3                          # safe at both samples
    assert not chk.ok and chk.min_separation_margin_m == pytest.approx(-0.1, abs=1e-9)
    # the airspace: a ball that touches the boundary only between the samples
    y = np.array([[1.02, 4.0, 4.0, -2.0, 0.0, 0.0]])          # x(t) = 1.02 - 2 t + 20 t^2: 0.97 m at t = 0.05 s
    chk = check_plan(y, np.array([[[40.0, 0.0, 0.0]]]), np.ones(1), cube(8.0), 5.0, 45.0, 0.1)
    assert chk.trajectory[0, 1, 0] == pytest.approx(1.02) and not chk.ok
    assert chk.min_clearance_margin_m == pytest.approx(-0.03, abs=1e-12)


def random_scenario(seed):
    rng = np.random.default_rng(seed)
    sphere = seed % 3 == 0
    n = int(rng.integers(2, 9))
    v, u = float(rng.uniform(1.0, 5.0)), float(rng.uniform(1.0, 5.0))
    radii = [float(r) for r in rng.uniform(0.4, 1.0, n)]
    dom = {'type': 'sphere', 'radius': 4.5} if sphere else {'type': 'cube', 'side': 7.0}
    return scenario_from_dict({'name': f'ct{seed}', 'domain': dom, 'v_max': v, 'u_max': u,
                               'drones': {'count': n, 'radii': radii, 'generator': 'random', 'seed': seed},
                               'mpc': {'horizon': int(rng.integers(3, 8))}, 'run': {'time_limit_s': 8.0}})


@pytest.mark.parametrize('seed', range(12))
def test_closed_loop_with_default_settings_is_safe_in_continuous_time(seed):
    """Random scenarios (cube and sphere, mixed radii, V and U from 1 to 5, H 3-7): the independent checker finds
    no pair closer than r_i + r_j and no ball outside at any time, and agrees with the package's minima."""
    sc = random_scenario(seed)
    res = simulate(sc)
    sep = ict.separation(res.states, sc.radii, sc.dt)
    air = ict.airspace(res.states, sc.radii, sc.domain.to_dict(), sc.dt)
    assert sep['continuous_m'] >= -1e-9, sep
    assert air['continuous_m'] >= -1e-9, air
    s = res.summary()
    assert s['violations'] == 0 and s['airspace_violations'] == 0
    assert s['min_separation_margin_ct_m'] == pytest.approx(sep['continuous_m'], abs=1e-9)
    assert s['min_clearance_margin_ct_m'] == pytest.approx(air['continuous_m'], abs=1e-9)
    assert res.statuses[0] != 'infeasible'


@pytest.mark.parametrize('name', ['default.yaml', 'paper_cube5_n7.yaml', 'paper_sphere_n6.yaml',
                                  'paper_cube5_faces_n6.yaml'])
def test_shipped_scenarios_are_safe_in_continuous_time(name):
    sc = load_scenario(CONFIG / name)
    res = simulate(sc)
    assert ict.separation(res.states, sc.radii, sc.dt)['continuous_m'] >= -1e-9
    assert ict.airspace(res.states, sc.radii, sc.domain.to_dict(), sc.dt)['continuous_m'] >= -1e-9


def test_starts_closer_than_the_margins_are_refused_with_the_required_clearance():
    base = {'domain': {'type': 'cube', 'side': 6.0}, 'v_max': V, 'u_max': U,
            'drones': [{'radius': 1.0, 'start': [1.5, 3.0, 3.0], 'goal': [4.5, 2.0, 3.0]},
                       {'radius': 1.0, 'start': [3.51, 3.0, 3.0], 'goal': [1.5, 4.0, 3.0]}]}
    m = separation_margin_m(2.0, V, U, DT)
    with pytest.raises(ConfigError, match=rf'drones\[0\].start: starts of drones 0 and 1 are 2.0100 m apart; the controller '
                                          rf'keeps pairs r_0 \+ r_1 \+ {m:.4g} m = {2 + m:.4f} m apart'):
        scenario_from_dict(base)
    # the paper's problem (no margin) accepts them, and so does a start far enough
    scenario_from_dict({**base, 'mpc': {'separation_margin_m': 0}})
    far = {**base, 'drones': [base['drones'][0], {**base['drones'][1], 'start': [3.53, 3.0, 3.0]}]}
    scenario_from_dict(far)
    wall = {**base, 'drones': [{**base['drones'][0], 'start': [1.002, 3.0, 3.0]}, far['drones'][1]]}
    with pytest.raises(ConfigError, match=rf'r \+ {airspace_margin_m(U, DT):.4g} m = 1.0037 m at every step'):
        scenario_from_dict(wall)


@pytest.mark.parametrize('seed', range(6))
def test_no_valid_scenario_is_infeasible_at_the_first_tick(seed):
    """Tight generated populations (the generator's spacing 0: pairs exactly r_i + r_j + the controller's margin
    apart, balls at the airspace margin): the first tick always has a verified plan."""
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(4, 12))
    sc = scenario_from_dict({'domain': {'type': 'cube', 'side': 6.0}, 'v_max': float(rng.uniform(1, 5)),
                             'u_max': float(rng.uniform(1, 5)),
                             'drones': {'count': n, 'radius': 1.0, 'generator': 'random', 'seed': seed, 'margin_m': 0.0}})
    res = JointMPC.from_scenario(sc).solve(sc.initial_state, sc.goals)
    assert res.verified and res.status != 'infeasible'


def test_the_check_tolerance_is_a_nanometre():
    assert SEPARATION_TOL_M <= 1e-9


def test_fuzz_benchmark_runs_random_scenarios_and_reports_violations(tmp_path):
    """bench --fuzz: the scenarios are reproducible from their seed, every run is checked in continuous time."""
    import io

    from drone_density_ros.cli.fuzz import fuzz_run, fuzz_scenario_dict, run_fuzz

    assert fuzz_scenario_dict(7) == fuzz_scenario_dict(7) and fuzz_scenario_dict(7) != fuzz_scenario_dict(8)
    out = io.StringIO()
    records, code = run_fuzz(4, seed=3, workers=1, out=str(tmp_path), stream=out)
    assert code == 0 and len(records) == 4, out.getvalue()
    assert 'continuous-time violations: separation in 0 runs, airspace in 0 runs; infeasible at tick 0: 0' in out.getvalue()
    ran = [r for r in records if r['outcome'] != 'not_placeable']
    assert ran and all(r['min_separation_margin_ct_m'] is None or r['min_separation_margin_ct_m'] >= -1e-9 for r in ran)
    assert fuzz_run(ran[0]['seed'])['steps'] == ran[0]['steps']
