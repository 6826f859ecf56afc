"""The controller seam: a back-end written outside the package plugs in by name, wrapped by the safety filter.

``StraightLineBackend`` below is a toy planner that knows nothing of other drones: each flies
straight at its goal at a braking-limited speed. It is registered from this test module (in
this process) and named as ``test_controller_seam:StraightLineBackend`` (in other processes:
``simulate`` and the ROS graph), without editing package code. The safety filter stays in
charge: where the straight lines cross, it refuses the toy's plans and falls back, so no
pair ever comes closer than r_k + r_l.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import CONFIG
from drone_density_ros.core.backends import Proposal
from drone_density_ros.core.config_checks import ConfigError
from drone_density_ros.core.controller import Controller, make_controller
from drone_density_ros.core.engine import simulate
from drone_density_ros.core.registry import BACKENDS, SAFETY_FILTERS
from drone_density_ros.core.scenario import load_scenario, scenario_from_dict

HERE = Path(__file__).resolve().parent
REFERENCE = 'test_controller_seam:StraightLineBackend'


class StraightLineBackend:
    """Each drone toward its goal along the straight line, ignoring every other drone.

    Desired velocity: toward the goal at min(0.9 v_max, sqrt(2 (0.8 u_max) d)) (so it can still
    brake within the distance d left); input: the acceleration that reaches it in one step,
    clamped to u_max. Rolled out over the horizon, one candidate.
    """

    def __init__(self, problem, settings, pairs):
        self.problem = problem
        self.calls = 0

    def reset(self):
        self.calls = 0

    def propose(self, tick, guess):
        p = self.problem
        self.calls += 1
        x = tick.states.copy()
        u = np.zeros((p.n, p.horizon, 3))
        for h in range(p.horizon):
            d = tick.goals - x[:, :3]
            dist = np.linalg.norm(d, axis=1, keepdims=True)
            speed = np.minimum(0.9 * p.v_max, np.sqrt(2 * 0.8 * p.u_max * dist))
            v_des = np.divide(d, dist, out=np.zeros_like(d), where=dist > 1e-9) * speed
            a = (v_des - x[:, 3:]) / p.dt
            norm = np.linalg.norm(a, axis=1, keepdims=True)
            a = a * np.minimum(1.0, p.u_max / np.maximum(norm, 1e-12))
            u[:, h] = a
            x[:, :3] += p.dt * x[:, 3:] + 0.5 * p.dt ** 2 * a
            x[:, 3:] += p.dt * a
        return Proposal([(u, True)], 'straight_line', 0, 1)


def lanes(n=3, solver=REFERENCE, **mpc):
    """N drones in parallel lanes across [0,8]^3: straight lines that never meet."""
    drones = [{'radius': 1.0, 'start': [1.5, 1.5 + 2.5 * i, 4.0], 'goal': [6.5, 1.5 + 2.5 * i, 4.0]} for i in range(n)]
    return {'name': 'lanes', 'domain': {'type': 'cube', 'side': 8.0}, 'v_max': 2.5, 'u_max': 3.0,
            'drones': drones, 'mpc': {'solver': solver, **mpc}, 'run': {'time_limit_s': 20.0}}


def head_on(solver=REFERENCE):
    """Two drones swapping along one line: the toy would fly them into each other."""
    return {'name': 'head_on', 'domain': {'type': 'cube', 'side': 8.0}, 'v_max': 2.5, 'u_max': 3.0,
            'drones': [{'radius': 1.0, 'start': [1.5, 4.0, 4.0], 'goal': [6.5, 4.0, 4.0]},
                       {'radius': 1.0, 'start': [6.5, 4.0, 4.0], 'goal': [1.5, 4.0, 4.0]}],
            'mpc': {'solver': solver}, 'run': {'time_limit_s': 15.0, 'deadlock_window_s': 3.0}}


@pytest.fixture
def registered():
    BACKENDS.register('straight_line', StraightLineBackend)
    yield 'straight_line'
    BACKENDS.unregister('straight_line')


def test_a_registered_backend_is_a_scenario_choice_and_runs_wrapped_by_the_filter(registered):
    assert 'straight_line' in BACKENDS.names()
    sc = scenario_from_dict(lanes(solver=registered))
    ctrl = make_controller(sc)
    assert isinstance(ctrl, Controller) and isinstance(ctrl.backend, StraightLineBackend)
    res = simulate(sc, controller=ctrl)
    assert res.outcome == 'reached' and not res.violations
    assert ctrl.backend.calls == len(res.inputs)
    # the braking filter certified the toy's plans with a verified stop, tick by tick
    assert sum(v for k, v in ctrl.counters.items() if k.startswith('certified_')) >= len(res.inputs) - ctrl.counters['fallback']


def test_the_filter_keeps_a_backend_that_ignores_other_drones_separated(registered):
    sc = scenario_from_dict(head_on(solver=registered))
    res = simulate(sc)
    assert not res.violations
    assert np.nanmin(res.min_margin_m) >= -1e-6
    assert res.summary()['fallbacks'] > 0                 # the toy's plans into each other were refused
    assert res.outcome != 'reached'


def test_unknown_and_unimportable_backends_are_refused_with_the_field():
    with pytest.raises(ConfigError, match=r"mpc.solver: unknown back-end 'magic'.*'fast', 'exact'"):
        scenario_from_dict(lanes(solver='magic'))
    with pytest.raises(ConfigError, match=r"mpc.solver: 'no_such_module:X' does not import: ModuleNotFoundError"):
        scenario_from_dict(lanes(solver='no_such_module:X'))
    with pytest.raises(ConfigError, match=r"mpc.safety_filter: unknown safety filter 'paranoid'"):
        scenario_from_dict(lanes(solver='fast', safety_filter='paranoid'))
    assert SAFETY_FILTERS.names()[:2] == ('braking', 'none')


def test_safety_filter_names_and_the_old_booleans():
    assert scenario_from_dict(lanes(solver='fast')).mpc.safety_filter == 'braking'
    assert scenario_from_dict(lanes(solver='fast', safety_filter=True)).mpc.safety_filter == 'braking'
    assert scenario_from_dict(lanes(solver='fast', safety_filter=False)).mpc.safety_filter == 'none'
    assert scenario_from_dict(lanes(solver='fast', safety_filter='none')).mpc.safety_filter == 'none'


def _plugin_env(**extra):
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(HERE), env.get('PYTHONPATH', '')])
    env.update(extra)
    return env


def test_simulate_runs_a_backend_named_by_reference(tmp_path):
    from rostest_util import exe

    path = tmp_path / 'lanes.yaml'
    path.write_text(yaml.safe_dump(lanes()))
    out = subprocess.run([exe('simulate'), str(path), '--json', '--out', str(tmp_path / 'run')], env=_plugin_env(),
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary['outcome'] == 'reached' and summary['violations'] == 0 and summary['solver'] == REFERENCE
    assert summary['steps'] == simulate(load_scenario(path)).summary()['steps']


@pytest.mark.ros
def test_the_graph_runs_a_backend_named_by_reference_and_equals_the_engine(tmp_path):
    from rostest_util import exe, isolated_env

    path = tmp_path / 'lanes.yaml'
    path.write_text(yaml.safe_dump(lanes()))
    env = _plugin_env(**{k: v for k, v in isolated_env().items() if k.startswith('ROS_')})
    out = tmp_path / 'graph'
    run = subprocess.run([exe('swarm'), str(path), '--composed', '--no-record', '--out', str(out)], env=env,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['outcome'] == 'reached' and summary['violations'] == 0
    engine = simulate(load_scenario(path))
    traj = np.load(out / 'trajectory.npz')
    assert traj['states'].shape == engine.states.shape
    assert np.abs(traj['states'] - engine.states).max() <= 1e-9


def test_shipped_default_still_uses_the_builtin_backend_and_filter():
    sc = load_scenario(CONFIG / 'default.yaml')
    ctrl = make_controller(sc)                      # the coordination layer over the MPC
    assert type(ctrl).__name__ == 'CoordinatedController' and type(ctrl.inner).__name__ == 'JointMPC'
    assert type(ctrl.inner.backend).__name__ == 'SQPBackend' and type(ctrl.safety_filter).__name__ == 'BrakingFilter'
    assert sys.modules['drone_density_ros.core.backends.sqp'] is not None
