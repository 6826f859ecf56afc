"""Speed-dependent separation margins (``mpc.speed_margin: braking``, the paper's Section 6), checked from outside.

* The planning distance of every pair is recomputed here from the states with the test's own formula
  (r_k + r_l + m + c^2 / (4 U), c the rate at which the pair's distance falls) and compared with what the
  controller plans at; a pair at rest or moving apart gets nothing, one inside its distance is planned at
  where braking takes it.
* The plans honour it: the MPC's predicted positions of a fast closing pair keep that distance.
* Pruning keeps a pair that only the speed term brings within reach.
* Safety is the MPC's, whatever the margin: closed loops with the speed margin (random swaps, head-on
  pairs at full speed) are checked in continuous time by ``independent_ct_check`` (imports nothing from
  the package).
* Slow drones pack as close as with the fixed continuous-time margin (goals at r_i + r_j + m are
  accepted and reached), which the fixed braking margin (m + V^2 / U) refuses.
"""

import numpy as np
import pytest

import independent_ct_check as ict
from drone_density_ros.core.config_checks import ConfigError
from drone_density_ros.core.engine import simulate
from drone_density_ros.core.mpc import JointMPC
from drone_density_ros.core.scenario import scenario_from_dict

V, U, DT, R = 2.5, 3.0, 0.1, 0.5


def ct_margin(d, v=V, u=U, dt=DT):
    """The continuous-time margin of 'auto' for pair distance d, written out here (segments' derivation)."""
    return float(np.hypot(d + 0.25 * u * dt * dt, v * dt) - d)


def listed(starts, goals, speed_margin='braking', side=12.0, **mpc):
    return scenario_from_dict({
        'name': 'sm', 'domain': {'type': 'cube', 'side': side}, 'v_max': V, 'u_max': U, 'dt': DT,
        'drones': [{'radius': R, 'start': list(map(float, s)), 'goal': list(map(float, g))}
                   for s, g in zip(starts, goals)],
        'mpc': {'horizon': 5, 'speed_margin': speed_margin, **mpc}, 'run': {'time_limit_s': 20.0}})


def expected_need(x, k, l, margin):
    dp, dv = x[k, :3] - x[l, :3], x[k, 3:] - x[l, 3:]
    closing = max(0.0, -float(dp @ dv) / float(np.linalg.norm(dp)))
    return 2 * R + margin + closing ** 2 / (4 * U)


def test_each_pair_is_planned_its_braking_distance_farther_while_closing():
    starts = [(2, 6, 6), (8, 6, 6), (6, 2, 2), (6, 2, 9), (10, 10, 10)]
    sc = listed(starts, starts)
    mpc = JointMPC.from_scenario(sc)
    x = np.zeros((5, 6))
    x[:, :3] = starts
    x[0, 3:] = (2.0, 0.0, 0.0)       # 0 and 1 head-on, closing at 3.5 m/s
    x[1, 3:] = (-1.5, 0.0, 0.0)
    x[2, 3:] = (0.0, 0.0, -1.0)      # 2 and 3 moving apart
    x[3, 3:] = (0.0, 0.0, 1.0)
    x[4, 3:] = (1.0, 1.0, 0.0)       # 4 moving away from everyone
    tick = mpc.tick_for(x, x[:, :3])
    margin = ct_margin(2 * R)
    idx = [tuple(p) for p in mpc.pairs.index]
    for pos, (k, l) in enumerate(idx):
        assert tick.planning_need[pos] == pytest.approx(expected_need(x, k, l, margin), abs=1e-12), (k, l)
    assert tick.planning_need[idx.index((0, 1))] == pytest.approx(2 * R + margin + 3.5 ** 2 / 12, abs=1e-12)
    assert tick.planning_need[idx.index((2, 3))] == pytest.approx(2 * R + margin, abs=1e-12)
    # without the option: the fixed margin for every pair
    plain = JointMPC.from_scenario(listed(starts, starts, 'none')).tick_for(x, x[:, :3])
    assert np.allclose(plain.planning_need, 2 * R + margin, atol=1e-12)


def test_a_pair_already_inside_its_distance_is_planned_where_braking_takes_it():
    starts = [(4.0, 6, 6), (6.0, 6, 6)]          # 2.0 m apart, closing at 2 m/s: needs 1.0 + m + 1/3 m
    sc = listed(starts, starts)
    x = np.zeros((2, 6))
    x[:, :3] = starts
    x[0, 3], x[1, 3] = 1.0, -1.0
    tick = JointMPC.from_scenario(sc).tick_for(x, x[:, :3])
    assert tick.planning_need[0] == pytest.approx(2 * R + ct_margin(2 * R) + 4 / 12, abs=1e-12)
    x[1, 0] = 4.0 + 2 * R + 0.2                  # 1.2 m apart: braking brings them to 1.2 - 1/3 < r_k + r_l
    tick = JointMPC.from_scenario(sc).tick_for(x, x[:, :3])
    assert tick.planning_need[0] == pytest.approx(2 * R, abs=1e-12)      # never below what the checks require
    x[1, 0] = 4.0 + 2 * R + 0.4                  # 1.4 m apart: braking takes them to 1.4 - 1/3
    tick = JointMPC.from_scenario(sc).tick_for(x, x[:, :3])
    assert tick.planning_need[0] == pytest.approx(1.4 - 4 / 12, abs=1e-8)


@pytest.mark.parametrize('gap, speed', [(2.0, 1.0), (3.0, 2.0)])
def test_the_plan_of_a_closing_pair_keeps_its_planning_distance(gap, speed):
    """Two drones at ``speed`` toward each other, ``gap`` apart. The test computes the barrier level
    dist - c^2 / (4 U) and the planning distance r_k + r_l + m + c^2 / (4 U); the MPC's predicted positions keep
    the smaller of the two (the planning distance when the pair has room for it after braking, else where
    braking at the full rate takes it) at every step of the horizon, and without the option come closer."""
    starts, goals = [(3.0, 6, 6), (3.0 + gap, 6.05, 6)], [(9.0, 6, 6), (1.0, 6.05, 6)]
    x = np.zeros((2, 6))
    x[:, :3] = starts
    x[0, 3], x[1, 3] = speed, -speed
    c = 2 * speed
    need = expected_need(x, 0, 1, ct_margin(2 * R))
    low = min(need, np.linalg.norm(x[0, :3] - x[1, :3]) - c * c / (4 * U))
    d = {}
    for option in ('braking', 'none'):
        res = JointMPC.from_scenario(listed(starts, goals, option)).solve(x, np.array(goals))
        assert res.fallback is None, res.message
        d[option] = np.linalg.norm(res.plan_states[0, :, :3] - res.plan_states[1, :, :3], axis=1).min()
    assert d['braking'] >= low - 1e-4, (d, low)
    assert d['none'] < low - 0.1, (d, low)


def test_pruning_keeps_a_pair_only_the_speed_term_brings_within_reach():
    """3.9 m apart, closing at 4 m/s: the fixed margin's pruning may leave the pair out (it cannot touch within the
    horizon's free flight and U (H dt)^2), the speed term's planning distance (1 + m + 16/12 m) needs its rows."""
    starts = [(2.0, 6, 6), (5.9, 6, 6)]
    x = np.zeros((2, 6))
    x[:, :3] = starts
    x[0, 3], x[1, 3] = 2.0, -2.0
    plain = JointMPC.from_scenario(listed(starts, starts, 'none'))
    speed = JointMPC.from_scenario(listed(starts, starts))
    assert len(plain.kept_pairs(x)) == 0
    assert list(speed.kept_pairs(x)) == [0]


@pytest.mark.parametrize('seed', range(4))
def test_random_swaps_with_the_speed_margin_are_safe_in_continuous_time(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 10))
    sc = scenario_from_dict({'name': f'sm{seed}', 'domain': {'type': 'cube', 'side': 6.0}, 'v_max': 3.5, 'u_max': 3.0,
                             'drones': {'count': n, 'radius': 0.6, 'generator': 'antipodal' if seed % 2 else 'random',
                                        'seed': seed},
                             'mpc': {'horizon': 5, 'speed_margin': 'braking'}, 'run': {'time_limit_s': 25.0}})
    res = simulate(sc)
    sep = ict.separation(res.states, sc.radii, sc.dt)
    air = ict.airspace(res.states, sc.radii, sc.domain.to_dict(), sc.dt)
    assert sep['continuous_m'] >= -1e-9, sep
    assert air['continuous_m'] >= -1e-9, air
    assert res.summary()['outcome'] in ('reached', 'deadlock', 'time_limit'), res.summary()['outcome']


def test_head_on_at_full_speed_brakes_earlier_and_stays_safe():
    """Two drones launched at V toward each other (starts 8 m apart, slightly offset): the speed margin keeps them
    farther apart at the moment their distance falls fastest, and both loops are safe between the samples."""
    starts, goals = [(1.5, 6, 6), (10.5, 6.2, 6)], [(10.5, 6, 6), (1.5, 6.2, 6)]
    out = {}
    for option in ('braking', 'none'):
        sc = listed(starts, goals, option)
        res = simulate(sc)
        sep = ict.separation(res.states, sc.radii, sc.dt)
        assert sep['continuous_m'] >= -1e-9, (option, sep)
        p, v = res.states[:, :, :3], res.states[:, :, 3:]
        dp, dv = p[:, 0] - p[:, 1], v[:, 0] - v[:, 1]
        dist = np.linalg.norm(dp, axis=1)
        closing = np.maximum(-np.sum(dp * dv, axis=1) / dist, 0.0)
        # the distance at every step where the pair closes faster than 1 m/s
        fast = closing > 1.0
        out[option] = (dist[fast].min(initial=np.inf), res.summary()['outcome'])
    assert out['braking'][1] == 'reached' and out['none'][1] == 'reached'
    assert out['braking'][0] > out['none'][0] + 0.1, out


def test_slow_drones_pack_as_close_as_with_the_fixed_margin_but_not_under_the_fixed_braking_margin():
    """Goals exactly r_i + r_j + m apart (m the continuous-time margin): accepted and reached with the speed margin,
    refused at load time with a fixed margin of m + V^2 / U, one line naming the field."""
    m = ct_margin(2 * R)
    starts = [(2.0, 2.0, 2.0), (2.0, 9.0, 2.0)]
    goals = [(6.0, 6.0, 6.0), (6.0 + 2 * R + m + 1e-6, 6.0, 6.0)]
    sc = listed(starts, goals)
    res = simulate(sc)
    s = res.summary()
    assert s['outcome'] == 'reached'
    assert ict.separation(res.states, sc.radii, sc.dt)['continuous_m'] >= -1e-9
    end = np.linalg.norm(res.states[-1, 0, :3] - res.states[-1, 1, :3])
    assert end < 2 * R + m + 2 * 0.1
    with pytest.raises(ConfigError, match='separation_margin_m'):
        listed(starts, goals, 'none', separation_margin_m=m + V ** 2 / U)


@pytest.mark.parametrize('value', ['fast', 1, True, None])
def test_bad_speed_margin_is_one_line_naming_the_field(value):
    with pytest.raises(ConfigError) as e:
        listed([(2, 2, 2)], [(5, 5, 5)], value)
    text = str(e.value)
    assert 'mpc.speed_margin' in text and '\n' not in text
