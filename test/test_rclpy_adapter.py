"""The workarounds on rclpy internals (nodes.rclpy_adapter): they fail here first when rclpy changes them."""

import contextlib
import time

import numpy as np
import pytest

from rostest_util import isolated_env

pytestmark = pytest.mark.ros


@pytest.fixture
def context():
    import rclpy

    isolated_env()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def test_the_private_rclpy_attributes_the_adapter_relies_on_are_there(context):
    """Executor._nodes (a set) and _nodes_lock; Node._time_source with detach_node and attach_clock."""
    from rclpy.executors import SingleThreadedExecutor

    from drone_density_ros.nodes.common import GraphNode

    ex = SingleThreadedExecutor(context=context)
    node = GraphNode('adapter_probe', context=context)
    try:
        ex.add_node(node)
        assert isinstance(ex._nodes, set) and node in ex._nodes
        with ex._nodes_lock:
            pass
        source = node._time_source
        assert callable(source.detach_node) and callable(source.attach_clock)
    finally:
        ex.remove_node(node)
        node.destroy_node()


def test_ordered_executor_serves_ready_nodes_in_the_order_they_were_added(context):
    from drone_density_ros.nodes.common import GraphNode
    from drone_density_ros.nodes.rclpy_adapter import ordered_executor

    ex = ordered_executor(context)
    order = [5, 0, 3, 1, 4, 2]
    nodes = {k: GraphNode(f'ordered_{k}', context=context) for k in order}
    seen = []
    try:
        guards = []
        for k in order:
            ex.add_node(nodes[k])
            guards.append(nodes[k].create_guard_condition(lambda k=k: seen.append(k)))
        assert ex.get_nodes() == [nodes[k] for k in order]
        for rounds in range(3):                           # every node ready in the same wake-up, every time
            seen.clear()
            for g in reversed(guards):
                g.trigger()
            for _ in order:
                ex.spin_once(timeout_sec=1.0)
            assert seen == order, (rounds, seen)
        ex.remove_node(nodes[3])
        assert ex.get_nodes() == [nodes[k] for k in order if k != 3]
        ex.add_node(nodes[3])
        assert ex.get_nodes()[-1] is nodes[3]
    finally:
        for n in nodes.values():
            ex.remove_node(n)
            n.destroy_node()


def test_shared_clock_subscription_sets_every_composed_clock(context):
    """share_clock_subscription leaves one /clock subscription in the process, and it moves every node's clock."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock

    from drone_density_ros.nodes.common import GraphNode, s_to_stamp
    from drone_density_ros.nodes.rclpy_adapter import share_clock_subscription

    sim = [Parameter('use_sim_time', value=True)]
    nodes = [GraphNode(f'n{k}', context=context, parameter_overrides=sim) for k in range(3)]
    wall = GraphNode('wall_clock_node', context=context)
    clock_pub = wall.create_publisher(Clock, '/clock', 10)
    ex = SingleThreadedExecutor(context=context)
    for n in nodes + [wall]:
        ex.add_node(n)
    try:
        assert wall.count_subscribers('/clock') == 3
        assert share_clock_subscription(nodes + [wall]) == 2
        assert wall.count_subscribers('/clock') == 1
        assert sum(len([s for s in n.subscriptions if s.topic_name == '/clock']) for n in nodes) == 1
        end = time.monotonic() + 20
        while time.monotonic() < end and not all(n.get_clock().now().nanoseconds == 7_250_000_000 for n in nodes):
            clock_pub.publish(Clock(clock=s_to_stamp(7.25)))
            ex.spin_once(timeout_sec=0.05)
        assert [n.get_clock().now().nanoseconds for n in nodes] == [7_250_000_000] * 3
        assert wall.get_clock().now().nanoseconds > 10**18           # the wall-time node keeps system time
    finally:
        for n in nodes + [wall]:
            n.destroy_node()


def test_a_node_reading_the_clock_takes_each_message_once_after_its_clock_is_set(context):
    """on_clock_message: a sim-time node that reads /clock itself has one /clock subscription (its TimeSource's), whose
    messages reach the callback with the node's clock already at their time; composed (share_clock_subscription)
    every node's callback still comes, from the one subscription left, and after use_sim_time off and on again; a
    wall-time node gets a subscription of its own."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock

    from drone_density_ros.nodes.common import CLOCK_SUB, GraphNode, ns_to_stamp, stamp_to_ns
    from drone_density_ros.nodes.rclpy_adapter import on_clock_message, share_clock_subscription

    sim = [Parameter('use_sim_time', value=True)]
    nodes = [GraphNode(f'reader{k}', context=context, parameter_overrides=sim) for k in range(2)]
    wall = GraphNode('wall_reader', context=context)
    pub = wall.create_publisher(Clock, '/clock', 10)
    seen = {k: [] for k in range(3)}
    for k, n in enumerate(nodes + [wall]):
        on_clock_message(n, lambda m, k=k, n=n: seen[k].append((stamp_to_ns(m.clock), n.get_clock().now().nanoseconds)),
                         CLOCK_SUB)
    ex = SingleThreadedExecutor(context=context)
    for n in nodes + [wall]:
        ex.add_node(n)

    def clock_until(t_ns, wanted):
        end = time.monotonic() + 20
        while time.monotonic() < end and not all(seen[k] and seen[k][-1][0] == t_ns for k in wanted):
            pub.publish(Clock(clock=ns_to_stamp(t_ns)))
            ex.spin_once(timeout_sec=0.05)

    try:
        assert [len([s for s in n.subscriptions if s.topic_name == '/clock']) for n in nodes + [wall]] == [1, 1, 1]
        assert wall.count_subscribers('/clock') == 3
        clock_until(1_500_000_000, (0, 1, 2))
        assert seen[0][-1] == (1_500_000_000, 1_500_000_000) and seen[1][-1] == (1_500_000_000, 1_500_000_000)
        assert seen[2][-1][0] == 1_500_000_000 and seen[2][-1][1] > 10**18     # the wall-time node: its own time
        assert share_clock_subscription(nodes + [wall]) == 1
        assert wall.count_subscribers('/clock') == 2                          # one for both sim-time nodes
        clock_until(2_500_000_000, (0, 1))
        assert seen[0][-1] == (2_500_000_000, 2_500_000_000) and seen[1][-1] == (2_500_000_000, 2_500_000_000)
        nodes[0].set_parameters([Parameter('use_sim_time', value=False)])    # the TimeSource unsubscribes ...
        nodes[0].set_parameters([Parameter('use_sim_time', value=True)])     # ... and subscribes again
        clock_until(3_500_000_000, (0, 1))
        assert seen[0][-1] == (3_500_000_000, 3_500_000_000) and seen[1][-1] == (3_500_000_000, 3_500_000_000)
    finally:
        for n in nodes + [wall]:
            n.destroy_node()


def test_take_queued_takes_what_is_queued_in_order_up_to_its_limit(context):
    """Subscription.handle.take_message(msg_type, raw), msg_type and raw: what take_queued uses, outside the executor."""
    from std_msgs.msg import String

    from drone_density_ros.nodes.common import RELIABLE, GraphNode
    from drone_density_ros.nodes.rclpy_adapter import take_queued

    node = GraphNode('take_probe', context=context)
    try:
        sub = node.create_subscription(String, '/take_probe', lambda m: None, RELIABLE)
        raw = node.create_subscription(String, '/take_probe', lambda m: None, RELIABLE, raw=True)
        assert sub.msg_type is String and sub.raw is False and raw.raw is True
        pub = node.create_publisher(String, '/take_probe', RELIABLE)
        end = time.monotonic() + 20
        while pub.get_subscription_count() < 2 and time.monotonic() < end:
            time.sleep(0.05)
        assert take_queued(sub, 10) == []
        for k in range(5):
            pub.publish(String(data=str(k)))
        time.sleep(1.0)                                       # delivered to both readers' queues
        assert [m.data for m in take_queued(sub, 3)] == ['0', '1', '2']
        assert [m.data for m in take_queued(sub, 10)] == ['3', '4']
        assert take_queued(sub, 10) == []
        taken = take_queued(raw, 10)
        assert len(taken) == 5 and all(isinstance(b, bytes) for b in taken)
        node.destroy_subscription(sub)
        assert take_queued(sub, 10) == []
    finally:
        node.destroy_node()


@contextlib.contextmanager
def _five_drones_odometry(context, name):
    """A node with subscribe_odom on drones 0-4 (callback appends (drone, stamp)) and a publisher per drone, matched
    and on an executor: yields (executor, publishers, received, deadline [monotonic s])."""
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor

    from drone_density_ros.nodes.common import RELIABLE, GraphNode, subscribe_odom

    node = GraphNode(name, context=context)
    ex = SingleThreadedExecutor(context=context)
    got = []
    try:
        for i in range(5):
            subscribe_odom(node, i, lambda i, t, x: got.append((i, t)), RELIABLE)
        pubs = [node.create_publisher(Odometry, f'/drone_{i}/odom', RELIABLE) for i in range(5)]
        ex.add_node(node)
        end = time.monotonic() + 20
        while any(p.get_subscription_count() < 1 for p in pubs) and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        yield ex, pubs, got, end
    finally:
        ex.remove_node(node)
        node.destroy_node()


def test_a_nodes_odometry_subscriptions_are_drained_together(context):
    """subscribe_odom: when the executor hands over one odometry message, the callback also takes up to
    ODOM_DRAIN_LIMIT messages queued on each of the node's odometry subscriptions: 5 drones x 4 queued messages are
    delivered in 3 executor steps instead of 20 (1 + 5 x 2, then the rest), each drone's in order."""
    from nav_msgs.msg import Odometry

    from drone_density_ros.nodes.common import ODOM_DRAIN_LIMIT, fill_odom, ns_to_stamp

    assert ODOM_DRAIN_LIMIT == 2
    with _five_drones_odometry(context, 'drain_probe') as (ex, pubs, got, _):
        for k in range(4):
            for i, p in enumerate(pubs):
                p.publish(fill_odom(Odometry(), np.full(6, float(i)), ns_to_stamp(1_000_000_000 * (k + 1)),
                                    f'drone_{i}/base_link'))
        time.sleep(1.0)                                       # all 20 in the queues
        ex.spin_once(timeout_sec=1.0)
        assert len(got) == 1 + 5 * ODOM_DRAIN_LIMIT, got
        delivering = 1
        for _ in range(40):
            before = len(got)
            ex.spin_once(timeout_sec=0.02)
            delivering += len(got) > before
        assert len(got) == 20 and delivering <= 3, (delivering, got)
        for i in range(5):
            assert [t for j, t in got if j == i] == [1_000_000_000 * (k + 1) for k in range(4)]


def test_a_sweep_that_finds_nothing_is_not_tried_again_for_the_next_n_messages(context, monkeypatch):
    """Odometry that comes one message at a time (drones in processes of their own): the first message's sweep of
    the 5 subscriptions finds nothing, so the next 5 messages are taken without one (5 takes for 6 messages, not
    30), and every message is delivered."""
    from nav_msgs.msg import Odometry

    from drone_density_ros.nodes import rclpy_adapter
    from drone_density_ros.nodes.common import fill_odom, ns_to_stamp

    takes = []
    real = rclpy_adapter.take_queued
    monkeypatch.setattr(rclpy_adapter, 'take_queued', lambda sub, limit: takes.append(sub) or real(sub, limit))
    with _five_drones_odometry(context, 'sweep_probe') as (ex, pubs, got, end):
        for k in range(6):
            pubs[k % 5].publish(fill_odom(Odometry(), np.zeros(6), ns_to_stamp(1_000_000_000 * (k + 1)),
                                          f'drone_{k % 5}/base_link'))
            while len(got) < k + 1 and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.05)
        assert [t for _, t in got] == [1_000_000_000 * (k + 1) for k in range(6)]
        assert len(takes) == 5, len(takes)
