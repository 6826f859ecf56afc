"""nodes/drone_group.py: the composed simulators stepped on one timer, one stacked ``plant.step``, fly as each
drone alone does: the stacked step is bit for bit the drones' own steps, and real drone_sim nodes in a group
publish the odometry (every stamp, every bit) that the same nodes with their own timers publish, under the same
plans and the same clock."""

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from rostest_util import isolated_env

from drone_density_ros.core.dynamics import DoubleIntegrator


@pytest.mark.parametrize('seed', range(5))
def test_the_stacked_step_is_each_drone_s_own_step_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    plant = DoubleIntegrator(2.5, 3.0, 0.02)
    n = int(rng.integers(2, 60))
    states = np.concatenate([rng.uniform(-50, 50, (n, 3)), rng.normal(0, 2.0, (n, 3))], axis=1)
    inputs = rng.normal(0, 2.5, (n, 3))                       # some above u_max, some speeds above v_max: clamped
    inputs[::7] = 0.0
    stacked, u_over, v_over = plant.step(states, inputs)
    assert u_over.any() and v_over.any()
    for i in range(n):
        alone, u1, v1 = plant.step(states[i], inputs[i])
        assert np.array_equal(stacked[i], alone) and bool(u_over[i]) == bool(u1) and bool(v_over[i]) == bool(v1)


GROUP_VS_ALONE = textwrap.dedent('''
    import json, rclpy
    import numpy as np
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from trajectory_msgs.msg import MultiDOFJointTrajectory
    from drone_density_ros.io.plan_cdr import encode_plan
    from drone_density_ros.nodes.common import RELIABLE, ns_to_stamp, stamp_to_ns
    from drone_density_ros.nodes.drone_group import DroneGroup
    from drone_density_ros.nodes.drone_sim import DroneSim
    rclpy.init()
    params = lambda i: [Parameter('scenario', value='config/paper_cube5_n3.yaml'), Parameter('drone_id', value=i),
                        Parameter('use_sim_time', value=True), Parameter('physics_dt', value=0.02),
                        Parameter('control_dt', value=0.1)]
    sims = {side: [DroneSim(namespace=f'/{side}/drone_{i}', parameter_overrides=params(i)) for i in range(3)]
            for side in ('group', 'alone')}
    group = DroneGroup(sims['group'])
    assert len(group.members) == 3 and all(d.physics_timer is None for d in sims['group'])
    assert all(d.physics_timer is not None for d in sims['alone'])
    probe = rclpy.create_node('probe')
    clock = probe.create_publisher(Clock, '/clock', 10)
    got = {'group': {}, 'alone': {}}
    plans = []
    for side in got:
        for i in range(3):
            probe.create_subscription(Odometry, f'/{side}/drone_{i}/odom', lambda m, side=side, i=i: got[side].setdefault(
                i, {}).__setitem__(stamp_to_ns(m.header.stamp), [m.pose.pose.position.x, m.pose.pose.position.y,
                                   m.pose.pose.position.z, m.twist.twist.linear.x, m.twist.twist.linear.y,
                                   m.twist.twist.linear.z]), RELIABLE)
            plans.append(probe.create_publisher(MultiDOFJointTrajectory, f'/{side}/drone_{i}/cmd_plan', RELIABLE))
    ex = SingleThreadedExecutor()
    for n in [probe] + sims['group'] + sims['alone']:
        ex.add_node(n)
    while any(p.get_subscription_count() < 1 for p in plans):
        ex.spin_once(timeout_sec=0.05)
    rng = np.random.default_rng(3)
    # drone 0: a long plan near the limits (speed clamps), drone 1: a short one, then braking in motion, drone 2: none
    u = [np.tile(rng.normal(0, 1, 3), (30, 1)) + 0.1 * rng.normal(0, 1, (30, 3)), rng.normal(0, 1, (4, 3))]
    u = [2.99 * x / np.linalg.norm(x, axis=1, keepdims=True) for x in u]
    for k, pub in enumerate(plans):
        i = k % 3
        if i < 2:
            pub.publish(encode_plan(200_000_000, 'world', [f'drone_{i}/base_link'], u[i], 100_000_000))
    for _ in range(20):
        ex.spin_once(timeout_sec=0.01)
    t = 0
    while t <= 4_000_000_000:
        clock.publish(Clock(clock=ns_to_stamp(t)))
        for _ in range(12):
            ex.spin_once(timeout_sec=0.002)
        t += 10_000_000
    for _ in range(50):
        ex.spin_once(timeout_sec=0.01)
    counts = {side: [dict(d.counts) for d in sims[side]] for side in sims}
    print(json.dumps({'got': got, 'counts': counts}), flush=True)
''')


@pytest.mark.ros
def test_drones_in_a_group_publish_what_they_publish_alone():
    run = subprocess.run([sys.executable, '-c', GROUP_VS_ALONE], env=isolated_env(), capture_output=True, text=True,
                         timeout=180)
    assert run.returncode == 0, run.stderr[-3000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    got, counts = out['got'], out['counts']
    for i in ('0', '1', '2'):
        group, alone = got['group'][i], got['alone'][i]
        assert len(alone) > 150, len(alone)                      # 4 s of 50 Hz odometry, give or take the last
        common = sorted(set(group) & set(alone), key=int)
        assert len(common) >= len(alone) - 5
        assert all(group[s] == alone[s] for s in common), i      # every bit of every state
    assert got['group']['0'][max(got['group']['0'], key=int)] != got['group']['2'][max(got['group']['2'], key=int)]
    assert counts['group'] == [{**c, 'odom_published': g['odom_published']} for c, g in zip(counts['alone'],
                                                                                               counts['group'])]
    assert counts['group'][0]['speed_clamps'] > 0 and counts['group'][1]['braking_timeouts'] > 0, counts
