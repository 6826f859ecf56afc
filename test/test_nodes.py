"""The ROS graph with real processes over DDS: bring-up, determinism, parameters, faults."""

import json
import os
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from conftest import CONFIG
from drone_density_ros.core import bounds as B
from drone_density_ros.core.engine import simulate
from drone_density_ros.core.scenario import load_scenario
from rostest_util import Probe, Proc, exe, isolated_env

pytestmark = pytest.mark.ros

ODOM_LISTENER = textwrap.dedent('''
    import json, sys, rclpy
    from nav_msgs.msg import Odometry
    from rclpy.parameter import Parameter
    from drone_density_ros.nodes.common import RELIABLE
    rclpy.init()
    node = rclpy.create_node('odom_listener', parameter_overrides=[Parameter('use_sim_time', value=True)])
    seen = []
    def cb(m):
        seen.append({'frame': m.header.frame_id, 'child': m.child_frame_id,
                     't': m.header.stamp.sec + m.header.stamp.nanosec * 1e-9,
                     'x': m.pose.pose.position.x, 'w': m.pose.pose.orientation.w})
        if len(seen) >= 40:
            print(json.dumps(seen), flush=True)
            raise SystemExit(0)
    node.create_subscription(Odometry, '/drone_0/odom', cb, RELIABLE)
    try:
        rclpy.spin(node)
    except SystemExit:
        pass
''')


def test_lockstep_graph_reaches_goals_matches_engine_and_reports_bounds(tmp_path):
    env = isolated_env()
    listener = Proc([sys.executable, '-c', ODOM_LISTENER], env)
    out = tmp_path / 'run'
    swarm = subprocess.run([exe('swarm'), str(CONFIG / 'paper_cube5_n4.yaml'), '--clock', 'lockstep', '--no-record',
                            '--out', str(out)], env=env, capture_output=True, text=True, timeout=300)
    assert swarm.returncode == 0, swarm.stdout + swarm.stderr
    listener.p.wait(timeout=30)
    summary = json.loads((out / 'summary.json').read_text())
    sc = load_scenario(CONFIG / 'paper_cube5_n4.yaml')
    assert summary['outcome'] == 'reached' and summary['violations'] == 0
    assert summary['bounds_live']['violations'] == 0 and summary['bounds_live']['airspace_violations'] == 0
    # continuous time between the ticks, from the graph's states: the engine's minima; the monitor's live minimum
    assert summary['min_separation_margin_ct_m'] == pytest.approx(simulate(load_scenario(CONFIG / 'paper_cube5_n4.yaml'))
                                                                  .summary()['min_separation_margin_ct_m'], abs=1e-9)
    assert summary['bounds_live']['min_margin_ct_run_m'] == pytest.approx(summary['min_separation_margin_ct_m'], abs=1e-9)
    # The monitor's live margins are the core's bounds.
    rep = B.bounds_report(sc.domain, 1.0, sc.v_max, sc.u_max, sc.mpc.horizon, sc.dt, n_drones=sc.n)
    live = summary['bounds_live']
    assert live['packing_ratio'] == pytest.approx(sc.n / rep.packing_number)
    assert live['dyn_jam_ratio'] == pytest.approx(sc.n / rep.dynamic_jamming_number)
    assert live['packing_finite_ratio'] == pytest.approx(sc.n / rep.packing_finite_lower_bound)
    assert live['kappa'] == rep.kappa
    # Determinism: the graph in lock-step is the headless engine, step by step.
    engine = simulate(sc)
    traj = np.load(out / 'trajectory.npz')
    assert traj['states'].shape == engine.states.shape
    assert np.abs(traj['states'] - engine.states).max() <= 1e-9
    assert np.abs(traj['inputs'] - engine.inputs).max() <= 1e-9
    assert summary['steps'] == engine.summary()['steps']
    for key in ('outcome', 'steps', 'sim_time_s', 'min_separation_m', 'min_separation_margin_m', 'fallbacks',
                'step_ms_median', 'step_ms_p95', 'ticks_on_time_fraction'):
        assert key in summary
    # A separate process saw /drone_0/odom with the right frames and ROS-time stamps on the tick grid.
    seen = json.loads(listener.output.strip().splitlines()[-1])
    assert all(s['frame'] == 'world' and s['child'] == 'drone_0/base_link' and s['w'] == 1.0 for s in seen)
    stamps = sorted({round(s['t'], 6) for s in seen})
    assert all(abs(t / sc.dt - round(t / sc.dt)) < 1e-6 for t in stamps)
    assert stamps == sorted(stamps) and len(stamps) > 10


def test_composed_lockstep_graph_matches_engine(tmp_path):
    """All nodes in one process (one executor, one shared /clock subscription): still the engine, step by step."""
    env = isolated_env()
    out = tmp_path / 'run'
    swarm = subprocess.run([exe('swarm'), str(CONFIG / 'paper_cube5_n4.yaml'), '--composed', '--clock', 'lockstep',
                            '--no-record', '--out', str(out)], env=env, capture_output=True, text=True, timeout=300)
    assert swarm.returncode == 0, swarm.stdout + swarm.stderr
    engine = simulate(load_scenario(CONFIG / 'paper_cube5_n4.yaml'))
    traj = np.load(out / 'trajectory.npz')
    assert traj['states'].shape == engine.states.shape
    assert np.abs(traj['states'] - engine.states).max() <= 1e-9
    assert np.abs(traj['inputs'] - engine.inputs).max() <= 1e-9


MONITOR_BATCHES = textwrap.dedent('''
    import json, sys
    import numpy as np, rclpy
    from rclpy.parameter import Parameter
    from drone_density_ros.nodes.monitor import Monitor
    rclpy.init()
    n, stamps, dt_ns = 12, 6, 100_000_000
    rng = np.random.default_rng(3)
    xs = np.zeros((stamps, n, 6))
    xs[:, :, :3] = rng.uniform(1.0, 4.0, size=(stamps, n, 3))    # 12 r = 0.5 m drones in 3 m: overlaps at every stamp
    orders = [rng.permutation(n) for _ in range(stamps)]
    out = []
    for batches in json.loads(sys.argv[1]):                      # batches per stamp
        mon = Monitor(parameter_overrides=[Parameter('scenario', value=sys.argv[2]), Parameter('finite_packing', value=False)])
        cut_rng = np.random.default_rng(batches)
        for k in range(stamps):
            cuts = [0, *sorted(cut_rng.choice(np.arange(1, n), size=batches - 1, replace=False).tolist()), n]
            for a, b in zip(cuts, cuts[1:]):                    # the stamp's messages in batches, in random order
                for i in orders[k][a:b]:
                    mon.on_odom(int(i), (k + 1) * dt_ns, xs[k, i])
                mon.check_odometry()
        out.append(sorted([e['pair'][0], e['pair'][1], round(e['t'], 6), round(e['depth_m'], 9)] for e in mon.violation_events))
        mon.destroy_node()
    truth, open_pairs = [], set()                                # brute force: every pair at every stamp
    for k in range(stamps):
        for i in range(n):
            for j in range(i + 1, n):
                depth = 1.0 - float(np.sqrt(((xs[k, i, :3] - xs[k, j, :3]) ** 2).sum()))
                if depth > 1e-6 and (i, j) not in open_pairs:
                    truth.append([i, j, round((k + 1) * 0.1, 6)])
                    open_pairs.add((i, j))
                elif depth <= 0:
                    open_pairs.discard((i, j))
    print(json.dumps({'events': out, 'truth': sorted(truth)}))
    rclpy.shutdown()
''')


def test_the_monitor_checks_a_batch_of_odometry_as_it_would_each_message(tmp_path):
    """The monitor checks separation once per batch of odometry (subscribe_odom's after_batch): the same violation
    events, pair, stamp and depth, whether a stamp's states come one per batch (as from drones in processes of
    their own), a few per batch, or all in one (a composed graph's drain), in random order; and the same pairs at
    the same stamps as a brute-force check of every pair (new events only: an open event is not counted again).
    """
    sc = tmp_path / 'crowd.yaml'
    sc.write_text(json.dumps({'name': 'crowd', 'domain': {'type': 'cube', 'side': 5.0}, 'v_max': 2.5, 'u_max': 3.0,
                              'drones': {'count': 12, 'radius': 0.5, 'generator': 'random', 'seed': 0}}))
    splits = [12, 3, 1]                                        # 12 batches of one message, 3 batches, one batch
    res = subprocess.run([sys.executable, '-c', MONITOR_BATCHES, json.dumps(splits), str(sc)], env=isolated_env(),
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-3000:]
    got = json.loads(res.stdout.strip().splitlines()[-1])
    one_each, few, one_batch = got['events']
    assert one_each and one_each == few == one_batch
    assert [e[:3] for e in one_each] == got['truth']


def test_monitor_reports_which_pair_when_and_how_deep():
    """Odometry with two drones overlapping: the monitor names the pair, the stamp and the depth, closes the event
    when they part, and sees a second one between states of different stamps (carried at constant velocity).
    """
    from nav_msgs.msg import Odometry
    from std_msgs.msg import String

    from drone_density_ros.nodes.common import RELIABLE, base_frame, fill_odom, s_to_stamp
    env = isolated_env()
    mon = Proc([exe('monitor'), '--ros-args', '-p', f'scenario:={CONFIG / "paper_cube5_n4.yaml"}',
                '-p', 'finite_packing:=false', '-p', 'rate_hz:=20.0'], env)
    probe = Probe('violation_probe')
    try:
        probe.collect(String, '/monitor/summary', 100)
        pubs = [probe.node.create_publisher(Odometry, f'/drone_{i}/odom', RELIABLE) for i in range(4)]
        assert probe.wait(lambda: all(p.get_subscription_count() > 0 for p in pubs), timeout=60), mon.output
        apart = {0: (1.0, 1.0, 1.0), 1: (1.0, 4.0, 1.0), 2: (1.0, 4.0, 4.0), 3: (4.0, 4.0, 4.0)}   # >= 3 m apart

        def send(t, where, moving=None):
            for i, p in where.items():
                v = moving.get(i, (0.0, 0.0, 0.0)) if moving else (0.0, 0.0, 0.0)
                pubs[i].publish(fill_odom(Odometry(), np.array([*p, *v]), s_to_stamp(t), base_frame(i)))
        for k in range(5):
            send(1.0 + 0.1 * k, apart)
        send(2.0, {**apart, 2: (1.0, 4.0, 2.7)})             # 1.7 m apart: 0.3 m deep, same stamp
        send(2.5, apart)                                      # apart again: the event closes
        send(3.0, {0: apart[0], 1: apart[1], 3: apart[3]}, moving={1: (0.0, 0.0, 1.0)})
        time.sleep(0.5)                                       # one reader per topic: keep drone 2's state the later one
        send(3.03, {2: (1.0, 4.0, 2.83)})                     # drone 1 carried to 3.03 s: z = 1.03, 0.2 m deep

        def events():
            for m in reversed(probe.msgs['/monitor/summary']):
                ev = json.loads(m.data)['violation_events']
                if len(ev) >= 2:
                    return ev
            return None
        assert probe.wait(lambda: events() is not None, timeout=30), mon.output
        first, second = events()[:2]
        assert first['pair'] == [1, 2] and first['t'] == pytest.approx(2.0) and first['depth_m'] == pytest.approx(0.3)
        assert second['pair'] == [1, 2] and second['t'] == pytest.approx(3.03)
        assert second['depth_m'] == pytest.approx(0.2, abs=1e-9)
        assert 'separation violated: drones (1, 2) at t = 2.00 s' in mon.output
    finally:
        probe.close()
        mon.stop()


def _monitor_and_coordinator(scenario, *params):
    """A real monitor process on ``scenario`` with ``params`` ('name:=value', ...) and a probe node named
    'coordinator' that collects its latched outcome and publishes coordinator/stats: (monitor, probe, stats
    publisher, the outcomes received so far)."""
    from std_msgs.msg import String

    from drone_density_ros.nodes.common import LATCHED, RELIABLE_DEEP
    args = [exe('monitor'), '--ros-args', '-p', f'scenario:={scenario}']
    for p in params:
        args += ['-p', p]
    mon = Proc(args, isolated_env())
    probe = Probe('coordinator')
    probe.collect(String, '/monitor/outcome', LATCHED)
    stats = probe.node.create_publisher(String, '/coordinator/stats', RELIABLE_DEEP)
    return mon, probe, stats, probe.msgs['/monitor/outcome']


def test_a_heartbeat_from_a_node_that_is_not_the_coordinator_keeps_nothing_alive():
    """Lock-step monitor, told to call the coordinator lost after 0.5 + 0.5 s of silence. The node that sent the
    statistics sends heartbeats (a search inside a tick): still running after 2.5 s. Then it stops and another node,
    which publishes no statistics, sends heartbeats: named in the monitor's log, ignored, and the outcome is
    controller_lost (before the check, its heartbeats kept the dead coordinator alive for as long as they came).
    """
    from std_msgs.msg import Header, String

    mon, coordinator, stats, outcomes = _monitor_and_coordinator(CONFIG / 'default.yaml', 'lockstep:=true',
                                                                 'controller_timeout_s:=0.5', 'controller_lost_s:=0.5')
    intruder = None
    try:
        beat = coordinator.node.create_publisher(Header, '/coordinator/heartbeat', 10)
        assert coordinator.wait(lambda: stats.get_subscription_count() > 0 and beat.get_subscription_count() > 0,
                                timeout=60), mon.output
        t_ns = time.time_ns()                       # the monitor runs on system time here: ROS time moves on
        stats.publish(String(data=json.dumps({'t_ns': t_ns, 'verified': True})))

        def beats(pub, seconds, until=None):
            end = time.monotonic() + seconds
            stop = until or (lambda: outcomes and outcomes[-1].data == 'controller_lost')
            while time.monotonic() < end and not stop():
                pub.publish(Header())
                time.sleep(0.1)
        beats(beat, 2.5)
        assert [m.data for m in outcomes] == ['running'], mon.output
        intruder = Probe('intruder')
        foreign_beat = intruder.node.create_publisher(Header, '/coordinator/heartbeat', 10)
        beats(beat, 60.0, until=lambda: foreign_beat.get_subscription_count() > 0)   # the coordinator dies once it is up
        assert foreign_beat.get_subscription_count() > 0, mon.output
        beats(foreign_beat, 8.0)
        assert outcomes[-1].data == 'controller_lost', mon.output
        named = 'published by /intruder, which does not publish coordinator/stats'
        beats(foreign_beat, 8.0, until=lambda: named in mon.output)      # named once discovery knows its node
        assert named in mon.output and '_NODE_NAME_UNKNOWN_' not in mon.output, mon.output
    finally:
        coordinator.close()
        if intruder is not None:
            intruder.close()
        mon.stop()


RACE = textwrap.dedent("""
    import sys
    import rclpy
    from std_msgs.msg import Header
    from drone_density_ros.nodes.common import run_node

    def make():
        node = rclpy.create_node('racer')
        pub = node.create_publisher(Header, 'x', 10)

        def tick():
            if sys.argv[1] == 'shutdown':
                rclpy.shutdown()                 # what a SIGINT does while a tick is publishing its commands
            else:
                raise RuntimeError('a real fault in a callback')
            pub.publish(Header())
        node.create_timer(0.05, tick)
        return node
    sys.exit(run_node(make, argv=['racer']))
""")


@pytest.mark.parametrize('case, code', [('shutdown', 0), ('fault', 1)])
def test_a_publish_that_meets_the_shutdown_ends_the_node_cleanly_a_fault_does_not(case, code):
    """A lock-step coordinator stopped by SIGINT while it published a tick's commands exited 1 with rcl's "publisher's
    context is invalid" (test_killed_drone..., 2026-12-24); that is the shutdown, not a fault. A callback's own error
    still ends the node with a traceback and a non-zero status."""
    res = subprocess.run([sys.executable, '-c', RACE, case], env=isolated_env(), capture_output=True, text=True,
                         timeout=60)
    assert (res.returncode != 0) == bool(code), res.stderr[-2000:]
    assert ('Traceback' in res.stderr) == bool(code), res.stderr[-2000:]


def test_clock_holds_at_zero_until_its_start_signal():
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Empty

    from drone_density_ros.nodes.common import LATCHED
    env = isolated_env()
    clock = Proc([exe('sim_clock'), '--ros-args', '-p', 'mode:=realtime', '-p', 'start_topic:=/go'], env)
    probe = Probe('start_probe')
    try:
        probe.collect(Clock, '/clock')
        assert probe.wait(lambda: len(probe.msgs['/clock']) > 20, timeout=60), clock.output
        time.sleep(1.0)
        assert all(m.clock.sec == 0 and m.clock.nanosec == 0 for m in probe.msgs['/clock'])
        go = probe.node.create_publisher(Empty, '/go', LATCHED)
        go.publish(Empty())
        assert probe.wait(lambda: probe.msgs['/clock'][-1].clock.nanosec > 0 or probe.msgs['/clock'][-1].clock.sec > 0,
                          timeout=30), clock.output
        assert 'clock started' in clock.output
    finally:
        probe.close()
        clock.stop()


def test_a_long_tick_is_not_charged_to_the_drones_that_wait_for_its_commands():
    """Lock-step clock, drones declared missing after 0.5 s of silence. The coordinator's tick takes 1.5 s (a search
    inside it); its drone answers 0.3 s after the commands. The drone is not missing and the clock advances. (Before:
    the wait counted from the clock's last advance, so after any tick longer than the timeout every drone was dropped
    before it could answer -- in the composed graph the whole run then hung, 2026-12-24.)"""
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Header, String

    from drone_density_ros.nodes.common import LATCHED, RELIABLE, base_frame, fill_odom, ns_to_stamp
    env = isolated_env()
    clock = Proc([exe('sim_clock'), '--ros-args', '-p', 'mode:=lockstep', '-p', 'num_drones:=1', '-p', 'control_dt:=0.1',
                  '-p', 'lockstep_timeout_s:=0.5', '-p', 'heartbeat_s:=0.05'], env)
    probe = Probe('lockstep_probe')
    try:
        probe.collect(Clock, '/clock')
        probe.collect(String, '/sim_clock/missing', LATCHED)
        tick = probe.node.create_publisher(Header, '/coordinator/tick', RELIABLE)
        odom = probe.node.create_publisher(Odometry, '/drone_0/odom', RELIABLE)
        assert probe.wait(lambda: tick.get_subscription_count() and odom.get_subscription_count()
                          and probe.msgs['/clock'], timeout=60), clock.output

        def now_ns():
            m = probe.msgs['/clock'][-1].clock
            return m.sec * 10 ** 9 + m.nanosec

        def step(t_ns, search_s, answer_s):
            time.sleep(search_s)                                   # the coordinator computes the tick of t_ns
            tick.publish(Header(stamp=ns_to_stamp(t_ns), frame_id='world'))
            time.sleep(answer_s)                                   # the drone steps on its commands
            odom.publish(fill_odom(Odometry(), np.zeros(6), ns_to_stamp(t_ns + 100_000_000), base_frame(0)))
            assert probe.wait(lambda: now_ns() == t_ns + 100_000_000, timeout=10), (now_ns(), clock.output)
        step(0, 0.0, 0.0)
        step(100_000_000, 1.5, 0.3)
        assert 'no longer waited for' not in clock.output, clock.output
        assert all(m.data == '[]' for m in probe.msgs['/sim_clock/missing']), [m.data for m in probe.msgs['/sim_clock/missing']]
    finally:
        probe.close()
        clock.stop()


def test_coordinator_answers_ros_args_and_params_file(tmp_path):
    env = isolated_env()
    c = Proc([exe('coordinator'), '--ros-args', '-p', f'scenario:={CONFIG / "default.yaml"}', '-p', 'horizon:=7'], env)
    try:
        assert c.wait_for('6 drones, box, H = 7', timeout=60), c.output
    finally:
        c.stop()
    params = tmp_path / 'coord.yaml'
    params.write_text(textwrap.dedent('''
        coordinator:
          ros__parameters:
            num_drones: 2
            radius: 1.0
            goals: [1.01, 1.01, 1.01, 3.99, 3.99, 3.99]
            domain_type: cube
            domain_side: 5.0
            solver: fast
            horizon: 4
    '''))
    c = Proc([exe('coordinator'), '--ros-args', '--params-file', str(params)], env)
    try:
        assert c.wait_for('2 drones, box, H = 4', timeout=60), c.output
        probe = Probe('goal_probe')
        from geometry_msgs.msg import PoseStamped

        from drone_density_ros.nodes.common import LATCHED
        probe.collect(PoseStamped, '/drone_1/goal', LATCHED)
        assert probe.wait(lambda: probe.msgs['/drone_1/goal'], timeout=20)
        g = probe.msgs['/drone_1/goal'][0]
        assert (g.pose.position.x, g.pose.position.y, g.header.frame_id) == (3.99, 3.99, 'world')
        probe.close()
    finally:
        c.stop()


def test_coordinator_topics_follow_its_namespace_and_remaps():
    """The central nodes' names are relative too: a coordinator in /fleet reads /fleet/drone_<i>/odom, publishes the goals
    under /fleet (one remapped) and its statistics as /fleet/coordinator/stats."""
    from geometry_msgs.msg import PoseStamped

    from drone_density_ros.nodes.common import LATCHED
    env = isolated_env()
    c = Proc([exe('coordinator'), '--ros-args', '-r', '__ns:=/fleet', '-r', 'drone_1/goal:=drone_1/target',
              '-p', f'scenario:={CONFIG / "paper_cube5_n2.yaml"}'], env)
    probe = Probe('fleet_probe')
    try:
        probe.collect(PoseStamped, '/fleet/drone_0/goal', LATCHED)
        probe.collect(PoseStamped, '/fleet/drone_1/target', LATCHED)
        assert probe.wait(lambda: probe.msgs['/fleet/drone_0/goal'] and probe.msgs['/fleet/drone_1/target'], timeout=60), \
            c.output
        node = probe.node
        assert node.count_subscribers('/fleet/drone_0/odom') == 1 and node.count_subscribers('/drone_0/odom') == 0
        assert node.count_publishers('/fleet/drone_1/cmd_accel') == 1 and node.count_publishers('/fleet/coordinator/stats') == 1
        assert node.count_publishers('/fleet/drone_1/goal') == 0
    finally:
        probe.close()
        c.stop()


@pytest.mark.parametrize('arg,name', [('horizon:=500', "'horizon'"), ('stale_timeout_s:=-1.0', "'stale_timeout_s'"),
                                      ('solver:=magic', "'solver'")])
def test_out_of_range_parameter_is_refused_by_name(arg, name):
    env = isolated_env()
    out = subprocess.run([exe('coordinator'), '--ros-args', '-p', f'scenario:={CONFIG / "default.yaml"}', '-p', arg],
                         env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out.stdout + out.stderr
    assert name in out.stderr and 'Traceback' not in out.stderr


@pytest.mark.parametrize('physics_dt,control_dt', [(0.03, 0.1), (1 / 30, 0.1), (0.1, 0.25)])
def test_drone_sim_refuses_a_physics_step_that_does_not_divide_the_control_period(physics_dt, control_dt):
    """Commands take effect on the control grid (integer ns), which must be a point of the physics grid."""
    args = ['-p', f'physics_dt:={physics_dt!r}', '-p', f'control_dt:={control_dt!r}']
    out = subprocess.run([exe('drone_sim'), '--ros-args', *args], env=isolated_env(), capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out.stdout + out.stderr
    assert f"parameter 'physics_dt' = {physics_dt:g}: must divide control_dt = {control_dt:g} s in whole nanoseconds" \
        in out.stderr and 'Traceback' not in out.stderr


def watched_drone_sim(ros_args, probe_name, odom_topic):
    """A drone_sim process started with these ``--ros-args``, and a probe collecting odometry on ``odom_topic``."""
    from nav_msgs.msg import Odometry

    from drone_density_ros.nodes.common import RELIABLE
    sim = Proc([exe('drone_sim'), '--ros-args', *ros_args, '-p', 'start:=[1.0,2.0,3.0]', '-p', 'physics_dt:=0.05'],
               isolated_env())
    probe = Probe(probe_name)
    probe.collect(Odometry, odom_topic, RELIABLE)
    return sim, probe


def test_drone_sim_ignores_and_counts_bad_commands():
    sim, probe = watched_drone_sim(['-r', '__ns:=/drone_0', '-p', 'drone_id:=0', '-p', 'cmd_timeout_s:=5.0'], 'cmd_probe',
                                   '/drone_0/odom')
    try:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import AccelStamped

        from drone_density_ros.nodes.common import RELIABLE
        probe.collect(DiagnosticArray, '/diagnostics')
        assert probe.wait(lambda: len(probe.msgs['/drone_0/odom']) > 3, timeout=60), sim.output
        pub = probe.node.create_publisher(AccelStamped, '/drone_0/cmd_accel', RELIABLE)
        probe.wait(lambda: pub.get_subscription_count() > 0, timeout=20)
        for frame, value in (('world', float('nan')), ('map', 1.0), ('world', float('inf'))):
            m = AccelStamped()
            m.header.frame_id = frame
            m.header.stamp = probe.node.get_clock().now().to_msg()
            m.accel.linear.x = value
            pub.publish(m)

        def rejected():
            for arr in probe.msgs['/diagnostics']:
                for st in arr.status:
                    kv = {v.key: v.value for v in st.values}
                    if st.name == 'drone_0/sim' and kv.get('rejected_commands') == '3':
                        return True
            return False
        assert probe.wait(rejected, timeout=20), sim.output
        last = probe.msgs['/drone_0/odom'][-1]
        assert (last.pose.pose.position.x, last.pose.pose.position.y, last.pose.pose.position.z) == (1.0, 2.0, 3.0)
        assert last.twist.twist.linear.x == 0.0
        assert 'ignored command' in sim.output
    finally:
        probe.close()
        sim.stop()


def test_drone_sim_topics_follow_its_namespace_and_remaps():
    """Relative names: in namespace /fleet/drone_3 with odom remapped, the odometry is on /fleet/drone_3/odometry and the
    commands are read from /fleet/drone_3/cmd_accel; the frames keep their drone_<i> names."""
    from nav_msgs.msg import Odometry

    from drone_density_ros.nodes.common import RELIABLE
    sim, probe = watched_drone_sim(['-r', '__ns:=/fleet/drone_3', '-r', 'odom:=odometry', '-p', 'drone_id:=3'],
                                   'namespace_probe', '/fleet/drone_3/odometry')
    try:
        probe.collect(Odometry, '/drone_3/odom', RELIABLE)
        assert probe.wait(lambda: len(probe.msgs['/fleet/drone_3/odometry']) > 3, timeout=60), sim.output
        m = probe.msgs['/fleet/drone_3/odometry'][-1]
        assert (m.header.frame_id, m.child_frame_id) == ('world', 'drone_3/base_link')
        assert m.pose.pose.position.z == 3.0
        assert probe.node.count_subscribers('/fleet/drone_3/cmd_accel') == 1
        assert probe.node.count_subscribers('/fleet/drone_3/cmd_plan') == 1
        assert probe.node.count_publishers('/fleet/drone_3/odom') == 0 and not probe.msgs['/drone_3/odom']
        assert 'odometry on /fleet/drone_3/odometry' in sim.output
    finally:
        probe.close()
        sim.stop()


def test_killed_drone_is_reported_within_a_second_and_the_others_stay_separated(tmp_path):
    from std_msgs.msg import String

    from drone_density_ros.nodes.bringup import ProcessGraph
    from drone_density_ros.nodes.graph import GraphOptions, graph_spec
    env = isolated_env()
    scenario = CONFIG / 'paper_cube5_n4.yaml'
    sc = load_scenario(scenario)
    os.environ.update({k: env[k] for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')})
    graph = ProcessGraph(graph_spec(str(scenario), sc, GraphOptions(clock='lockstep')).nodes, tmp_path)
    probe = Probe('fault_probe', use_sim_time=True)
    try:
        probe.collect(String, '/coordinator/stats', 200)
        probe.collect(String, '/monitor/summary', 200)
        from nav_msgs.msg import Odometry

        from drone_density_ros.nodes.common import RELIABLE
        probe.collect(Odometry, '/drone_0/odom', RELIABLE)       # the clock starts once the listeners are there

        def stats():
            return [json.loads(m.data) for m in probe.msgs['/coordinator/stats']]
        assert probe.wait(lambda: len(stats()) >= 20 and probe.msgs['/monitor/summary'], timeout=120), (
            (tmp_path / 'coordinator.log').read_text(), (tmp_path / 'monitor.log').read_text())
        victim = graph.procs['drone_2/drone_sim']
        victim.kill()
        victim.wait()
        t_kill = stats()[-1]['t']
        assert probe.wait(lambda: any(2 in s['stale'] for s in stats()), timeout=60)
        first_stale = min(s['t'] for s in stats() if 2 in s['stale'])
        assert first_stale - t_kill <= 1.0 + 1e-6, (t_kill, first_stale)

        def monitor_reports():
            return [json.loads(m.data) for m in probe.msgs['/monitor/summary'] if 2 in json.loads(m.data)['stale']]
        assert probe.wait(lambda: monitor_reports(), timeout=30), json.dumps(
            [len(probe.msgs['/monitor/summary'])] + [(json.loads(m.data)['t_ns'], json.loads(m.data)['stale'])
                                                     for m in probe.msgs['/monitor/summary'][-5:]])
        assert min(s['t'] for s in monitor_reports()) - t_kill <= 1.0 + 1e-6
        # Let the others fly on around the frozen drone for 3 s of ROS time.
        assert probe.wait(lambda: stats()[-1]['t'] >= first_stale + 3.0, timeout=120)
        last = json.loads(probe.msgs['/monitor/summary'][-1].data)
        assert last['violations'] == 0, last['violation_events']
        # Until the kill every tick is certified. After it the others plan around a drone that stopped where it was
        # last seen, not along the plan they were certified against: a neighbour already inside its stopping
        # distance of that point may have no certified plan; it then brakes (the fallback), never anything else.
        assert all(s['verified'] for s in stats() if s['t'] < t_kill)
        after = [s for s in stats() if not s['verified']]
        assert all(s['fallback'] == 'brake' and s['stale'] == [2] for s in after), json.dumps(after[:3])
    finally:
        probe.close()
        codes = graph.stop()
    assert all(code in (0, -2, -9) for code in codes.values()), sorted(codes.items())


def test_malformed_scenario_stops_bring_up_before_any_node(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('domain: {type: cube, side: 5}\nv_max: 2.5\nu_max: 3\ndrones: {count: 3, radius: -1}\n')
    out = tmp_path / 'run'
    res = subprocess.run([exe('swarm'), str(bad), '--out', str(out)], env=isolated_env(), capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2
    assert 'drones.radius: must be positive' in res.stderr and 'Traceback' not in res.stderr
    assert not out.exists()


def test_every_node_answers_help():
    for name in ('drone_sim', 'coordinator', 'monitor', 'sim_clock', 'swarm'):
        res = subprocess.run([exe(name), '--help'], capture_output=True, text=True, timeout=60)
        assert res.returncode == 0 and 'usage' in res.stdout, name


def test_input_plan_message_round_trip_and_bad_plans():
    """cmd_plan as trajectory_msgs/MultiDOFJointTrajectory: inputs and stamps survive (integer nanoseconds, exact at the
    wall-clock epoch); bad plans name the problem."""
    from drone_density_ros.nodes.common import input_plan_from_msg, input_plan_msg

    u = np.array([[0.5, -1.0, 2.0], [0.0, 0.0, -3.0], [1e-3, 2e-3, 3e-3]])
    msg = input_plan_msg(12_300_000_000, u, 100_000_000, 'drone_3/base_link')
    assert msg.joint_names == ['drone_3/base_link'] and msg.header.frame_id == 'world'
    t, back, step = input_plan_from_msg(msg)
    assert (t, step) == (12_300_000_000, 100_000_000) and np.array_equal(back, u)
    epoch = 1_800_000_000_700_000_001                                       # 1 ns off the grid, at 1.8e9 s
    assert input_plan_from_msg(input_plan_msg(epoch, u, 33_333_333, 'x'))[::2] == (epoch, 33_333_333)
    bad = input_plan_msg(1_000_000_000, u, 100_000_000, 'drone_3/base_link')
    bad.header.frame_id = 'map'
    with pytest.raises(ValueError, match="frame 'map'"):
        input_plan_from_msg(bad)
    bad = input_plan_msg(1_000_000_000, u, 100_000_000, 'drone_3/base_link')
    bad.points[1].accelerations[0].linear.x = float('nan')
    with pytest.raises(ValueError, match='non-finite'):
        input_plan_from_msg(bad)
    bad = input_plan_msg(1_000_000_000, u, 100_000_000, 'drone_3/base_link')
    bad.points[2].time_from_start.nanosec = 150_000_000
    with pytest.raises(ValueError, match='evenly spaced'):
        input_plan_from_msg(bad)
    bad = input_plan_msg(1_000_000_000, u, 100_000_000, 'drone_3/base_link')
    bad.points[2].time_from_start.nanosec = 200_000_001                    # evenly spaced means to the nanosecond
    with pytest.raises(ValueError, match='evenly spaced'):
        input_plan_from_msg(bad)
    with pytest.raises(ValueError, match='no points'):
        input_plan_from_msg(input_plan_msg(1_000_000_000, np.zeros((0, 3)), 100_000_000, 'x'))


def test_diagnostics_rate_is_once_per_period_and_at_once_on_a_change():
    from drone_density_ros.nodes.common import DiagnosticsRate
    rate = DiagnosticsRate(1.0)
    seen = [(t, key, rate.due(t, key)) for t, key in
            [(0.0, 'ok'), (0.1, 'ok'), (0.9, 'ok'), (1.0, 'ok'), (1.3, 'stale 2'), (1.4, 'stale 2'), (2.3, 'stale 2'),
             (2.4, 'ok'), (0.5, 'ok')]]
    assert [t for t, _, due in seen if due] == [0.0, 1.0, 1.3, 2.3, 2.4, 0.5]   # 0.5: the clock went back


def test_replay_republishes_recorded_topics_relative_to_its_namespace():
    from drone_density_ros.nodes.replay import republished_name

    assert [republished_name(t) for t in ('/drone_0/odom', '/coordinator/stats', '/run2/monitor/summary')] == \
        ['drone_0/odom', 'coordinator/stats', 'run2/monitor/summary']
    assert [republished_name(t) for t in ('/tf', '/tf_static', '/diagnostics')] == ['/tf', '/tf_static', '/diagnostics']


def test_a_clock_that_stands_still_at_the_last_tick_ends_the_run_as_clock_stopped():
    """Lock-step monitor on ROS time, clock_stopped_s 1.5 s. A probe plays clock and coordinator: ticks with the
    clock moving on for 3 s (running), then the clock keeps repeating the last tick's time, as sim_clock's heartbeat
    does while it waits for drones that never answer (the composed lock-step graph once hung so, 2026-12-24): the
    controller owes nothing, so it is no missing controller, but within seconds the outcome is clock_stopped, with
    the reason in the log (before: running for ever)."""
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    from drone_density_ros.nodes.common import ns_to_stamp
    mon, probe, stats, outcomes = _monitor_and_coordinator(CONFIG / 'default.yaml', 'lockstep:=true', 'use_sim_time:=true',
                                                           'clock_stopped_s:=1.5', 'finite_packing:=false')
    try:
        clock = probe.node.create_publisher(Clock, '/clock', 10)
        assert probe.wait(lambda: stats.get_subscription_count() > 0 and clock.get_subscription_count() > 0,
                          timeout=60), mon.output
        t_ns = 0
        end = time.monotonic() + 3.0
        while time.monotonic() < end:              # a tick every 0.1 s of wall time, the clock moving on
            t_ns += 100_000_000
            clock.publish(Clock(clock=ns_to_stamp(t_ns)))
            time.sleep(0.02)
            stats.publish(String(data=json.dumps({'t_ns': t_ns, 'verified': True})))
            time.sleep(0.08)
        assert [m.data for m in outcomes] == ['running'], mon.output
        t_stop = time.monotonic()
        while time.monotonic() < t_stop + 10.0 and outcomes[-1].data == 'running':
            clock.publish(Clock(clock=ns_to_stamp(t_ns)))         # the heartbeat of a clock that waits
            time.sleep(0.1)
        assert outcomes[-1].data == 'clock_stopped', mon.output
        assert 1.4 < time.monotonic() - t_stop < 4.0
        assert f'clock stopped: ROS time has stood at t = {t_ns / 1e9:.2f} s' in mon.output
        assert 'coordinator missing' not in mon.output
    finally:
        probe.close()
        mon.stop()


def _play_tick(clock_pub, odom, stats, t_ns, stamp_ns=None, positions=None, velocities=None):
    """A probe's control period: /clock at t_ns [ns]; when ``stamp_ns`` is given, every drone's odometry (publishers
    ``odom``) stamped ``stamp_ns`` at ``positions`` (N, 3) [m] with ``velocities`` (N, 3) [m/s] (default at rest);
    then the coordinator's statistics of t_ns; 0.1 s of wall time in all."""
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    from drone_density_ros.nodes.common import ns_to_stamp
    clock_pub.publish(Clock(clock=ns_to_stamp(t_ns)))
    if stamp_ns is not None:
        for i, pub in enumerate(odom):
            m = Odometry()
            m.header.stamp, m.header.frame_id, m.child_frame_id = ns_to_stamp(stamp_ns), 'world', f'drone_{i}/base_link'
            m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z = (float(c) for c in positions[i])
            if velocities is not None:
                m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z = (float(c) for c in velocities[i])
            m.pose.pose.orientation.w = 1.0
            pub.publish(m)
    time.sleep(0.02)
    stats.publish(String(data=json.dumps({'t_ns': t_ns, 'verified': True})))
    time.sleep(0.08)


@pytest.mark.parametrize('clock', ['lockstep', 'realtime'])
def test_a_run_whose_drones_all_fall_silent_ends_as_drones_lost(clock):
    """A monitor on ROS time and a probe playing clock, coordinator and both drones of paper_cube5_n2: ticks with
    odometry for 1.5 s (running); then no drone reports any more -- in lock-step the clock declares both missing,
    in real time their odometry stops while the clock moves on (drones_lost_s 1 s). The outcome is drones_lost, not a
    deadlock or a time limit (before: in lock-step the monitor, with no drone left to evaluate, decided nothing)."""
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    from drone_density_ros.nodes.common import LATCHED, RELIABLE
    sc = load_scenario(CONFIG / 'paper_cube5_n2.yaml')
    mon, probe, stats, outcomes = _monitor_and_coordinator(CONFIG / 'paper_cube5_n2.yaml',
                                                           f'lockstep:={str(clock == "lockstep").lower()}',
                                                           'use_sim_time:=true', 'drones_lost_s:=1.0',
                                                           'finite_packing:=false')
    try:
        clock_pub = probe.node.create_publisher(Clock, '/clock', 10)
        missing = probe.node.create_publisher(String, '/sim_clock/missing', LATCHED)
        odom = [probe.node.create_publisher(Odometry, f'/drone_{i}/odom', RELIABLE) for i in range(sc.n)]
        assert probe.wait(lambda: all(p.get_subscription_count() > 0 for p in [stats, clock_pub, missing, *odom]),
                          timeout=60), mon.output

        def tick(t_ns, with_odometry):
            _play_tick(clock_pub, odom, stats, t_ns, t_ns if with_odometry else None, sc.starts)
        t_ns = 0
        for _ in range(15):
            t_ns += 100_000_000
            tick(t_ns, True)
        assert [m.data for m in outcomes] == ['running'], mon.output
        if clock == 'lockstep':
            missing.publish(String(data=json.dumps(list(range(sc.n)))))
        t_silent = time.monotonic()
        while time.monotonic() < t_silent + 10.0 and outcomes[-1].data == 'running':
            t_ns += 100_000_000
            tick(t_ns, False)
        assert outcomes[-1].data == 'drones_lost', mon.output
        assert 'outcome drones_lost' in mon.output and 'deadlock' not in mon.output
        assert ('declared all 2 drones missing' if clock == 'lockstep' else 'no odometry from any drone for') in mon.output
    finally:
        probe.close()
        mon.stop()


def test_a_monitor_that_takes_its_odometry_late_is_no_lost_swarm():
    """Real time: a monitor that cannot keep up takes its reliable odometry queue late, so its newest stamp falls
    seconds behind ROS time while the drones still publish (the N = 25 composed graph at 50 Hz, 2026-12-25: 5 s behind
    after 12 s). Played by a probe: odometry arrives every tick but stamped 2.5 s in the past, with drones_lost_s
    1 s. The run goes on (before: drones_lost, a swarm that never fell silent), the monitor says it is behind; when
    the odometry then stops, the outcome is drones_lost."""
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock

    from drone_density_ros.nodes.common import RELIABLE
    sc = load_scenario(CONFIG / 'paper_cube5_n2.yaml')
    mon, probe, stats, outcomes = _monitor_and_coordinator(CONFIG / 'paper_cube5_n2.yaml', 'lockstep:=false',
                                                           'use_sim_time:=true', 'drones_lost_s:=1.0',
                                                           'finite_packing:=false')
    try:
        clock_pub = probe.node.create_publisher(Clock, '/clock', 10)
        odom = [probe.node.create_publisher(Odometry, f'/drone_{i}/odom', RELIABLE) for i in range(sc.n)]
        assert probe.wait(lambda: all(p.get_subscription_count() > 0 for p in [stats, clock_pub, *odom]),
                          timeout=60), mon.output

        def tick(t_ns, lag_ns=None):
            if lag_ns is None:
                return _play_tick(clock_pub, odom, stats, t_ns)
            stamp = max(0, t_ns - lag_ns)
            f = min(1.0, stamp / 20e9)                      # along the straight line to the goal in 20 s
            _play_tick(clock_pub, odom, stats, t_ns, stamp, sc.starts + f * (sc.goals - sc.starts),
                       (sc.goals - sc.starts) / 20.0)
        t_ns = 0
        for _ in range(15):
            t_ns += 100_000_000
            tick(t_ns, 0)
        for _ in range(40):                                 # 4 s of odometry taken 2.5 s late
            t_ns += 100_000_000
            tick(t_ns, 2_500_000_000)
        assert [m.data for m in outcomes] == ['running'], mon.output
        assert 'the monitor is behind: the newest odometry it has taken is' in mon.output
        t_silent = time.monotonic()
        while time.monotonic() < t_silent + 10.0 and outcomes[-1].data == 'running':
            t_ns += 100_000_000
            tick(t_ns)
        assert outcomes[-1].data == 'drones_lost', mon.output
        assert time.monotonic() - t_silent < 4.0
    finally:
        probe.close()
        mon.stop()


LOCKSTEP_COORDINATOR_AND_PROBE = textwrap.dedent('''
    import json, time, rclpy
    from geometry_msgs.msg import AccelStamped
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from drone_density_ros.core.scenario import load_scenario
    from drone_density_ros.nodes.common import RELIABLE, ns_to_stamp, stamp_to_ns
    from drone_density_ros.nodes.coordinator import Coordinator
    rclpy.init()
    path = 'config/paper_cube5_n2.yaml'
    sc = load_scenario(path)
    coord = Coordinator(parameter_overrides=[Parameter('scenario', value=path), Parameter('use_sim_time', value=True),
                                             Parameter('lockstep', value=True)])
    probe = rclpy.create_node('probe')
    clock = probe.create_publisher(Clock, '/clock', 10)
    odom = [probe.create_publisher(Odometry, f'/drone_{i}/odom', RELIABLE) for i in range(sc.n)]
    got = []                                        # the commands received: (drone, stamp [ns])
    for i in range(sc.n):
        probe.create_subscription(AccelStamped, f'/drone_{i}/cmd_accel',
                                  lambda m, i=i: got.append((i, stamp_to_ns(m.header.stamp))), RELIABLE)
    ex = SingleThreadedExecutor()
    ex.add_node(coord)
    ex.add_node(probe)
    while coord.count_subscribers('/drone_0/cmd_accel') < 1 or probe.count_subscribers('/drone_0/odom') < 1 \\
            or probe.count_subscribers('/clock') < 1:
        ex.spin_once(timeout_sec=0.05)
''')
"""A lock-step coordinator of the two-drone scenario in this process and a probe node with a /clock publisher
``clock``, odometry publishers ``odom`` and the commands it receives in ``got``, matched on one executor ``ex``."""


REPEATED_CLOCK = LOCKSTEP_COORDINATOR_AND_PROBE + textwrap.dedent('''
    t = 1_000_000_000
    for i, pub in enumerate(odom):                  # both drones at rest at their starts, stamped t
        m = Odometry()
        m.header.stamp, m.header.frame_id, m.child_frame_id = ns_to_stamp(t), 'world', f'drone_{i}/base_link'
        m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z = (float(v) for v in sc.starts[i])
        m.pose.pose.orientation.w = 1.0
        pub.publish(m)
    end = time.monotonic() + 20
    while coord.states[0] is None or coord.states[1] is None:
        ex.spin_once(timeout_sec=0.01)
    clock.publish(Clock(clock=ns_to_stamp(t)))
    while coord.last_tick_ns != t and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.01)
    clock.publish(Clock(clock=ns_to_stamp(t)))      # at once: the clock's heartbeat that came due during the tick
    for _ in range(20):
        ex.spin_once(timeout_sec=0.005)
    soon = len(got)
    time.sleep(0.15)
    clock.publish(Clock(clock=ns_to_stamp(t)))      # later: the clock still waits, maybe for a lost command
    for _ in range(40):
        ex.spin_once(timeout_sec=0.005)
    print(json.dumps({'ticked': coord.last_tick_ns == t, 'soon': soon, 'later': len(got)}), flush=True)
''')


def test_a_lockstep_clock_repeat_right_after_the_tick_resends_nothing_a_later_one_resends_the_tick():
    """Lock-step: the coordinator re-sends its last tick's commands when the clock repeats that time (lost-message
    insurance); a repeat that comes right after the commands went out (sim_clock's heartbeat, due during a long tick)
    made it re-send all of them (composed N = 100, 2026-12-24: 2.3 times a tick). A real coordinator in process, a
    probe playing clock and drones: the repeat at once sends nothing, the one 0.15 s later sends every command."""
    run = subprocess.run([sys.executable, '-c', REPEATED_CLOCK], env=isolated_env(), capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    got = json.loads(run.stdout.strip().splitlines()[-1])
    assert got == {'ticked': True, 'soon': 2, 'later': 4}, got


EARLY_TICK = LOCKSTEP_COORDINATOR_AND_PROBE + textwrap.dedent("""
    def state(i, t):                                # drone i at rest at its start, stamped t [ns]
        m = Odometry()
        m.header.stamp, m.header.frame_id, m.child_frame_id = ns_to_stamp(t), 'world', f'drone_{i}/base_link'
        m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z = (float(v) for v in sc.starts[i])
        m.pose.pose.orientation.w = 1.0
        odom[i].publish(m)

    def spin(seconds, until=lambda: False):
        end = time.monotonic() + seconds
        while time.monotonic() < end and not until():
            ex.spin_once(timeout_sec=0.01)

    t, dt = 1_000_000_000, 100_000_000
    for i in range(sc.n):
        state(i, t)
    spin(20, lambda: all(s is not None for s in coord.states))
    clock.publish(Clock(clock=ns_to_stamp(t)))      # the clock at t, and never further
    spin(20, lambda: coord.last_tick_ns == t)
    first = coord.last_tick_ns
    state(0, t + dt)                                # one drone's state of t + dt: the step is not complete
    spin(1.0)
    partial = coord.last_tick_ns
    state(1, t + dt)                                # both: the tick of t + dt, before any /clock of t + dt
    spin(20, lambda: coord.last_tick_ns == t + dt)
    spin(0.3)
    print(json.dumps({'first': first, 'partial': partial, 'early': coord.last_tick_ns, 'clock': coord.clock_ns,
                      'commands': sorted(got)}), flush=True)
""")


def test_a_lockstep_coordinator_plans_the_next_tick_once_every_state_of_it_is_in_before_the_clock_says_so():
    """Lock-step: once every drone's state of (k + 1) dt is in, the coordinator plans tick k + 1 at once -- the
    clock's own rule for advancing (core.timing.lockstep_step_complete) -- instead of a message hop later, when the
    clock's /clock of (k + 1) dt arrives; with one state missing it waits. A real coordinator in process, a probe
    playing clock (at t, never further) and drones: no tick on one state of t + dt, the tick of t + dt on both, its
    commands stamped t + dt, the node's clock still at t."""
    run = subprocess.run([sys.executable, '-c', EARLY_TICK], env=isolated_env(), capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    got = json.loads(run.stdout.strip().splitlines()[-1])
    t, dt = 1_000_000_000, 100_000_000
    assert (got['first'], got['partial'], got['early'], got['clock']) == (t, t, t + dt, t), got
    assert got['commands'] == [[0, t], [0, t + dt], [1, t], [1, t + dt]], got
