"""The ``distributed`` back-end: per-drone problems against the neighbours' last plans, certified jointly."""

import numpy as np
import pytest

import independent_ct_check as ict
from drone_density_ros.core.backends.distributed import PLANE_SLACK_M, DistributedBackend
from drone_density_ros.core.domain import cube
from drone_density_ros.core.engine import simulate
from drone_density_ros.core.mpc import JointMPC
from drone_density_ros.core.prediction import rollout
from drone_density_ros.core.problem import MPCProblem
from drone_density_ros.core.qp import StructuredQP, linalg
from drone_density_ros.core.registry import BACKENDS
from drone_density_ros.core.scenario import scenario_from_dict


def random_swarm(n=12, side=9.0, seed=0, solver='distributed', limit=8.0):
    return scenario_from_dict({'name': f'd{n}', 'domain': {'type': 'cube', 'side': side}, 'v_max': 2.5, 'u_max': 3.0,
                               'drones': {'count': n, 'radius': 1.0, 'generator': 'random', 'seed': seed},
                               'mpc': {'horizon': 5, 'solver': solver}, 'run': {'time_limit_s': limit}})


def test_it_is_a_registered_backend():
    assert 'distributed' in BACKENDS.names()
    assert isinstance(JointMPC.from_scenario(random_swarm()).backend, DistributedBackend)


@pytest.mark.parametrize('seed', range(4))
def test_plans_that_keep_to_their_planes_are_jointly_separated(seed):
    """Whatever each drone chooses on its side of its planes, every pair keeps min(d, what the last plans had)."""
    rng = np.random.default_rng(seed)
    sc = random_swarm(seed=seed)
    mpc = JointMPC.from_scenario(sc)
    x = sc.initial_state.copy()
    x[:, 3:] = rng.normal(size=(sc.n, 3)) * 0.5
    tick = mpc.tick_for(x, sc.goals)
    lin = rollout(x, rng.uniform(-3, 3, (sc.n, 5, 3)) / np.sqrt(3), sc.dt)[:, 1:, :3]
    need = tick.planning_need[tick.kept]
    drones, normals, bounds = mpc.backend.planes(lin, tick.kept, need)
    pr = mpc.pairs.index[tick.kept]
    for _ in range(50):                      # random positions, pushed onto the feasible side of each plane
        p = lin + rng.normal(size=lin.shape) * 0.3
        for _ in range(20):
            slack = np.sum(normals * p[drones], axis=-1) - bounds
            np.add.at(p, drones, np.where(slack[..., None] < 0, -slack[..., None] * normals, 0.0))
        slack = np.sum(normals * p[drones], axis=-1) - bounds
        if slack.min() < -1e-12:
            continue
        sep = np.linalg.norm(p[pr[:, 0]] - p[pr[:, 1]], axis=-1)
        had = np.linalg.norm(lin[pr[:, 0]] - lin[pr[:, 1]], axis=-1)
        assert np.all(sep >= np.minimum(need[:, None], had) - 2 * PLANE_SLACK_M - 1e-9)


def test_closed_loop_is_safe_in_continuous_time():
    sc = random_swarm(n=10, seed=3, limit=10.0)
    res = simulate(sc)
    assert ict.separation(res.states, sc.radii, sc.dt)['continuous_m'] >= -1e-9
    assert ict.airspace(res.states, sc.radii, sc.domain.to_dict(), sc.dt)['continuous_m'] >= -1e-9
    assert res.summary()['statuses'].get('solved', 0) > len(res.inputs) // 2


@pytest.mark.parametrize('n, side, generator', [(7, 5.6, 'random'), (7, 5.6, 'antipodal'), (25, 8.0, 'random')])
def test_the_combined_plan_passes_the_joint_check_without_fallbacks(n, side, generator):
    """Planes around the certified motion keep r_k + r_l at every sample, so the joint check accepts the combined plan
    (the filter fell back in 9-15 of these 40 ticks when the planes were around the nominal plan shifted, whose appended step
    nobody checked); the run is separated in continuous time by the test's own check."""
    sc = scenario_from_dict({'name': f'd{n}', 'domain': {'type': 'cube', 'side': side}, 'v_max': 2.5, 'u_max': 3.0,
                             'drones': {'count': n, 'radius': 1.0, 'generator': generator, 'seed': 0},
                             'mpc': {'horizon': 5, 'solver': 'distributed'}, 'run': {'time_limit_s': 4.0}})
    res = simulate(sc)
    s = res.summary()
    assert s['fallbacks'] == 0 and s['statuses'] == {'solved': len(res.inputs)}, s['statuses']
    assert ict.separation(res.states, sc.radii, sc.dt)['continuous_m'] >= -1e-9
    assert ict.airspace(res.states, sc.radii, sc.domain.to_dict(), sc.dt)['continuous_m'] >= -1e-9


def test_block_diagonal_factorisation_gives_the_dense_solution(monkeypatch):
    """A QP with one-drone rows only (the distributed problem) factored per drone equals the dense factorisation."""
    rng = np.random.default_rng(1)
    n, h = 30, 5
    prob = MPCProblem(np.ones(n), cube(40.0), h, 0.1, 2.5, 3.0)
    x = np.hstack([rng.uniform(2, 38, (n, 3)), rng.normal(size=(n, 3)) * 0.5])
    goals = rng.uniform(2, 38, (n, 3))
    obs = (np.arange(n), np.broadcast_to([1.0, 0.0, 0.0], (n, h, 3)).copy(), x[:, None, 0] - 1.0 + np.zeros((n, h)))
    sols = []
    for threshold in (10 ** 9, 10):
        monkeypatch.setattr(linalg, 'BLOCK_MIN_VARS', threshold)
        sols.append(StructuredQP(prob, warm_start=False).solve(x, goals, np.zeros((0, 2), int), np.zeros((0, h, 3)),
                                                               obstacles=obs))
    assert sols[0].status == sols[1].status == 'Solved' and sols[0].iterations == sols[1].iterations
    assert np.abs(sols[0].inputs - sols[1].inputs).max() < 1e-9


def test_sparse_factorisation_gives_the_dense_solution(monkeypatch):
    """The coupled joint QP factored by CHOLMOD equals the dense factorisation (N = 30, kept pairs coupled)."""
    sc = random_swarm(n=30, side=10.0, seed=2, solver='fast')
    mpc = JointMPC.from_scenario(sc)
    x = sc.initial_state
    tick = mpc.tick_for(x, sc.goals)
    lin = rollout(x, mpc._guess(x), sc.dt)[:, 1:, :3]
    need = tick.planning_need[tick.kept]
    args = (x, sc.goals, mpc.pairs.index[tick.kept], mpc.pairs.normals(lin, tick.kept, 0.1, need), need)
    assert len(tick.kept) > 10
    sols = []
    for threshold in (10 ** 9, 10):
        monkeypatch.setattr(linalg, 'SPARSE_MIN_VARS', threshold)
        sols.append(StructuredQP(mpc.problem, warm_start=False).solve(*args))
    assert sols[0].status == sols[1].status == 'Solved' and sols[0].iterations == sols[1].iterations
    assert np.abs(sols[0].inputs - sols[1].inputs).max() < 1e-9
