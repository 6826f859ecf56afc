"""The coordination layer (core/coordination/): its plans, schedules and closed loop, checked from outside.

Plans are checked by sampling the lock-step motion between the configurations (not by the planner's closed-form
minimum), and the closed loop by the engine's continuous-time margins.
"""

import sys

import numpy as np
import pytest

from drone_density_ros.core.config_checks import ConfigError
from drone_density_ros.core.controller import make_controller
from drone_density_ros.core.coordination.lacam import plan_moves
from drone_density_ros.core.coordination.schedule import LockstepSchedule, flight_time_s, plan_duration_s
from drone_density_ros.core.coordination.smoothing import shortcut, smooth, straighten
from drone_density_ros.core.coordination.layer import CoordinatedController
from drone_density_ros.core.coordination.roadmap import Roadmap
from drone_density_ros.core.domain import cube
from drone_density_ros.core.dynamics import DoubleIntegrator
from drone_density_ros.core.engine import simulate
from drone_density_ros.core.metrics import ProgressTracker
from drone_density_ros.core.mpc import JointMPC
from drone_density_ros.core.problem import resolve_margins
from drone_density_ros.core.reachability import unreachable_pairs
from drone_density_ros.core.scenario import RunSettings, load_scenario, scenario_from_dict
from drone_density_ros.core.segments import origin_distance, segment_distances

CONFIG = __import__('pathlib').Path(__file__).resolve().parents[1] / 'config'

HEAD_ON = {
    'name': 'head_on_2', 'domain': {'type': 'cube', 'side': 5.0}, 'v_max': 2.5, 'u_max': 3.0, 'dt': 0.1,
    'drones': [{'radius': 1.0, 'start': [1.2, 2.5, 2.5], 'goal': [3.8, 2.5, 2.5]},
               {'radius': 1.0, 'start': [3.8, 2.5, 2.5], 'goal': [1.2, 2.5, 2.5]}],
    'mpc': {'horizon': 5, 'symmetry_break': 0.0}, 'run': {'time_limit_s': 40.0},
}
"""Two drones head-on on one line with the symmetry break off: the joint MPC stalls face to face."""


def _plan(sc, division=2, buffer=0.0, seed=0, max_successors=5000):
    """A plan for scenario ``sc`` from its starts to its goals: (roadmap, result, need, clearance)."""
    sep, air = resolve_margins(sc.radii, sc.v_max, sc.u_max, sc.dt, sc.mpc)
    r, n = sc.radii, sc.n
    need = r[:, None] + r[None, :] + sep + buffer
    clearance = float(r.max()) + air
    rm = Roadmap.build(sc.domain, clearance, float(2 * r.min() + sep) / division, np.vstack([sc.starts, sc.goals]),
                       np.concatenate([np.arange(n)] * 2))
    g0 = len(rm.points) - 2 * n
    res = plan_moves(rm, g0 + np.arange(n), g0 + n + np.arange(n), need, seed=seed, max_successors=max_successors)
    return rm, res, need, clearance


def _sampled_min(p0, p1, q0, q1, samples=401):
    """Least distance of two points flown straight p0 -> p1 and q0 -> q1 in the same time, sampled."""
    t = np.linspace(0.0, 1.0, samples)[:, None]
    return float(np.linalg.norm((p0 + t * (p1 - p0)) - (q0 + t * (q1 - q0)), axis=1).min())


def _point_segment_sampled(p, a, b, samples=401):
    t = np.linspace(0.0, 1.0, samples)[:, None]
    return float(np.linalg.norm(a + t * (b - a) - p, axis=1).min())


def test_lockstep_distance_is_exact_against_sampling():
    rng = np.random.default_rng(3)
    a0, a1, b0, b1 = (rng.normal(size=(300, 3)) for _ in range(4))
    lock = origin_distance(a0 - b0, a1 - b1)
    assert np.allclose(lock, [_sampled_min(*z, samples=2001) for z in zip(a0, a1, b0, b1)], atol=2e-3)
    assert np.all(lock <= [_sampled_min(*z, samples=2001) + 1e-12 for z in zip(a0, a1, b0, b1)])
    assert np.all(segment_distances(a0, a1, b0, b1) <= lock + 1e-12)     # apart is stricter than lock-step


def _assert_moves_valid(x, need):
    """Every move of the plan x (T+1, N, 3), sampled independently of lacam's exact rule: flown together each pair
    keeps min(need, its distance at the start); when both move, also one after the other in some order, or apart."""
    n = x.shape[1]
    for k in range(len(x) - 1):
        for i in range(n):
            for j in range(i + 1, n):
                d = _sampled_min(x[k, i], x[k + 1, i], x[k, j], x[k + 1, j])
                assert d >= min(need[i, j], np.linalg.norm(x[k, i] - x[k, j])) - 1e-9, (k, i, j, d)
                moving = np.any(x[k, i] != x[k + 1, i]) and np.any(x[k, j] != x[k + 1, j])
                if moving:           # both move: also safe one after the other in some order, or far apart
                    seg = min(_point_segment_sampled(p, x[k, i], x[k + 1, i]) for p in
                              np.linspace(x[k, j], x[k + 1, j], 101))
                    i_first = (_point_segment_sampled(x[k, j], x[k, i], x[k + 1, i]) >= need[i, j] - 1e-9
                               and _point_segment_sampled(x[k + 1, i], x[k, j], x[k + 1, j]) >= need[i, j] - 1e-9)
                    j_first = (_point_segment_sampled(x[k, i], x[k, j], x[k + 1, j]) >= need[i, j] - 1e-9
                               and _point_segment_sampled(x[k + 1, j], x[k, i], x[k + 1, i]) >= need[i, j] - 1e-9)
                    assert seg >= need[i, j] - 1e-9 or i_first or j_first, (k, i, j)


@pytest.mark.parametrize('n', [4, 6])
def test_plans_keep_every_pair_apart_between_the_configurations(n):
    sc = load_scenario(CONFIG / f'paper_cube5_n{n}.yaml')
    rm, res, need, clearance = _plan(sc)
    assert res.status == 'found', res.reason
    conf = np.array(res.configurations)
    x = rm.points[conf]                                   # (T+1, N, 3)
    assert np.allclose(x[0], sc.starts) and np.allclose(x[-1], sc.goals)
    assert np.all(sc.domain.clearance(x.reshape(-1, 3)) >= sc.radii.min() - 1e-9)
    lattice = rm.owner[conf] < 0
    assert np.all(sc.domain.clearance(x[lattice]) >= clearance - 1e-9)
    for k in range(len(x) - 1):
        for i in range(n):
            assert conf[k + 1, i] == conf[k, i] or conf[k + 1, i] in rm.neighbours[conf[k, i]]
    _assert_moves_valid(x, need)
    # the shortened plan: a subsequence of the configurations, from the start to the goals, its moves as valid
    short = shortcut(x, need)
    assert (len(short) < len(x) if n == 6 else len(short) <= len(x))      # N = 4: the 5 moves are already maximal
    assert np.array_equal(short[0], x[0]) and np.array_equal(short[-1], x[-1])
    rows = [next(k for k in range(len(x)) if np.array_equal(x[k], c)) for c in short]
    assert rows == sorted(rows)
    _assert_moves_valid(short, need)


def _path_lengths(x):
    return np.linalg.norm(np.diff(x, axis=0), axis=-1).sum(axis=0)


@pytest.mark.parametrize('n', [6, 7])
def test_smoothed_plans_are_shorter_and_every_move_stays_valid(n):
    sc = load_scenario(CONFIG / f'paper_cube5_n{n}.yaml')
    rm, res, need, clearance = _plan(sc)
    assert res.status == 'found', res.reason
    x = rm.points[np.array(res.configurations)]
    short = shortcut(x, need)
    smoothed = smooth(x, need)
    # the ends are the plan's, the moves valid by the sampled check, the points admissible
    assert np.array_equal(smoothed[0], x[0]) and np.array_equal(smoothed[-1], x[-1])
    _assert_moves_valid(smoothed, need)
    for i in range(n):
        assert np.all(sc.domain.clearance(smoothed[:, i]) >= sc.radii[i] - 1e-9)
    # no drone flies farther, and the plan is no longer in moves or in time than the temporal shortcut's
    assert np.all(_path_lengths(smoothed) <= _path_lengths(x) + 1e-9)
    assert len(smoothed) <= len(short)
    assert plan_duration_s(smoothed, 2.0) <= plan_duration_s(short, 2.0) + 1e-9
    assert plan_duration_s(smoothed, 2.0) < plan_duration_s(x, 2.0)


def test_straightening_keeps_a_detour_around_a_drone_and_drops_one_in_free_space():
    # drone 1 holds the origin; drone 0 goes round it at 3 m. The chord through the origin would pass at 0 m:
    # straightening may cut corners of the detour only as far as 2.5 m from drone 1 (sampled, not the planner's rule)
    angles = np.linspace(np.pi, 0.0, 9)
    detour = np.stack([3.0 * np.cos(angles), 3.0 * np.sin(angles), np.zeros(9)], axis=1)
    x = np.stack([detour, np.zeros((9, 3))], axis=1)                       # (9, 2, 3)
    need = np.array([[0.0, 2.5], [2.5, 0.0]])
    y = straighten(x, need)
    assert np.array_equal(y[0], x[0]) and np.array_equal(y[-1], x[-1])
    _assert_moves_valid(y, need)
    assert _path_lengths(y)[0] <= _path_lengths(x)[0] + 1e-9
    t = np.linspace(0, 1, 201)[:, None]
    least = min(np.linalg.norm(y[k, 0] + t * (y[k + 1, 0] - y[k, 0]), axis=1).min() for k in range(8))
    assert least >= 2.5 - 1e-9
    # the same wander 20 m away from drone 1 becomes the straight segment between its ends
    far = x.copy()
    far[:, 1] = [0.0, 20.0, 0.0]
    z = straighten(far, need)
    assert np.isclose(_path_lengths(z)[0], 6.0)
    _assert_moves_valid(z, need)


def test_a_creep_too_slow_for_the_time_limit_counts_as_a_stall():
    # 1 drone, 10 m from its goal, creeping 0.05 m per 0.1 s tick (0.5 m/s): never a deadlock by the 0.3 m per 3 s
    # threshold, yet behind time when less than 20 s are left, and not while more are
    run = RunSettings(deadlock_window_s=3.0, deadlock_progress_m=0.3)
    tracker = ProgressTracker(np.zeros((1, 3)), run, dt=0.1)
    for k in range(31):
        tracker.update(np.array([[10.0 - 0.05 * k, 0.0, 0.0]]))
    assert not tracker.deadlocked()
    assert tracker.behind_time(16.9) and not tracker.behind_time(17.1)   # 8.5 m left at 0.5 m/s: 17 s
    assert tracker.behind_time(8.4, factor=2.0) and not tracker.behind_time(8.6, factor=2.0)   # twice the time left
    assert not tracker.behind_time(0.0, factor=0.0)                       # 0: the test is off
    assert not ProgressTracker(np.zeros((1, 3)), run, dt=0.1).behind_time(0.0)   # no window yet: no verdict


def test_no_plan_where_geometry_forbids_the_swap():
    # two r = 1.5 m drones in [0,5]^3: the centres' difference lives in 8 corners (issue 17); the search must
    # exhaust its space and say so, in agreement with the independent octant argument of core/reachability
    sc = scenario_from_dict({'domain': {'type': 'cube', 'side': 5.0}, 'v_max': 2.5, 'u_max': 3.0,
                             'drones': [{'radius': 1.5, 'start': [1.55, 1.55, 1.55], 'goal': [3.45, 3.45, 3.45]},
                                        {'radius': 1.5, 'start': [3.45, 3.45, 3.45], 'goal': [1.55, 1.55, 1.55]}]})
    assert unreachable_pairs(sc.domain, sc.radii, sc.starts, sc.goals) == [(0, 1)]
    for division in (1, 2, 3):
        _, res, _, _ = _plan(sc, division=division)
        assert res.status == 'no_plan', res.status
        assert res.configurations is None


def test_lockstep_schedule_waits_for_the_slowest_drone():
    path = np.array([[[0.0, 0, 0], [5.0, 0, 0]], [[1.0, 0, 0], [5.0, 1, 0]], [[2.0, 0, 0], [5.0, 2, 0]]])
    s = LockstepSchedule(path, tolerance_m=0.1, speed_mps=1.0, dt=0.1)
    assert s.steps == 2 and np.allclose(s.at(0.5), [[0.5, 0, 0], [5, 0.5, 0]])
    pos = path[0].copy()
    targets, _ = s.targets(pos)                          # both on their path: the clock runs
    assert s.clock == pytest.approx(0.1)
    assert np.allclose(targets, s.at(1.1))            # one step (the lead) ahead of the clock
    pos[1] = [7.0, 0, 0]                                 # drone 1 off its path: the clock stands still
    for _ in range(5):
        s.targets(pos)
    assert s.clock == pytest.approx(0.1)
    calls = 0
    while not s.complete and calls < 1000:               # drones that fly exactly to where they are sent
        pos = s.at(s.clock)
        s.targets(pos)
        calls += 1
    assert s.complete and calls == 19                     # 2 steps of 1 m at 1 m/s and 0.1 s per call
    assert np.allclose(s.targets(pos)[0], path[-1])


def test_the_tracking_law_follows_the_moving_reference_and_holds_its_end():
    """u_ref = k_p (P(s) - p) + k_v (dP/dt - v), written out here from the path: on the reference at its speed it is
    0; behind it, it pulls forward; at the end of the plan it holds the final vertex; it never exceeds u_max."""
    from drone_density_ros.core.coordination.schedule import TRACK_KP, TRACK_KV

    path = np.array([[[0.0, 0, 0], [5.0, 0, 0]], [[1.0, 0, 0], [5.0, 1, 0]], [[2.0, 0, 0], [5.0, 2, 0]]])
    s = LockstepSchedule(path, tolerance_m=0.5, speed_mps=1.0, dt=0.1)
    s.targets(path[0])                                    # the clock runs: 1 m/s along x for drone 0, y for drone 1
    v_path = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    assert np.allclose(s.velocity, v_path)
    on = np.hstack([s.at(s.clock), v_path])
    assert np.allclose(s.tracking_inputs(on, 3.0), 0.0, atol=1e-12)
    behind = on.copy()
    behind[0, 0] -= 0.2
    behind[1, 4] = 0.0                                    # drone 1 at rest on the reference
    u = s.tracking_inputs(behind, 10.0)
    assert np.allclose(u[0], [TRACK_KP * 0.2, 0, 0]) and np.allclose(u[1], [0, TRACK_KV * 1.0, 0])
    far = on.copy()
    far[0, :3] -= 10.0
    assert np.linalg.norm(s.tracking_inputs(far, 3.0)[0]) == pytest.approx(3.0)
    while not s.complete:
        s.targets(s.at(s.clock))
    s.targets(path[-1])
    assert np.allclose(s.velocity, 0.0)
    assert np.allclose(s.tracking_inputs(np.hstack([path[-1], np.zeros((2, 3))]), 3.0), 0.0)


def test_a_short_horizon_flies_the_plan_and_arrives():
    """The default [0,5]^3 N = 6 swap with the layer at H = 1 (H = 2 alike, 49 s; left out for time): the paper's
    cost barely moves the drones toward a goal one lattice step ahead (the MPC alone, and the layer before its
    tracking input, ended at the 60 s limit still flying); with the plan's tracking law as the first input's
    reference they arrive, separated in continuous time (the package-free checker on the trajectory)."""
    import independent_ct_check as ict

    data = load_scenario(CONFIG / 'default.yaml').to_dict()
    data['mpc']['horizon'] = 1
    sc = scenario_from_dict(data)
    res = simulate(sc)
    s = res.summary()
    assert s['outcome'] == 'reached', (s['outcome'], s['sim_time_s'], s['coordination'])
    assert s['coordination']['plans'] >= 1
    assert ict.separation(res.states, sc.radii, sc.dt)['continuous_m'] >= -1e-9
    assert ict.airspace(res.states, sc.radii, sc.domain.to_dict(), sc.dt)['continuous_m'] >= -1e-9


def test_layer_turns_the_head_on_deadlock_into_an_arrival():
    sc = scenario_from_dict(HEAD_ON)
    alone = simulate(sc).summary()
    assert alone['outcome'] == 'deadlock'
    lay = sc.replace(coordination={'method': 'mapf'})
    ctl = make_controller(lay)
    assert isinstance(ctl, CoordinatedController)
    run = simulate(lay, controller=ctl)
    s = run.summary()
    assert s['outcome'] == 'reached', s
    assert s['violations'] == 0 and s['airspace_violations'] == 0
    assert s['min_separation_margin_ct_m'] >= 0.0 and s['min_clearance_margin_ct_m'] >= 0.0
    assert ctl.counters['coordination_plans'] >= 1
    again = simulate(lay)                                 # deterministic
    assert np.array_equal(again.states, run.states)


def test_without_a_layer_the_controller_is_the_mpc_itself():
    sc = load_scenario(CONFIG / 'paper_cube5_n6.yaml')
    assert type(make_controller(sc)) is JointMPC
    assert 'coordination' not in sc.to_dict()
    back = scenario_from_dict(sc.replace(coordination={'method': 'mapf', 'lattice_divisions': [3]}).to_dict())
    assert back.coordination.method == 'mapf' and back.coordination.lattice_divisions == (3,)


@pytest.mark.parametrize('section, field', [
    ({'method': 'lacam9'}, 'coordination.method'),
    ({'engage': 'sometimes'}, 'coordination.engage'),
    ({'stall_window_s': -1}, 'coordination.stall_window_s'),
    ({'lattice_divisions': []}, 'coordination.lattice_divisions'),
    ({'lattice_divisions': [2, 'x']}, 'coordination.lattice_divisions[1]'),
    ({'buffers_m': [0.1, -0.2]}, 'coordination.buffers_m[1]'),
    ({'max_successors': 0}, 'coordination.max_successors'),
    ({'track_speed_fraction': 1.5}, 'coordination.track_speed_fraction'),
    ({'planner': 'x'}, 'coordination.planner'),
    ({'shortcut': 'yes'}, 'coordination.shortcut'),
    ({'behind_factor': -1}, 'coordination.behind_factor'),
    ({'flight_time_fraction': -0.5}, 'coordination.flight_time_fraction'),
    ({'flight_time_fraction': 'half'}, 'coordination.flight_time_fraction'),
])
def test_bad_coordination_settings_name_the_field(section, field):
    data = dict(HEAD_ON, coordination=section)
    with pytest.raises(ConfigError) as err:
        scenario_from_dict(data)
    assert err.value.field == field, str(err.value)
    assert '\n' not in str(err.value)


def test_a_completed_move_restarts_the_deadlock_window():
    run = RunSettings(deadlock_window_s=1.0, deadlock_progress_m=0.1)
    tracker = ProgressTracker(np.zeros((1, 3)), run, dt=0.1)
    for _ in range(11):
        tracker.update(np.ones((1, 3)))
    assert tracker.deadlocked()
    tracker.credit(1)                                    # the plan clock passed its first step
    assert not tracker.deadlocked()
    for _ in range(10):
        tracker.update(np.ones((1, 3)))
    assert tracker.deadlocked()
    tracker.credit(1)                                    # no new step, no credit (a count, not an event)
    tracker.credit(None)
    assert tracker.deadlocked()


def test_the_lattice_reaches_the_faces_and_stays_admissible():
    rm = Roadmap.build(cube(5.0), 1.0, 0.7, np.zeros((0, 3)), np.zeros(0, int))
    assert rm.points.min() == pytest.approx(1.0) and rm.points.max() == pytest.approx(4.0)
    assert np.all(cube(5.0).clearance(rm.points) >= 1.0 - 1e-9)
    assert rm.step_m <= 0.7 + 1e-12
    assert all(len(nb) <= 26 for nb in rm.neighbours)


@pytest.mark.ros
def test_the_lockstep_graph_with_the_layer_equals_the_engine(tmp_path):
    # the coordinator runs the layer, the monitor credits its plan steps as the engine does: same run, same outcome
    import json
    import subprocess

    import yaml
    from rostest_util import exe, isolated_env

    path = tmp_path / 'head_on.yaml'
    path.write_text(yaml.safe_dump(dict(HEAD_ON, coordination={'method': 'mapf'})))
    out = tmp_path / 'graph'
    run = subprocess.run([exe('swarm'), str(path), '--composed', '--no-record', '--out', str(out)], env=isolated_env(),
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    summary = json.loads((out / 'summary.json').read_text())
    engine = simulate(load_scenario(path))
    assert summary['outcome'] == engine.outcome == 'reached' and summary['violations'] == 0
    traj = np.load(out / 'trajectory.npz')
    assert traj['states'].shape == engine.states.shape
    assert np.abs(traj['states'] - engine.states).max() <= 1e-9


GRAPH_WITH_A_QUICK_MONITOR = """
import dataclasses, json, sys
from pathlib import Path
import yaml
from drone_density_ros.core.scenario import load_scenario
from drone_density_ros.nodes.bringup import run_graph
from drone_density_ros.nodes.graph import GraphOptions, graph_spec

path, out, timeout_s, lost_s = Path(sys.argv[1]), Path(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
sc = load_scenario(str(path))
spec = graph_spec(str(path), sc, GraphOptions(clock='lockstep', record=False, supervisor=True))
quick = {'controller_timeout_s': timeout_s, 'controller_lost_s': lost_s}
spec = dataclasses.replace(spec, nodes=tuple(dataclasses.replace(n, parameters={**n.parameters, **quick})
                                             if n.executable == 'monitor' else n for n in spec.nodes))
(out / 'logs').mkdir(parents=True)
run = run_graph(spec, sc, composed=False, log_dir=out / 'logs', startup_timeout_s=90.0)
s = run.supervisor.result(run.wall_s, 1.0, run.run_wall_s)[0].summary()
plan_s = [(st.get('coordination') or {}).get('plan_s') or 0.0 for st in run.supervisor.stats]
print(json.dumps({'outcome': s['outcome'], 'error': run.error, 'violations': s['violations'], 'plan_s_max': max(plan_s)}))
"""


@pytest.mark.ros
@pytest.mark.slow
def test_a_search_inside_a_lockstep_tick_is_not_taken_for_a_lost_coordinator(tmp_path):
    """The [0,5]^3 eight-drone swap with the layer plans inside the tick (lock-step: ROS time waits), its longest
    search about 1.8 s headless. The monitor, told to call the coordinator lost after 0.25 + 0.25 s of silence, hears
    its heartbeat instead and the run arrives. (Before the heartbeat: controller_lost after 48 steps, measured
    2026-12-24 on the default swap with the behind-time stall, whose search took 1.7 s then and 0.3-0.55 s since the
    search is compiled: too short to need the heartbeat.)"""
    import json
    import subprocess

    import yaml
    from rostest_util import isolated_env

    data = yaml.safe_load((CONFIG / 'paper_cube5_n8.yaml').read_text())
    data['coordination'] = {'method': 'mapf'}
    path = tmp_path / 'cube5_n8_layer.yaml'
    path.write_text(yaml.safe_dump(data))
    run = subprocess.run([sys.executable, '-c', GRAPH_WITH_A_QUICK_MONITOR, str(path), str(tmp_path / 'run'), '0.25', '0.25'],
                         env=isolated_env(), capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    got = json.loads(run.stdout.strip().splitlines()[-1])
    assert got['plan_s_max'] > 0.6, got          # longer than the monitor's patience: the heartbeat was needed
    assert got['outcome'] == 'reached' and got['error'] is None and got['violations'] == 0, got
    log = (tmp_path / 'run' / 'logs' / 'monitor.log').read_text()
    assert 'coordinator searching a joint plan inside the tick' in log and 'coordinator missing' not in log


def test_auto_engages_at_the_start_only_when_theorem_5_finds_too_many_conflicts():
    lanes = dict(HEAD_ON, drones=[{'radius': 1.0, 'start': [1.2, 1.2, 2.5], 'goal': [3.8, 1.2, 2.5]},
                                  {'radius': 1.0, 'start': [1.2, 3.8, 2.5], 'goal': [3.8, 3.8, 2.5]}],
                 coordination={'method': 'mapf', 'engage': 'auto'})
    for data, planned in ((lanes, 0), (dict(HEAD_ON, coordination={'method': 'mapf', 'engage': 'auto'}), 1)):
        sc = scenario_from_dict(data)
        ctl = make_controller(sc)
        res = ctl.solve(sc.initial_state, sc.goals)
        assert ctl.counters['coordination_plans'] == planned
        assert res.coordination['mode'] == ('executing' if planned else 'mpc')


def test_the_eight_drone_swap_the_mpc_jams_arrives_with_the_layer():
    # issue 17's case: [0,5]^3, r = 1 m, N = 8 antipodal at H = 10. Alone the MPC deadlocks (21.9 s); the layer's
    # joint plan brings every drone home, separated in continuous time (the engine's independent margins)
    sc = load_scenario(CONFIG / 'paper_cube5_n8_coordinated.yaml')
    s = simulate(sc).summary()
    assert s['outcome'] == 'reached', s
    assert s['violations'] == 0 and s['airspace_violations'] == 0
    assert s['min_separation_margin_ct_m'] >= 0.0 and s['min_clearance_margin_ct_m'] >= 0.0


def test_in_real_time_the_search_runs_beside_the_ticks_and_yields_the_same_plan():
    import time

    sc = scenario_from_dict(dict(HEAD_ON, coordination={'method': 'mapf', 'engage': 'start'}))
    inline = make_controller(sc)
    inline.solve(sc.initial_state, sc.goals)                       # lock-step: planned inside the tick
    live = make_controller(sc)
    res = live.solve(sc.initial_state, sc.goals, deadline_s=time.perf_counter() + 0.1)
    assert res.coordination['mode'] in ('planning', 'executing')
    for _ in range(200):                                           # the drones held at the start meanwhile
        if res.coordination['mode'] == 'executing':
            break
        time.sleep(0.05)
        res = live.solve(sc.initial_state, sc.goals, deadline_s=time.perf_counter() + 0.1)
    assert res.coordination['mode'] == 'executing'
    assert np.array_equal(live.schedule.positions, inline.schedule.positions)


def test_a_killed_planning_process_is_a_failed_plan_and_the_next_search_starts_another():
    import os
    import signal
    import time

    sc = scenario_from_dict(dict(HEAD_ON, coordination={'method': 'mapf', 'engage': 'start'}))
    live = make_controller(sc)
    res = live.solve(sc.initial_state, sc.goals, deadline_s=time.perf_counter() + 0.1)
    assert res.coordination['mode'] == 'planning'
    proc = live._process._proc
    os.kill(proc.pid, signal.SIGKILL)                              # the search dies under way
    proc.join(10)
    res = live.solve(sc.initial_state, sc.goals, deadline_s=time.perf_counter() + 0.1)
    assert res.coordination['mode'] == 'mpc' and res.coordination['failed_plans'] == 1
    assert 'the planning process failed' in live.last_reason and 'exit code -9' in live.last_reason
    live.next_plan_call = 0                                        # skip the back-off: search again at once
    res = live.solve(sc.initial_state, sc.goals, deadline_s=time.perf_counter() + 0.1)
    for _ in range(200):
        if res.coordination['mode'] == 'executing':
            break
        time.sleep(0.05)
        res = live.solve(sc.initial_state, sc.goals, deadline_s=time.perf_counter() + 0.1)
    assert res.coordination['mode'] == 'executing' and live._process._proc.pid != proc.pid
    live._process.close()


def test_a_process_with_a_search_under_way_exits_at_once():
    """The planning process is daemonic: a coordinator that exits does not wait for the search (a search of the
    jammed [0,5]^3 N = 8 swap at H = 10 takes 10-40 s)."""
    import subprocess
    import sys
    import time

    code = (f"import time; from drone_density_ros.core.scenario import load_scenario; "
            f"from drone_density_ros.core.controller import make_controller; "
            f"sc = load_scenario({str(CONFIG / 'paper_cube5_n8_coordinated.yaml')!r}).replace("
            f"coordination={{'method': 'mapf', 'engage': 'start', 'max_successors': 10000000}}); "
            f"c = make_controller(sc); r = c.solve(sc.initial_state, sc.goals, deadline_s=time.perf_counter() + 1); "
            f"assert r.coordination['mode'] == 'planning'; time.sleep(2); print('leaving', flush=True)")
    t0 = time.monotonic()
    run = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and 'leaving' in run.stdout, run.stderr[-2000:]
    assert time.monotonic() - t0 < 20, time.monotonic() - t0


def test_failed_plans_back_off_exponentially():
    # two r = 1.5 m drones whose swap geometry forbids: every attempt ends without a plan, and the attempts thin out
    sc = scenario_from_dict({'domain': {'type': 'cube', 'side': 5.0}, 'v_max': 2.5, 'u_max': 3.0,
                             'drones': [{'radius': 1.5, 'start': [1.55, 1.55, 1.55], 'goal': [3.45, 3.45, 3.45]},
                                        {'radius': 1.5, 'start': [3.45, 3.45, 3.45], 'goal': [1.55, 1.55, 1.55]}],
                             'coordination': {'method': 'mapf', 'stall_window_s': 0.5}})
    ctl = make_controller(sc)
    attempts = []
    for k in range(300):
        ctl.solve(sc.initial_state, sc.goals)                     # held still: a stall in every window
        if ctl.counters['coordination_no_plan'] > len(attempts):
            attempts.append(k)
    gaps = np.diff(attempts)
    assert len(attempts) >= 4 and np.all(gaps[1:] > gaps[:-1]), attempts
    assert 'no_plan' in ctl.last_reason


def test_conflicts_are_those_of_the_straight_lockstep_flight_checked_by_sampling():
    """``conflicting`` against an independent sampled check of the straight flights, on random and on crafted pairs:
    crossing paths at the same time conflict, the same paths crossed at different times do not, and a pair whose goals
    are closer than need is no conflict for that alone."""
    ctl = make_controller(scenario_from_dict(HEAD_ON).replace(coordination={'method': 'mapf'}))
    need = float(ctl.need[0, 1])
    rng = np.random.default_rng(3)
    for _ in range(300):
        p, g = rng.uniform(0.0, 5.0, (2, 3)), rng.uniform(0.0, 5.0, (2, 3))
        sampled = _sampled_min(p[0], g[0], p[1], g[1], samples=4001)
        # a pair that starts or ends closer than need is held to that distance (as by the planner's move rule)
        allowed = min(need, float(np.linalg.norm(p[0] - p[1])), float(np.linalg.norm(g[0] - g[1])))
        if abs(sampled - allowed) > 1e-3:
            assert ctl.conflicting(p, g) == (sampled < allowed)
    head_on = np.array([[1.2, 2.5, 2.5], [3.8, 2.5, 2.5]])
    assert ctl.conflicting(head_on, head_on[::-1])
    cross = np.array([[0.0, 2.5, 2.5], [2.5, 0.0, 2.5]]), np.array([[5.0, 2.5, 2.5], [2.5, 5.0, 2.5]])
    assert ctl.conflicting(*cross)                                     # both at the centre halfway
    late = np.array([[0.0, 2.5, 2.5], [2.5, -7.5, 2.5]]), np.array([[5.0, 2.5, 2.5], [2.5, 2.5, 2.5]])
    assert need < 2.236 and not ctl.conflicting(*late)   # the second reaches the crossing as the first is 2.5 m past
    assert not ctl.conflicting(head_on, head_on)                       # at the goals
    close = np.array([[1.0, 2.5, 2.5], [1.0 + need - 0.05, 2.5, 2.5]])
    assert not ctl.conflicting(close + [0.0, 1.0, 0.0], close)         # goals closer than need, approached in parallel
    assert ctl.conflicting(close + [0.0, 1.0, 0.0], close[::-1])       # ... but swapped they cross


def test_a_slow_final_approach_is_no_jam_and_is_flown_as_without_the_layer():
    """[0,5]^3, N = 3, H = 3: the MPC creeps to its goals (27.4 s; stalls of the short window near the end). With time
    to spare (a 1000 s limit) the layer sees no conflict left at those stalls and does not plan, so the run is the
    MPC's own (a plan there used to miss the time limit). Under a 40 s limit the creep at 5-6 s is too slow to
    arrive in time while pairs still conflict (`behind_factor: 1`, the default; not twice too slow, so not with 2):
    the layer plans, and the swarm arrives sooner than alone."""
    from drone_density_ros.experiments.spec import scenario_spec

    def runs(limit_s, behind_factor=1.0):
        sc = scenario_from_dict(scenario_spec('slow_n3', {'type': 'cube', 'side': 5.0}, 3, 1.0, 2.5, 3.0, 0, horizon=3,
                                              time_limit_s=limit_s))
        lay = sc.replace(coordination={'method': 'mapf', 'behind_factor': behind_factor})
        ctl = make_controller(lay)
        return simulate(sc), simulate(lay, controller=ctl), ctl

    alone, run, ctl = runs(1000.0)
    assert alone.outcome == run.outcome == 'reached'
    assert ctl.counters['coordination_stall_without_conflict'] >= 1 and ctl.counters['coordination_plans'] == 0
    assert np.array_equal(run.states, alone.states)
    assert run.summary()['coordination']['plans'] == 0
    assert runs(40.0, behind_factor=2.0)[2].counters['coordination_plans'] == 0
    alone, run, ctl = runs(40.0)
    assert alone.outcome == run.outcome == 'reached' and ctl.counters['coordination_plans'] == 1
    assert run.times[-1] < alone.times[-1]
    assert run.summary()['violations'] == 0 and run.summary()['min_separation_margin_ct_m'] >= 0.0


def test_a_buffer_is_cut_where_the_goals_are_closer_so_buffered_plans_exist():
    """With one buffer for all pairs an antipodal swap of packed drones has no plan (its goals are closer than
    need + buffer and the move rule lets no pair come closer than its plan distance); the cut gives every pair
    the buffer its goals allow, and the buffered plan of the [0,5]^3 N = 6 swap is found (within 2000 successors)."""
    from drone_density_ros.core.coordination.layer import buffered_need

    need = np.full((3, 3), 2.0)
    gap = np.array([[0.0, 2.1, 5.0], [2.1, 0.0, 1.9], [5.0, 1.9, 0.0]])
    out = buffered_need(need, 0.25, gap)
    assert out[0, 1] == pytest.approx(2.1) and out[0, 2] == pytest.approx(2.25)
    assert out[1, 2] == pytest.approx(1.9)      # goals closer than need itself (a controller's larger margin): the goals
    sc = load_scenario(CONFIG / 'paper_cube5_n6.yaml')
    sep, air = resolve_margins(sc.radii, sc.v_max, sc.u_max, sc.dt, sc.mpc)
    r, n = sc.radii, sc.n
    base = r[:, None] + r[None, :] + sep
    rm = Roadmap.build(sc.domain, float(r.max()) + air, float(2 * r.min() + sep) / 2, np.vstack([sc.starts, sc.goals]),
                       np.concatenate([np.arange(n)] * 2))
    g0 = len(rm.points) - 2 * n
    gaps = np.linalg.norm(sc.goals[:, None] - sc.goals[None], axis=-1)
    uniform = plan_moves(rm, g0 + np.arange(n), g0 + n + np.arange(n), base + 0.25, max_successors=2000)
    cut = buffered_need(base, 0.25, gaps)
    res = plan_moves(rm, g0 + np.arange(n), g0 + n + np.arange(n), cut, max_successors=2000)
    assert uniform.status == 'budget' and res.status == 'found'
    assert np.any(cut > base + 0.2)                                    # some pairs do keep the whole buffer
    _assert_moves_valid(rm.points[np.array(res.configurations)], cut)


def test_two_drones_filling_a_sphere_have_a_plan_along_its_shell():
    """Two r = 1.5 m drones in the 3.1 m sphere can swap only by turning about the centre on the boundary of the
    admissible centres (a ball of radius 1.6 m, the pair >= 3 m apart); the lattice's points stay inside it and the
    search proved no plan on them. With the shell vertices a plan exists, and checked from outside (sampled
    lock-step flight, clearance of every vertex and of the segments' midpoints) it keeps both constraints."""
    from drone_density_ros.core.coordination.roadmap import lattice_points, shell_points

    sc = scenario_from_dict({'domain': {'type': 'sphere', 'radius': 3.1, 'centre': [0, 0, 0]}, 'v_max': 2.5,
                             'u_max': 3.0, 'drones': {'count': 2, 'radius': 1.5, 'generator': 'antipodal', 'seed': 1},
                             'mpc': {'horizon': 2}, 'coordination': {'method': 'mapf'}})
    ctl = make_controller(sc)
    grid, _, _, step = lattice_points(sc.domain, ctl.clearance_m, float(ctl.need[0, 1]) / 2, 4000)
    assert len(shell_points(sc.domain, ctl.clearance_m, step, grid)) > 0
    assert len(shell_points(load_scenario(CONFIG / 'default.yaml').domain, 1.02, 1.0,
                            lattice_points(load_scenario(CONFIG / 'default.yaml').domain, 1.02, 1.0, 4000)[0])) == 0
    out = ctl.plan(sc.starts, sc.goals)
    assert out.positions is not None, out.reason
    pos = out.positions
    assert np.allclose(pos[0], sc.starts) and np.allclose(pos[-1], sc.goals)
    need = float(ctl.need[0, 1])
    for a, b in zip(pos[:-1], pos[1:]):
        assert _sampled_min(a[0], b[0], a[1], b[1], samples=2001) >= min(need, np.linalg.norm(a[0] - a[1])) - 1e-6
        mid = 0.5 * (a + b)
        assert np.all(np.linalg.norm(np.vstack([a, mid]), axis=1) <= 3.1 - 1.5 + 1e-9)


def test_a_plans_flight_time_obeys_the_acceleration_limit_and_the_plan_clock():
    """:func:`flight_time_s` against bounds of kinematics alone: one drone from rest along a 10 m straight plan of 5
    steps. The clock advances only while the drone is within the tolerance of its path piece ahead, so the plan is
    complete no sooner than the drone has come within tolerance + one clock advance of the end, which from rest at
    u_max takes at least sqrt(2 d / u_max); nor sooner than the clock's own pace, L / speed. With a large u_max the
    estimate is that pace within a few periods; with a small one, far more than the speed-only duration."""
    plan = np.linspace([0.0, 0.0, 0.0], [10.0, 0.0, 0.0], 6)[:, None, :]        # (6, 1, 3)
    rest = np.zeros((1, 6))
    tol, speed, dt = 0.8, 2.0, 0.1
    assert plan_duration_s(plan, speed) == pytest.approx(5.0)
    for u_max in (0.2, 0.5, 1.0, 3.0, 100.0):
        t = flight_time_s(plan, rest, DoubleIntegrator(2.5, u_max, dt), tol, speed, 1000.0)
        assert t >= 5.0 - dt - 1e-9
        assert t >= np.sqrt(2.0 * (10.0 - tol - speed * dt) / u_max) - 1e-9, (u_max, t)
        if u_max == 100.0:
            assert t <= 5.0 + 5 * dt
        if u_max <= 0.5:
            assert t > 1.5 * 5.0
    # beyond the limit: inf, and the work stops there
    assert flight_time_s(plan, rest, DoubleIntegrator(2.5, 0.2, dt), tol, speed, 3.0) == float('inf')
    # the smaller u_max, the longer (a drone already moving along the plan at the clock's speed is sooner)
    times = [flight_time_s(plan, rest, DoubleIntegrator(2.5, u, dt), tol, speed, 1000.0) for u in (0.3, 1.0, 3.0)]
    assert times[0] > times[1] > times[2]
    moving = np.array([[0.0, 0, 0, speed, 0, 0]])
    assert flight_time_s(plan, moving, DoubleIntegrator(2.5, 0.3, dt), tol, speed, 1000.0) < times[0]


def test_a_plan_that_cannot_be_flown_in_the_time_left_is_not_taken():
    """Head-on pair, the layer engaging at the start, u_max = 0.5 m/s^2: the plan found is flown when its estimated
    flight fits in the time left, and refused (the MPC alone, its very inputs, with the reason) when it does not."""
    base = dict(HEAD_ON, u_max=0.5, coordination={'method': 'mapf', 'engage': 'start'})
    probe = make_controller(scenario_from_dict(base))
    sc = scenario_from_dict(base)
    assert np.isnan(probe.planner(sc.starts, sc.goals, 0).flight_s)               # no limit given: no estimate
    flight = probe.planner(sc.starts, sc.goals, 0, None, 1000.0).flight_s
    assert 5.0 < flight < 1000.0
    for limit_s, taken in ((flight * 1.2, True), (flight * 0.8, False)):
        sc = scenario_from_dict(dict(base, run={'time_limit_s': limit_s}))
        ctl = make_controller(sc)
        res = ctl.solve(sc.initial_state, sc.goals)
        assert ctl.counters['coordination_plans'] == int(taken)
        assert ctl.counters['coordination_plan_too_slow'] == int(not taken)
        if not taken:
            assert res.coordination['mode'] == 'mpc' and 'would take more than' in ctl.last_reason, ctl.last_reason
            assert 'inf' not in ctl.last_reason and f'{0.8 * flight:.1f} s left' in ctl.last_reason, ctl.last_reason
            alone = make_controller(sc.replace(coordination={'method': 'none'})).solve(sc.initial_state, sc.goals)
            assert np.array_equal(res.u0, alone.u0)
    # every plan refused over a whole run (a fraction no plan fits in): the run is the MPC alone's, state for state
    sc = scenario_from_dict(dict(HEAD_ON, coordination={'method': 'mapf', 'flight_time_fraction': 1e-3}))
    ctl = make_controller(sc)
    run, alone = simulate(sc, controller=ctl), simulate(sc.replace(coordination={'method': 'none'}))
    assert ctl.counters['coordination_plan_too_slow'] >= 2 and ctl.counters['coordination_plans'] == 0
    assert np.array_equal(run.states, alone.states) and run.outcome == alone.outcome == 'deadlock'
    # 0: every plan is flown
    sc = scenario_from_dict(dict(base, run={'time_limit_s': flight * 0.5},
                                 coordination=dict(base['coordination'], flight_time_fraction=0.0)))
    ctl = make_controller(sc)
    ctl.solve(sc.initial_state, sc.goals)
    assert ctl.counters['coordination_plans'] == 1
