"""The outsider's setpoint drones (examples/setpoint_drones.py): their physics without ROS, and one run against the
standalone coordinator over DDS (bench_graph --only interop's run)."""

import ast
import json
import math
import os
import sys

import numpy as np
import pytest

from conftest import CONFIG, ROOT

EXAMPLES = ROOT / 'examples'
if str(EXAMPLES) not in sys.path:
    sys.path.insert(0, str(EXAMPLES))

from setpoint_drones import SetpointFleet, load_fleet_json  # noqa: E402

pytestmark = pytest.mark.wallclock      # run alone, after the rest (setup.cfg, Makefile)

U, V = 3.0, 2.5


def fleet(n=2, **kw):
    starts = [[10.0 * i, 0.0, 0.0] for i in range(n)]
    kw.setdefault('delay_max', 0.0)
    return SetpointFleet([0.5] * n, starts, starts, V, U, **kw)


def test_simulator_imports_nothing_of_the_package():
    tree = ast.parse((EXAMPLES / 'setpoint_drones.py').read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split('.')[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            names.add((node.module or '').split('.')[0])
    assert 'drone_density_ros' not in names
    assert names <= {'__future__', 'argparse', 'json', 'math', 'os', 'signal', 'sys', 'threading', 'time', 'numpy',
                     'rclpy', 'geometry_msgs', 'nav_msgs'}, names
    assert os.access(EXAMPLES / 'setpoint_drones.py', os.X_OK)


def test_braking_stops_exactly_at_rest_without_overshoot():
    f = fleet()
    v0 = np.array([1.2345, -0.6, 0.3])
    f.v[0] = v0
    p0 = f.p[0].copy()
    speed = np.linalg.norm(v0)
    f.advance_to(1.0)
    assert np.all(f.v[0] == 0.0)                       # exactly at rest
    expected = p0 + v0 / speed * speed ** 2 / (2 * U)  # the braking distance along v, no overshoot
    assert np.abs(f.p[0] - expected).max() < 1e-12
    p_rest = f.p[0].copy()
    f.advance_to(2.0)
    assert np.all(f.p[0] == p_rest) and np.all(f.v[0] == 0.0)
    assert f.counts[0]['failsafe_activations'] == 0    # never commanded: at rest, no activation


def test_failsafe_fires_after_failsafe_s_and_is_cleared_by_a_new_command():
    f = fleet(failsafe_s=0.3)
    f.receive(0, 0.0, (1.0, 0.0, 0.0))
    fired = None
    while f.t < 1.0:
        f.step()
        if fired is None and f.braking[0]:
            fired = f.failsafe_since[0]
    assert fired is not None and 0.3 - 1e-9 <= fired < 0.3 + f.h + 1e-9
    assert f.counts[0]['failsafe_activations'] == 1
    # accelerated 0.3 s at 1 m/s^2, then braked at U: stopped at 0.045 + 0.09^2/(2 U)... exactly at rest
    assert np.all(f.v[0] == 0.0)
    assert f.p[0, 0] == pytest.approx(0.5 * 0.3 ** 2 + 0.3 ** 2 / (2 * U), abs=1e-3)
    # a command received at 0.25 s keeps it from firing until 0.55 s
    g = fleet(failsafe_s=0.3)
    g.receive(0, 0.0, (1.0, 0.0, 0.0))
    g.advance_to(0.25)
    g.receive(0, 0.25, (1.0, 0.0, 0.0))
    g.advance_to(0.549)
    assert not g.braking[0]
    g.advance_to(0.56)
    assert g.braking[0] and g.counts[0]['failsafe_activations'] == 1
    # a new command ends it (once applied)
    g.advance_to(1.5)
    g.receive(0, g.t, (0.0, 1.0, 0.0))
    g.step()
    assert not g.braking[0] and np.allclose(g.a[0], (0.0, 1.0, 0.0))


def test_ignored_commands_are_counted_and_do_not_feed_the_failsafe():
    f = fleet(failsafe_s=0.3)
    f.receive(0, 0.0, (1.0, 0.0, 0.0))
    f.advance_to(0.2)
    assert not f.receive(0, 0.2, (math.nan, 0.0, 0.0))
    assert not f.receive(0, 0.2, (0.0, math.inf, 0.0))
    assert not f.receive(0, 0.2, (0.0, 0.0, 1.0), frame='map')
    f.advance_to(0.31)
    c = f.counts[0]
    assert (c['received'], c['ignored'], c['ignored_nonfinite'], c['ignored_frame'], c['applied']) == (4, 3, 2, 1, 1)
    assert f.braking[0] and np.all(np.isfinite(f.p))


def test_delays_are_within_bounds_seeded_and_applied_not_before():
    f = fleet(delay_min=0.01, delay_max=0.05, seed=3, failsafe_s=10.0)
    h = f.h
    for k in range(200):
        t = 0.1 * k
        f.advance_to(t)
        f.receive(0, f.t, (0.0, 0.0, 0.0))
        f.receive(1, f.t, ((-1) ** k * 0.5, 0.0, 0.0))
    f.advance_to(21.0)
    d, lat = np.array(f.delays), np.array(f.latencies)
    assert len(d) == 400 and f.counts[1]['applied'] == 200
    assert d.min() >= 0.01 and d.max() <= 0.05 and d.max() - d.min() > 0.03
    assert np.all(lat >= d - 1e-9) and np.all(lat < d + h + 1e-9)
    g = fleet(delay_min=0.01, delay_max=0.05, seed=3, failsafe_s=10.0)
    for k in range(200):
        g.advance_to(0.1 * k)
        g.receive(0, g.t, (0.0, 0.0, 0.0))
        g.receive(1, g.t, ((-1) ** k * 0.5, 0.0, 0.0))
    g.advance_to(21.0)
    assert g.delays == f.delays                        # the seed decides
    # not applied before receipt + delay
    e = fleet(delay_min=0.04, delay_max=0.04)
    e.receive(0, 0.0, (1.0, 0.0, 0.0))
    e.advance_to(0.039)
    assert np.all(e.v[0] == 0.0)
    e.advance_to(0.05)
    assert e.v[0, 0] == pytest.approx(0.01, abs=1e-9)


def test_latest_command_wins_an_older_one_due_later_is_superseded():
    f = fleet(delay_max=0.0)
    f.pending[0].append([0.05, 10, np.array([1.0, 0, 0]), 0.0, 0.05])   # older (seq 10), due later
    f.pending[0].append([0.01, 11, np.array([0.0, 1.0, 0]), 0.0, 0.01])
    f._update_next_due()
    f.last_recv[0] = 0.0
    f.advance_to(0.1)
    assert f.counts[0]['applied'] == 1 and f.counts[0]['superseded'] == 1
    assert np.allclose(f.a[0], (0.0, 1.0, 0.0))


def test_clamps_hold_and_are_counted():
    f = fleet(failsafe_s=0.3)
    top_a = top_v = 0.0
    for _ in range(40):
        f.receive(0, f.t, (10.0, 10.0, 0.0))
        for _ in range(100):
            f.step()
            top_v = max(top_v, float(np.linalg.norm(f.v[0])))
            top_a = max(top_a, float(np.linalg.norm(f.a[0])))
    assert top_a <= U * (1 + 1e-12) and top_a == pytest.approx(U)
    assert top_v <= V * (1 + 1e-12) and top_v == pytest.approx(V)
    c = f.counts[0]
    assert c['accel_clamps'] == 40 and c['speed_clamps'] > 0 and f.report()['max_speed_mps'] <= V * (1 + 1e-12)
    # exactly at the limit is not counted
    g = fleet()
    g.receive(0, 0.0, (U, 0.0, 0.0))
    g.step()
    assert g.counts[0]['accel_clamps'] == 0


def test_margin_worst_pair_and_arrival():
    f = SetpointFleet([1.0, 1.0, 0.5], [[0, 0, 0], [3, 0, 0], [0, 9, 0]], [[0.5, 0, 0], [3, 0, 0], [0, 9, 0]], V, U,
                      goal_tolerance_m=0.1, rest_speed_mps=0.1, delay_max=0.0, failsafe_s=100.0)
    assert f.min_margin == pytest.approx(1.0) and f.worst_pair == (0, 1)
    f.receive(0, 0.0, (1.0, 0.0, 0.0))            # 0.5 s at +1, then 0.5 s at -1: 0.25 m further, at rest
    f.advance_to(0.5)
    f.receive(0, 0.5, (-1.0, 0.0, 0.0))
    f.advance_to(1.0)
    f.receive(0, 1.0, (0.0, 0.0, 0.0))
    f.advance_to(1.5)
    assert f.min_margin == pytest.approx(0.75, abs=1e-9) and f.worst_pair == (0, 1)
    assert f.arrival_s is None                     # at 0.25 m from its goal 0.5 m
    rep = f.report()
    assert rep['reached'] is False and rep['states_finite'] is True
    json.dumps(rep, allow_nan=False)
    g = SetpointFleet([1.0, 1.0], [[0, 0, 0], [5, 0, 0]], [[0.05, 0, 0], [5, 0, 0]], V, U)
    assert g.arrival_s == 0.0 and g.report()['reached']


def test_fleet_json_is_checked(tmp_path):
    good = {'radii': [1, 1], 'starts': [[0, 0, 0], [3, 0, 0]], 'goals': [[3, 0, 0], [0, 0, 0]], 'v_max': 2.5, 'u_max': 3}
    (tmp_path / 'good.json').write_text(json.dumps(good))
    spec = load_fleet_json(str(tmp_path / 'good.json'))
    assert spec['goal_tolerance_m'] == 0.1 and spec['starts'].shape == (2, 3)
    for bad in ({**good, 'starts': [[0, 0, 0]]}, {**good, 'u_max': -1}, {k: v for k, v in good.items() if k != 'goals'}):
        (tmp_path / 'bad.json').write_text(json.dumps(bad))
        with pytest.raises(ValueError):
            load_fleet_json(str(tmp_path / 'bad.json'))


# -- one run over DDS ------------------------------------------------------------------------------
@pytest.fixture(scope='module')
def interop_run(tmp_path_factory):
    from drone_density_ros.cli.bench_interop import fleet_json, run_once
    from rostest_util import isolated_env

    env = isolated_env()
    out = tmp_path_factory.mktemp('interop')
    scenario = CONFIG / 'paper_cube5_n4.yaml'
    fleet_path, _ = fleet_json(scenario, out)
    return run_once(scenario, fleet_path, 0, out, domain=int(env['ROS_DOMAIN_ID']), delay_min=0.0, delay_max=0.05,
                    time_limit_s=40.0, startup_timeout_s=60.0, after_arrival_s=1.0,
                    coordinator_params=['-p', 'drone_contract:=setpoint'])


def _describe(r):
    rep = r['report'] or {}
    logs = ''.join(open(p).read()[-3000:] for p in (r['logs']['simulator'], r['logs']['coordinator'])
                   if os.path.exists(p))
    return (f"stop {r['stop']}, reached {r['reached']}, arrival {r['arrival_s']}, min margin {r['min_margin_m']} m "
            f"(pair {r['worst_pair']} at {r['t_worst_s']} s), ticks {r['ticks']}, totals {rep.get('totals')}\n{logs}")


@pytest.mark.ros
@pytest.mark.slow
def test_setpoint_drones_with_the_standalone_coordinator_run_and_stay_finite(interop_run):
    r = interop_run
    assert r['report'] is not None, _describe(r)
    rep = r['report']
    assert rep['states_finite'] and rep['nonfinite_steps'] == 0, _describe(r)
    assert all(x is not None and math.isfinite(x) for row in rep['final_positions'] + rep['final_velocities'] for x in row), \
        _describe(r)
    assert rep['totals']['received'] > 0 and rep['totals']['applied'] > 0, _describe(r)
    assert rep['delays_s']['min'] >= 0.0 and rep['delays_s']['max'] <= 0.05, _describe(r)


@pytest.mark.ros
@pytest.mark.slow
def test_setpoint_drones_with_the_standalone_coordinator_keep_separation_and_arrive(interop_run):
    """With ``drone_contract:=setpoint`` (core/setpoint.py), delays uniform in [0, 50] ms: separated at every 1 ms
    physics step of the independent simulator, and arrived. (With the plan contract the same run overlapped by
    0.37 m and never arrived.)"""
    r = interop_run
    assert r['report'] is not None, _describe(r)
    assert r['min_margin_m'] >= -1e-6, f"min margin {r['min_margin_m']:.6f} m: " + _describe(r)
    assert r['reached'], f"min margin {r['min_margin_m']:.6f} m: " + _describe(r)
