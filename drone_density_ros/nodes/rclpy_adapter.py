"""The package's workarounds on rclpy internals, all in one place (rclpy 7.1, ROS 2 Jazzy).

The composed graph (``swarm --composed``) needs two things rclpy has no public API for, so
this module relies on these private attributes:

* ``Executor._nodes`` and ``Executor._nodes_lock`` (``rclpy/executors.py``: the set of added
  nodes and the lock that guards it), which :func:`ordered_executor` reads in ``get_nodes``
  to serve ready nodes in the order they were added;
* ``Node._time_source`` (``rclpy/node.py``: the ``TimeSource`` that owns a sim-time node's
  /clock subscription) with its ``detach_node`` and ``attach_clock``, which
  :func:`share_clock_subscription` uses to set every clock from one subscription.

And for every graph: the TimeSource's ``clock_callback`` and ``_clock_sub`` (the subscription it
creates with that callback), which :func:`on_clock_message` extends so that a node reading /clock
itself takes each message once, not once for its clock and once more for itself; and taking the
messages queued on a subscription outside the executor (:func:`take_queued`), with
``Subscription.handle.take_message(msg_type, raw)``, ``Subscription.msg_type`` and
``Subscription.raw`` -- what ``Executor._take_subscription`` does for one message.

``test/test_rclpy_adapter.py`` fails when rclpy renames or changes any of them.
"""

from __future__ import annotations

__all__ = ['ordered_executor', 'share_clock_subscription', 'on_clock_message', 'take_queued']


def take_queued(sub, limit: int) -> list:
    """The messages queued on subscription ``sub`` now, oldest first, at most ``limit``: taken as the executor takes
    them (raw bytes for a raw subscription), without waiting. A destroyed subscription has nothing queued; an error
    of the take (a context shutting down: the take race of :func:`.common._spin`) is raised as from the executor's.

    One executor wake-up per message costs a Python node about a tenth of a millisecond; a node with many
    subscriptions that fill together (odometry of N drones at 50 Hz) takes them all in one callback instead.
    """
    from rclpy.exceptions import InvalidHandle

    out = []
    try:
        with sub.handle:
            while len(out) < limit:
                got = sub.handle.take_message(sub.msg_type, sub.raw)
                if got is None:
                    break
                out.append(got[0])
    except InvalidHandle:
        pass
    return out


def ordered_executor(context=None):
    """A SingleThreadedExecutor (of ``context``, default rclpy's) that serves ready nodes in the order they were added.

    rclpy keeps an executor's nodes in a set, so when the coordinator's timer comes due in
    the same wake-up as 25 simulators' physics timers and their odometry, it may wait for all
    of them; in order, its tick runs first and the others after it. Relies on
    ``Executor._nodes`` and ``Executor._nodes_lock``.
    """
    from rclpy.executors import SingleThreadedExecutor

    class OrderedExecutor(SingleThreadedExecutor):
        def __init__(self):
            super().__init__(context=context)
            self._order = []

        def add_node(self, node) -> bool:
            added = super().add_node(node)
            if node not in self._order:
                self._order.append(node)
            return added

        def remove_node(self, node) -> None:
            super().remove_node(node)
            if node in self._order:
                self._order.remove(node)

        def get_nodes(self):
            with self._nodes_lock:
                return [n for n in self._order if n in self._nodes]

    return OrderedExecutor()


def share_clock_subscription(nodes) -> int:
    """Feed every sim-time node's clock in this process from the first one's /clock subscription.

    rclpy gives each node with ``use_sim_time`` a /clock subscription of its own, so in one
    process every clock message is taken once per node (18 takes per lock-step tick with
    N = 7). The first node's time source now sets all the clocks; put it first in the
    executor's order so the clocks are set before any other callback of that wake-up. Uses
    rclpy's ``Node._time_source`` (no public handle): a node without one keeps its own
    subscription. Returns the number of subscriptions removed.
    """
    sim = [n for n in nodes if n.get_parameter('use_sim_time').value and getattr(n, '_time_source', None) is not None]
    for n in sim[1:]:
        hooks = getattr(n._time_source, '_clock_hooks', [])
        n._time_source.detach_node()                  # destroys its /clock subscription
        sim[0]._time_source.attach_clock(n.get_clock())
        for hook in hooks:                            # what the node read from its own: now from the shared one
            _hook_time_source(sim[0]._time_source, hook)
    return max(0, len(sim) - 1)


def _hook_time_source(ts, callback) -> None:
    """Make TimeSource ``ts`` call ``callback(msg)`` after it set its clocks from each /clock message: on the
    subscription it has now and on any it creates later (use_sim_time switched off and on again).
    """
    hooks = getattr(ts, '_clock_hooks', None)
    if hooks is None:
        hooks = ts._clock_hooks = []
        set_clocks = ts.clock_callback

        def clock_callback(msg):
            set_clocks(msg)
            for hook in list(hooks):
                hook(msg)
        ts.clock_callback = clock_callback           # read when the TimeSource subscribes again
        if ts._clock_sub is not None:
            ts._clock_sub.callback = clock_callback  # the executor calls a subscription's callback attribute
    hooks.append(callback)


def on_clock_message(node, callback, qos) -> None:
    """Call ``callback(msg)`` (rosgraph_msgs/Clock) for every /clock message ``node`` takes, after its ROS clock has
    been set from it.

    With ``use_sim_time`` rclpy's TimeSource already subscribes /clock for the node's clock; a second
    subscription of the node's own made every lock-step drone and the coordinator take each message twice
    (a drone alone in lock-step: 0.73-0.87 -> 0.63-0.71 ms of CPU a step with one take). So the callback runs
    from the TimeSource's subscription (depth 1, best effort: the newest time, which is all a node reads
    from /clock). Without sim time, a subscription of its own with ``qos``.
    """
    from rosgraph_msgs.msg import Clock

    ts = getattr(node, '_time_source', None)
    if node.get_parameter('use_sim_time').value and ts is not None and getattr(ts, '_clock_sub', None) is not None:
        _hook_time_source(ts, callback)
        return
    node.create_subscription(Clock, '/clock', callback, qos)
