"""Issue 18: bounded uncertainty in the loop and the robust controller's guarantee, checked from outside.

- The tube (core/uncertainty/tube.py) against this file's own simulation of a drone's deviation from
  its nominal plan (1-D, 200 samples per period), driven by the worst-case inputs this file finds from
  the simulation's own impulse responses: the package's bound is never exceeded, and the worst case
  uses more than 80 % of it (a tube 20 % smaller fails).
- The closed loop under an adversary that pushes every drone toward its nearest neighbour or wall and
  makes its odometry say it is farther away, as old as allowed: separation and airspace checked in
  continuous time by ``independent_ct_check`` (imports nothing from the package) on the true states.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import time

import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from drone_density_ros.core.config_checks import ConfigError
from drone_density_ros.core.engine import simulate
from drone_density_ros.core.scenario import scenario_from_dict
from drone_density_ros.core.uncertainty.settings import UncertaintySettings
from drone_density_ros.core.uncertainty.tube import tube_bounds
from drone_density_ros.core.uncertainty.world import GustProcess, UncertainPlant

import independent_ct_check as ict
from rostest_util import exe, isolated_env

BOUNDS = {'accel_disturbance_max': 0.5, 'position_noise_m': 0.02, 'velocity_noise_mps': 0.05,
          'odom_latency_max_s': 0.05, 'command_latency_max_s': 0.05}
"""The issue's bounds: W = 0.5 m/s^2, 2 cm, 5 cm/s, 50 ms latency (here both the odometry's and the command's)."""


def scenario(n=6, side=7.0, generator='random', seed=1, radius=0.5, uncertainty=None, **extra):
    spec = {'name': f'unc_{generator}_{n}', 'domain': {'type': 'cube', 'side': side}, 'v_max': 2.5, 'u_max': 3.0,
            'drones': {'count': n, 'radius': radius, 'generator': generator, 'seed': seed},
            'run': {'time_limit_s': 40.0}, **extra}
    if uncertainty is not None:
        spec['uncertainty'] = uncertainty
    return scenario_from_dict(spec)


# ---------------------------------------------------------------------------------------------
# The tube against an independent simulation of the deviation


def deviation_run(kp, kv, dt, w, n_p, n_v, e0, samples=200):
    """This file's own simulation of one axis: deviation e = x - x_nom under c = -kp (e_p + n_p) - kv (e_v + n_v)
    and disturbance w, each held over its period; returns the sampled (positions, velocities, corrections)."""
    ep, ev = float(e0[0]), float(e0[1])
    ps, vs, cs = [], [], []
    tau = np.linspace(0.0, dt, samples)
    for k in range(len(w)):
        c = -kp * (ep + n_p[k]) - kv * (ev + n_v[k])
        a = c + w[k]
        ps.append(ep + ev * tau + 0.5 * a * tau * tau)
        vs.append(ev + a * tau)
        cs.append(c)
        ep, ev = ep + ev * dt + 0.5 * a * dt * dt, ev + a * dt
    return np.concatenate(ps), np.concatenate(vs), np.array(cs)


def worst_case(kp, kv, dt, bounds, steps, target, which=0):
    """The input sequence that maximises the deviation ``which`` (0 position, 1 velocity, 2 correction) at sample
    index ``target``: the simulation is linear in its inputs, so each input at its bound with the sign of its
    impulse response (found by simulating unit impulses, not from the package's formulas)."""
    names = ('w', 'n_p', 'n_v')
    zero = {k: np.zeros(steps) for k in names}
    seq = {}
    for name, bound in zip(names, bounds[:3]):
        coef = np.zeros(steps)
        for j in range(steps):
            inputs = {k: v.copy() for k, v in zero.items()}
            inputs[name][j] = 1.0
            coef[j] = deviation_run(kp, kv, dt, inputs['w'], inputs['n_p'], inputs['n_v'], (0.0, 0.0))[which][target]
        seq[name] = bound * np.sign(coef)
    e0 = np.zeros(2)
    for i, bound in enumerate(bounds[3:]):
        unit = np.zeros(2)
        unit[i] = 1.0
        e0[i] = bound * np.sign(deviation_run(kp, kv, dt, zero['w'], zero['n_p'], zero['n_v'], unit)[which][target])
    return seq['w'], seq['n_p'], seq['n_v'], e0


@pytest.mark.parametrize('gains', [(2.59, 2.54), (6.0, 4.1), (30.0, 9.0)])
def test_tube_is_never_exceeded_and_the_worst_case_uses_80_percent_of_it(gains):
    kp, kv = gains
    dt, w_max, e_p, e_v = 0.1, 0.5, 0.02, 0.05
    tube = tube_bounds(kp, kv, dt, w_max, e_p, e_v, 0.0)
    assert tube is not None
    steps, samples = 120, 200
    bounds = (w_max, e_p, e_v, e_p, e_v)          # the start: the nominal at the first estimate, e_0 = -eps_0
    reached = np.zeros(3)
    # worst cases at the last period, at several points inside it (the bound is a sup over continuous time)
    for which in (0, 1, 2):
        targets = [(steps - 1) * samples + s for s in (0, 60, 120, 199)] if which < 2 else [steps - 1]
        for target in targets:
            w, n_p, n_v, e0 = worst_case(kp, kv, dt, bounds, steps, target, which)
            run = deviation_run(kp, kv, dt, w, n_p, n_v, e0, samples)
            reached[which] = max(reached[which], abs(run[which][target]))
            assert np.abs(run[0]).max() <= tube.z_p + 1e-9
            assert np.abs(run[1]).max() <= tube.z_v + 1e-9
            assert np.abs(run[2]).max() <= tube.c_max + 1e-9
    assert reached[0] >= 0.8 * tube.z_p, (reached, tube)      # a position tube 20 % smaller is violated
    assert reached[1] >= 0.8 * tube.z_v and reached[2] >= 0.8 * tube.c_max
    rng = np.random.default_rng(0)
    for _ in range(20):                           # random inputs within the bounds (the bound is a sup)
        run = deviation_run(kp, kv, dt, rng.uniform(-w_max, w_max, steps), rng.uniform(-e_p, e_p, steps),
                            rng.uniform(-e_v, e_v, steps), rng.uniform(-1, 1, 2) * [e_p, e_v], 50)
        assert np.abs(run[0]).max() <= tube.z_p and np.abs(run[1]).max() <= tube.z_v


def test_older_information_widens_the_tube_and_unstable_gains_are_refused():
    base = tube_bounds(3.0, 3.0, 0.1, 0.5, 0.02, 0.05, 0.0)
    older = tube_bounds(3.0, 3.0, 0.1, 0.5, 0.02, 0.05, 0.1)
    assert older.z_p > base.z_p and older.eps_p == pytest.approx(0.02 + 0.05 * 0.1 + 0.5 * 0.01 / 2)
    assert older.eps_v == pytest.approx(0.05 + 0.5 * 0.1)
    assert tube_bounds(400.0, 0.1, 0.1, 0.5, 0.0, 0.0, 0.0) is None        # the period map is unstable


# ---------------------------------------------------------------------------------------------
# The section: validation and "none" = today's loop


def test_without_the_section_or_with_zero_bounds_the_loop_is_todays():
    plain = scenario(n=3)
    zero = scenario(n=3, uncertainty={'seed': 5, 'robust': True})
    assert not zero.uncertainty.enabled and 'uncertainty' not in zero.to_dict()
    a, b = simulate(plain), simulate(zero)
    assert np.array_equal(a.states, b.states) and a.uncertainty is None and b.uncertainty is None


@pytest.mark.parametrize('spec, field, problem', [
    ({'accel_disturbance_max': -1}, 'uncertainty.accel_disturbance_max', 'non-negative'),
    ({'drop_fraction': 1.0}, 'uncertainty.drop_fraction', '<= 0.99'),
    ({'feedback_gains': [1.0]}, 'uncertainty.feedback_gains', 'two positive numbers'),
    ({'feedback_gains': [1.0, -2.0]}, 'uncertainty.feedback_gains[1]', 'positive'),
    ({'wind': 1}, 'uncertainty.wind', 'unknown key'),
    ({'robust': 'yes'}, 'uncertainty.robust', 'true or false'),
    ({'accel_disturbance_max': 5.0}, 'uncertainty', 'no feedback gains'),
    ({'accel_disturbance_max': 0.5, 'feedback_gains': [0.01, 0.01]}, 'uncertainty.feedback_gains', 'spectral radius'),
])
def test_bad_uncertainty_input_is_one_line_naming_the_field(spec, field, problem):
    t0 = time.perf_counter()
    with pytest.raises(ConfigError) as err:
        scenario(n=3, uncertainty=spec)
    assert err.value.field == field and problem in err.value.problem and '\n' not in str(err.value)
    assert time.perf_counter() - t0 < 10.0


def test_a_tube_too_wide_for_the_starts_is_refused_at_load_time():
    drones = [{'radius': 1.0, 'start': [1.2, 1.2, 1.2], 'goal': [3.8, 3.8, 3.8]},
              {'radius': 1.0, 'start': [3.8, 3.8, 3.8], 'goal': [1.2, 1.2, 1.2]}]
    with pytest.raises(ConfigError) as err:
        scenario_from_dict({'domain': {'type': 'cube', 'side': 5.0}, 'v_max': 2.5, 'u_max': 3.0, 'drones': drones,
                            'uncertainty': BOUNDS})
    assert err.value.field == 'drones[0].start' and 'robust tube' in err.value.problem
    assert 'lower the uncertainty bounds' in err.value.problem and 'mpc.' not in err.value.problem


def test_the_processes_are_functions_of_seed_and_index():
    s = UncertaintySettings(accel_disturbance_max=0.5, gust_hold_s=0.3, seed=4)
    a, b = GustProcess(s, 5, 0.1), GustProcess(s, 5, 0.1)
    late = b.at(17)
    assert np.array_equal(a.at(17), late) and np.array_equal(a.at(15), a.at(17))     # one gust = 3 periods
    assert not np.array_equal(a.at(17), a.at(18))
    assert np.linalg.norm(a.at(17), axis=1).max() <= 0.5


# ---------------------------------------------------------------------------------------------
# The closed loop: the true drones, checked from outside


class AdversarialPlant(UncertainPlant):
    """Gusts push every drone at full strength toward its nearest neighbour's ball (or the nearest wall, when that
    is closer); every odometry message is as old as allowed, with the largest errors pointing away from that
    threat (the controller believes the drone farther from it and slower toward it)."""

    def __init__(self, sc, strength=1.0):
        super().__init__(sc.initial_state, sc.v_max, sc.u_max, sc.dt, sc.uncertainty)
        self.sc, self.radii, self.strength = sc, sc.radii, strength
        self.gusts = self
        self.odometry.age_ns = lambda k: np.full(len(self.radii), self.odometry.age_max_ns)
        self.odometry.noise = self._noise

    def _threat(self, state):
        p = state[:, :3]
        lo, hi = self.sc.domain.bounding_box
        out = np.zeros_like(p)
        for i in range(len(p)):
            d = p - p[i]
            gap = np.linalg.norm(d, axis=1) - self.radii - self.radii[i]
            gap[i] = np.inf
            j = int(np.argmin(gap))
            best, direction = gap[j], d[j] / max(np.linalg.norm(d[j]), 1e-12)
            walls = np.concatenate([p[i] - self.radii[i] - lo, hi - p[i] - self.radii[i]])
            m = int(np.argmin(walls))
            if walls[m] < best:
                direction = np.zeros(3)
                direction[m % 3] = -1.0 if m < 3 else 1.0
            out[i] = direction
        return out

    def at(self, k):
        return self.strength * self.settings.accel_disturbance_max * self._threat(self.state)

    def _noise(self, k):
        away = -self._threat(self.state)
        return self.settings.position_noise_m * away, self.settings.velocity_noise_mps * away


def independent_margins(res):
    """The true states' least separation and airspace margins in continuous time [m], by the package-free checker."""
    sc = res.scenario
    return {'min_separation_margin_m': ict.separation(res.states, sc.radii, sc.dt)['continuous_m'],
            'min_clearance_margin_m': ict.airspace(res.states, sc.radii, sc.domain.to_dict(), sc.dt)['continuous_m']}


@pytest.mark.parametrize('generator, n, side, seed', [('antipodal', 6, 6.0, 1), ('random', 8, 7.0, 2)])
def test_worst_case_gusts_and_odometry_never_break_separation_with_the_robust_controller(generator, n, side, seed):
    sc = scenario(n=n, side=side, generator=generator, seed=seed, uncertainty=BOUNDS)
    res = simulate(sc, plant=AdversarialPlant(sc))
    ct = independent_margins(res)
    s = res.summary()
    assert ct['min_separation_margin_m'] >= -1e-9 and ct['min_clearance_margin_m'] >= -1e-9, ct
    assert s['violations'] == 0 and s['airspace_violations'] == 0 and s['speed_clamps'] == 0
    u = s['uncertainty']
    assert u['tube_exceeded'] == 0 and u['deviation_max_m'] <= u['tube']['z_p']
    assert u['disturbance_max_mps2'] == pytest.approx(0.5)
    assert np.linalg.norm(res.inputs, axis=-1).max() <= sc.u_max + 1e-9        # the drones' limits hold
    assert np.linalg.norm(res.states[:, :, 3:], axis=-1).max() <= sc.v_max + 1e-9
    assert s['outcome'] in ('reached', 'time_limit', 'deadlock')


def test_the_need_the_same_adversary_breaks_the_controller_that_trusts_its_estimates():
    sc = scenario(n=6, side=6.0, generator='antipodal', seed=1, uncertainty=BOUNDS)
    trusting = dataclasses.replace(sc, uncertainty=dataclasses.replace(sc.uncertainty, robust=False))
    res = simulate(trusting, plant=AdversarialPlant(trusting))
    ct = independent_margins(res)
    assert min(ct['min_separation_margin_m'], ct['min_clearance_margin_m']) < 0, ct


@pytest.mark.parametrize('generator, seed, extra', [('random', 3, {}), ('antipodal', 4, {}),
                                                   ('random', 5, {'drop_fraction': 0.3, 'max_consecutive_drops': 1,
                                                              'accel_disturbance_max': 0.2})])
def test_random_gusts_and_noise_within_the_bounds_keep_separation(generator, seed, extra):
    sc = scenario(n=8, side=7.0, generator=generator, seed=seed, uncertainty={**BOUNDS, 'seed': seed, **extra})
    res = simulate(sc)
    ct = independent_margins(res)
    assert ct['min_separation_margin_m'] >= -1e-9 and ct['min_clearance_margin_m'] >= -1e-9, ct
    assert res.summary()['uncertainty']['tube_exceeded'] == 0
    assert res.outcome == 'reached'


def test_disturbances_above_the_declared_bound_are_reported():
    sc = scenario(n=4, side=7.0, uncertainty={'accel_disturbance_max': 0.2, 'position_noise_m': 0.01})
    stronger = dataclasses.replace(sc.uncertainty, accel_disturbance_max=1.5, gust_hold_s=5.0)
    plant = UncertainPlant(sc.initial_state, sc.v_max, sc.u_max, sc.dt, stronger)
    res = simulate(sc, plant=plant)
    assert res.summary()['uncertainty']['tube_exceeded'] > 0


# ---------------------------------------------------------------------------------------------
# The ROS graph in lock-step under the same model: still the engine


def test_the_lockstep_graph_under_wind_and_noisy_lost_odometry_equals_the_engine(tmp_path):
    """drone_sim applies the engine's gusts and odometry model from the same seed: the true states (recorded on
    ``ground_truth``, read back with rosbags, an independent reader) are the engine's, and what ``odom`` says differs
    from them by exactly the engine's estimate errors."""
    spec = {'name': 'wind_graph', 'domain': {'type': 'cube', 'side': 6.0}, 'v_max': 2.5, 'u_max': 3.0,
            'drones': {'count': 3, 'radius': 0.5, 'generator': 'random', 'seed': 2}, 'run': {'time_limit_s': 30.0},
            'uncertainty': {**BOUNDS, 'drop_fraction': 0.2, 'max_consecutive_drops': 1, 'seed': 4}}
    path = tmp_path / 'wind.yaml'
    path.write_text(yaml.safe_dump(spec))
    out = tmp_path / 'run'
    res = subprocess.run([exe('swarm'), str(path), '--clock', 'lockstep', '--out', str(out)], env=isolated_env(),
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    sc = scenario_from_dict(spec)
    engine = simulate(sc)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['outcome'] == engine.outcome == 'reached' and summary['steps'] == len(engine.inputs)
    traj = np.load(out / 'trajectory.npz')
    assert np.abs(traj['states'] - engine.states).max() <= 1e-9 and np.abs(traj['inputs'] - engine.inputs).max() <= 1e-9
    store = get_typestore(Stores.ROS2_JAZZY)
    seen = {}
    swarm_output = res.stdout[-3000:] + res.stderr[-3000:]
    with Reader(out / 'bag') as reader:
        counts = {c.topic: c.msgcount for c in reader.connections if c.topic.endswith(('/odom', '/ground_truth'))}
        for conn, _, raw in reader.messages():
            if conn.topic.endswith(('/odom', '/ground_truth')):
                m = store.deserialize_cdr(raw, conn.msgtype)
                t = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                p, v = m.pose.pose.position, m.twist.twist.linear
                seen[(conn.topic, t)] = np.array([p.x, p.y, p.z, v.x, v.y, v.z])
    dt_ns = round(sc.dt * 1e9)
    want = [(f'/drone_{i}/{topic}', k * dt_ns) for k in range(len(engine.inputs)) for i in range(sc.n)
            for topic in ('ground_truth', 'odom')]
    missing = [key for key in want if key not in seen]
    assert not missing, (f'{len(missing)} of {len(want)} messages not in the bag, e.g. {missing[:5]}; per topic in the '
                         f'bag: {counts}; swarm output: ' + swarm_output)
    errors = []
    for k in range(len(engine.inputs)):
        for i in range(sc.n):
            truth, says = seen[(f'/drone_{i}/ground_truth', k * dt_ns)], seen[(f'/drone_{i}/odom', k * dt_ns)]
            assert np.abs(truth - engine.states[k, i]).max() <= 1e-9
            errors.append([np.linalg.norm(says[:3] - truth[:3]), np.linalg.norm(says[3:] - truth[3:])])
    errors = np.array(errors).reshape(len(engine.inputs), sc.n, 2)
    plant_errors = engine_errors(sc)
    assert np.abs(errors - plant_errors[:len(errors)]).max() <= 1e-9 and errors[:, :, 0].max() > 0.005
    # analyze reads the true states from the bag (ground_truth), not what the odometry says
    res = subprocess.run([exe('analyze'), str(out / 'bag'), '--out', str(tmp_path / 'an')], env=isolated_env(),
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    metrics = json.loads((tmp_path / 'an' / 'metrics.json').read_text())
    assert metrics['min_separation_margin_ct_m'] == pytest.approx(engine.summary()['min_separation_margin_ct_m'], abs=1e-9)


def engine_errors(sc):
    """The engine plant's estimate errors per tick and drone (||p_hat - p||, ||v_hat - v||)."""
    from drone_density_ros.core.engine import Engine

    eng = Engine(sc)
    while eng.outcome() is None:
        eng.plant_step(eng.control().u0)
    return eng.plant.estimate_error
