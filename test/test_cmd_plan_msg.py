"""``cmd_plan`` (trajectory_msgs/MultiDOFJointTrajectory): the certified inputs with, optionally, the planned
position and velocity at the start of each input (``nodes/common.py``: ``input_plan_msg(..., states=)``,
``plan_states_from_msg``). No DDS: messages are built, serialized and read in this process."""

import numpy as np
import pytest

from drone_density_ros.core.prediction import rollout
from drone_density_ros.nodes.common import input_plan_from_msg, input_plan_msg, plan_states_from_msg

EPOCH_NS = 1_800_000_000_700_000_001          # 1.8e9 s of ROS time, 1 ns off the 0.1 s grid
STEP_NS = 100_000_000


def _plan(k: int = 7, seed: int = 3):
    """Inputs (K, 3) and their exact roll-out (K+1, 6) from a moving state, as the coordinator has them."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(-3.0, 3.0, (1, k, 3)) / np.sqrt(3.0)
    x0 = np.concatenate([rng.uniform(1.0, 4.0, 3), rng.uniform(-1.0, 1.0, 3)])[None]
    return u[0], rollout(x0, u, STEP_NS / 1e9)[0]


def _old_input_plan_msg(stamp_ns, inputs, step_ns, child_frame):
    """``input_plan_msg`` as it was before planned states (the reference for backward compatibility)."""
    import operator

    from builtin_interfaces.msg import Duration, Time
    from geometry_msgs.msg import Twist
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

    msg = MultiDOFJointTrajectory()
    msg.header.stamp = Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
    msg.header.frame_id = 'world'
    msg.joint_names = [child_frame]
    for k, u in enumerate(np.asarray(inputs, float).reshape(-1, 3)):
        ns = k * operator.index(step_ns)
        acc = Twist()
        acc.linear.x, acc.linear.y, acc.linear.z = (float(v) for v in u)
        msg.points.append(MultiDOFJointTrajectoryPoint(accelerations=[acc], time_from_start=Duration(
            sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)))
    return msg


def _wire(msg):
    """The message after a trip over the wire (CDR), as a subscriber gets it. (Serialized bytes are not compared:
    CDR padding is not zeroed, two serializations of one message can differ there.)"""
    from rclpy.serialization import deserialize_message, serialize_message
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    return deserialize_message(serialize_message(msg), MultiDOFJointTrajectory)


def test_states_round_trip_exactly_at_the_epoch():
    u, x = _plan()
    msg = input_plan_msg(EPOCH_NS, u, STEP_NS, 'drone_4/base_link', states=x)
    assert msg.header.frame_id == 'world' and msg.joint_names == ['drone_4/base_link'] and len(msg.points) == len(u)
    for k, pt in enumerate(msg.points):
        assert (pt.time_from_start.sec * 1_000_000_000 + pt.time_from_start.nanosec) == k * STEP_NS
        q = pt.transforms[0].rotation
        assert (q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.0, 1.0)
        w = pt.velocities[0].angular
        assert (w.x, w.y, w.z) == (0.0, 0.0, 0.0)
    stamp, back_u, step, back_x = plan_states_from_msg(_wire(msg))
    assert (stamp, step) == (EPOCH_NS, STEP_NS)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1_800_000_000, 700_000_001)
    assert np.array_equal(back_u, u) and np.array_equal(back_x, x[:-1])      # float64 end to end: bit for bit
    # (K, 6) gives the same message as (K+1, 6): the end state is not sent
    assert input_plan_msg(EPOCH_NS, u, STEP_NS, 'drone_4/base_link', states=x[:-1]) == msg
    # the existing reader takes the message with states as before: the same stamp, inputs, step
    t, back, s = input_plan_from_msg(msg)
    assert (t, s) == (EPOCH_NS, STEP_NS) and np.array_equal(back, u)


def test_end_state_follows_from_the_last_point():
    """What a setpoint consumer derives for t past the last point: the state at stamp + K step (the roll-out's last row)."""
    u, x = _plan(k=9, seed=11)
    _, back_u, step, back_x = plan_states_from_msg(input_plan_msg(EPOCH_NS, u, STEP_NS, 'x', states=x))
    h = step / 1e9
    p, v, a = back_x[-1, :3], back_x[-1, 3:], back_u[-1]
    assert np.allclose(p + v * h + 0.5 * a * h * h, x[-1, :3], rtol=0, atol=1e-12)
    assert np.allclose(v + a * h, x[-1, 3:], rtol=0, atol=1e-12)
    # in between: the parabola of each interval runs through the next point's state
    for k in range(len(u) - 1):
        pk, vk, ak = back_x[k, :3], back_x[k, 3:], back_u[k]
        assert np.allclose(pk + vk * h + 0.5 * ak * h * h, back_x[k + 1, :3], rtol=0, atol=1e-12)


def test_without_states_the_message_is_unchanged():
    u, _ = _plan()
    for stamp, step in ((12_300_000_000, STEP_NS), (EPOCH_NS, 33_333_333)):
        msg = input_plan_msg(stamp, u, step, 'drone_3/base_link')
        assert msg == _old_input_plan_msg(stamp, u, step, 'drone_3/base_link')    # every field (rclpy's __eq__)
        assert msg != _old_input_plan_msg(stamp, u + 1e-12, step, 'drone_3/base_link')
        assert all(pt.transforms == [] and pt.velocities == [] and len(pt.accelerations) == 1 for pt in msg.points)
        t, back, s, states = plan_states_from_msg(_wire(msg))
        assert (t, s) == (stamp, step) and np.array_equal(back, u) and states is None
        assert input_plan_from_msg(msg)[::2] == (stamp, step)
    one = plan_states_from_msg(input_plan_msg(EPOCH_NS, u[:1], STEP_NS, 'x', states=np.zeros((2, 6))))
    assert one[2] == 0 and one[3].shape == (1, 6)                     # one point: step 0, as input_plan_from_msg


def test_writer_refuses_bad_states():
    u, x = _plan(k=4)
    with pytest.raises(ValueError, match=r'states of shape \(3, 6\) for 4 inputs: expected \(5, 6\) or \(4, 6\)'):
        input_plan_msg(EPOCH_NS, u, STEP_NS, 'x', states=x[:3])
    with pytest.raises(ValueError, match=r'states of shape \(5, 3\)'):
        input_plan_msg(EPOCH_NS, u, STEP_NS, 'x', states=x[:, :3])
    bad = x.copy()
    bad[2, 4] = np.inf
    with pytest.raises(ValueError, match=r'non-finite planned state .* \(row 2\)'):
        input_plan_msg(EPOCH_NS, u, STEP_NS, 'x', states=bad)


@pytest.mark.parametrize('damage, match', [
    (lambda m: m.points[2].transforms.clear(), r'point 2 of 5: 0 transforms and 1 velocities'),
    (lambda m: m.points[0].velocities.clear(), r'point 0 of 5: 1 transforms and 0 velocities'),
    (lambda m: m.points[4].velocities.append(m.points[4].velocities[0]), r'point 4 of 5: 1 transforms and 2 velocities'),
    (lambda m: setattr(m.points[1].transforms[0].translation, 'y', float('nan')), r'point 1: non-finite planned position'),
    (lambda m: setattr(m.points[3].velocities[0].linear, 'z', float('-inf')), r'point 3: non-finite planned velocity'),
    (lambda m: setattr(m.points[3].accelerations[0].linear, 'x', float('nan')), r'non-finite accelerations'),
    (lambda m: m.points[1].accelerations.clear(), r'every point needs exactly one acceleration'),
    (lambda m: setattr(m.points[2].time_from_start, 'nanosec', 200_000_001), r'evenly spaced'),
    (lambda m: setattr(m.header, 'frame_id', 'map'), r"frame 'map'"),
])
def test_reader_names_the_problem(damage, match):
    u, x = _plan(k=5)
    msg = input_plan_msg(EPOCH_NS, u, STEP_NS, 'x', states=x)
    damage(msg)
    with pytest.raises(ValueError, match=match):
        plan_states_from_msg(msg)


def test_states_in_only_some_points_are_refused():
    """An input plan (no states) with a transform in one point is neither form."""
    u, _ = _plan(k=3)
    from geometry_msgs.msg import Transform, Twist
    msg = input_plan_msg(EPOCH_NS, u, STEP_NS, 'x')
    msg.points[1].transforms = [Transform()]
    msg.points[1].velocities = [Twist()]
    with pytest.raises(ValueError, match=r'point 0 of 3: 0 transforms and 0 velocities'):
        plan_states_from_msg(msg)
