"""The ``exact`` MPC back-end (CasADi + IPOPT, core/backends/exact_nlp.py): closed loops, optimality, safety."""

from functools import cache

import numpy as np
import pytest
import yaml
from conftest import CONFIG

from drone_density_ros.core.engine import Engine, simulate
from drone_density_ros.core.mpc import JointMPC
from drone_density_ros.core.backends.exact_nlp import ExactNLP
from drone_density_ros.core.prediction import rollout
from drone_density_ros.core.problem import MPCProblem
from drone_density_ros.core.safety import check_plan
from drone_density_ros.core.scenario import load_scenario, scenario_from_dict


def sphere_n2():
    data = yaml.safe_load((CONFIG / 'paper_sphere_n6.yaml').read_text())
    data['name'] = 'sphere3.1_antipodal_n2'
    data['drones']['count'] = 2
    return scenario_from_dict(data)


SCENARIOS = {
    'cube5_n2': lambda: load_scenario(CONFIG / 'paper_cube5_n2.yaml'),
    'cube5_n3': lambda: load_scenario(CONFIG / 'paper_cube5_n3.yaml'),
    'sphere_n2': sphere_n2,
}


@cache
def run(name, solver):
    return simulate(SCENARIOS[name]().replace(mpc={'solver': solver}))


def plan_cost(sc, states, inputs):
    """The cost of Section 3.2 (with the terminal weight) of a plan, from its exact roll-out."""
    m = sc.mpc
    traj = rollout(states, inputs, sc.dt)
    p, v = traj[:, 1:, :3], traj[:, 1:, 3:]
    e = p - sc.goals[:, None, :]
    return float(m.q_position * np.sum(e ** 2) + m.q_velocity * np.sum(v ** 2) + m.r_input * np.sum(inputs ** 2)
                 + m.q_terminal * np.sum(e[:, -1] ** 2))


def exact_nlp(sc, **kw):
    return ExactNLP(MPCProblem.from_scenario(sc), **kw)


def check(sc, states, inputs):
    return check_plan(states, inputs, sc.radii, sc.domain, sc.v_max, sc.u_max, sc.dt)


# -- closed loop ---------------------------------------------------------------------------------------

def test_head_on_swap_reaches_goal_without_violations():
    res = run('cube5_n2', 'exact')
    assert res.outcome == 'reached'
    assert res.violations == []
    assert res.clamps == {'accel': 0, 'speed': 0}
    assert set(res.statuses) <= {'solved', 'solved_inexact'}
    assert np.all(np.linalg.norm(res.states[-1, :, :3] - res.scenario.goals, axis=1) <= res.scenario.run.goal_tolerance_m)


@pytest.mark.parametrize('name', list(SCENARIOS))
def test_exact_and_fast_reach_the_same_outcome(name):
    fast, exact = run(name, 'fast'), run(name, 'exact')
    assert fast.outcome == exact.outcome == 'reached'
    assert fast.violations == [] and exact.violations == []


def test_without_tie_break_the_exact_problem_parks_at_the_symmetric_standstill():
    # Why ExactNLP has a tie-break: the paper's problem solved exactly (symmetry_bias = 0) lets
    # the head-on pair settle pressed together, and the warm-start nudge cannot move a unique optimum.
    sc = load_scenario(CONFIG / 'paper_cube5_n2.yaml').replace(mpc={'solver': 'exact'})
    mpc = JointMPC.from_scenario(sc)
    mpc.backend.nlp = exact_nlp(sc, symmetry_bias=0.0)
    eng = Engine(sc, controller=mpc)
    outcome = eng.outcome()
    while outcome is None:
        eng.plant_step(eng.control().u0)
        outcome = eng.outcome()
    assert outcome == 'deadlock'
    # pressed together at r_0 + r_1 plus the continuous-time margin the controller plans with
    assert np.linalg.norm(eng.state[0, :3] - eng.state[1, :3]) == pytest.approx(2.0 + mpc.problem.separation_margin_m, abs=1e-3)


# -- one tick ------------------------------------------------------------------------------------------

@cache
def mid_swap_ticks():
    """(scenario, state, the fast controller's verified plan, kept pairs) at ticks where separation is active."""
    out = []
    for name, ticks in (('cube5_n2', (5, 15, 25)), ('cube5_n3', (10, 20, 40)), ('sphere_n2', (10, 20))):
        sc = SCENARIOS[name]()
        eng = Engine(sc)
        for t in range(max(ticks) + 1):
            res = eng.control()
            if t in ticks:
                assert res.status == 'solved'
                out.append((sc, eng.state.copy(), res.plan_inputs.copy(), eng.controller.kept_pairs(eng.state)))
            eng.plant_step(res.u0)
    return out


def test_exact_cost_not_worse_than_convexified():
    """The convexified feasible set is an inner approximation: from the fast plan, IPOPT can only improve it."""
    any_active = False
    for sc, x, u_fast, kept in mid_swap_ticks():
        nlp = exact_nlp(sc, symmetry_bias=0.0)
        sol = nlp.solve(x, sc.goals, u_fast, nlp.pairs, kept)
        assert sol.status == 'Solve_Succeeded'
        assert check(sc, x, sol.inputs).ok
        c_fast, c_exact = plan_cost(sc, x, u_fast), plan_cost(sc, x, sol.inputs)
        assert c_exact <= c_fast + 1e-6 * (1.0 + abs(c_fast))
        any_active |= bool(sol.active_separation)
    assert any_active, 'the ticks should include ones where the separation constraint binds'


@pytest.mark.parametrize('bias', [0.0, 0.5])
def test_exact_solution_satisfies_the_true_constraints(bias):
    for sc, x, u_fast, kept in mid_swap_ticks():
        nlp = exact_nlp(sc, symmetry_bias=bias)
        guess = np.zeros_like(u_fast)                                 # a cold, uninformed start
        sol = nlp.solve(x, sc.goals, guess, nlp.pairs, kept)
        assert sol.status == 'Solve_Succeeded'
        assert sol.inputs.shape == (sc.n, sc.mpc.horizon, 3)
        chk = check(sc, x, sol.inputs)
        assert chk.ok, chk
        assert sol.iterations > 0 and sol.solve_time_s > 0
        traj = rollout(x, sol.inputs, sc.dt)
        for k, l, h in sol.active_separation:
            d = np.linalg.norm(traj[k, h, :3] - traj[l, h, :3])
            assert d == pytest.approx(sc.radii[k] + sc.radii[l] + nlp.problem.separation_margin_m, abs=1e-5)


def test_warm_start_from_previous_multipliers_matches_cold_solution():
    sc, x, u_fast, kept = mid_swap_ticks()[4]
    warm, cold = exact_nlp(sc), exact_nlp(sc, warm_start_multipliers=False)
    for nlp in (warm, cold):
        nlp.solve(x, sc.goals, u_fast, nlp.pairs, kept)                 # a first solve stores multipliers
    x1 = rollout(x, u_fast, sc.dt)[:, 1]
    guess = np.concatenate([u_fast[:, 1:], np.zeros((sc.n, 1, 3))], axis=1)
    kept1 = JointMPC.from_scenario(sc).kept_pairs(x1)
    a = warm.solve(x1, sc.goals, guess, warm.pairs, kept1)
    b = cold.solve(x1, sc.goals, guess, cold.pairs, kept1)
    assert a.status == b.status == 'Solve_Succeeded'
    assert np.allclose(a.inputs, b.inputs, atol=1e-5)


# -- structure: pruning, terminal rest, airspace -----------------------------------------------------------

def head_on():
    return scenario_from_dict({
        'name': 'head_on', 'domain': {'type': 'cube', 'side': 5.0}, 'v_max': 2.5, 'u_max': 3.0, 'dt': 0.1,
        'drones': [{'radius': 1.0, 'start': [1.2, 2.5, 2.5], 'goal': [3.99, 2.5, 2.5]},
                   {'radius': 1.0, 'start': [3.8, 2.5, 2.5], 'goal': [1.01, 2.5, 2.5]}]})


def test_pruned_pairs_are_switched_off_and_kept_pairs_enforced():
    sc = head_on()
    x = np.hstack([sc.starts, [[1.0, 0, 0], [-1.0, 0, 0]]])        # closing at 2 m/s, 0.6 m from contact
    nlp = exact_nlp(sc)
    guess = np.zeros((2, sc.mpc.horizon, 3))
    off = nlp.solve(x, sc.goals, guess, nlp.pairs, np.array([], int))
    assert off.active_separation == []
    assert check(sc, x, off.inputs).min_separation_margin_m < -0.1    # nothing stops them: the pair is off
    on = nlp.solve(x, sc.goals, guess, nlp.pairs, np.array([0]))
    assert on.status == 'Solve_Succeeded'
    assert check(sc, x, on.inputs).ok
    assert on.active_separation                                      # they stop in contact
    with pytest.raises(ValueError, match='pairs_all'):
        nlp.solve(x, sc.goals, guess, nlp.pairs[::-1] + 1, np.array([0]))


def test_infeasibility_is_reported_in_the_status():
    sc = head_on()
    x = np.hstack([sc.starts, [[2.0, 0, 0], [-2.0, 0, 0]]])        # closing at 4 m/s: no input avoids contact
    nlp = exact_nlp(sc)
    sol = nlp.solve(x, sc.goals, np.zeros((2, sc.mpc.horizon, 3)), nlp.pairs, np.array([0]))
    assert 'Infeasible' in sol.status
    assert sol.inputs is None or not check(sc, x, sol.inputs).ok


def test_terminal_rest_and_sphere_airspace():
    sc = sphere_n2().replace(mpc={'terminal': 'rest', 'horizon': 12})
    x = np.hstack([sc.starts, np.zeros((2, 3))])
    nlp = exact_nlp(sc)
    assert nlp.problem.terminal_rest
    sol = nlp.solve(x, sc.goals, np.zeros((2, 12, 3)), nlp.pairs, np.array([0]))
    assert sol.status == 'Solve_Succeeded'
    traj = rollout(x, sol.inputs, sc.dt)
    assert np.allclose(traj[:, -1, 3:], 0.0, atol=1e-7)
    assert np.all(np.linalg.norm(traj[:, 1:, :3] - sc.domain.center, axis=-1) <= sc.domain.radius - sc.radii[:, None] + 1e-6)
    assert check(sc, x, sol.inputs).ok
