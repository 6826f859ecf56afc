"""Shared wiring of the nodes: topic names, QoS, parameter declaration, message conversion, main().

Conventions (REP 103/105): SI units, ENU ``world`` frame, child frames ``drone_<i>/base_link``,
every drone namespaced ``drone_<i>`` (drone 0 too), stamped commands, ROS time everywhere
(``use_sim_time`` with :mod:`.sim_clock` as the single ``/clock`` authority).
"""

from __future__ import annotations

import math
import operator
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

from ..core.config_checks import shown
from ..core.timing import s_to_ns
from ..io.odom_cdr import OdomCodecError, decode_odom
from ..io.plan_cdr import decode_plan, encode_plan

__all__ = [
    'GraphNode', 'WORLD_FRAME', 'ODOM', 'GROUND_TRUTH', 'ground_truth_topic', 'state_topic', 'CMD_ACCEL', 'CMD_PLAN',
    'GOAL', 'PLAN', 'STATS_TOPIC', 'HEARTBEAT_TOPIC', 'HEARTBEAT_PERIOD_S', 'TICK_TOPIC', 'MISSING_TOPIC',
    'INTERMEDIATE_GOALS_TOPIC',
    'SUMMARY_TOPIC', 'OUTCOME_TOPIC', 'drone_ns', 'odom_topic', 'cmd_topic', 'cmd_plan_topic', 'goal_topic', 'plan_topic',
    'base_frame',
    'RELIABLE', 'ODOM_LATEST', 'RELIABLE_DEEP',
    'LATCHED', 'START_HISTORY', 'HISTORY_PUB', 'HISTORY_SUB', 'SENSOR', 'CLOCK_SUB',
    'Param', 'ParameterError', 'declare_parameters', 'help_text', 'stamp_to_s', 'stamp_to_ns', 'ns_to_stamp',
    's_to_stamp', 'report_ns', 'subscribe_odom', 'fill_odom', 'heard', 'input_plan_bytes', 'input_plan_msg',
    'input_plan_from_msg', 'plan_states_from_msg', 'plan_from_wire', 'drone_sim_counters', 'drone_sim_statuses',
    'run_node', 'DIAGNOSTICS_PERIOD_S',
    'DiagnosticsRate', 'subscribe_goal', 'take_goal', 'NO_CLOCK_WAIT_S',
    'warn_without_clock', 'json_default',
]

WORLD_FRAME = 'world'

#: Reliable, keep last 10: commands, odometry for the controller (lock-step must not lose a sample).
RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
#: Reliable, keep last 1: odometry for the controller in real time, which needs each drone's latest state only;
#: when the executor falls behind (during a solve) older samples are overwritten instead of taken one by one.
ODOM_LATEST = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
#: Reliable, keep last 100: subscribers that must not drop samples when they fall behind (monitor, replay).
RELIABLE_DEEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)
#: Latched (transient local, depth 1): goals, outcome -- late joiners get the last value.
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Run-record topics as published (odometry, the coordinator's per-tick statistics): reliable,
#: transient local with a history of ``START_HISTORY`` samples, so a subscriber that matches late
#: (the recorder, the bring-up's supervisor, the monitor, any tool started after the swarm) still
#: receives the first ones, the initial state included. Discovery is per pair of participants:
#: "the subscriber is in the graph" does not mean "this writer has matched it yet".
#: Volatile and best-effort subscribers are compatible with it and simply get no history; a
#: transient-local subscriber (``HISTORY_SUB``) gets it but cannot match volatile publishers
#: (a replay of a foreign bag, other simulators), so only the bring-up's supervisor uses it and
#: the recorder chooses per topic from the offered QoS, as rosbag2 does.
START_HISTORY = 100
HISTORY_PUB = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=START_HISTORY, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Subscribing to a run-record topic with its start-up history (reliable, transient local, deep queue).
HISTORY_SUB = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Sensor data (best effort): monitoring subscriptions where losing one sample is fine.
SENSOR = qos_profile_sensor_data
#: Subscribing to /clock ourselves (lock-step triggers); best effort, matches any publisher.
CLOCK_SUB = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)


# Topic names are relative (or private, ``~/...``) and resolve in the node's namespace, so namespaces and
# ``--ros-args -r`` remaps shape the graph as ROS users expect; in the default graph (central nodes in ``/``,
# drone ``i`` in ``/drone_<i>``) they resolve to ``/drone_<i>/odom``, ``/coordinator/stats``, ... Only the
# ROS-wide topics are absolute: ``/clock``, ``/tf``, ``/diagnostics``.
ODOM = 'odom'
GROUND_TRUTH = 'ground_truth'
"""A drone's odometry, nav_msgs/Odometry (in its namespace)."""
CMD_ACCEL = 'cmd_accel'
"""A drone's acceleration command, geometry_msgs/AccelStamped (in its namespace)."""
CMD_PLAN = 'cmd_plan'
"""A drone's certified input sequence, trajectory_msgs/MultiDOFJointTrajectory (in its namespace)."""
GOAL = 'goal'
"""A drone's goal, geometry_msgs/PoseStamped (in its namespace)."""
PLAN = 'plan'
"""The coordinator's predicted positions of a drone, nav_msgs/Path (in its namespace)."""
STATS_TOPIC = 'coordinator/stats'
"""The coordinator's per-tick statistics (its ``~/stats``), std_msgs/String JSON."""
HEARTBEAT_TOPIC = 'coordinator/heartbeat'
"""Lock-step: the coordinator is inside a tick's budgeted search (the coordination layer's joint plan) and ROS time
waits for it (its ``~/heartbeat``), std_msgs/Header stamped with the last tick's time, every
:data:`HEARTBEAT_PERIOD_S` of wall time while the search runs; the monitor takes it as a sign of life, not a tick."""
HEARTBEAT_PERIOD_S = 0.1
INTERMEDIATE_GOALS_TOPIC = 'coordinator/intermediate_goals'
"""The coordination layer's goals for the MPC while it flies a plan (the coordinator's ``~/intermediate_goals``),
geometry_msgs/PoseArray in ``world``, one pose per drone in drone order; the true goals otherwise."""
TICK_TOPIC = 'coordinator/tick'
"""Lock-step: the coordinator's tick announcements (its ``~/tick``), std_msgs/Header."""
MISSING_TOPIC = 'sim_clock/missing'
"""Lock-step: the drones the clock no longer waits for (its ``~/missing``), std_msgs/String JSON, latched."""
SUMMARY_TOPIC = 'monitor/summary'
"""The monitor's evaluations (its ``~/summary``), std_msgs/String JSON."""
OUTCOME_TOPIC = 'monitor/outcome'
"""The run outcome (the monitor's ``~/outcome``), std_msgs/String, latched."""


def drone_ns(i: int) -> str:
    """Namespace of drone i, relative: ``drone_<i>``."""
    return f'drone_{i}'


def odom_topic(i: int) -> str:
    """``drone_<i>/odom`` (nav_msgs/Odometry), relative: ``/drone_<i>/odom`` in the root namespace."""
    return f'{drone_ns(i)}/{ODOM}'


def ground_truth_topic(i: int) -> str:
    """``drone_<i>/ground_truth`` (nav_msgs/Odometry): a simulated drone's true state under an ``uncertainty:``
    section, where ``odom`` carries what its odometry says (noisy, late, lost: :mod:`..core.uncertainty.world`).
    """
    return f'{drone_ns(i)}/{GROUND_TRUTH}'


def state_topic(i: int, scenario) -> str:
    """The topic the separation and the outcome are judged on: drone i's true state, which is its odometry unless
    the scenario declares uncertainty (then :func:`ground_truth_topic`).
    """
    return ground_truth_topic(i) if scenario is not None and scenario.uncertainty.enabled else odom_topic(i)


def cmd_topic(i: int) -> str:
    """``drone_<i>/cmd_accel`` (geometry_msgs/AccelStamped), relative."""
    return f'{drone_ns(i)}/{CMD_ACCEL}'


def goal_topic(i: int) -> str:
    """``drone_<i>/goal`` (geometry_msgs/PoseStamped), relative."""
    return f'{drone_ns(i)}/{GOAL}'


def cmd_plan_topic(i: int) -> str:
    """``drone_<i>/cmd_plan`` (trajectory_msgs/MultiDOFJointTrajectory): the certified input sequence, relative."""
    return f'{drone_ns(i)}/{CMD_PLAN}'


def plan_topic(i: int) -> str:
    """``drone_<i>/plan`` (nav_msgs/Path): the coordinator's predicted positions, relative."""
    return f'{drone_ns(i)}/{PLAN}'


def base_frame(i: int) -> str:
    """``drone_<i>/base_link`` (tf2 has no tf_prefix, so frame ids carry the namespace)."""
    return f'{drone_ns(i)}/base_link'


class ParameterError(ValueError):
    """A node parameter is missing, of the wrong type or out of range; the message names it."""


@dataclass(frozen=True)
class Param:
    """A declared node parameter: name, default (its type is the parameter's), description, range."""

    name: str
    default: Any
    description: str
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] | None = None


def _descriptor(p: Param) -> ParameterDescriptor:
    desc = ParameterDescriptor(description=p.description)
    if p.choices:
        desc.additional_constraints = 'one of: ' + ', '.join(p.choices)
    if isinstance(p.default, bool) or p.minimum is None:
        return desc
    if isinstance(p.default, int):
        desc.integer_range = [IntegerRange(from_value=int(p.minimum), to_value=int(p.maximum), step=1)]
    elif isinstance(p.default, float):
        desc.floating_point_range = [FloatingPointRange(from_value=float(p.minimum), to_value=float(p.maximum), step=0.0)]
    return desc


def declare_parameters(node, params: list[Param]) -> dict[str, Any]:
    """Declare ``params`` with descriptors and return their values, validated.

    Raises :class:`ParameterError` naming the parameter for a wrong type, a value out of
    range or not among the choices.
    """
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

    values = {}
    for p in params:
        try:
            value = node.declare_parameter(p.name, p.default, _descriptor(p)).value
        except (InvalidParameterValueException, InvalidParameterTypeException) as exc:
            raise ParameterError(f"parameter '{p.name}': {_range_text(p)}; rejected: {exc}") from None
        if isinstance(p.default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if p.minimum is not None and isinstance(value, (int, float)) and not isinstance(value, bool):
            if not (p.minimum <= value <= p.maximum) or (isinstance(value, float) and not math.isfinite(value)):
                raise ParameterError(f"parameter '{p.name}' = {shown(value)}: out of range, {_range_text(p)}")
        if p.choices and value not in p.choices:
            raise ParameterError(f"parameter '{p.name}' = {shown(value)}: must be one of {', '.join(p.choices)}")
        values[p.name] = value
    return values


def _range_text(p: Param) -> str:
    if p.choices:
        return 'must be one of ' + ', '.join(p.choices)
    if p.minimum is not None:
        return f'must lie in [{p.minimum:g}, {p.maximum:g}]'
    return f'must be of type {type(p.default).__name__}'


def help_text(prog: str, summary: str, params: list[Param], example: str) -> str:
    """The ``--help`` text of a node: usage, summary, its parameters with defaults and ranges."""
    lines = [f'usage: ros2 run drone_density_ros {prog} [--ros-args -p NAME:=VALUE ... | --params-file FILE]', '',
             summary, '', 'parameters:']
    for p in params:
        extra = ''
        if p.choices:
            extra = f" (one of {', '.join(p.choices)})"
        elif p.minimum is not None:
            extra = f' (range [{p.minimum:g}, {p.maximum:g}])'
        lines.append(f'  {p.name:<22} default {p.default!r}{extra}\n      {p.description}')
    lines += ['', f'example: {example}']
    return '\n'.join(lines)


def stamp_to_s(stamp) -> float:
    """builtin_interfaces/Time -> seconds (for logs and displays: stamps are compared in :func:`stamp_to_ns`)."""
    return stamp.sec + stamp.nanosec * 1e-9


def stamp_to_ns(stamp) -> int:
    """builtin_interfaces/Time -> integer nanoseconds, exactly (how the nodes match and compare stamps)."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def ns_to_stamp(ns: int):
    """Integer nanoseconds -> builtin_interfaces/Time, exactly (``stamp_to_ns`` gives ``ns`` back)."""
    from builtin_interfaces.msg import Time

    ns = operator.index(ns)                                  # an integer (float seconds are a TypeError)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def s_to_stamp(t: float):
    """Seconds -> builtin_interfaces/Time (rounded to the nanosecond; for stamps of logs and displays)."""
    return ns_to_stamp(s_to_ns(t))


def report_ns(report: dict, *names: str) -> int:
    """A ROS time [ns] of a JSON report (the coordinator's statistics, the monitor's summary): the first of
    ``names`` (default ``'t'``) it has, as its integer field ``<name>_ns``, or, in a report without one, its
    seconds ``<name>`` rounded to the nanosecond; 0 when it has none.
    """
    for name in names or ('t',):
        ns, s = report.get(f'{name}_ns'), report.get(name)
        if isinstance(ns, int) and not isinstance(ns, bool):
            return ns
        if isinstance(s, (int, float)) and not isinstance(s, bool):
            return s_to_ns(s)
    return 0


ODOM_DRAIN_LIMIT = 2
"""At most this many queued messages per odometry subscription are taken in one drain (:func:`subscribe_odom`)."""


def subscribe_odom(node, i: int, callback, qos, topic: str | None = None, after_batch=None):
    """Subscribe drone i's odometry (``drone_<i>/odom``, or ``topic``, resolved in the node's namespace and remapped)
    as serialized messages: ``callback(i, stamp_ns, state)``, the stamp in integer nanoseconds.

    The state is (position, linear velocity) [m, m/s; world]: the twist is the world-frame
    velocity (the body frame is kept aligned with ``world``, orientation identity). Read
    straight from the CDR bytes (:mod:`..io.odom_cdr`, 2 us instead of rclpy's 47 us per
    message). A message that is not Odometry, or not in the ``world`` frame, is dropped with
    a throttled error naming the topic.

    A node's odometry subscriptions are *drained together*: when the executor hands one message over, the messages
    queued on every odometry subscription of the node are taken in the same callback (each subscription's in
    order, up to :data:`ODOM_DRAIN_LIMIT` each; :func:`.rclpy_adapter.take_queued`). N drones' odometry arrives
    together, and one executor wake-up per message (about 0.1 ms in Python) was most of what a composed graph
    at 50 Hz x 25 drones could not keep up with; the callback sees the same messages, per drone in order.
    A sweep costs a take per subscription (about 6 us when empty), so where messages come one at a time (drones
    in processes of their own) a sweep that found nothing is not tried again for the next N messages: at most
    one empty take per message, not N.

    ``after_batch`` (a callable without arguments; one per node, the last given counts) is called at the end of
    every such callback, after the message handed over and those drained with it: a node that works on its
    odometry together (the monitor's separation check) does it once per batch, not once per message.
    """
    from .rclpy_adapter import take_queued

    relative = topic or odom_topic(i)
    topic = node.resolve_topic_name(relative)                 # for the messages: the name it resolves to
    group = node.__dict__.setdefault('_odometry_subscriptions', _OdomGroup())
    if after_batch is not None:
        group.after_batch = after_batch

    def handle(j, name, buf):
        try:
            t_ns, frame, _, x = decode_odom(buf)
        except OdomCodecError as exc:
            node.get_logger().error(f'{name}: {exc}', throttle_duration_sec=1.0)
            return
        if frame != WORLD_FRAME:
            node.get_logger().error(f"{name}: odometry in frame '{frame}' ignored (expected '{WORLD_FRAME}')",
                                    throttle_duration_sec=1.0)
            return
        callback(j, t_ns, x)

    def on_raw(buf):
        handle(i, topic, buf)
        if group.skip:
            group.skip -= 1
        else:
            found = 0
            for sub, j, name, handle_j in group.members:
                for queued in take_queued(sub, ODOM_DRAIN_LIMIT):
                    handle_j(j, name, queued)
                    found += 1
            if not found:
                group.skip = len(group.members)
        if group.after_batch is not None:
            group.after_batch()

    sub = node.create_subscription(Odometry, relative, on_raw, qos, raw=True)
    group.members.append((sub, i, topic, handle))
    return sub


class _OdomGroup:
    """A node's odometry subscriptions (:func:`subscribe_odom`): ``members`` (subscription, drone, topic, handler),
    ``skip``, the messages to come before the next sweep is tried, and ``after_batch`` (None or the node's callable).
    """

    def __init__(self):
        self.members: list = []
        self.skip = 0
        self.after_batch = None


def fill_odom(msg, state: np.ndarray, stamp, child_frame: str):
    """Fill a nav_msgs/Odometry from a state (identity orientation, world-aligned body frame)."""
    msg.header.stamp = stamp
    msg.header.frame_id = WORLD_FRAME
    msg.child_frame_id = child_frame
    pos, lin = msg.pose.pose.position, msg.twist.twist.linear
    pos.x, pos.y, pos.z = (float(v) for v in state[:3])
    msg.pose.pose.orientation.w = 1.0
    lin.x, lin.y, lin.z = (float(v) for v in state[3:6])
    return msg


def input_plan_bytes(stamp_ns: int, inputs: np.ndarray, step_ns: int, child_frame: str, *, states=None) -> bytes:
    """A certified input sequence as a serialized trajectory_msgs/MultiDOFJointTrajectory, optionally with its
    planned states: the ``cmd_plan`` the coordinator publishes (written by :mod:`..io.plan_cdr`, the bytes rclpy
    would write for the message; :func:`input_plan_msg` is the same as a message object).

    Header: stamp = when input 0 takes effect [ns of ROS time], frame ``world``; one joint,
    the drone's ``drone_<i>/base_link``; point k (k = 0..K-1): ``time_from_start`` = k step_ns [ns] and
    ``accelerations[0].linear`` = input k [m/s^2; world], held constant over [stamp + k step,
    stamp + (k+1) step).

    ``states`` (keyword; (K+1, 6) or (K, 6): [position m, velocity m/s; world]): row k is the planned
    state at stamp + k step, when input k starts. Given, point k also carries
    ``transforms[0].translation`` = that position (rotation identity) and ``velocities[0].linear`` =
    that velocity (angular zero), what a drone with its own position controller needs (PX4
    trajectory setpoints, Crazyswarm2 full-state setpoints: position, velocity, acceleration). Row K
    of a (K+1, 6) array, the state at the end of the plan, is not sent: it follows exactly from point
    K-1 (position + velocity step + input step^2 / 2, velocity + input step). Without ``states`` every
    point's ``transforms`` and ``velocities`` are empty lists (the message of an input plan alone);
    that is how a reader tells the two apart (:func:`plan_states_from_msg`).

    Raises ValueError for states of the wrong shape or not finite (the readers refuse such a message).
    """
    u_all = np.asarray(inputs, float).reshape(-1, 3)
    step_ns = operator.index(step_ns)
    x_all = None
    if states is not None:
        x_all = np.asarray(states, float)
        if x_all.ndim != 2 or x_all.shape[1] != 6 or len(x_all) not in (len(u_all), len(u_all) + 1):
            raise ValueError(f'states of shape {x_all.shape} for {len(u_all)} inputs: expected ({len(u_all) + 1}, 6) '
                             f'or ({len(u_all)}, 6), [position m, velocity m/s] at the start of each input')
        if not np.all(np.isfinite(x_all)):
            bad = int(np.flatnonzero(~np.isfinite(x_all).all(axis=1))[0])
            raise ValueError(f'non-finite planned state {x_all[bad].tolist()} (row {bad})')
        x_all = x_all[:len(u_all)]
    return encode_plan(stamp_ns, WORLD_FRAME, [child_frame], u_all.tolist(), step_ns,
                       None if x_all is None else x_all[:, :3].tolist(), None if x_all is None else x_all[:, 3:].tolist())


def input_plan_msg(stamp_ns: int, inputs: np.ndarray, step_ns: int, child_frame: str, *, states=None):
    """:func:`input_plan_bytes` as a trajectory_msgs/MultiDOFJointTrajectory object (for callers that want one)."""
    from rclpy.serialization import deserialize_message
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    return deserialize_message(input_plan_bytes(stamp_ns, inputs, step_ns, child_frame, states=states),
                               MultiDOFJointTrajectory)


def plan_from_wire(wire, with_states: bool) -> tuple[int, np.ndarray, int, np.ndarray | None]:
    """(stamp [ns], inputs (K, 3) [m/s^2], step [ns], states (K, 6) or None) of a decoded ``cmd_plan``
    (:class:`..io.plan_cdr.PlanWire`), times in integers: the one definition of a plan a drone obeys.

    Raises ValueError naming the problem: wrong frame, no points, a point without exactly one
    acceleration, non-finite values, or points not evenly spaced from 0 to the nanosecond. With
    ``with_states``, ``states[k]`` = [position m, velocity m/s; world] planned for stamp + k step (point k's
    transform translation and linear velocity; rotation and angular velocity are not read), None when no point
    has a transform or a velocity (an input plan alone); also refused then: a point whose ``transforms`` or
    ``velocities`` do not hold exactly one entry when another point's do (none anywhere, or one in every
    point), non-finite positions or velocities. Without it the states are not read (None).
    """
    if wire.frame_id != WORLD_FRAME:
        raise ValueError(f"frame '{wire.frame_id}' (expected '{WORLD_FRAME}')")
    pts = wire.points
    if not pts:
        raise ValueError('no points')
    if any(len(pt.accelerations) != 1 for pt in pts):
        raise ValueError('every point needs exactly one acceleration')
    u = np.array([pt.accelerations[0][:3] for pt in pts], dtype=float)
    if not np.all(np.isfinite(u)):
        raise ValueError('non-finite accelerations')
    t = [pt.time_from_start_ns for pt in pts]
    step = t[1] - t[0] if len(t) > 1 else 0
    if t[0] != 0 or (len(t) > 1 and (step <= 0 or any(b - a != step for a, b in zip(t, t[1:])))):
        raise ValueError('points must start at time_from_start 0 and be evenly spaced')
    if not with_states or all(not pt.transforms and not pt.velocities for pt in pts):
        return wire.stamp_ns, u, step, None
    for k, pt in enumerate(pts):
        if len(pt.transforms) != 1 or len(pt.velocities) != 1:
            raise ValueError(f'point {k} of {len(pts)}: {len(pt.transforms)} transforms and {len(pt.velocities)} '
                             'velocities; a plan with planned states needs exactly one of each in every point')
    x = np.array([pt.transforms[0][:3] + pt.velocities[0][:3] for pt in pts], dtype=float)
    finite = np.isfinite(x)
    if not finite.all():
        k = int(np.flatnonzero(~finite.all(axis=1))[0])
        what = 'position' if not finite[k, :3].all() else 'velocity'
        raise ValueError(f'point {k}: non-finite planned {what} {x[k].tolist()}')
    return wire.stamp_ns, u, step, x


def _wire_of(msg):
    from rclpy.serialization import serialize_message

    return decode_plan(serialize_message(msg))


def input_plan_from_msg(msg) -> tuple[int, np.ndarray, int]:
    """(stamp [ns], inputs (K, 3) [m/s^2], step [ns]) of an input plan (:func:`input_plan_msg`), times in integers
    (:func:`plan_from_wire`; planned states, when the message has them, are not read here).
    """
    return plan_from_wire(_wire_of(msg), False)[:3]


def plan_states_from_msg(msg) -> tuple[int, np.ndarray, int, np.ndarray | None]:
    """(stamp [ns], inputs (K, 3) [m/s^2], step [ns], states (K, 6) or None) of a ``cmd_plan`` message
    (:func:`plan_from_wire` with its states).
    """
    return plan_from_wire(_wire_of(msg), True)


def drone_sim_statuses(msg) -> list:
    """The statuses of a DiagnosticArray that drones report as ``drone_<i>/sim`` (``drone_sim`` does; a drone
    of the user's own may too).
    """
    return [st for st in msg.status if st.name.startswith('drone_') and st.name.endswith('/sim')]


def drone_sim_counters(msg) -> dict[str, dict[str, int]]:
    """The integer counters (``late_commands``, ``rejected_commands``, clamps, ...) that each
    ``drone_sim`` reports on ``/diagnostics`` (status ``drone_<i>/sim``), by status name.
    """
    return {st.name: {kv.key: int(kv.value) for kv in st.values if kv.value.isdigit()} for st in drone_sim_statuses(msg)}


def subscribe_goal(node, i: int, callback) -> None:
    """Subscribe drone i's goal (``drone_<i>/goal``, geometry_msgs/PoseStamped) from reliable publishers of
    either durability: ``callback(i, position (3,) [m], frame_id)`` once per message.

    Two subscriptions: a transient-local one (the coordinator's latched goals, so a late joiner
    gets the goal in force) matches only transient-local publishers, so a volatile one takes the
    others (``create_publisher``'s default QoS, a user's own tool). A transient-local publisher
    reaches both; its messages are passed on once (the same publication time and sequence number).
    """
    from collections import deque

    from geometry_msgs.msg import PoseStamped

    seen: deque = deque(maxlen=32)

    def on_goal(msg, info) -> None:
        key = (info['source_timestamp'], info['publication_sequence_number'])
        if key in seen:
            return
        seen.append(key)
        p = msg.pose.position
        callback(i, np.array([p.x, p.y, p.z], dtype=float), msg.header.frame_id)

    for qos in (LATCHED, RELIABLE):
        node.create_subscription(PoseStamped, goal_topic(i), on_goal, qos)


def take_goal(node, goals, i: int, goal: np.ndarray, frame: str, diag_pub, status_name: str) -> bool:
    """Offer drone i a new goal [m] in ``frame`` (:meth:`..core.goals.GoalsInForce.offer`): log an accepted one;
    a refused one is logged once with the reason and reported at once on ``/diagnostics`` (WARN
    ``<status_name>``, naming the drone and the reason). Returns whether the goal in force changed.
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    decision = goals.offer(i, goal, frame)
    shown_goal = np.round(goal, 4).tolist()
    if decision.status == 'accepted':
        node.get_logger().info(f'drone {i}: new goal {shown_goal}')
    elif decision.status == 'refused':
        text = f'drone {i}: goal {shown_goal} refused: {decision.reason}'
        node.get_logger().warning(text)
        st = DiagnosticStatus(name=status_name, hardware_id=drone_ns(i), level=DiagnosticStatus.WARN, message=text,
                              values=[KeyValue(key='drone', value=str(i)), KeyValue(key='goal', value=str(shown_goal)),
                                      KeyValue(key='frame', value=frame), KeyValue(key='reason', value=decision.reason)])
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = node.get_clock().now().to_msg()
        diag_pub.publish(arr)
    return decision.status == 'accepted'


NO_CLOCK_WAIT_S = 2.0
"""Wall time [s] a node with ``use_sim_time`` waits for its first /clock message before it says there is none."""


def warn_without_clock(node, diag_pub, status_name: str, wait_s: float = NO_CLOCK_WAIT_S) -> None:
    """With ``use_sim_time``: when no /clock message arrives within ``wait_s`` of wall time, say so (a log
    warning, and WARN ``<status_name>`` on ``/diagnostics`` every ``wait_s`` until the clock comes), naming
    the parameter and the fix: ROS time then stands at 0 and a node that works on ROS time does nothing
    at all. Said OK (and logged) when the clock comes after all. The subscription is gone after the first
    message and the timer with it; a wall-clock timer, since a missing clock cannot be seen on ROS time.
    """
    if not node.get_parameter('use_sim_time').value:
        return
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.clock import Clock as WallClock
    from rclpy.clock import ClockType
    from rosgraph_msgs.msg import Clock

    state = {'seen': False, 'warned': False}

    def report(level, text: str) -> None:
        arr = DiagnosticArray(status=[DiagnosticStatus(name=status_name, hardware_id='clock', level=level, message=text)])
        arr.header.stamp = node.get_clock().now().to_msg()
        diag_pub.publish(arr)

    def on_clock(_msg) -> None:
        if state['seen']:
            return
        state['seen'] = True
        node.destroy_subscription(sub)
        node.destroy_timer(timer)
        if state['warned']:
            node.get_logger().info('/clock arrived: ROS time runs')
            report(DiagnosticStatus.OK, '/clock arrived')

    def check() -> None:
        if state['seen']:
            return
        text = (f'use_sim_time is true but no /clock message arrived in {wait_s:g} s of wall time: ROS time stands '
                'still and this node does nothing; start the clock (ros2 run drone_density_ros sim_clock) or run '
                'with -p use_sim_time:=false')
        if not state['warned']:
            node.get_logger().warning(text)
        state['warned'] = True
        report(DiagnosticStatus.WARN, text)

    sub = node.create_subscription(Clock, '/clock', on_clock, CLOCK_SUB)
    timer = node.create_timer(wait_s, check, clock=WallClock(clock_type=ClockType.STEADY_TIME))


DIAGNOSTICS_PERIOD_S = 1.0
"""Period of the per-tick nodes' /diagnostics [s of ROS time] (diagnostic_updater's default rate); a change
of what they report (a level, stale drones, violations) goes out at once."""


class DiagnosticsRate:
    """Whether a node's /diagnostics is due: every ``period_s`` of ROS time, and at once when ``key`` changes.

    The coordinator and monitor evaluate every tick (100 per wall second in a fast lock-step run);
    their per-tick values are on their own topics, /diagnostics is for operators' tools.
    """

    def __init__(self, period_s: float = DIAGNOSTICS_PERIOD_S):
        self.period_s = period_s
        self._last: tuple[float, Any] | None = None

    def due(self, t: float, key: Any = None) -> bool:
        """True (and remembered) when a report for ROS time t [s] with ``key`` should go out."""
        last = self._last
        if last is None or key != last[1] or t - last[0] >= self.period_s - 1e-9 or t < last[0]:
            self._last = (t, key)
            return True
        return False


class GraphNode(Node):
    """rclpy Node whose publishers and subscriptions have no QoS event handlers unless given.

    rclpy gives every publisher and subscription two default handlers (incompatible QoS,
    incompatible type) that only log; each is a waitable the Python executor polls on every
    wake-up: a fifth of a lock-step tick's time with N = 7 in one process. A peer with
    incompatible QoS is still reported on its own side (ROS tools keep the defaults).
    """

    def create_publisher(self, *args, **kwargs):
        """``Node.create_publisher`` without default QoS event handlers."""
        kwargs.setdefault('event_callbacks', PublisherEventCallbacks(use_default_callbacks=False))
        return super().create_publisher(*args, **kwargs)

    def create_subscription(self, *args, **kwargs):
        """``Node.create_subscription`` without default QoS event handlers."""
        kwargs.setdefault('event_callbacks', SubscriptionEventCallbacks(use_default_callbacks=False))
        return super().create_subscription(*args, **kwargs)


def heard(pub) -> bool:
    """Whether anything subscribes to ``pub`` now. Volatile topics published every tick are built only
    then: in Python, making and publishing a message nobody receives costs the executor time the graph needs.
    """
    return pub.get_subscription_count() > 0


def json_default(obj):
    """json.dumps default for numpy values."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(type(obj).__name__)


TAKE_RACE = "Unable to convert call argument '0' to Python object"
"""What rclpy raises when a take_message runs into the context being shut down (a SIGINT, ros/joint_state_publisher#117)."""

MAX_TAKE_RACES = 100
"""A node that meets :data:`TAKE_RACE` this often without a shutdown gives up (re-raises)."""


def _spin(rclpy, node) -> None:
    """``rclpy.spin(node)``, surviving :data:`TAKE_RACE`: the executor is inside take_message when a SIGINT shuts the
    context down, and ``rclpy.ok()`` can still be True at that instant, so the error is not proof of a failure. Spin
    again: during a shutdown the next spin returns or raises ExternalShutdownException at once; otherwise one message
    was lost and the node goes on (logged), up to :data:`MAX_TAKE_RACES` times. An rcl error once the context is
    shut down (``rclpy.ok()`` False: a publish, a wait set, a take that met the SIGINT's shutdown -- "context is
    invalid", "context is not valid", ...) is that shutdown: return. Any other error is raised.
    """
    from rclpy._rclpy_pybind11 import RCLError

    for _ in range(MAX_TAKE_RACES):
        try:
            rclpy.spin(node)
            return
        except RuntimeError as exc:
            if isinstance(exc, RCLError) and not rclpy.ok():
                return
            if TAKE_RACE not in str(exc):
                raise
            if rclpy.ok():
                node.get_logger().warning(f'a message could not be taken ({exc}); spinning on',
                                          throttle_duration_sec=1.0)
    rclpy.spin(node)


def run_node(make_node, argv=None, prog: str = '', summary: str = '', params: list[Param] | None = None,
             example: str = '') -> int:
    """Standard main: ``--help``, rclpy init, build the node, spin, clean shutdown.

    A :class:`ParameterError` or :class:`~..core.config_checks.ConfigError` from the node's
    construction is printed as one line and exits 2; otherwise the exit status is the node's
    ``exit_code`` attribute after :meth:`close` (0 when it has none).
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from ..core.config_checks import ConfigError

    argv = sys.argv if argv is None else argv
    user = argv[1:argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    if '-h' in user or '--help' in user:
        try:
            print(help_text(prog, summary, params or [], example))
        except BrokenPipeError:          # `--help | head`
            pass
        return 0
    rclpy.init(args=argv)
    node = None
    code = 0
    try:
        node = make_node()
        _spin(rclpy, node)
    except (ParameterError, ConfigError) as exc:
        print(f'error: {prog}: {exc}', file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        import signal
        signal.signal(signal.SIGINT, signal.SIG_IGN)    # a late Ctrl-C must not cut the cleanup short
        if node is not None:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            code = code or int(getattr(node, 'exit_code', 0))     # e.g. the recorder's 3: its bag is cut short
            node.destroy_node()
        rclpy.try_shutdown()
    return code
