"""``recorder``: record every topic of the graph into a rosbag2-compatible MCAP bag.

Topics are discovered as they appear (a wall-time poll of the ROS graph, so discovery works
before ``/clock`` runs) and subscribed *raw*: the CDR bytes are written exactly as received,
with the publishers' offered QoS profiles and the type hash in the channel metadata (what
``ros2 bag record`` stores). The subscription matches the publishers: reliable when every
publisher is reliable, transient local (latched) when every publisher is. Log times are the
node's ROS clock (sim time with ``use_sim_time:=true``); messages that arrive before the first
``/clock`` message (latched goals, typically) are held back and logged at that first clock time.

The bag is ``<output_dir>/<bag_name>/<bag_name>_0.mcap`` plus ``metadata.yaml``. Chunks are
flushed at the latest ``max_chunk_age_s`` after their first message, so a killed recorder
loses at most about that much data (``bag_check BAG --recover OUT`` repairs the file).
SIGINT / SIGTERM close the file properly. An unwritable folder or a full disk is reported at
once, with the path, in the log and as an ERROR on ``/diagnostics``; the recorder then stops
writing and stays alive, so the graph keeps running, and exits with status 3 (its bag is missing
or cut short: the chunks flushed before the failure stay readable). Counters (messages received / written
per topic) are published on the latched ``~/status`` (``/recorder/status`` in the default graph; JSON) and on
``/diagnostics``.

The node runs composed too: ``Recorder(parameter_overrides=[...])`` in any executor, with
:meth:`Recorder.close` called before ``destroy_node()``.
"""

from __future__ import annotations

import importlib
import json
import os
import re
import sys
import threading
import time
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import String

from ..core.scenario import load_scenario
from ..io import BagWriteError, BagWriter, MessageDefinitionError
from ..io.bag_writer import DEFAULT_CHUNK_SIZE
from .common import CLOCK_SUB, LATCHED, GraphNode, Param, ParameterError, declare_parameters, run_node

__all__ = ['Recorder', 'PARAMS', 'message_class', 'subscription_qos', 'default_bag_name', 'main', 'entry']

PARAMS = [
    Param('output_dir', '.', 'folder in which the bag folder is created (made if missing)'),
    Param('bag_name', '', 'bag folder name, the file is <bag_name>_0.mcap; empty: rosbag2_YYYY_MM_DD-HH_MM_SS'),
    Param('include', ['.*'], 'record the topics whose name matches one of these regular expressions (re.search)'),
    Param('exclude', ['^/parameter_events$'],
          "never record topics matching one of these (wins over include; '' entries are ignored, so [''] excludes nothing)"),
    Param('include_hidden', False, 'also record hidden topics (a name component starting with _)'),
    Param('scenario', '', 'scenario YAML stored in the bag (custom_data scenario_yaml): analyze reads radii, airspace, goals'),
    Param('discovery_period_s', 0.5, 'wall-time period of the topic discovery poll [s]', 0.01, 60.0),
    Param('chunk_size', DEFAULT_CHUNK_SIZE, 'close a chunk once its messages reach this many bytes', 1024, 1 << 30),
    Param('max_chunk_age_s', 1.0, 'flush a chunk at the latest this long [s, wall] after its first message '
          '(bounds what a killed recorder loses)', 0.01, 3600.0),
    Param('fsync', False, 'fsync the file after every chunk (survives power loss, costs a disk sync per chunk)'),
    Param('queue_depth', 1000, 'depth of every subscription queue [messages]', 1, 1000000),
    Param('status_period_s', 1.0, 'wall-time period of /recorder/status and /diagnostics [s]', 0.05, 3600.0),
]

SUMMARY = __doc__.split('\n\n')[0].replace('``', '')
STATUS_TOPIC = '~/status'
"""The recorder's status (private: ``/recorder/status`` for the node ``recorder`` in ``/``)."""
MAX_HELD = 100000
"""Messages held back while waiting for the first /clock message (beyond: logged at ROS time now)."""

_message_classes: dict[str, Any] = {}


def message_class(type_name: str):
    """The Python class of a ROS message type.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type``.

    Returns
    -------
    type or None
        The class (``rosidl_runtime_py.utilities.get_message`` when that package is installed,
        else ``importlib`` of ``pkg.msg``), or ``None`` when the type is not installed.
    """
    if type_name in _message_classes:
        return _message_classes[type_name]
    cls = None
    try:
        from rosidl_runtime_py.utilities import get_message
    except ImportError:
        get_message = None
    try:
        if get_message is not None:
            cls = get_message(type_name)
        else:
            package, folder, short = type_name.split('/')
            cls = getattr(importlib.import_module(f'{package}.{folder}'), short)
    except (ValueError, ImportError, AttributeError):
        cls = None
    _message_classes[type_name] = cls
    return cls


def subscription_qos(publishers, depth: int) -> QoSProfile:
    """The subscription QoS that receives from every publisher of a topic, as rosbag2 chooses it.

    Parameters
    ----------
    publishers : list of rclpy.topic_endpoint_info.TopicEndpointInfo
        The publishers' endpoint info (``get_publishers_info_by_topic``).
    depth : int
        History depth of the subscription [messages].

    Returns
    -------
    rclpy.qos.QoSProfile
        Keep-last ``depth``; reliable only if every publisher is reliable (else best effort, which
        matches both); transient local only if every publisher is (else volatile).
    """
    profiles = [p.qos_profile for p in publishers]
    reliable = bool(profiles) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in profiles)
    latched = bool(profiles) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in profiles)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(depth),
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def default_bag_name(now: float | None = None) -> str:
    """``rosbag2_YYYY_MM_DD-HH_MM_SS`` of the local wall time, as ``ros2 bag record`` names bags.

    Parameters
    ----------
    now : float, optional
        Wall time [s since the epoch]; default: now.

    Returns
    -------
    str
        The folder name.
    """
    return time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S', time.localtime(now))


def _compile(patterns: list[str], name: str) -> list[re.Pattern]:
    """Compile the non-empty regular expressions of a parameter (ParameterError names a bad one)."""
    out = []
    for text in patterns:
        if not text:
            continue
        try:
            out.append(re.compile(text))
        except re.error as exc:
            raise ParameterError(f"parameter '{name}': {text!r} is not a regular expression ({exc})") from None
    return out


def _hidden(topic: str) -> bool:
    """Whether a topic name has a component starting with ``_`` (ROS hidden topics)."""
    return any(part.startswith('_') for part in topic.split('/'))


class _Topic:
    """Book-keeping of one recorded topic."""

    def __init__(self, name: str, type_name: str, qos: QoSProfile):
        self.name = name
        self.type_name = type_name
        self.qos = qos
        self.subscription = None
        self.received = 0
        self.written = 0


class Recorder(GraphNode):
    """The recorder node (see the module docstring).

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (``parameter_overrides``, ``context``, ``namespace``, ...).

    Attributes
    ----------
    bag_path : pathlib.Path
        The bag folder.
    writer : BagWriter or None
        The open writer (``None`` if opening failed).
    error : str or None
        What went wrong with the bag, with the path, once writing has stopped.
    """

    def __init__(self, **kwargs):
        super().__init__('recorder', **kwargs)
        p = declare_parameters(self, PARAMS)
        self.include = _compile(list(p['include']), 'include')
        self.exclude = _compile(list(p['exclude']), 'exclude')
        self.include_hidden = bool(p['include_hidden'])
        self.depth = int(p['queue_depth'])
        self.sim_time = bool(self.get_parameter('use_sim_time').value)
        self.topics: dict[str, _Topic] = {}
        self._ignored: set[str] = set()
        self._warned: set[str] = set()
        self._held: list[tuple[str, bytes]] = []
        self._clock_ns: int | None = None            # latest /clock seen by our own subscription [ns]
        self.error: str | None = None
        self.closed = False
        custom = self._custom_data(p['scenario'])
        self.status_pub = self.create_publisher(String, STATUS_TOPIC, LATCHED)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.bag_path = self._bag_folder(p['output_dir'], p['bag_name'])
        self.writer: BagWriter | None = None
        try:
            self.writer = BagWriter(self.bag_path, chunk_size=int(p['chunk_size']), max_chunk_age_s=p['max_chunk_age_s'],
                                    fsync=bool(p['fsync']), custom_data=custom)
        except BagWriteError as exc:
            self._fail(exc)
        if self.sim_time:
            self.create_subscription(ClockMsg, '/clock', self._on_clock, CLOCK_SUB)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        # Wall-time timers: discovery and disk flushing are I/O, not logic, and must run before /clock does.
        self.create_timer(p['discovery_period_s'], self.discover, clock=wall)
        self.create_timer(min(0.1, p['max_chunk_age_s'] / 5.0), self._flush_if_due, clock=wall)
        self.create_timer(p['status_period_s'], self.publish_status, clock=wall)
        if self.writer is not None:
            self.get_logger().info(f'recording to {self.writer.path} (log time: '
                                   f'{"sim time from /clock" if self.sim_time else "ROS time = system time"})')
        self.discover()
        self.publish_status()

    # -- set-up ----------------------------------------------------------------------------------
    @staticmethod
    def _bag_folder(output_dir: str, bag_name: str) -> Path:
        """The bag folder; a default name gets ``_1``, ``_2``, ... if the folder exists already."""
        out = Path(os.path.expanduser(output_dir or '.'))
        if bag_name:
            if '/' in bag_name or bag_name in ('.', '..'):
                raise ParameterError(f"parameter 'bag_name' = {bag_name!r}: must be a plain folder name")
            return out / bag_name
        base = default_bag_name()
        folder, k = out / base, 0
        while folder.exists():
            k += 1
            folder = out / f'{base}_{k}'
        return folder

    @staticmethod
    def _custom_data(scenario: str) -> dict[str, str]:
        """custom_data of the bag: the scenario file and its text (validated first)."""
        if not scenario:
            return {}
        load_scenario(scenario)                    # ConfigError names the field (exit 2 from run_node)
        try:
            text = Path(scenario).read_text(encoding='utf-8')
        except OSError as exc:
            raise ParameterError(f"parameter 'scenario' = {scenario!r}: {exc.strerror}") from None
        return {'scenario_file': str(Path(scenario).resolve()), 'scenario_yaml': text}

    def wanted(self, topic: str) -> bool:
        """Whether a topic name passes the hidden / include / exclude filters.

        Parameters
        ----------
        topic : str
            Fully qualified topic name.

        Returns
        -------
        bool
            True if it should be recorded.
        """
        if _hidden(topic) and not self.include_hidden:
            return False
        if not any(r.search(topic) for r in self.include):
            return False
        return not any(r.search(topic) for r in self.exclude)

    # -- discovery -------------------------------------------------------------------------------
    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    def discover(self) -> None:
        """Subscribe every new wanted topic that has a publisher; adapt the QoS of known topics."""
        if self.writer is None or self.error is not None or self.closed:
            return
        for name, types in self.get_topic_names_and_types():
            if name in self._ignored:
                continue
            if name in self.topics:
                self._adapt_qos(self.topics[name])
                continue
            if not self.wanted(name):
                self._ignored.add(name)
                continue
            if len(types) != 1:
                self._warn_once(name, f'{name}: published with several types {types}; not recorded')
                continue
            publishers = self.get_publishers_info_by_topic(name)
            if not publishers:
                continue                           # only subscribers so far: wait for a publisher
            self._add(name, types[0], publishers)

    def _add(self, name: str, type_name: str, publishers) -> None:
        """Create the bag channel and the raw subscription of a topic."""
        cls = message_class(type_name)
        if cls is None:
            self._warn_once(name, f'{name}: type {type_name} is not installed here; not recorded')
            self._ignored.add(name)
            return
        digests = {str(p.topic_type_hash) for p in publishers} - {'', 'None'}
        try:
            self.writer.add_topic(name, type_name, [p.qos_profile for p in publishers],
                                  rihs01=digests.pop() if len(digests) == 1 else None)
        except MessageDefinitionError as exc:
            self._warn_once(name, f'{name}: {exc}; not recorded')
            self._ignored.add(name)
            return
        except BagWriteError as exc:
            self._fail(exc)
            return
        topic = _Topic(name, type_name, subscription_qos(publishers, self.depth))
        self.topics[name] = topic
        self._subscribe(topic)
        self.get_logger().info(f'recording {name} [{type_name}] '
                               f'({topic.qos.reliability.name.lower()}, {topic.qos.durability.name.lower()})')

    def _subscribe(self, topic: _Topic) -> None:
        cls = message_class(topic.type_name)
        topic.subscription = self.create_subscription(cls, topic.name, lambda data, t=topic: self.on_message(t, data),
                                                      topic.qos, raw=True)

    def _adapt_qos(self, topic: _Topic) -> None:
        """Re-subscribe with weaker QoS when a new publisher offers less than we request."""
        publishers = self.get_publishers_info_by_topic(topic.name)
        if not publishers:
            return
        want = subscription_qos(publishers, self.depth)
        weaker = ((topic.qos.reliability == ReliabilityPolicy.RELIABLE and want.reliability != ReliabilityPolicy.RELIABLE)
                  or (topic.qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
                      and want.durability != DurabilityPolicy.TRANSIENT_LOCAL))
        if not weaker:
            return
        self.get_logger().warning(f'{topic.name}: a new publisher offers weaker QoS; re-subscribing '
                                  f'{want.reliability.name.lower()}, {want.durability.name.lower()}')
        self.destroy_subscription(topic.subscription)
        topic.qos = want
        self._subscribe(topic)

    # -- data ------------------------------------------------------------------------------------
    def _on_clock(self, msg: ClockMsg) -> None:
        """Our own view of /clock: the first message releases the held-back messages at its time."""
        t = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
        first = self._clock_ns is None
        self._clock_ns = t                         # the latest, not the largest: a replayed clock may jump back
        if first and self._held:
            held, self._held = self._held, []
            for topic, data in held:
                self._write(self.topics[topic], data, t)

    def log_time_ns(self) -> int:
        """The log time of a message received now: the ROS clock [ns] (never behind the latest /clock seen).

        Returns
        -------
        int
            Nanoseconds of ROS time.
        """
        now = self.get_clock().now().nanoseconds
        return now if self._clock_ns is None else max(now, self._clock_ns)

    def on_message(self, topic: _Topic, data: bytes) -> None:
        """Write one received message (raw CDR bytes) with the current ROS time.

        Parameters
        ----------
        topic : _Topic
            The topic's book-keeping.
        data : bytes
            The serialized message as received.
        """
        topic.received += 1
        if self.writer is None or self.error is not None or self.closed:
            return
        if self.sim_time and self._clock_ns is None and len(self._held) < MAX_HELD:
            self._held.append((topic.name, data))
            return
        self._write(topic, data, self.log_time_ns())

    def _write(self, topic: _Topic, data: bytes, log_time_ns: int) -> None:
        if self.error is not None or self.closed:
            return
        try:
            self.writer.write(topic.name, data, log_time_ns)
        except BagWriteError as exc:
            self._fail(exc)
            return
        topic.written += 1

    def _flush_if_due(self) -> None:
        if self.writer is None or self.error is not None or self.closed:
            return
        try:
            self.writer.flush_if_due()
        except BagWriteError as exc:
            self._fail(exc)

    def _fail(self, exc: BagWriteError) -> None:
        """Stop writing, report the path and the reason at once (log, /diagnostics, /recorder/status)."""
        if self.error is not None:
            return
        self.error = str(exc)
        self.get_logger().error(f'{self.error}; recording stopped, the graph keeps running')
        self.publish_status()

    # -- reporting -------------------------------------------------------------------------------
    @property
    def exit_code(self) -> int:
        """The process's exit status after :meth:`close`: 3 when writing the bag failed (missing or cut short), else 0."""
        return 3 if self.error is not None else 0

    def status(self) -> dict[str, Any]:
        """The recorder's state and counters (what ``/recorder/status`` carries).

        Returns
        -------
        dict
            ``state`` (recording / failed / closed), ``bag``, ``file``, ``error``, totals and per-topic
            ``{type, received, written}``; ``flushed`` is what survives a killed process.
        """
        state = 'failed' if self.error else 'closed' if self.closed else 'recording'
        return {
            'state': state, 'bag': str(self.bag_path.resolve()) if self.bag_path else '',
            'file': str(self.writer.path.resolve()) if self.writer else '', 'error': self.error,
            'ros_time_s': self.get_clock().now().nanoseconds * 1e-9,
            'messages_received': sum(t.received for t in self.topics.values()),
            'messages_written': sum(t.written for t in self.topics.values()),
            'messages_flushed': self.writer.durable_message_count if self.writer else 0,
            'held_until_first_clock': len(self._held),
            'topics': {t.name: {'type': t.type_name, 'received': t.received, 'written': t.written}
                       for t in self.topics.values()},
        }

    def publish_status(self) -> None:
        """Publish ``/recorder/status`` (latched JSON) and the ``recorder`` status on ``/diagnostics``."""
        st = self.status()
        diag = DiagnosticStatus(name='recorder', hardware_id=st['bag'])
        diag.level = DiagnosticStatus.ERROR if self.error else DiagnosticStatus.OK
        diag.message = self.error or (f'{st["state"]}: {st["messages_written"]} messages on {len(self.topics)} topics '
                                      f'to {st["file"]}')
        diag.values = [KeyValue(key=k, value=str(st[k])) for k in
                       ('state', 'bag', 'messages_received', 'messages_written', 'messages_flushed')]
        diag.values += [KeyValue(key=name, value=f'received {t["received"]}, written {t["written"]}')
                        for name, t in st['topics'].items()]
        arr = DiagnosticArray(status=[diag])
        arr.header.stamp = self.get_clock().now().to_msg()
        try:
            self.status_pub.publish(String(data=json.dumps(st)))
            self.diag_pub.publish(arr)
        except Exception as exc:  # the context may already be shut down (closing after a signal)
            self.get_logger().debug(f'status not published: {exc}')

    def _close_writer(self) -> None:
        try:
            self.writer.close()
        except BagWriteError as exc:
            self.error = str(exc)
            self.get_logger().error(self.error)

    def close(self) -> None:
        """Write the held-back messages, finish the bag (summary, metadata) and publish the final status."""
        if self.closed:
            return
        if self.writer is not None and self.error is None:
            held, self._held = self._held, []
            for topic, data in held:
                self._write(self.topics[topic], data, self.log_time_ns())
        self.closed = True
        if self.writer is not None:
            # Finish in a worker thread: a SIGINT delivered late (KeyboardInterrupt, main thread only) must
            # not cut the summary short; the main thread just keeps waiting for it.
            worker = threading.Thread(target=self._close_writer, name='recorder-close')
            worker.start()
            while worker.is_alive():
                try:
                    worker.join()
                except KeyboardInterrupt:
                    pass
        st = self.status()
        if self.writer is not None and self.error is None:
            text = f'bag {self.writer.path}: {st["messages_written"]} messages on {len(self.topics)} topics'
            if self.context.ok():
                self.get_logger().info(text)
            else:                                  # after a signal: the logger's /rosout publisher is gone
                print(f'[recorder] {text}', file=sys.stderr)
        self.publish_status()


def main(argv=None) -> int:
    """Entry point of ``recorder``."""
    return run_node(Recorder, argv, 'recorder', SUMMARY, PARAMS,
                    'ros2 run drone_density_ros recorder --ros-args -p use_sim_time:=true -p output_dir:=bags '
                    "-p bag_name:=run1 -p exclude:=\"['^/rosout$', '^/parameter_events$']\"")


def entry():
    """Console-script entry."""
    raise SystemExit(main())
