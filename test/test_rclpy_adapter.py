"""The workarounds on rclpy internals (nodes.rclpy_adapter): they fail here first when rclpy changes them."""

import time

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
