"""ROS hygiene: the coordinator, monitor and simulators with users' own nodes and tools (issue 15).

Process-level tests run real nodes over DDS and talk to them with plain rclpy publishers written
here (default QoS, standard message types, nothing of the package on the publishing side), as an
outside user would: goals from a volatile publisher, goals the controller cannot reach, foreign
and unstamped commands, no /clock, a killed coordinator, and the counts the summary reports.
The unit tests pin the core rules behind them (:mod:`drone_density_ros.core.goals`,
:mod:`~drone_density_ros.core.commands`, :class:`~drone_density_ros.core.metrics.ControllerWatch`).
"""

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import CONFIG
from drone_density_ros.core.commands import CommandGate
from drone_density_ros.core.goals import GoalsInForce
from drone_density_ros.core.metrics import OUTCOMES, ControllerWatch
from drone_density_ros.core.scenario import load_scenario
from drone_density_ros.core.timing import CommandTiming
from rostest_util import Probe, Proc, exe, isolated_env

N2 = CONFIG / 'paper_cube5_n2.yaml'
MS = 1_000_000


# -- the core rules ----------------------------------------------------------------------------------------

def test_one_goal_check_for_coordinator_and_monitor():
    sc = load_scenario(N2)
    goals = GoalsInForce.for_scenario(sc)
    sep, air = goals.separation_margin_m, goals.airspace_margin_m
    assert sep == pytest.approx(0.0230, abs=1e-4) and air == pytest.approx(0.00375)   # the controller's 'auto' margins
    other = goals.goals[1].copy()
    inward = (sc.domain.center - other) / np.linalg.norm(sc.domain.center - other)
    assert goals.offer(0, goals.goals[0].copy()).status == 'unchanged'
    for goal, frame, why in [((0.5, 2.5, 2.5), 'world', 'outside the airspace'),
                             ((1.0 + air - 1e-4, 2.5, 2.5), 'world', 'r_0 + airspace margin = 1.0037 m'),
                             (other, 'world', 'from the goal of drone 1 in force'),
                             (other + (2.0 + sep - 1e-4) * inward, 'world', 'separation margin = 2.0230 m'),
                             ((2.5, 2.5, float('nan')), 'world', 'not a finite position'),
                             ((2.5, 2.5, 2.5), 'map', "frame 'map'")]:
        decision = goals.offer(0, np.array(goal, float), frame)
        assert decision.status == 'refused' and why in decision.reason, (goal, decision)
    assert np.array_equal(goals.goals[1], other)
    edge = np.array([4.0 - air, 2.5, 3.0])                          # exactly the clearance the controller keeps
    assert goals.offer(0, edge).status == 'accepted' and np.array_equal(goals.goals[0], edge)
    assert 'from the goal of drone 0' in goals.offer(1, edge - [0.5, 0, 0]).reason      # against the new goal in force


@pytest.mark.parametrize('base_s', [0.0, 3_600.0, 1.8e9])
@pytest.mark.parametrize('lead_periods', [2, 3, 5])
def test_the_coordinators_stamps_pass_the_gate_in_sim_time_and_near_the_epoch(base_s, lead_periods):
    """Every command stamp core.timing makes (k dt_ns + lead_ns, integers) is on the grid as the drone checks it, to
    the nanosecond in sim time and near the wall-clock epoch alike."""
    timing = CommandTiming(0.1, command_lead_s=lead_periods * 0.1)
    gate = CommandGate(100 * MS, 3.0)
    k0 = int(base_s / 0.1)
    for k in range(k0, k0 + 2000):
        tick = timing.tick(k)
        assert gate.foreign(tick.effective_ns, np.array([[0.0, 3.0, 0.0]]), 0, tick.stamp_ns) is None, k
        gate.accept(tick.effective_ns, np.array([[0.0, 3.0, 0.0]]))
    tick = timing.tick(k0 + 2000)                             # exact everywhere: one nanosecond off is off the grid
    for off in (1, -1, 256):
        assert 'not on the control grid' in gate.foreign(tick.effective_ns + off, np.zeros((1, 3)), 0, tick.stamp_ns)


def test_the_gate_drops_what_the_coordinator_never_sends():
    gate = CommandGate(100 * MS, 3.0, max_ahead_ns=1_000 * MS)
    now, u = 5_000 * MS, np.array([[1.0, 0.0, 0.0]])
    plan = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    assert gate.malformed('map', u) == "frame 'map' (expected 'world')" and 'non-finite' in gate.malformed('world', u * np.nan)
    assert 'above the limit u_max = 3 m/s^2' in gate.foreign(5_200 * MS, np.array([[100.0, 0, 0]]), 0, now)
    assert gate.foreign(5_200 * MS, np.array([[3.0 * (1 + 1e-7), 0, 0]]), 0, now) is None     # check_plan's tolerance
    assert gate.foreign(0, u, 0, now) == 'unstamped (stamp 0)'
    assert 'not on the control grid' in gate.foreign(5_234_567_891, u, 0, now)
    assert 'ahead of the drone' in gate.foreign(6_100 * MS, u, 0, now)
    assert 'plan step 0.05 s' in gate.foreign(5_200 * MS, plan, 50 * MS, now)
    assert gate.foreign(5_200 * MS, plan, 100 * MS, now) is None
    gate.accept(5_200 * MS, plan)
    assert gate.foreign(5_200 * MS, u, 0, now) is None                       # the tick's cmd_accel beside its plan
    assert 'with another input' in gate.foreign(5_200 * MS, -u, 0, now)
    assert 'older than the last accepted' in gate.foreign(5_100 * MS, u, 0, now)
    assert gate.foreign(5_300 * MS, u, 0, now) is None
    gate.reset()                                                             # the clock jumped back
    assert gate.foreign(300 * MS, u, 0, 100 * MS) is None
    lock = CommandGate(100 * MS, 3.0, lockstep=True)                        # lock-step: limits only
    assert lock.foreign(0, u, 0, 0) is None and 'above the limit' in lock.foreign(0, u * 5, 0, 0)


def test_a_clock_standing_at_the_last_tick_is_measured_from_when_it_stopped():
    watch = ControllerWatch(0.1)
    watch.state(0.0, 0)
    assert watch.clock_stopped_for(5.0, 0) == 0.0 and 'clock_stopped' in OUTCOMES   # no statistics yet
    watch.heard(10.0, 1_000 * MS)
    watch.state(10.0, 1_000 * MS)                                 # the clock at the tick's time since 10.0 s
    watch.state(12.5, 1_000 * MS)
    assert watch.clock_stopped_for(12.5, 1_000 * MS) == pytest.approx(2.5)
    watch.state(13.0, 1_100 * MS)                                 # it moved on: nothing stopped
    assert watch.clock_stopped_for(13.0, 1_100 * MS) == 0.0
    watch.state(20.0, 1_100 * MS)                                 # stands past the tick: a tick owed (the controller's)
    assert watch.clock_stopped_for(20.0, 1_100 * MS) == 0.0
    watch.heard(21.0, 1_100 * MS)                                 # a long tick at 1.1 s (a search): from its end on
    assert watch.clock_stopped_for(24.0, 1_100 * MS) == pytest.approx(3.0)     # it is the clock that stands
    watch.heard(25.0, 1_200 * MS)         # lock-step: the tick of 1.2 s planned on the drones' states, before /clock
    watch.state(25.0, 1_100 * MS)         # of 1.2 s, which never comes: the clock stands one period behind
    assert watch.clock_stopped_for(27.0, 1_100 * MS) == pytest.approx(2.0)
    assert watch.state(27.0, 1_100 * MS) == 'ok'                  # and the controller owes nothing
    watch.heard(28.0, 1_300 * MS)                                 # two periods behind: not the coordinator's rule
    assert watch.clock_stopped_for(30.0, 1_100 * MS) == 0.0


def test_controller_watch_needs_wall_time_and_owed_ticks_or_a_stopped_clock():
    watch = ControllerWatch(0.1, timeout_s=1.0, lost_after_s=2.0)
    assert watch.state(0.0, 0) == 'waiting' and 'controller_lost' in OUTCOMES
    watch.heard(10.0, 1_000 * MS)                                 # the tick of t = 1.0 s
    assert watch.state(10.9, 1_900 * MS) == 'ok'                  # not yet 1 s of wall time
    assert watch.state(11.2, 1_300 * MS) == 'ok'                  # a slow clock: 3 ticks owed, still moving
    assert watch.state(11.3, 1_500 * MS) == 'missing'             # 1 s of wall time and 5 ticks owed
    assert watch.state(13.2, 3_000 * MS) == 'missing'
    assert watch.state(13.3, 3_100 * MS) == 'lost'                # missing 2 s longer
    watch.heard(20.0, 5_000 * MS)                                 # lock-step: the clock waits for a drone at 5.0 s
    assert watch.state(20.1, 5_000 * MS) == 'ok' and watch.state(23.0, 5_000 * MS) == 'ok'
    watch.heard(30.0, 6_000 * MS)                                 # lock-step: ticked 6.0 s, the clock moved to 6.1 s
    assert watch.state(30.1, 6_100 * MS) == 'ok' and watch.state(31.0, 6_100 * MS) == 'ok'
    assert watch.silence(31.2, 6_100 * MS) == (pytest.approx(1.2), pytest.approx(0.1), True)
    assert watch.state(31.2, 6_100 * MS) == 'missing'             # one tick owed and ROS time stopped: a fault
    watch.heard(31.5, 6_100 * MS)
    assert watch.state(31.6, 6_100 * MS) == 'ok'                  # statistics back: cleared
    assert watch.state(38.0, 6_200 * MS) == 'ok'                  # lock-step: ticked 6.1 s, the clock at 6.2 s ...
    assert watch.state(39.0, 6_200 * MS) == 'missing'             # ... stopped there for 1 s
    watch.alive(40.0)                                             # a heartbeat (a search in the tick): the silence
    assert watch.state(40.5, 6_200 * MS) == 'ok'                  # counts from it ...
    assert watch.silence(40.5, 6_200 * MS)[1] == pytest.approx(0.1)   # ... the tick still owed
    assert watch.state(41.1, 6_200 * MS) == 'missing'             # and without more heartbeats the fault returns


# -- real nodes over DDS -----------------------------------------------------------------------------------

def at_rest_scenario(path: Path) -> Path:
    """Two drones whose goals are their starts (the controller holds them still), far apart in [0,5]^3."""
    sc = load_scenario(N2).to_dict()
    sc['name'] = 'at_rest_n2'
    sc['drones'] = [{'radius': 1.0, 'start': p, 'goal': p} for p in ([1.5, 1.5, 1.5], [3.5, 3.5, 3.5])]
    sc['run']['time_limit_s'] = 600.0
    path.write_text(yaml.safe_dump(sc))
    return path


class Graph:
    """The real-time graph of a scenario (drones, coordinator, monitor, clock), each node its own process."""

    def __init__(self, scenario: Path, log_dir: Path):
        from drone_density_ros.nodes.bringup import ProcessGraph
        from drone_density_ros.nodes.graph import GraphOptions, graph_spec

        self.env = isolated_env()
        os.environ.update({k: self.env[k] for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')})
        self.log_dir = log_dir
        self.procs = ProcessGraph(graph_spec(str(scenario), load_scenario(scenario), GraphOptions(clock='realtime')).nodes,
                                  log_dir)

    def log(self, label: str) -> str:
        return (self.log_dir / f'{label.replace("/", "_")}.log').read_text()


def statuses(probe, name: str) -> list[dict]:
    """Every status ``name`` seen on /diagnostics: level, message and values."""
    return [{'level': int.from_bytes(st.level, 'little') if isinstance(st.level, bytes) else int(st.level),
             'message': st.message, **{kv.key: kv.value for kv in st.values}}
            for arr in list(probe.msgs['/diagnostics']) for st in arr.status if st.name == name]


@pytest.fixture(scope='module')
def graph(tmp_path_factory):
    """One real-time graph of two drones at rest, shared by the tests below in order (commands, then goals)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from std_msgs.msg import String

    tmp = tmp_path_factory.mktemp('hygiene')
    g = Graph(at_rest_scenario(tmp / 'at_rest.yaml'), tmp)
    probe = Probe('hygiene_probe', use_sim_time=True)
    for topic, kind in (('/coordinator/stats', String), ('/monitor/summary', String), ('/diagnostics', DiagnosticArray),
                        ('/drone_0/odom', Odometry)):
        probe.collect(kind, topic, 1000)
    g.probe = probe
    try:
        # the tests read the probe's latest odometry: wait for it too (it can match after the statistics)
        assert probe.wait(lambda: len(probe.msgs['/coordinator/stats']) >= 10 and probe.msgs['/monitor/summary']
                          and probe.msgs['/drone_0/odom'], timeout=120), g.log('coordinator')
        yield g
    finally:
        probe.close()
        g.procs.stop()


@pytest.mark.ros
def test_foreign_and_unstamped_commands_are_dropped_and_counted_apart_from_late_ones(graph):
    """A 100 m/s^2 command stamped now and an unstamped one, from a plain rclpy publisher: dropped (the drone stays at
    rest), counted as foreign_commands on its /diagnostics, not as late commands, and the coordinator keeps its lead."""
    from geometry_msgs.msg import AccelStamped

    probe = graph.probe
    pub = probe.node.create_publisher(AccelStamped, '/drone_0/cmd_accel', 10)
    assert probe.wait(lambda: pub.get_subscription_count() > 0, timeout=30)
    for stamp, ax in ((probe.node.get_clock().now().to_msg(), 100.0), (None, 1.0)):
        m = AccelStamped()
        m.header.frame_id = 'world'
        if stamp is not None:
            m.header.stamp = stamp
        m.accel.linear.x = ax
        pub.publish(m)
    t_sent = probe.msgs['/drone_0/odom'][-1].header.stamp.sec + probe.msgs['/drone_0/odom'][-1].header.stamp.nanosec * 1e-9

    def counted():
        return [s for s in statuses(probe, 'drone_0/sim') if s.get('foreign_commands') == '2']
    assert probe.wait(counted, timeout=30), graph.log('drone_0/drone_sim')
    report = counted()[-1]
    assert report['late_commands'] == '0' and report['rejected_commands'] == '0' and 'unstamped' in report['last_foreign']
    assert 'acceleration 100 m/s^2 above the limit u_max = 3 m/s^2' in graph.log('drone_0/drone_sim')
    # the motion: a second of odometry after the commands, still at rest where it started
    assert probe.wait(lambda: probe.msgs['/drone_0/odom'][-1].header.stamp.sec >= t_sent + 1.0, timeout=30)
    after = [m for m in probe.msgs['/drone_0/odom'] if m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 >= t_sent]
    assert max(abs(m.twist.twist.linear.x) for m in after) < 1e-3
    assert max(abs(m.pose.pose.position.x - 1.5) for m in after) < 1e-3
    # the coordinator's lead: still two periods, unless the drones counted genuinely late commands of the
    # coordinator's own stream (a loaded host, as on CI: 4 processes on 2 cores); the foreign ones are not late
    # (above), so the lead then grew by exactly the periods the drones' late counts explain
    stats = [json.loads(m.data) for m in probe.msgs['/coordinator/stats']]
    late_total = sum(int(statuses(probe, f'drone_{i}/sim')[-1]['late_commands']) for i in (0, 1))
    if late_total == 0:
        assert stats[-1]['command_lead_s'] == pytest.approx(0.2) and 'reached them late' not in graph.log('coordinator')
    else:
        assert 'reached them late' in graph.log('coordinator') and stats[-1]['command_lead_s'] <= 0.2 + 0.1 * late_total + 1e-9
    for node in ('coordinator', 'monitor', 'drone_0/drone_sim'):   # a clock that started late was waited for, then came
        log = graph.log(node)
        late = log.find('no /clock message')
        assert late < 0 or '/clock arrived' in log[late:], log


@pytest.mark.ros
def test_goals_from_volatile_publishers_are_obeyed_and_unreachable_ones_refused_by_both(graph):
    """A default-QoS (volatile) goal publisher reaches the coordinator and the monitor; a goal outside the airspace and
    one on the other drone's goal are refused by both with the reason (log and WARN on /diagnostics); a good one is
    flown to and is the goal the monitor reports."""
    from geometry_msgs.msg import PoseStamped

    probe = graph.probe
    pub = probe.node.create_publisher(PoseStamped, '/drone_0/goal', 10)
    assert probe.wait(lambda: pub.get_subscription_count() >= 2, timeout=30), pub.get_subscription_count()

    def send(x, y, z):
        m = PoseStamped()
        m.header.frame_id = 'world'
        m.pose.position.x, m.pose.position.y, m.pose.position.z = x, y, z
        m.pose.orientation.w = 1.0
        pub.publish(m)
    send(0.5, 2.5, 2.5)
    send(3.5, 3.5, 3.5)                                              # drone 1's goal in force
    for node in ('coordinator', 'monitor'):
        def refused(node=node):
            return {s['reason'] for s in statuses(probe, f'{node}/goals') if s['level'] == 1 and s['drone'] == '0'}
        assert probe.wait(lambda: len(refused()) == 2, timeout=30), (node, refused())
        log = graph.log(node)
        assert 'drone 0: goal [0.5, 2.5, 2.5] refused: outside the airspace: boundary clearance 0.5000 m' in log
        assert 'drone 0: goal [3.5, 3.5, 3.5] refused: 0.0000 m from the goal of drone 1 in force' in log
    send(1.5, 3.5, 1.5)
    assert probe.wait(lambda: 'drone 0: new goal [1.5, 3.5, 1.5]' in graph.log('coordinator'), timeout=30)

    def monitor_goal():
        return json.loads(probe.msgs['/monitor/summary'][-1].data)['goals'][0]
    assert probe.wait(lambda: monitor_goal() == [1.5, 3.5, 1.5], timeout=30), monitor_goal()
    assert probe.wait(lambda: probe.msgs['/drone_0/odom'][-1].pose.pose.position.y > 1.8, timeout=30)


@pytest.mark.ros
def test_without_a_clock_every_sim_time_node_says_so_within_seconds():
    """use_sim_time and no /clock publisher (the README's coordinator example on a wall-clock system): the
    coordinator, the monitor and a drone each warn after 2 s of wall time, in the log and on /diagnostics."""
    from diagnostic_msgs.msg import DiagnosticArray

    env = isolated_env()
    sim = ['-p', 'use_sim_time:=true']
    nodes = {'coordinator': (Proc([exe('coordinator'), '--ros-args', '-p', f'scenario:={N2}', *sim], env), '2 drones, box'),
             'monitor': (Proc([exe('monitor'), '--ros-args', '-p', f'scenario:={N2}', '-p', 'finite_packing:=false', *sim],
                              env), 'N = 2:'),
             'drone_0': (Proc([exe('drone_sim'), '--ros-args', '-r', '__ns:=/drone_0', '-p', f'scenario:={N2}', *sim], env),
                         'drone 0 at')}
    probe = Probe('clock_probe')
    try:
        probe.collect(DiagnosticArray, '/diagnostics', 100)
        for proc, started in nodes.values():
            assert proc.wait_for(started, timeout=60), proc.output
        t_started = time.monotonic()
        for name, (proc, _) in nodes.items():
            assert proc.wait_for('no /clock message arrived in 2 s of wall time', timeout=max(0.5, t_started + 3.0
                                                                                               - time.monotonic())), name
            assert 'use_sim_time:=false' in proc.output and 'sim_clock' in proc.output
        for name in ('coordinator/clock', 'monitor/clock', 'drone_0/clock'):
            assert probe.wait(lambda name=name: any(s['level'] == 1 for s in statuses(probe, name)), timeout=10), name
    finally:
        probe.close()
        for proc, _ in nodes.values():
            proc.stop()


def children(pid: int) -> dict[int, str]:
    """The processes whose parent is ``pid``: their command lines."""
    out = {}
    for d in Path('/proc').iterdir():
        if d.name.isdigit():
            try:
                stat = (d / 'stat').read_text()
                if int(stat.rsplit(')', 1)[1].split()[1]) == pid:
                    out[int(d.name)] = (d / 'cmdline').read_text().replace('\0', ' ')
            except (OSError, ValueError, IndexError):
                continue
    return out


def _node_pid_once_ticking(swarm, probe, executable: str) -> int:
    """The pid of the one node process of ``swarm`` whose command line holds ``executable`` (e.g. '/monitor '),
    once the monitor reports the coordinator ticking (``probe`` collects /diagnostics from then on)."""
    from diagnostic_msgs.msg import DiagnosticArray

    probe.collect(DiagnosticArray, '/diagnostics', 1000)
    assert probe.wait(lambda: any(s['state'] == 'ok' for s in statuses(probe, 'monitor/controller')), timeout=120)
    pids = [pid for pid, cmd in children(swarm.pid).items() if executable in cmd]
    assert len(pids) == 1, children(swarm.pid)
    return pids[0]


@pytest.mark.ros
@pytest.mark.parametrize('clock', ['realtime', 'lockstep'])
def test_a_killed_coordinator_is_reported_and_ends_the_run_as_controller_lost(tmp_path, clock):
    """SIGKILL the coordinator of a running swarm: the monitor reports ERROR monitor/controller within seconds and
    decides controller_lost (not a deadlock later), and the bring-up ends the run with it. In lock-step the clock
    stops one tick later (it waits for the coordinator): a stopped clock with a tick owed is the fault."""

    out = tmp_path / 'run'
    swarm = subprocess.Popen([exe('swarm'), str(N2), '--clock', clock, '--no-record', '--out', str(out)], env=isolated_env(),
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    probe = Probe('lost_probe')
    try:
        os.kill(_node_pid_once_ticking(swarm, probe, '/coordinator '), signal.SIGKILL)
        t_kill = time.monotonic()
        assert probe.wait(lambda: any(s['level'] == 2 for s in statuses(probe, 'monitor/controller')), timeout=30)
        assert time.monotonic() - t_kill < 5.0
        error = [s for s in statuses(probe, 'monitor/controller') if s['level'] == 2][0]
        assert 'no statistics from the coordinator for' in error['message'] and 's of wall time' in error['message']
        text, _ = swarm.communicate(timeout=120)
    finally:
        probe.close()
        if swarm.poll() is None:
            swarm.send_signal(signal.SIGINT)
            swarm.wait(timeout=30)
    summary = json.loads((out / 'summary.json').read_text())
    assert swarm.returncode == 1 and summary['outcome'] == 'controller_lost', text[-3000:]
    assert 'coordinator' in summary['error']
    monitor_log = (out / 'logs' / 'monitor.log').read_text()
    assert 'coordinator missing: no statistics from the coordinator' in monitor_log
    assert 'outcome controller_lost' in monitor_log and 'deadlock' not in monitor_log


def _swarm_with_a_node_stopped(tmp_path, executable: str, *args: str):
    """Run the two-drone lock-step swarm (``args`` added), SIGSTOP its one node process whose command line holds
    ``executable`` once the monitor reports the coordinator ticking, and let the swarm end by itself (killed after
    120 s): (its exit code, its output, its summary, the wall time [s] from the stop to its end, the /clock and
    /coordinator/stats messages a probe received meanwhile, by topic)."""
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    out = tmp_path / 'run'
    swarm = subprocess.Popen([exe('swarm'), str(N2), '--clock', 'lockstep', '--no-record', '--out', str(out), *args],
                             env=isolated_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    probe = Probe('stopping_probe')
    stopped = []
    try:
        probe.collect(String, '/coordinator/stats', 10000)
        probe.collect(Clock, '/clock', 10000)             # reliable, as sim_clock publishes it
        stopped = [_node_pid_once_ticking(swarm, probe, executable)]
        os.kill(stopped[0], signal.SIGSTOP)
        t_stop = time.monotonic()
        text, _ = swarm.communicate(timeout=120)
        waited = time.monotonic() - t_stop
        msgs = {topic: list(m) for topic, m in probe.msgs.items()}
    finally:
        probe.close()
        for pid in stopped:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if swarm.poll() is None:
            swarm.send_signal(signal.SIGINT)
            swarm.wait(timeout=30)
    return swarm.returncode, text, json.loads((out / 'summary.json').read_text()), waited, msgs


@pytest.mark.ros
def test_a_hung_monitor_ends_the_run_with_an_error_instead_of_never(tmp_path):
    """SIGSTOP the monitor of a running lock-step swarm: the coordinator and the clock tick on, the outcome can never
    be decided; the bring-up stops the run after --monitor-timeout (3 s) of wall time without a summary while ticks
    came, exit 1, the reason in the summary (before: the swarm ran for ever)."""
    code, text, summary, waited, _ = _swarm_with_a_node_stopped(tmp_path, '/monitor ', '--monitor-timeout', '3')
    assert code == 1, text[-3000:]
    assert 'the monitor has published no summary for 3 s of wall time while the coordinator published' in summary['error']
    assert summary['outcome'] == 'unknown' and waited < 60      # nobody decided one


@pytest.mark.ros
def test_a_hung_lockstep_clock_stops_the_swarm_and_ends_the_run_as_clock_stopped(tmp_path):
    """SIGSTOP the sim_clock of a running lock-step swarm (separate processes). The coordinator plans a tick as soon
    as the drones' states of it are in, before the clock's message of it, but never more than one step ahead of
    /clock, so the graph stops with the clock (before that bound the swarm flew on to 'reached' with every other
    node's ROS time frozen, and nobody noticed); the monitor decides clock_stopped once ROS time has stood one step
    behind the coordinator's last tick for clock_stopped_s (15 s), and the bring-up ends the run with it."""
    from drone_density_ros.nodes.common import stamp_to_ns

    code, text, summary, waited, msgs = _swarm_with_a_node_stopped(tmp_path, '/sim_clock ')
    assert code == 1 and summary['outcome'] == 'clock_stopped', text[-3000:]
    assert 14.0 < waited < 60.0, waited
    last_clock = max(stamp_to_ns(m.clock) for m in msgs['/clock'])
    last_tick = max(json.loads(m.data)['t_ns'] for m in msgs['/coordinator/stats'])
    assert last_clock <= last_tick <= last_clock + 100_000_000, (last_clock, last_tick)   # at most one step ahead
    assert 'clock stopped: ROS time has stood at t = ' in (tmp_path / 'run' / 'logs' / 'monitor.log').read_text()


@pytest.mark.ros
def test_a_lockstep_clock_waiting_for_a_killed_drone_is_no_missing_coordinator(tmp_path):
    """Lock-step, a drone killed: the clock stands still at the coordinator's last tick for the clock's 5 s before it
    declares the drone missing; the coordinator owes no tick meanwhile, so the monitor keeps it OK."""
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import String

    from drone_density_ros.nodes.bringup import ProcessGraph
    from drone_density_ros.nodes.graph import GraphOptions, graph_spec

    env = isolated_env()
    os.environ.update({k: env[k] for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')})
    graph = ProcessGraph(graph_spec(str(N2), load_scenario(N2), GraphOptions(clock='lockstep')).nodes, tmp_path)
    probe = Probe('waiting_probe', use_sim_time=True)
    try:
        probe.collect(DiagnosticArray, '/diagnostics', 1000)
        probe.collect(String, '/coordinator/stats', 1000)
        assert probe.wait(lambda: len(probe.msgs['/coordinator/stats']) >= 10, timeout=120)
        graph.procs['drone_1/drone_sim'].kill()
        graph.procs['drone_1/drone_sim'].wait()
        n_before = len(probe.msgs['/coordinator/stats'])
        assert probe.wait(lambda: len(probe.msgs['/coordinator/stats']) > n_before + 20, timeout=60)  # the clock went on
        assert not [s for s in statuses(probe, 'monitor/controller') if s['level'] != 0]
        assert 'missing' not in (tmp_path / 'monitor.log').read_text()
        assert 'drone 1: no state' in (tmp_path / 'sim_clock.log').read_text()
    finally:
        probe.close()
        graph.stop()


@pytest.mark.ros
def test_summary_counts_the_drones_clamps_from_their_diagnostics(tmp_path):
    """One drone slower than the controller plans (v_max 0.5 against 2.5 m/s): it clamps its speed, and the summary
    reports the clamps its /diagnostics counted (it used to say 0), with the command counts beside them."""
    import dataclasses

    from drone_density_ros.nodes.bringup import run_graph
    from drone_density_ros.nodes.graph import GraphOptions, graph_spec

    env = isolated_env()
    os.environ.update({k: env[k] for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')})
    sc = load_scenario(N2)
    data = sc.to_dict()
    data['run']['time_limit_s'] = 3.0
    (tmp_path / 'run.yaml').write_text(yaml.safe_dump(data))
    data['drones'] = [{'radius': 1.0, 'start': s.tolist(), 'goal': g.tolist()} for s, g in zip(sc.starts, sc.goals)]
    data['v_max'] = 0.5
    (tmp_path / 'slow.yaml').write_text(yaml.safe_dump(data))
    run_sc = load_scenario(tmp_path / 'run.yaml')
    spec = graph_spec(str(tmp_path / 'run.yaml'), run_sc, GraphOptions(clock='lockstep', supervisor=True))
    slow = dataclasses.replace(spec.nodes[0], parameters={**spec.nodes[0].parameters, 'scenario': str(tmp_path / 'slow.yaml')})
    spec = dataclasses.replace(spec, nodes=(slow,) + spec.nodes[1:])
    run = run_graph(spec, run_sc, composed=False, log_dir=tmp_path, startup_timeout_s=90.0)
    assert run.error is None, run.error
    result, extra = run.supervisor.result(run.wall_s, 1.0, run.run_wall_s)
    summary = {**result.summary(), **extra}
    reported = run.supervisor.drone_counts['drone_0/sim']
    assert summary['speed_clamps'] > 0 and summary['speed_clamps'] == reported['speed_clamps']
    assert summary['accel_clamps'] == reported['accel_clamps'] == 0
    assert (summary['foreign_commands'], summary['late_commands'], summary['rejected_commands']) == (0, 0, 0)
    assert summary['foreign_reasons'] == {}                        # drone -> why its last foreign command was dropped


def test_the_supervisor_measures_the_run_by_the_goals_in_force():
    """The monitor's summaries carry the goals in force; the bring-up's goal distances (final_goal_distance_max_m)
    use them from the time they were reported, not the scenario's original goals."""
    import rclpy
    from std_msgs.msg import String

    from drone_density_ros.nodes.supervisor import Supervisor

    sc = load_scenario(N2)
    new = sc.goals.copy()
    new[0] = [2.5, 2.5, 1.2]
    rclpy.init()
    sup = Supervisor(sc)
    try:
        for k in range(3):
            x = np.zeros((sc.n, 6))
            x[:, :3] = sc.starts if k < 2 else new                   # at the new goals in the end
            for i in range(sc.n):
                sup.odom[i][k * 100_000_000] = x[i]                      # stamps [ns]
            sup.stats.append({'tick': k, 't': k * 0.1, 't_start': 0.0, 'u0': np.zeros((sc.n, 3)).tolist(),
                              'solve_time_ms': 1.0, 'status': 'solved', 'fallback': None, 'iterations': 1, 'pairs_kept': 1})
        for t, goals, outcome in ((0.0, sc.goals, 'running'), (0.1, new, 'running'), (0.2, new, 'reached')):
            sup._on_summary(String(data=json.dumps({'t': t, 'goals': goals.tolist(), 'outcome': outcome})))
        result, _ = sup.result(1.0)
    finally:
        sup.node.destroy_node()
        rclpy.try_shutdown()
    assert np.allclose(result.goal_distance_m[0], np.linalg.norm(sc.starts - sc.goals, axis=1))
    assert np.allclose(result.goal_distance_m[1], np.linalg.norm(sc.starts - new, axis=1))
    assert result.summary()['final_goal_distance_max_m'] == 0.0


def test_the_supervisor_checks_between_ticks_only_where_no_period_was_skipped():
    """Between two tick states the supervisor reconstructs the motion over one control period. Across a skipped
    period (an overloaded coordinator) that motion is not the one flown: it invented a 0.7 mm violation in an
    N = 100 run (2026-12-24) whose sampled states were 7.7 and 9.1 mm clear. Here drone 1 comes at drone 0 at
    3 m/s and leaves at 3 m/s, 2.05 m from it at both samples: over one period the constant acceleration between
    them takes it 2.5 cm too close (a violation, found); the same samples 0.2 s apart are not judged.
    """
    import rclpy

    from drone_density_ros.nodes.supervisor import Supervisor

    sc = load_scenario(N2)
    need = float(sc.radii[0] + sc.radii[1])
    x0 = np.array([1.2, 2.5, 2.5, 0.0, 0.0, 0.0])
    near = 1.2 + need + 0.05
    rclpy.init()
    try:
        found = {}
        for gap_ns in (100_000_000, 200_000_000):
            sup = Supervisor(sc)
            try:
                for t, x1, v1 in ((0, near, -3.0), (gap_ns, near, 3.0), (gap_ns + 100_000_000, near + 0.3, 3.0)):
                    sup.odom[0][t] = x0
                    sup.odom[1][t] = np.array([x1, 2.5, 2.5, v1, 0.0, 0.0])
                for k, t in enumerate((0, gap_ns)):
                    sup.stats.append({'tick': k, 't_ns': t, 't_start_ns': 0, 'u0': np.zeros((sc.n, 3)).tolist(),
                                      'solve_time_ms': 1.0, 'status': 'solved', 'fallback': None, 'iterations': 1,
                                      'pairs_kept': 1})
                result, _ = sup.result(1.0)
            finally:
                sup.node.destroy_node()
            found[gap_ns] = result
    finally:
        rclpy.try_shutdown()
    one, skipped = found[100_000_000], found[200_000_000]
    assert len(one.violations) == 1 and one.violations[0][3] == pytest.approx(0.025, abs=1e-6), one.violations
    assert one.summary()['min_separation_margin_ct_m'] == pytest.approx(-0.025, abs=1e-6)
    assert skipped.violations == [] and np.isnan(skipped.margins.separation_ct_m[0]), skipped.margins.separation_ct_m
    assert skipped.summary()['min_separation_margin_m'] == pytest.approx(0.05, abs=1e-9)     # the samples are judged
