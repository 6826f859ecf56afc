"""The structured interior-point QP solves the same convexified joint-MPC problem as ClarabelQP (Clarabel).

Random problems (N 2..12, H 3..10, cube and sphere, with and without terminal rest, random
weights, states within the limits, pairs and normals from ``JointMPC.kept_pairs`` /
``JointMPC.normals``): same optimum as a tightly converged Clarabel, every constraint
satisfied, infeasible problems reported ``PrimalInfeasible``, and closed loops on
``config/paper_cube5_n4.yaml`` with the solver as the ``fast`` back-end's QP reach the goal safely.
"""

import numpy as np
import pytest

from conftest import CONFIG
from drone_density_ros.core.domain import Sphere, cube
from drone_density_ros.core.engine import Engine
from drone_density_ros.core.mpc import JointMPC
from drone_density_ros.core.prediction import rollout
from drone_density_ros.core.problem import MPCProblem
from drone_density_ros.core.qp import SEP_MARGIN_M, ClarabelQP, StructuredQP
from drone_density_ros.core.safety import violations
from drone_density_ros.core.scenario import MPCSettings, generate_drones, load_scenario

REL_COST, ABS_INPUT, CONE_REL = 1e-5, 1e-4, 1e-7


class reference:
    """ClarabelQP converged below its defaults (1e-10), so that it is the reference optimum.

    Clarabel's default 1e-8 leaves input errors up to ~1e-4 m/s^2 on these problems (the
    structured solver lands ~1e-6 from the tight optimum); when the tight run stops short
    (``AlmostSolved``), the default run is the reference.
    """

    def __init__(self, problem):
        self.tight, self.default = ClarabelQP(problem), ClarabelQP(problem)
        for name in ('tol_gap_abs', 'tol_gap_rel', 'tol_feas', 'tol_ktratio'):
            setattr(self.tight.settings, name, 1e-10)
        self.tight.settings.max_iter = 200

    def solve(self, *problem, **options):
        sol = self.tight.solve(*problem, **options)
        return sol if sol.status in ('Solved', 'PrimalInfeasible') else self.default.solve(*problem, **options)


def cost(prob, x0, goals, u):
    """The MPC cost of Section 3.2 of a plan u (N, H, 3) (the QP objective up to a constant)."""
    qp, qv, r, qt = prob.weights
    traj = rollout(x0, u, prob.dt)
    w = np.full(u.shape[1], qp)
    w[-1] += qt
    return float(np.sum(w[None, :, None] * (traj[:, 1:, :3] - goals[:, None, :]) ** 2)
                 + qv * np.sum(traj[:, 1:, 3:] ** 2) + r * np.sum(u ** 2))


def random_problem(seed):
    """A random but realistic instance: (MPCProblem, solve arguments)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 13))
    h = int(rng.integers(3, 11))
    sphere = seed % 3 == 2
    rest = seed % 2 == 1
    r = float(rng.uniform(0.4, 0.8))
    if sphere:
        dom = Sphere((1.0, -2.0, 0.5), float(rng.uniform(3.5, 5.0)))
    else:
        dom = cube(float(rng.uniform(5.0, 8.0)), origin=(0.0, 1.0, -1.0))
    radii = np.full(n, r) * rng.uniform(0.8, 1.0, n)
    starts, goals = generate_drones('random', dom, radii, seed=seed, margin_m=0.05)
    v_max, u_max, dt = float(rng.uniform(1.5, 4.0)), float(rng.uniform(1.5, 5.0)), 0.1
    speed = v_max * rng.uniform(0.0, 0.6 if rest else 0.9, n)
    d = rng.normal(size=(n, 3))
    x0 = np.hstack([starts, d / np.linalg.norm(d, axis=1, keepdims=True) * speed[:, None]])
    weights = (float(rng.uniform(1, 10)), float(rng.uniform(0.1, 2)), float(rng.uniform(0.2, 2)),
               float(rng.uniform(0, 5)) * (seed % 4 == 0))
    settings = MPCSettings(horizon=h, terminal='rest' if rest else 'none')
    mpc = JointMPC(MPCProblem.from_settings(radii, dom, v_max, u_max, dt, settings), settings)
    guess = rng.uniform(-1, 1, (n, h, 3)) * u_max / np.sqrt(3)
    # every pair that can meet at speeds <= v_max (the coarse rule: more rows than JointMPC.kept_pairs keeps)
    i, j = mpc.pairs.index.T
    pair_idx = np.flatnonzero(np.linalg.norm(x0[i, :3] - x0[j, :3], axis=1) <= radii[i] + radii[j] + 2 * h * dt * v_max)
    normals = mpc.pairs.normals(rollout(x0, guess, dt)[:, 1:, :3], pair_idx, settings.symmetry_break)
    prob = MPCProblem(radii, dom, h, dt, v_max, u_max, *weights, terminal_rest=rest)
    return prob, (x0, goals, mpc.pairs.index[pair_idx], normals)


def check_feasible(prob, problem, u, need=None):
    """Every constraint of the QP holds for the plan u (relative 1e-7 on the cones)."""
    radii, dom, v_max = prob.radii, prob.domain, prob.v_max
    x0, goals, pairs, normals = problem
    traj = rollout(x0, u, prob.dt)
    assert np.all(np.linalg.norm(u, axis=-1) <= prob.u_max * (1 + CONE_REL))
    speed = np.linalg.norm(traj[:, 1:, 3:], axis=-1)
    assert np.all(speed <= v_max * (1 + CONE_REL))
    if prob.terminal_rest:
        assert np.all(speed[:, -1] <= v_max * CONE_REL)
    pos = traj[:, 1:, :3]
    scale = dom.radius if isinstance(dom, Sphere) else 1.0
    assert np.all(dom.clearance(pos) >= radii[:, None] - CONE_REL * scale)
    if len(pairs):
        k, l = pairs[:, 0], pairs[:, 1]
        dist = radii[k] + radii[l] if need is None else need
        lhs = np.sum(normals * (pos[k] - pos[l]), axis=-1)
        assert np.all(lhs >= dist[:, None] + SEP_MARGIN_M - 1e-8)


@pytest.mark.parametrize('seed', range(48))
def test_same_optimum_as_clarabel(seed):
    prob, problem = random_problem(seed)
    ref = reference(prob).solve(*problem)
    sol = StructuredQP(prob).solve(*problem)
    if ref.status == 'PrimalInfeasible':
        assert sol.status == 'PrimalInfeasible' and sol.inputs is None
        return
    assert ref.status == 'Solved', ref.status
    assert sol.status == 'Solved', sol.status
    check_feasible(prob, problem, sol.inputs)
    x0, goals = problem[:2]
    c_ref, c_sol = cost(prob, x0, goals, ref.inputs), cost(prob, x0, goals, sol.inputs)
    assert abs(c_sol - c_ref) <= REL_COST * (abs(c_ref) + 1.0)
    assert np.max(np.abs(sol.inputs - ref.inputs)) <= ABS_INPUT * max(1.0, prob.u_max)


@pytest.mark.parametrize('seed', range(12))
def test_warm_resolve_with_new_normals_matches_clarabel(seed):
    # the second convexification of a tick: same state and pairs, normals tilted a little; the structured
    # solver then starts from its previous solution (active-set path, else warm interior point)
    prob, problem = random_problem(seed)
    solver = StructuredQP(prob)
    first = solver.solve(*problem)
    if first.status != 'Solved':
        return
    x0, goals, pairs, normals = problem
    rng = np.random.default_rng(seed)
    tilted = normals + 0.05 * rng.normal(size=normals.shape)
    tilted /= np.linalg.norm(tilted, axis=-1, keepdims=True)
    problem2 = (x0, goals, pairs, tilted)
    ref = reference(prob).solve(*problem2)
    sol = solver.solve(*problem2)
    assert sol.status == ref.status
    if ref.status == 'Solved':
        check_feasible(prob, problem2, sol.inputs)
        assert np.max(np.abs(sol.inputs - ref.inputs)) <= ABS_INPUT * max(1.0, prob.u_max)


@pytest.mark.parametrize('config, terminal', [('paper_cube5_n4.yaml', 'none'), ('paper_sphere_n6.yaml', 'rest')])
def test_warm_start_sequence_matches_cold_solves(config, terminal):
    """Solving a closed-loop sequence warm (the default: active-set path, else warm IPM) gives the cold optima."""
    sc = load_scenario(CONFIG / config).replace(mpc={'terminal': terminal})
    mpc = JointMPC.from_scenario(sc)
    prob = MPCProblem.from_scenario(sc)
    warm, cold = StructuredQP(prob), StructuredQP(prob, warm_start=False)
    eng = Engine(sc, mpc)
    for _ in range(10):
        x = eng.state
        pair_idx = mpc.kept_pairs(x)
        lin = rollout(x, mpc._guess(x), sc.dt)[:, 1:, :3]
        problem = (x, eng.goals, mpc.pairs.index[pair_idx], mpc.pairs.normals(lin, pair_idx, sc.mpc.symmetry_break))
        a, b = warm.solve(*problem), cold.solve(*problem)
        assert a.status == b.status == 'Solved'
        assert np.max(np.abs(a.inputs - b.inputs)) <= ABS_INPUT * sc.u_max
        again = warm.solve(*problem)                   # the same problem once more (the active-set path)
        assert again.status == 'Solved'
        if terminal == 'none':                         # there it settles at once
            assert again.iterations <= 2
        assert np.max(np.abs(again.inputs - b.inputs)) <= ABS_INPUT * sc.u_max
        eng.plant_step(eng.control().u0)
    ref = reference(prob).solve(*problem)
    assert np.max(np.abs(again.inputs - ref.inputs)) <= ABS_INPUT * sc.u_max


def test_need_and_frozen_as_in_clarabelqp():
    prob, problem = random_problem(5)
    x0, goals, pairs, normals = (np.array(p, dtype=float) for p in problem)
    pairs = pairs.astype(int)
    radii = prob.radii
    frozen = np.zeros(len(radii), bool)
    frozen[1] = True
    x0[frozen, 3:] = 0.0
    goals[frozen] = x0[frozen, :3]
    need = (radii[pairs[:, 0]] + radii[pairs[:, 1]]) * np.linspace(0.9, 1.0, len(pairs))
    ref = reference(prob).solve(x0, goals, pairs, normals, need, frozen)
    sol = StructuredQP(prob).solve(x0, goals, pairs, normals, need, frozen)
    assert ref.status == sol.status == 'Solved'
    assert np.all(sol.inputs[frozen] == 0.0)
    check_feasible(prob, (x0, goals, pairs, normals), sol.inputs, need=need)
    assert np.max(np.abs(sol.inputs - ref.inputs)) <= ABS_INPUT * max(1.0, prob.u_max)


@pytest.mark.parametrize('seed', range(8))
def test_an_input_reference_shifts_the_input_cost_as_in_clarabelqp(seed):
    """With u_ref the first step's input cost is r ||u(0) - u_ref||^2 (written out here): both solvers reach its
    optimum, and it differs from the one without a reference (the reference is not ignored)."""
    prob, problem = random_problem(seed)
    rng = np.random.default_rng(100 + seed)
    uref = rng.uniform(-1, 1, (len(prob.radii), 3)) * prob.u_max / 2
    x0, goals = problem[:2]
    ref = reference(prob).solve(*problem, input_reference=uref)
    sol = StructuredQP(prob).solve(*problem, input_reference=uref)
    if ref.status == 'PrimalInfeasible':
        assert sol.status == 'PrimalInfeasible'
        return
    assert ref.status == sol.status == 'Solved', (ref.status, sol.status)
    check_feasible(prob, problem, sol.inputs)
    qp, qv, r, qt = prob.weights

    def shifted(u):
        return cost(prob, x0, goals, u) - r * np.sum(u[:, 0] ** 2) + r * np.sum((u[:, 0] - uref) ** 2)

    assert abs(shifted(sol.inputs) - shifted(ref.inputs)) <= REL_COST * (abs(shifted(ref.inputs)) + 1.0)
    assert np.max(np.abs(sol.inputs - ref.inputs)) <= ABS_INPUT * max(1.0, prob.u_max)
    plain = StructuredQP(prob).solve(*problem)
    assert shifted(sol.inputs) <= shifted(plain.inputs) + 1e-9
    assert np.max(np.abs(sol.inputs - plain.inputs)) > 1e-3


@pytest.mark.parametrize('seed', range(12))
def test_obstacle_rows_are_the_pairs_with_fixed_drones(seed):
    """Solving over some drones with one-drone rows against the others' fixed trajectories is the joint
    problem with those others held fixed: here frozen at rest (zero input), as ClarabelQP states it. Every
    free drone's goal is a fixed drone's position, so the obstacle rows bind."""
    rng = np.random.default_rng(seed)
    n, h, rest = int(rng.integers(4, 11)), int(rng.integers(4, 9)), seed % 2 == 1
    dom = cube(6.0)
    radii = np.full(n, 0.6) * rng.uniform(0.8, 1.0, n)
    starts, _ = generate_drones('random', dom, radii, seed=seed, margin_m=0.05)
    fixed = np.zeros(n, bool)
    fixed[rng.permutation(n)[:n // 2]] = True
    x0 = np.hstack([starts, np.zeros((n, 3))])
    goals = x0[:, :3].copy()
    fx = np.flatnonzero(fixed)
    for k in np.flatnonzero(~fixed):                          # the nearest fixed drone, flying at it at 1.5 m/s
        goals[k] = x0[fx[np.argmin(np.linalg.norm(x0[fx, :3] - x0[k, :3], axis=1))], :3]
        x0[k, 3:] = 1.5 * (goals[k] - x0[k, :3]) / np.linalg.norm(goals[k] - x0[k, :3])
    i, j = np.triu_indices(n, 1)
    keep = ~(fixed[i] & fixed[j])                             # rows between two fixed drones are constants: left out
    pairs = np.stack([i[keep], j[keep]], axis=1)
    d = x0[pairs[:, 0], :3] - x0[pairs[:, 1], :3]
    normals = np.repeat((d / np.linalg.norm(d, axis=1, keepdims=True))[:, None], h, axis=1)
    prob = MPCProblem(radii, dom, h, 0.1, 2.5, 3.0, 60.0, 1.0, 0.1, terminal_rest=rest)
    ref = reference(prob).solve(x0, goals, pairs, normals, None, fixed)
    assert ref.status in ('Solved', 'PrimalInfeasible')
    k, l = pairs[:, 0], pairs[:, 1]
    assert ref.status != 'Solved' or any(fixed[a] != fixed[b] for a, b, _ in ref.active_separation), 'weak instance'
    sub = np.flatnonzero(~fixed)
    index = np.full(n, -1)
    index[sub] = np.arange(len(sub))
    inner = ~fixed[k] & ~fixed[l]
    a, b = ~fixed[k] & fixed[l], fixed[k] & ~fixed[l]
    need = radii[k] + radii[l]
    obs_n = np.concatenate([normals[a], -normals[b]])
    p_fixed = np.concatenate([x0[l[a], :3], x0[k[b], :3]])[:, None, :]
    obstacles = (np.concatenate([index[k[a]], index[l[b]]]), obs_n,
                 np.concatenate([need[a], need[b]])[:, None] + np.sum(obs_n * p_fixed, axis=-1))
    sol = StructuredQP(prob.replace(radii=radii[sub])).solve(
        x0[sub], goals[sub], np.stack([index[k[inner]], index[l[inner]]], axis=1), normals[inner], obstacles=obstacles)
    assert sol.status == ref.status
    if ref.status != 'Solved':
        return
    assert np.max(np.abs(sol.inputs - ref.inputs[sub])) <= ABS_INPUT * prob.u_max
    full = np.zeros((n, h, 3))
    full[sub] = sol.inputs
    check_feasible(prob, (x0, goals, pairs, normals), full)


def two_drone_problem(h=10, rest=True):
    return MPCProblem(np.array([1.0, 1.0]), cube(10.0), h, 0.1, 2.5, 3.0, 6.0, 1.0, 1.0, terminal_rest=rest)


@pytest.mark.parametrize('rest', [True, False])
def test_head_on_too_fast_to_separate_is_infeasible(rest):
    # 2.5 m apart (0.5 m of slack), closing at 2 x 2.5 m/s: each needs ~1 m to stop along the normal.
    prob = two_drone_problem(rest=rest)
    x0 = np.array([[3.75, 5.0, 5.0, 2.5, 0.0, 0.0], [6.25, 5.0, 5.0, -2.5, 0.0, 0.0]])
    goals = x0[::-1, :3].copy()
    normals = np.tile([-1.0, 0.0, 0.0], (1, 10, 1))
    problem = (x0, goals, np.array([[0, 1]]), normals)
    assert reference(prob).solve(*problem).status == 'PrimalInfeasible'
    sol = StructuredQP(prob).solve(*problem)
    assert sol.status == 'PrimalInfeasible' and sol.inputs is None
    # slower, they can stop in time: feasible; and a warm solver (active-set path tried first) still finds
    # the fast case infeasible, then the slow one solved
    slow = x0.copy()
    slow[:, 3] *= 0.3
    warm = StructuredQP(prob)
    for states, status in ((slow, 'Solved'), (slow, 'Solved'), (x0, 'PrimalInfeasible'), (slow, 'Solved')):
        sol = warm.solve(states, goals, np.array([[0, 1]]), normals)
        assert sol.status == status


def test_contradictory_half_spaces_are_infeasible():
    prob = two_drone_problem(h=5, rest=False)
    x0 = np.array([[3.0, 5.0, 5.0, 0.0, 0.0, 0.0], [7.0, 5.0, 5.0, 0.0, 0.0, 0.0]])
    n = np.tile([1.0, 0.0, 0.0], (5, 1))
    # the same pair twice, once as (1, 0): n.(p0 - p1) >= 2 and n.(p0 - p1) <= -2
    pairs, normals = np.array([[0, 1], [1, 0]]), np.stack([n, n])
    problem = (x0, x0[:, :3], pairs, normals)
    assert reference(prob).solve(*problem).status == 'PrimalInfeasible'
    sol = StructuredQP(prob).solve(*problem)
    assert sol.status == 'PrimalInfeasible' and sol.inputs is None


def test_speed_above_the_limit_that_cannot_be_braked_is_infeasible():
    prob = two_drone_problem(h=4, rest=False)
    x0 = np.array([[3.0, 5.0, 5.0, 3.0, 0.0, 0.0], [7.0, 5.0, 5.0, 0.0, 0.0, 0.0]])   # 3 m/s > 2.5 + 0.3
    problem = (x0, x0[:, :3], np.zeros((0, 2), int), np.zeros((0, 4, 3)))
    assert reference(prob).solve(*problem).status == 'PrimalInfeasible'
    assert StructuredQP(prob).solve(*problem).status == 'PrimalInfeasible'


def run_closed_loop(sc, backend_kw=None):
    """The loop of engine.simulate, with a JointMPC whose ``fast`` back-end solves with the given structured QP.

    ``simulate(scenario)`` builds its own controller, so the same loop runs here on
    ``Engine(scenario, controller)``, its building block.
    """
    mpc = JointMPC.from_scenario(sc)
    mpc.backend.qp = StructuredQP(MPCProblem.from_scenario(sc), **(backend_kw or {}))
    eng = Engine(sc, mpc)
    viol, clamps, statuses = [], 0, []
    outcome = eng.outcome()
    while outcome is None:
        res = eng.control()
        statuses.append(res.solver_status)
        u_over, v_over = eng.plant_step(res.u0)
        clamps += int(u_over.sum() + v_over.sum())
        viol += violations(eng.state[:, :3], sc.radii)
        outcome = eng.outcome()
    return outcome, eng, viol, clamps, statuses


@pytest.mark.parametrize('terminal', ['none', 'rest'])
def test_closed_loop_paper_cube5_n4_reaches_the_goal(terminal):
    sc = load_scenario(CONFIG / 'paper_cube5_n4.yaml').replace(mpc={'terminal': terminal})
    outcome, eng, viol, clamps, statuses = run_closed_loop(sc)
    assert outcome == 'reached'
    assert viol == [] and clamps == 0
    assert np.all(np.linalg.norm(eng.state[:, :3] - sc.goals, axis=1) <= sc.run.goal_tolerance_m)
    assert statuses.count('Solved') >= 0.95 * len(statuses)


@pytest.mark.parametrize('seed', [4, 5, 7, 9])     # solvable instances with an acceptable iterate before the optimum
def test_accept_stops_at_the_first_iterate_that_passes(seed):
    """``accept`` (the safety filter's true-constraint check) ends the interior point early, and only then."""
    prob, problem = random_problem(seed)
    full = StructuredQP(prob).solve(*problem)
    assert full.status == 'Solved'
    asked = []

    def accept(u):
        asked.append(u.copy())
        try:
            check_feasible(prob, problem, u)
        except AssertionError:
            return False
        return True

    early = StructuredQP(prob).solve(*problem, accept=accept)
    assert early.status == 'Accepted' and early.iterations < full.iterations
    assert np.array_equal(early.inputs, asked[-1])        # the plan returned is the one that was accepted
    check_feasible(prob, problem, early.inputs)
    never = StructuredQP(prob).solve(*problem, accept=lambda u: False)
    assert never.status == 'Solved' and np.allclose(never.inputs, full.inputs)


@pytest.mark.parametrize('seed', range(16))
def test_move_blocking_solves_the_coarser_problem_on_the_fine_constraints(seed):
    """input_block = 2: inputs constant over pairs of steps, every constraint of the fine problem met, terminal rest
    reached, and a cost no lower than the fine optimum (it optimises over a subset of the plans)."""
    prob, problem = random_problem(seed)
    h = prob.horizon
    if prob.terminal_rest and h < 4:
        with pytest.raises(ValueError, match='input_block'):
            StructuredQP(prob, input_block=h)
        return
    full = StructuredQP(prob).solve(*problem)
    blocked = StructuredQP(prob, input_block=2).solve(*problem)
    if blocked.status == 'PrimalInfeasible':
        return                                           # fewer plans: may be infeasible where the fine one is not
    assert blocked.status == 'Solved', blocked.status
    u = blocked.inputs
    assert np.allclose(u[:, 0:h - 1:2], u[:, 1:h:2], atol=1e-12), 'inputs differ inside a block'
    check_feasible(prob, problem, u)
    if full.status == 'Solved':
        x0, goals = problem[:2]
        assert cost(prob, x0, goals, u) >= cost(prob, x0, goals, full.inputs) - REL_COST


def test_sparse_schur_active_set_matches_clarabel(monkeypatch):
    """The active-set step with its Schur complement factored sparse (CHOLMOD, used above SPARSE_SCHUR_MIN_ROWS
    active rows: a hundred drones) reaches Clarabel's optimum, as the dense step does: forced here on every
    step of the warm re-solve of 12 random problems, and in most of them it must have found the optimum itself
    (the active-set path ended ``Solved``; a wrong step would leave it to the interior point).
    """
    from drone_density_ros.core.qp import active_set, linalg

    calls = []
    real = linalg.sparse_schur_solve

    def counted(*args):
        calls.append(1)
        return real(*args)

    outcomes = []
    real_path = StructuredQP._active_set

    def path(self, *args):
        result = real_path(self, *args)
        outcomes.append(result[1])
        return result

    monkeypatch.setattr(active_set, 'SPARSE_SCHUR_MIN_ROWS', 0)
    monkeypatch.setattr(active_set, 'sparse_schur_solve', counted)
    monkeypatch.setattr(StructuredQP, '_active_set', path)
    used = 0
    for seed in range(12):
        prob, problem = random_problem(seed)
        solver = StructuredQP(prob)
        if solver.solve(*problem).status != 'Solved':
            continue
        x0, goals, pairs, normals = problem
        tilted = normals + 0.02 * np.random.default_rng(seed).normal(size=normals.shape)
        tilted /= np.linalg.norm(tilted, axis=-1, keepdims=True)
        problem2 = (x0, goals, pairs, tilted)
        ref = reference(prob).solve(*problem2)
        calls.clear()
        outcomes.clear()
        sol = solver.solve(*problem2)
        assert sol.status == ref.status, seed
        if ref.status == 'Solved':
            check_feasible(prob, problem2, sol.inputs)
            assert np.max(np.abs(sol.inputs - ref.inputs)) <= ABS_INPUT * max(1.0, prob.u_max), seed
        used += bool(calls) and outcomes == ['Solved']          # the optimum found by the sparse steps themselves
    assert used >= 6, f'the active-set path ended Solved on sparse Schur steps in {used} of 12 problems'


def test_sparse_schur_solve_is_the_dense_solve():
    """sparse_schur_solve against the dense (A H^-1 A') mu = b written out here, on random sparse rows touching
    one or two drones, and None for dependent rows beyond the regularisation (a row given twice with opposite sign
    and another scale is still solvable after the shift: the dense path's rule)."""
    import scipy.sparse as sp

    from drone_density_ros.core.qp.linalg import sparse_schur_solve

    rng = np.random.default_rng(3)
    n, b, na = 30, 6, 70
    M = rng.normal(size=(n, b, b))
    Hinv = np.einsum('kij,klj->kil', M, M) + 0.5 * np.eye(b)
    A = np.zeros((na, n * b))
    for r in range(na):
        for k in rng.choice(n, size=int(rng.integers(1, 3)), replace=False):
            A[r, k * b:(k + 1) * b] = rng.normal(size=b)
    H = np.zeros((n * b, n * b))
    for k in range(n):
        H[k * b:(k + 1) * b, k * b:(k + 1) * b] = Hinv[k]
    rhs = rng.normal(size=na)
    mu = sparse_schur_solve(sp.csr_matrix(A), Hinv, rhs)
    assert np.allclose(mu, np.linalg.solve(A @ H @ A.T, rhs), rtol=1e-9, atol=1e-9)
