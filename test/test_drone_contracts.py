"""The two drone contracts in the graph, and the controller's load verdict (core/setpoint.py, core/load.py)."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest
from rostest_util import exe, isolated_env

from drone_density_ros.core.load import LoadMonitor
from drone_density_ros.core.scenario import load_scenario
from drone_density_ros.core.setpoint import SetpointReceiver
from drone_density_ros.nodes.graph import SETPOINT_DELAY_MAX_S, GraphOptions, graph_spec

pytestmark = pytest.mark.wallclock      # run alone, after the rest (setup.cfg, Makefile)


MS = 1_000_000


def test_a_setpoint_receiver_holds_the_latest_command_then_brakes_after_the_timeout():
    r = SetpointReceiver(300 * MS)
    assert r.input_at(0) is None                                   # never commanded: failsafe (at rest: stays)
    r.receive(120 * MS, np.array([1.0, 0, 0]))
    r.receive(100 * MS, np.array([2.0, 0, 0]))                     # applied first (its delay was shorter)
    assert r.input_at(99 * MS) is None
    assert r.input_at(100 * MS)[0] == 2.0
    assert r.input_at(119 * MS)[0] == 2.0
    assert r.input_at(120 * MS)[0] == 1.0                          # the latest applied wins
    assert r.input_at(419 * MS)[0] == 1.0                          # held T after it took effect ...
    assert r.input_at(420 * MS) is None and r.failsafes == 1       # ... then the failsafe
    r.receive(500 * MS, np.array([0, 0, 1.0]))
    assert r.input_at(500 * MS)[2] == 1.0                          # a new command ends the failsafe


def test_a_setpoint_drone_switches_at_the_command_s_own_time_within_a_physics_step():
    """A 0.1 s physics step is cut where a command takes effect and where the failsafe starts (without it a command
    applied 5 ms after a step began took effect 95 ms later, outside the contract's 50 ms)."""
    r = SetpointReceiver(300 * MS)
    a, b, c = np.array([1.0, 0, 0]), np.array([0, 2.0, 0]), np.array([0, 0, 3.0])
    r.receive(0, a)
    r.receive(130 * MS, b)
    r.receive(165 * MS, c)
    def as_lists(pieces):
        return [(d, None if u is None else u.tolist()) for d, u in pieces]

    assert as_lists(r.pieces(0, 100 * MS)) == [(100 * MS, a.tolist())]
    got = r.pieces(100 * MS, 200 * MS)
    assert [d for d, _ in got] == [30 * MS, 35 * MS, 35 * MS]
    assert [u.tolist() for _, u in got] == [a.tolist(), b.tolist(), c.tolist()]
    assert as_lists(r.pieces(200 * MS, 400 * MS)) == [(200 * MS, c.tolist())]
    got = r.pieces(400 * MS, 500 * MS)                                 # failsafe T = 0.3 s after 165 ms
    assert as_lists(got) == [(65 * MS, c.tolist()), (35 * MS, None)] and r.failsafes == 1


def test_the_graph_declares_the_drones_contract_to_the_coordinator():
    sc = load_scenario('config/paper_cube5_n4.yaml')
    for drones in ('plan', 'setpoint'):
        spec = graph_spec('/x.yaml', sc, GraphOptions(clock='realtime', drones=drones))
        sims = [s for s in spec.nodes if s.executable == 'drone_sim']
        coord = next(s for s in spec.nodes if s.executable == 'coordinator')
        assert {s.parameters['contract'] for s in sims} == {drones}
        assert coord.parameters['drone_contract'] == drones
        if drones == 'setpoint':
            assert {s.parameters['apply_delay_max_s'] for s in sims} == {SETPOINT_DELAY_MAX_S}
    with pytest.raises(ValueError, match='real time only'):
        graph_spec('/x.yaml', sc, GraphOptions(clock='lockstep', drones='setpoint'))
    run = subprocess.run([exe('swarm'), 'config/paper_cube5_n4.yaml', '--drones', 'setpoint'], env=isolated_env(),
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and run.stderr.strip().splitlines() == [
        'error: --drones: setpoint: needs --clock realtime (lock-step drones step on the command for their time)']


def test_the_load_verdict_counts_skipped_withheld_and_cut_short_periods():
    m = LoadMonitor(0.1)
    changes = [m.record(k, False, False, 0.02) for k in range(20)]
    assert changes == [None] * 20 and not m.overloaded
    assert m.record(22, False, False, 0.02) is None                # two skipped: 2 of 20
    assert m.record(23, True, False, 0.15) == 'overloaded'         # and one withheld: 3 of 20 > 10 %
    assert '3 of the last 20 control periods missed (2 skipped, 1 withheld, 0 cut short)' in m.message()
    changes = [m.record(k, False, k == 30, 0.02) for k in range(24, 44)]
    assert 'recovered' in changes and not m.overloaded
    assert m.periods_missed == 4


def test_the_control_timer_phase_is_measured_the_near_way_round_in_integers():
    from drone_density_ros.core.timing import grid_phase_error_ns

    dt = 100 * MS
    epoch = 1_797_604_590 * 1_000_000_000                          # the wall-clock epoch: integers stay exact
    assert grid_phase_error_ns(epoch + 2 * MS, dt, 2 * MS) == 0
    assert grid_phase_error_ns(epoch + 13 * MS, dt, 2 * MS) == 11 * MS
    assert grid_phase_error_ns(epoch + 97 * MS, dt, 2 * MS) == 5 * MS  # 5 ms early for the next point
    assert grid_phase_error_ns(epoch + 52 * MS, dt, 2 * MS) == 50 * MS


@pytest.mark.ros
@pytest.mark.slow
def test_the_graph_with_setpoint_drones_arrives_separated(tmp_path):
    """swarm --drones setpoint: drone_sim as autopilots (the latest command on receipt, up to 50 ms late, failsafe
    braking), the coordinator told so; paper_cube5_n3 keeps every pair and ball where allowed and arrives, unless the
    machine starved the coordinator (measured 2026-12-18: 13.8 s, least margin +0.216 m)."""
    import json

    out = tmp_path / 'run'
    run = subprocess.run([exe('swarm'), 'config/paper_cube5_n3.yaml', '--clock', 'realtime', '--drones', 'setpoint',
                          '--no-record', '--out', str(out)], env=isolated_env(), capture_output=True, text=True,
                         timeout=240)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    s = json.loads((out / 'summary.json').read_text())
    # Arrival in real time needs the machine: with others' load (or two busy loops beside it) the coordinator withholds
    # the ticks it cannot publish in time (measured 2026-12-24: 193 of 275 withheld, a deadlock at 28 s; on a quiet
    # machine 1-9 of 140-155). The drones then hold their last certified commands: safe, but not promised to arrive;
    # arrival is the benchmark's number (bench_graph --only interop). Starved further (the graph on one core beside
    # two busy loops: 2-73 % of ticks on time), late odometry widens the certificate's tubes and some ticks certify no
    # command (1-5 per run, measured 2026-12-24); 10 in a row end the run 'infeasible'. (Before drone_sim applied
    # setpoints at their own time rather than at its next 0.1 s physics step, 2 of 7 such runs ended so, with pairs
    # inside r_i + r_j, and CI saw one.) A run that does not arrive must have been starved.
    brief = {k: s.get(k) for k in ('outcome', 'ticks', 'late_ticks', 'ticks_on_time_fraction', 'statuses',
                                   'fallback_kinds', 'violations', 'min_separation_margin_ct_m', 'step_ms_p95')}
    starved = s['late_ticks'] >= 0.2 * s['ticks'] or s['ticks_on_time_fraction'] < 0.8
    assert s['outcome'] == 'reached' or (s['outcome'] in ('deadlock', 'time_limit', 'infeasible') and starved), brief
    assert s['violations'] == 0 and s['airspace_violations'] == 0 and s['bounds_live']['violations'] == 0, brief
    assert s['min_separation_margin_ct_m'] >= 0 and s['min_clearance_margin_ct_m'] >= 0, brief
    # withheld ticks are safe (the drones hold their last certified command); how many is a benchmark's number
    # (bench_graph): on a quiet machine none, on this shared one under others' load (2-3.7) 36-70 % were measured
    assert s['foreign_commands'] == 0 and s['rejected_commands'] == 0, s


@pytest.mark.ros
def test_a_setpoint_drone_under_a_plan_coordinator_is_reported():
    """drone_sim declares its contract on /diagnostics; a coordinator told the drones follow plans names the drone
    that says it does not (its commands are not certified for it) -- the other way round is safe and quiet."""
    from rostest_util import Proc

    env = isolated_env()
    wall = ['-p', 'use_sim_time:=false', '-p', 'scenario:=config/paper_cube5_n2.yaml']
    procs = [Proc([exe('drone_sim'), '--ros-args', '-r', '__ns:=/drone_0', '-p', 'drone_id:=0', '-p', 'contract:=setpoint',
                   *wall], env),
             Proc([exe('drone_sim'), '--ros-args', '-r', '__ns:=/drone_1', '-p', 'drone_id:=1', *wall], env)]
    coord = Proc([exe('coordinator'), '--ros-args', '-p', 'drone_contract:=plan', *wall], env)
    try:
        assert coord.wait_for('drone_0/sim declares contract setpoint', timeout=30), coord.output[-3000:]
    finally:
        for p in (coord, *procs):
            p.stop()
    assert 'drone_1/sim declares' not in coord.output


ONE_TICK_TWICE = textwrap.dedent('''
    import json, rclpy
    from geometry_msgs.msg import AccelStamped
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from drone_density_ros.core.scenario import load_scenario
    from drone_density_ros.nodes.common import RELIABLE, ns_to_stamp, stamp_to_ns
    from drone_density_ros.nodes.coordinator import Coordinator
    rclpy.init()
    sc = load_scenario('config/paper_cube5_n3.yaml')
    coord = Coordinator(parameter_overrides=[Parameter('scenario', value='config/paper_cube5_n3.yaml'),
                                             Parameter('use_sim_time', value=True),
                                             Parameter('drone_contract', value='setpoint')])
    probe = rclpy.create_node('probe')
    clock = probe.create_publisher(Clock, '/clock', 10)
    odom = [probe.create_publisher(Odometry, f'/drone_{i}/odom', RELIABLE) for i in range(sc.n)]
    got = []
    for i in range(sc.n):
        probe.create_subscription(AccelStamped, f'/drone_{i}/cmd_accel',
                                  lambda m, i=i: got.append([i, stamp_to_ns(m.header.stamp), m.accel.linear.x]), RELIABLE)
    ex = SingleThreadedExecutor()
    ex.add_node(coord)
    ex.add_node(probe)
    def at(t_ns):
        clock.publish(Clock(clock=ns_to_stamp(t_ns)))
        for i, pub in enumerate(odom):       # at rest at the start
            m = Odometry()
            m.header.stamp, m.header.frame_id, m.child_frame_id = ns_to_stamp(t_ns), 'world', f'drone_{i}/base_link'
            m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z = (float(v) for v in sc.starts[i])
            m.pose.pose.orientation.w = 1.0
            pub.publish(m)
        for _ in range(10):
            ex.spin_once(timeout_sec=0.002)
    while coord.count_subscribers('/drone_0/cmd_accel') < 1 or probe.count_subscribers('/drone_0/odom') < 1:
        ex.spin_once(timeout_sec=0.05)
    t = 1_003_000_000                        # 3 ms after tick 10: the aligned timer takes it when the clock gets here
    at(t)
    coord.on_timer()                         # a second call within the period (a late call and its catch-up)
    while t < 1_350_000_000:
        t += 2_000_000
        at(t)
    print(json.dumps(got), flush=True)
''')


@pytest.mark.ros
def test_a_tick_is_planned_and_sent_once_when_the_timer_calls_twice_in_its_period(tmp_path):
    """Setpoint drones: the coordinator sends a tick's commands L / 2 before they take effect, a period or more after
    the tick began; a second timer call within the period (a late call and its catch-up, or a clock jump) planned the
    tick again and sent every drone a second command for the same time (2026-12-24: the drones dropped them as foreign,
    `test_the_graph_with_setpoint_drones_arrives_separated` failed once in ten). A real coordinator, its timer called
    twice at one ROS time: one command per drone and stamp."""
    import json

    run = subprocess.run([sys.executable, '-c', ONE_TICK_TWICE], env=isolated_env(), capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    got = json.loads(run.stdout.strip().splitlines()[-1])
    stamps = [(i, stamp) for i, stamp, _ in got]
    assert {i for i, _ in stamps} == {0, 1, 2}, got        # commands were sent (to every drone)
    assert len(stamps) == len(set(stamps)), sorted(stamps)
