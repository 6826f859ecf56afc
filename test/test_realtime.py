"""Process-level tests of the graph on a real-time clock: certified plans under overload, complete recordings."""

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rostest_util import exe, isolated_env

from drone_density_ros.core.safety import SEPARATION_TOL_M
from drone_density_ros.core.scenario import load_scenario
from rostest_util import Probe, Proc

pytestmark = pytest.mark.wallclock      # run alone, after the rest (setup.cfg, Makefile)


CONFIG = Path(__file__).resolve().parents[1] / 'config'


def _swarm(args, env, timeout=300):
    run = subprocess.run([exe('swarm'), *args], env=env, capture_output=True, text=True, timeout=timeout)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return run


def test_overloaded_real_time_graph_follows_certified_plans_and_stays_separated(tmp_path):
    """Seven drones at four times real time on two cores: the coordinator cannot keep up (ticks late, skipped or
    withheld); every drone carries on along the last certified plan it got, and no pair comes closer than r_k + r_l
    at any tick. (The guarantee needs commands delivered before they are due: drones count the ones that were not.
    Measured 2026-12-13 with the controller of that evening: 2x now keeps up, 4x gives 74 % of ticks on time, 3
    withheld, 0 late commands.)
    """
    env = isolated_env()
    out = tmp_path / 'run'
    _swarm([str(CONFIG / 'paper_cube5_n7.yaml'), '--clock', 'realtime', '--rate', '4', '--odom-rate', '10', '--no-record',
            '--time-limit', '10', '--out', str(out)], env)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['ticks_on_time_fraction'] < 0.9 or summary['late_ticks'] > 0, summary   # the overload happened
    assert summary['violations'] == 0 and summary['bounds_live']['violations'] == 0, summary
    assert summary['min_separation_margin_m'] >= -SEPARATION_TOL_M


def test_recording_holds_every_odometry_message_published(tmp_path):
    """Composed real-time graph with the recorder: per drone, the bag holds exactly the odometry messages the
    simulator published (the initial state included), read back with the mcap library.
    """
    env = isolated_env()
    out = tmp_path / 'run'
    sc = load_scenario(CONFIG / 'paper_cube5_n4.yaml')
    _swarm([str(CONFIG / 'paper_cube5_n4.yaml'), '--composed', '--clock', 'realtime', '--odom-rate', '50',
            '--time-limit', '3', '--out', str(out)], env)
    summary = json.loads((out / 'summary.json').read_text())
    published = summary['odom_published']
    assert sorted(published) == [f'/drone_{i}/odom' for i in range(sc.n)]
    counts = {}
    stamps = {}
    with open(out / 'bag' / 'bag_0.mcap', 'rb') as f:
        for _, channel, message in make_reader(f).iter_messages(topics=list(published)):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            stamps.setdefault(channel.topic, []).append(message.log_time)
    assert counts == published, (counts, published)
    assert all(n >= 3 * 50 for n in published.values())           # 50 Hz over at least 3 s of ROS time
    assert all(np.all(np.diff(s) >= 0) for s in stamps.values())


def test_drones_and_coordinator_on_the_wall_clock_reach_the_goals_with_every_stamp_on_the_grid():
    """use_sim_time false: ROS time is the system clock, about 1.8e9 s, where float seconds resolve only 240 ns (the case
    float stamps got wrong: grid lookups returning the previous input, predictions off by up to a metre). Two real
    drone_sim processes and the coordinator reach the goals of paper_cube5_n2; every odometry stamp, command stamp and
    tick lies exactly on the 0.1 s grid in integer nanoseconds, commands take effect exactly the lead after their tick,
    and no drone saw a late or foreign command.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import AccelStamped
    from nav_msgs.msg import Odometry
    from std_msgs.msg import String

    from trajectory_msgs.msg import MultiDOFJointTrajectory

    from drone_density_ros.nodes.common import RELIABLE, drone_sim_counters, plan_states_from_msg, stamp_to_ns

    path = CONFIG / 'paper_cube5_n2.yaml'
    sc = load_scenario(path)
    env = isolated_env()
    wall = ['-p', 'use_sim_time:=false']
    procs = [Proc([exe('drone_sim'), '--ros-args', '-r', f'__ns:=/drone_{i}', '-p', f'drone_id:={i}', '-p', f'scenario:={path}',
                   *wall], env) for i in range(sc.n)]
    procs.append(Proc([exe('coordinator'), '--ros-args', '-p', f'scenario:={path}', '-p', 'drone_contract:=plan', *wall],
                      env))                                     # drone_sim follows plans: it says so
    probe = Probe('wall_clock_probe')
    for i in range(sc.n):
        probe.collect(Odometry, f'/drone_{i}/odom', RELIABLE)
    probe.collect(AccelStamped, '/drone_0/cmd_accel', RELIABLE)
    probe.collect(MultiDOFJointTrajectory, '/drone_0/cmd_plan', RELIABLE)
    probe.collect(String, '/coordinator/stats', 1000)
    probe.collect(DiagnosticArray, '/diagnostics', 1000)

    def reached():
        last = [probe.msgs[f'/drone_{i}/odom'][-1] if probe.msgs[f'/drone_{i}/odom'] else None for i in range(sc.n)]
        if any(m is None for m in last):
            return False
        p = np.array([[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z] for m in last])
        v = np.array([[m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z] for m in last])
        return bool(np.all(np.linalg.norm(p - sc.goals, axis=1) <= sc.run.goal_tolerance_m)
                    and np.all(np.linalg.norm(v, axis=1) <= sc.run.rest_speed_mps))
    try:
        assert probe.wait(reached, timeout=45), ''.join(p.output[-2000:] for p in procs)
        # the drones' counts as they report them (once per second of ROS time)
        assert probe.wait(lambda: len({n for a in probe.msgs['/diagnostics'] for n in drone_sim_counters(a)}) == sc.n,
                          timeout=5)
    finally:
        probe.close()
        for p in procs:
            p.stop()
    dt_ns = 100_000_000
    stats = [json.loads(m.data) for m in probe.msgs['/coordinator/stats']]
    odom = [stamp_to_ns(m.header.stamp) for i in range(sc.n) for m in probe.msgs[f'/drone_{i}/odom']]
    cmds = [stamp_to_ns(m.header.stamp) for m in probe.msgs['/drone_0/cmd_accel']]
    assert min(odom) > 1_700_000_000 * 10**9, min(odom)                       # the wall clock's ROS time
    assert all(t % dt_ns == 0 for t in odom), [t % dt_ns for t in odom if t % dt_ns][:5]
    assert cmds and all(t % dt_ns == 0 for t in cmds), [t % dt_ns for t in cmds if t % dt_ns][:5]
    assert stats and all(s['t_ns'] % dt_ns == 0 for s in stats)
    published = {s['t_ns'] + 2 * dt_ns for s in stats if s['published'] and not s['stale']}     # effective: the lead later
    assert len(cmds) >= 100 and {t for t in cmds if t <= max(published)} <= published     # (the last stats may not be in)
    counts = {}
    for arr in probe.msgs['/diagnostics']:
        counts.update(drone_sim_counters(arr))
    assert sorted(counts) == [f'drone_{i}/sim' for i in range(sc.n)]
    # Every command is the coordinator's and well formed. On a loaded machine a few may reach a drone after their
    # stamp (dropped and counted there; the drone flies its certified plan on): a few, not a stream.
    assert all(c['foreign_commands'] == 0 and c['rejected_commands'] == 0 for c in counts.values()), counts
    late_total = sum(c['late_commands'] for c in counts.values())
    assert late_total <= 0.05 * len(cmds) * sc.n, counts
    # the lead stays two periods unless the drones counted late commands; then it grew by at most what they explain
    assert stats[-1]['command_lead_s'] <= 0.2 + 0.1 * late_total + 1e-9 and (late_total or
                                                                         stats[-1]['command_lead_s'] == 0.2), counts
    # cmd_plan carries the planned states (for drones with their own position controller): point 0 is the state the
    # coordinator predicted for the stamp, which the drone really had then (the odometry of that stamp), to 1 um
    at = {stamp_to_ns(m.header.stamp): np.array([m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z,
                                                 m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z])
          for m in probe.msgs['/drone_0/odom']}
    errors = []
    for msg in probe.msgs['/drone_0/cmd_plan']:
        stamp, inputs, step, states = plan_states_from_msg(msg)
        assert states is not None and states.shape == (len(inputs), 6) and step == dt_ns
        if stamp in at:
            errors.append(float(np.abs(states[0] - at[stamp]).max()))
    assert len(errors) >= 100 and np.mean(np.array(errors) < 1e-6) >= 0.95, sorted(errors)[-5:]
