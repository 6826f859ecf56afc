"""The joint MPC and the closed loop: never unsafe, fallbacks reported, bad input refused."""

import numpy as np
import pytest

from conftest import CONFIG
from drone_density_ros.core.braking import BRAKE_ROW_SLACK_M
from drone_density_ros.core.domain import Sphere, cube
from drone_density_ros.core.engine import simulate
from drone_density_ros.core.mpc import STATUSES, JointMPC
from drone_density_ros.core.prediction import braking_plan, rollout
from drone_density_ros.core.problem import MPCProblem
from drone_density_ros.core.safety import SEPARATION_TOL_M, check_plan, pair_margins_over_steps
from drone_density_ros.core.scenario import MPCSettings, load_scenario, scenario_from_dict
from drone_density_ros.core.config_checks import ConfigError


def scenario(n, seed, gen='random', side=5.0, v=2.5, u=3.0, h=5, limit=6.0, sphere=False, **mpc):
    dom = {'type': 'sphere', 'radius': 3.1} if sphere else {'type': 'cube', 'side': side}
    return scenario_from_dict({'name': f't{n}_{seed}', 'domain': dom, 'v_max': v, 'u_max': u,
                               'drones': {'count': n, 'radius': 1.0, 'generator': gen, 'seed': seed},
                               'mpc': {'horizon': h, **mpc}, 'run': {'time_limit_s': limit}})


def joint(radii, domain, v_max, u_max, dt, settings):
    """The controller for these drones, airspace, limits [m/s, m/s^2], dt [s] and settings."""
    return JointMPC(MPCProblem.from_settings(radii, domain, v_max, u_max, dt, settings), settings)


def assert_closed_loop_safe(res):
    sc = res.scenario
    pos = res.states[:, :, :3]
    r = sc.radii
    i, j = np.triu_indices(sc.n, 1)
    d = np.linalg.norm(pos[:, i] - pos[:, j], axis=-1)
    assert np.all(d >= (r[i] + r[j]) - SEPARATION_TOL_M), 'separation violated'
    assert np.all(np.linalg.norm(res.states[:, :, 3:], axis=-1) <= sc.v_max * (1 + 1e-6)), 'speed limit violated'
    assert np.all(np.linalg.norm(res.inputs, axis=-1) <= sc.u_max * (1 + 1e-6)), 'acceleration limit violated'
    assert np.all(sc.domain.clearance(pos) >= r[None, :] - SEPARATION_TOL_M), 'safety ball left the airspace'
    assert res.violations == [] and res.clamps == {'accel': 0, 'speed': 0}


CASES = [dict(n=n, seed=s, gen=g) for s in range(4) for n, g in ((3, 'random'), (4, 'antipodal'), (5, 'random'))]
CASES += [dict(n=3, seed=s, gen='antipodal', sphere=True) for s in range(2)]
CASES += [dict(n=4, seed=s, gen='crossing', h=4) for s in range(2)]
CASES += [dict(n=2, seed=s, gen='random', v=4.0, u=1.5, h=3) for s in range(3)]


@pytest.mark.parametrize('case', CASES, ids=lambda c: '-'.join(f'{k}{v}' for k, v in c.items()))
def test_closed_loop_never_violates_constraints(case):
    res = simulate(scenario(**case))
    assert_closed_loop_safe(res)
    assert set(res.statuses) <= set(STATUSES)


def test_two_drone_head_on_swap_is_solved():
    sc = load_scenario(CONFIG / 'paper_cube5_n2.yaml')
    res = simulate(sc)
    assert res.outcome == 'reached'
    assert_closed_loop_safe(res)
    assert np.all(np.linalg.norm(res.states[-1, :, :3] - sc.goals, axis=1) <= sc.run.goal_tolerance_m)


def test_exact_head_on_line_is_resolved_by_the_symmetry_break():
    # Perfectly collinear swap: without a symmetry break a local method sits at the saddle.
    sc = scenario_from_dict({'name': 'line', 'domain': {'type': 'cube', 'side': 6.0}, 'v_max': 2.5, 'u_max': 3.0,
                             'drones': [{'radius': 1.0, 'start': [1.01, 3.0, 3.0], 'goal': [4.99, 3.0, 3.0]},
                                        {'radius': 1.0, 'start': [4.99, 3.0, 3.0], 'goal': [1.01, 3.0, 3.0]}],
                             'run': {'time_limit_s': 30.0}})
    res = simulate(sc)
    assert res.outcome == 'reached'
    stuck = simulate(sc.replace(mpc={'symmetry_break': 0.0}, run={'time_limit_s': 30.0, 'deadlock_window_s': 5.0}))
    assert stuck.outcome == 'deadlock'           # reported honestly, never a violation
    assert_closed_loop_safe(stuck)


HEAD_ON_U1_V5 = {'name': 'headon', 'domain': {'type': 'cube', 'side': 8.0}, 'v_max': 5.0, 'u_max': 1.0,
                 'drones': [{'radius': 1.0, 'start': [1.01, 4.0, 4.0], 'goal': [6.99, 4.0, 4.0]},
                            {'radius': 1.0, 'start': [6.99, 4.0, 4.0], 'goal': [1.01, 4.0, 4.0]}],
                 'mpc': {'horizon': 5}, 'run': {'time_limit_s': 40.0}}


def test_forced_fallback_is_survived_and_reported():
    # u_max = 1, v_max = 5 head-on: H dt = 0.5 s is far below the stopping time of 5 s; the
    # paper's controller fails here. The safety filter falls back to the certified stop.
    res = simulate(scenario_from_dict(HEAD_ON_U1_V5))
    assert_closed_loop_safe(res)
    s = res.summary()
    assert s['fallbacks'] > 0 and s['fallback_kinds'].get('shifted_plan', 0) > 0
    assert s['statuses'].get('fallback', 0) == s['fallbacks']


def test_without_the_safety_filter_the_short_horizon_trap_is_real():
    # The same scenario with the filter off reaches a state where no safe input exists;
    # the controller then reports it (infeasible), which is what the filter prevents.
    res = simulate(scenario_from_dict({**HEAD_ON_U1_V5, 'mpc': {'horizon': 5, 'safety_filter': False}}))
    assert res.outcome == 'infeasible'
    assert 'infeasible' in res.statuses or 'solver_error' in res.statuses


def test_terminal_rest_is_recursively_feasible():
    res = simulate(scenario_from_dict({**HEAD_ON_U1_V5, 'mpc': {'horizon': 5, 'terminal': 'rest', 'safety_filter': False}}))
    assert_closed_loop_safe(res)
    assert res.outcome == 'reached' and res.summary()['fallbacks'] == 0


def test_run_is_deterministic():
    sc = scenario(4, 3, gen='antipodal', limit=5.0)
    a, b = simulate(sc), simulate(sc)
    assert np.array_equal(a.states, b.states) and a.statuses == b.statuses


def test_result_object_reports_everything():
    sc = load_scenario(CONFIG / 'default.yaml')
    mpc = JointMPC.from_scenario(sc)
    res = mpc.solve(sc.initial_state, sc.goals)
    assert res.status == 'solved' and res.verified and res.fallback is None
    assert res.u0.shape == (6, 3) and res.plan_inputs.shape == (6, 5, 3) and res.plan_states.shape == (6, 6, 6)
    assert res.pairs_total == 15 and 0 < res.pairs_kept <= 15
    assert res.min_predicted_margin_m >= -SEPARATION_TOL_M and res.min_predicted_separation_m >= 2.0 - 1e-6
    assert res.iterations > 0 and res.solve_time_s > 0
    assert set(res.active) == {'separation', 'input_limit', 'speed_limit', 'airspace'}
    assert all(isinstance(res.active[k], int) and res.active[k] >= 0 for k in ('input_limit', 'speed_limit', 'airspace'))
    chk = check_plan(sc.initial_state, res.plan_inputs, sc.radii, sc.domain, sc.v_max, sc.u_max, sc.dt)
    assert chk.ok and np.allclose(chk.trajectory, res.plan_states)


def test_far_pairs_are_pruned():
    st = np.zeros((3, 6))
    st[:, :3] = [[1.0, 1.0, 1.0], [3.5, 1.0, 1.0], [19.0, 19.0, 19.0]]
    mpc = joint(np.ones(3), cube(20.0), 2.5, 3.0, 0.1, MPCSettings())
    res = mpc.solve(st, st[:, :3])
    # Only (0, 1) can meet: at rest, the others are more than 2 + u_max (H dt)^2 = 2.75 m apart.
    assert res.pairs_kept == 1 and res.pairs_total == 3
    # 2.8 m apart at rest: out of reach; closing at 1 m/s each: in reach
    st[1, 0] = 3.8
    assert len(mpc.kept_pairs(st)) == 0
    st[0, 3], st[1, 3] = 1.0, -1.0
    assert list(mpc.kept_pairs(st)) == [0]


@pytest.mark.parametrize('seed', range(6))
def test_pruned_pairs_cannot_touch_whatever_the_inputs(seed):
    """The reach rule of kept_pairs is exact: no inputs within u_max bring a left-out pair within r_k + r_l."""
    rng = np.random.default_rng(seed)
    n, h, dt, v, u = 12, int(rng.integers(3, 11)), 0.1, 2.5, 3.0
    mpc = joint(np.full(n, 1.0), cube(12.0), v, u, dt, MPCSettings(horizon=h))
    x = np.hstack([rng.uniform(0, 12, (n, 3)), rng.normal(size=(n, 3))])
    x[:, 3:] *= rng.uniform(0, v, (n, 1)) / np.linalg.norm(x[:, 3:], axis=1, keepdims=True)
    out = np.setdiff1d(np.arange(len(mpc.pairs)), mpc.kept_pairs(x))
    i, j = mpc.pairs.index[out].T
    hdt = dt * np.arange(1, h + 1)
    for _ in range(20):   # the worst inputs: both accelerate at u_max straight at each other, plus random ones
        toward = x[j, None, :3] - x[i, None, :3] + hdt[None, :, None] * (x[j, None, 3:] - x[i, None, 3:])
        toward /= np.linalg.norm(toward, axis=-1, keepdims=True)
        dev = rng.normal(size=(len(out), h, 3)) * 0.3
        ui = u * (toward + dev) / np.linalg.norm(toward + dev, axis=-1, keepdims=True)
        inputs = np.zeros((len(out), 2, h, 3))
        inputs[:, 0], inputs[:, 1] = ui, -ui
        # positions under those inputs (exact double integrator, speed not limited: a superset of the reachable set)
        p0 = np.stack([x[i, :3], x[j, :3]], axis=1)
        v0 = np.stack([x[i, 3:], x[j, 3:]], axis=1)
        pos = p0[:, :, None] + hdt[None, None, :, None] * v0[:, :, None]
        for step in range(h):
            pos[:, :, step:] += (dt ** 2) * ((np.arange(step, h) - step + 0.5)[None, None, :, None]) * inputs[:, :, step:step + 1]
        gap = np.linalg.norm(pos[:, 0] - pos[:, 1], axis=-1) - 2.0
        assert gap.min(initial=np.inf) > 0


def head_on_among_hovering(hover_y):
    """Two drones head-on (closing at 5 m/s, 0.8 m off the line: too close to stop in line) among six hovering."""
    x = np.zeros((8, 6))
    x[:6, :3] = [[2.0, 5 - hover_y, 5.0], [2.0, 5 + hover_y, 5.0], [5.0, 5 - hover_y, 5.0], [5.0, 5 + hover_y, 5.0],
                 [8.0, 5 - hover_y, 5.0], [8.0, 5 + hover_y, 5.0]]
    x[6:, :3] = [[3.2, 5.0, 5.0], [6.8, 5.8, 5.0]]
    x[6, 3], x[7, 3] = 2.5, -2.5
    mpc = joint(np.ones(8), cube(10.0), 2.5, 3.0, 0.1, MPCSettings())
    tick = mpc.tick_for(x, x[:, :3])
    brake = mpc.safety_filter.brake
    stop = braking_plan(x, brake.steps(x), 3.0, 0.1)
    traj = rollout(x, stop, 0.1)
    i, j = mpc.pairs.index.T
    gap = pair_margins_over_steps(traj, stop, i, j, tick.required(), 0.1).min(axis=1)
    clear = (cube(10.0).clearance_over_step(traj[:, :-1, :3], traj[:, :-1, 3:], stop, 0.1) - 1.0).min(axis=1)
    assert list(np.flatnonzero(brake.straight_unsafe(np.arange(len(mpc.pairs)), gap, clear))) == [6, 7]
    return x, tick, brake


def test_braking_plan_steers_only_the_unsafe_drones_and_their_near_neighbours():
    """The braking QP steers the two and the hovering drones their straight stop passes within
    BRAKE_ROW_SLACK_M of contact (found here by sampling the two straight stops densely, in closed
    form); the other hovering drones stay put as fixed obstacles, and the plan passes the true check."""
    x, tick, brake = head_on_among_hovering(3.5)
    t = np.linspace(0.0, 2.5 / 3.0, 2001)[:, None]
    paths = np.broadcast_to(x[:, None, :3], (8, len(t), 3)).copy()       # the hovering ones stay put
    for k, sign in ((6, 1.0), (7, -1.0)):                      # x(t) = x0 + v t - u t^2 / 2 along the line
        paths[k] = x[k, :3] + sign * np.array([1.0, 0.0, 0.0]) * (2.5 * t - 1.5 * t * t)
    i, j = brake.pairs.index.T
    gap = np.linalg.norm(paths[i] - paths[j], axis=-1).min(axis=1) - tick.required()
    near = {int(h) for a, b, g in zip(i, j, gap) for h, other in ((a, b), (b, a)) if other in (6, 7) and h < 6
            and g < BRAKE_ROW_SLACK_M}
    assert near and len(near) < 6
    steer = brake.with_neighbours(np.isin(np.arange(8), [6, 7]), np.arange(len(i)), gap)
    assert set(np.flatnonzero(steer)) == near | {6, 7}
    plan = brake.plan(x, tick, accept=lambda u: tick.check(x, u).ok)
    assert plan is not None and tick.check(x, plan).ok
    assert tick.counters['brake_qp_subset'] == 1
    far = sorted(set(range(6)) - near)
    assert np.all(plan[far] == 0.0)                            # the others stay put (they brake straight)
    assert np.abs(plan[6:, :, 1:]).max() > 0.1                # the two swerve out of the line


def test_braking_plan_moves_the_others_when_the_two_alone_cannot_stop():
    """Hovering drones 2.8 m off the line leave the two no room: the QP over the two and their near
    neighbours is infeasible, the one over all drones (with finer inputs, BRAKE_INPUT_BLOCK_FINE)
    moves the hovering ones aside."""
    x, tick, brake = head_on_among_hovering(2.8)
    plan = brake.plan(x, tick, accept=lambda u: tick.check(x, u).ok)
    assert plan is not None and tick.check(x, plan).ok
    assert tick.counters['brake_qp_subset'] == 0
    assert np.abs(plan[:6]).max() > 0.01


def test_past_its_deadline_a_tick_skips_the_braking_qp_and_stays_verified():
    """Real time: a tick out of time does not solve the braking QP to certify its plan; it applies a verified
    plan all the same (a stop the cheap candidates certify, or the backup), and counts the skip."""
    import copy

    from drone_density_ros.core.engine import Engine
    eng = Engine(load_scenario(CONFIG / 'paper_cube5_n7.yaml'))
    for _ in range(300):                                       # the first tick that needs the braking QP
        before = copy.deepcopy(eng.controller)
        res = eng.control()
        if eng.controller.counters['certified_brake_qp'] > before.counters['certified_brake_qp']:
            break
        eng.plant_step(res.u0)
    else:
        pytest.fail('no tick needed the braking QP')
    certified = before.counters['certified_brake_qp']
    late = before.solve(eng.state, eng.goals, deadline_s=0.0)
    assert before.counters['deadline'] == 1 and before.counters['certified_brake_qp'] == certified
    assert late.verified and late.status == 'fallback' and late.fallback == 'shifted_plan'
    assert check_plan(eng.state, late.plan_inputs, eng.scenario.radii, eng.scenario.domain, eng.scenario.v_max,
                      eng.scenario.u_max, eng.scenario.dt).ok


def test_sphere_domain_keeps_balls_inside():
    res = simulate(scenario(3, 1, gen='antipodal', sphere=True, limit=10.0))
    assert_closed_loop_safe(res)
    assert isinstance(res.scenario.domain, Sphere)


# ---- bad input

def test_nan_states_are_refused_before_any_solver_runs():
    sc = load_scenario(CONFIG / 'paper_cube5_n2.yaml')
    mpc = JointMPC.from_scenario(sc)
    x = sc.initial_state.copy()
    x[1, 4] = np.nan
    with pytest.raises(ValueError, match=r'states: non-finite values for drones \[1\]'):
        mpc.solve(x, sc.goals)
    with pytest.raises(ValueError, match='goals: expected shape'):
        mpc.solve(sc.initial_state, sc.goals[:1])
    assert mpc.ticks == 0


def test_zero_drones_and_zero_horizon_are_refused():
    with pytest.raises(ValueError, match='N = 0'):
        joint(np.zeros(0), cube(5.0), 2.5, 3.0, 0.1, MPCSettings())
    with pytest.raises(ValueError, match='mpc.horizon'):
        joint(np.ones(2), cube(5.0), 2.5, 3.0, 0.1, MPCSettings(horizon=0))
    with pytest.raises(ConfigError, match='mpc.horizon: must be >= 1'):
        scenario_from_dict({'domain': {'type': 'cube', 'side': 5.0}, 'v_max': 2.5, 'u_max': 3.0,
                            'drones': {'count': 2, 'radius': 1.0}, 'mpc': {'horizon': 0}})
    with pytest.raises(ConfigError, match='drones.count: must be >= 1'):
        scenario_from_dict({'domain': {'type': 'cube', 'side': 5.0}, 'v_max': 2.5, 'u_max': 3.0,
                            'drones': {'count': 0, 'radius': 1.0}})


def test_scenario_with_overlapping_starts_never_reaches_the_solver():
    with pytest.raises(ConfigError, match='closer than'):
        scenario_from_dict({'domain': {'type': 'cube', 'side': 5.0}, 'v_max': 2.5, 'u_max': 3.0,
                            'drones': [{'radius': 1.0, 'start': [1.5, 1.5, 1.5], 'goal': [4.0, 4.0, 4.0]},
                                       {'radius': 1.0, 'start': [2.5, 1.5, 1.5], 'goal': [1.0, 4.0, 4.0]}]})


@pytest.mark.parametrize('name', ['default.yaml', 'paper_cube5_n7.yaml'])
def test_every_tick_carries_a_certified_way_to_rest(name):
    """backup_inputs (what the drones follow when newer commands do not arrive) starts with u0, stays within the
    limits and separated on its exact roll-out, and ends at rest, on every tick of a run with the safety filter."""
    from drone_density_ros.core.engine import Engine
    from drone_density_ros.core.prediction import rollout

    sc = load_scenario(CONFIG / name).replace(run={'time_limit_s': 4.0})
    eng = Engine(sc)
    for _ in range(40):
        res = eng.control()
        b = res.backup_inputs
        assert np.array_equal(b[:, 0], res.u0)
        if res.verified:
            chk = check_plan(eng.state, b, sc.radii, sc.domain, sc.v_max, sc.u_max, sc.dt)
            assert chk.ok
            assert np.abs(rollout(eng.state, b, sc.dt)[:, -1, 3:]).max() <= 1e-9, 'the backup does not end at rest'
        eng.plant_step(res.u0)


@pytest.mark.parametrize('funnel', [True, False])
def test_goals_closer_than_the_planning_margins_are_reached_through_the_funnel(funnel, monkeypatch):
    """Two drones whose goals are 2.05 m apart (valid for the scenario's margin) and a third whose goal is 1 cm from a
    wall, flown by a controller planning with 0.4 m more margin per pair and 0.3 m more from the boundary (as the
    setpoint contract does): with the goal funnel all arrive (the engine's own continuous-time distances: no
    violation); with the funnel switched off (fraction 1, the triangle inequality's bound) the margins hold them
    about 0.2 m off their goals."""
    import drone_density_ros.core.mpc as mpc_module
    from drone_density_ros.core.controller import make_controller

    if not funnel:
        monkeypatch.setattr(mpc_module, 'FUNNEL_FRACTION', 1.0)
    sc = scenario_from_dict({'domain': {'type': 'cube', 'side': 10.0}, 'v_max': 2.5, 'u_max': 3.0,
                             'drones': [{'radius': 1.0, 'start': [4.0, 3.0, 5.0], 'goal': [4.0, 7.0, 5.0]},
                                        {'radius': 1.0, 'start': [6.6, 3.0, 5.0], 'goal': [6.05, 7.0, 5.0]},
                                        {'radius': 1.0, 'start': [8.8, 3.0, 5.0], 'goal': [8.99, 7.0, 5.0]}],
                             'run': {'time_limit_s': 20.0}})
    from drone_density_ros.core.problem import resolve_margins

    sep, air = resolve_margins(sc.radii, sc.v_max, sc.u_max, sc.dt, sc.mpc)
    ctl = make_controller(sc, separation_margin_m=sep + 0.4, airspace_margin_m=air + 0.3)
    run = simulate(sc, controller=ctl)
    s = run.summary()
    assert s['violations'] == 0 and s['min_separation_margin_ct_m'] >= 0 and s['min_clearance_margin_ct_m'] >= 0
    off = np.linalg.norm(run.states[-1][:, :3] - sc.goals, axis=1)
    if funnel:
        assert s['outcome'] == 'reached', (s['outcome'], off)
    else:                                       # held off by the pair's margin and by the wall's
        assert s['outcome'] != 'reached' and min(off[0], off[1]) > 0.15 and off[2] > 0.15, (s['outcome'], off)
