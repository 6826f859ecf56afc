"""``ros2 run drone_density_ros replay BAG``: play a recorded bag back into a ROS graph, with its sim time.

Every selected topic is republished with its recorded QoS (reliability, durability: latched
topics stay latched) and the recorded bytes, unchanged. ``/clock`` is generated from the
recorded log times at the chosen rate (the bag's own ``/clock`` messages are not republished),
so nodes started with ``use_sim_time:=true`` see the recorded time: a fresh monitor or rerun
bridge re-lives the run. Between messages the clock advances smoothly at ``--clock-hz``.
With ``--start S`` the first S seconds are skipped, but the latest message of every latched
topic before S is still published at the start (late joiners need the goals).

Topics are republished under their recorded names made relative (``/drone_0/odom`` as
``drone_0/odom``), so in the root namespace they are the recorded ones and with
``-r __ns:=/run2`` they land under ``/run2``; the ROS-wide topics (:data:`GLOBAL_TOPICS`) stay
absolute. ``--ros-args -r`` remaps apply as to any node.
"""

from __future__ import annotations

import argparse
import heapq
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from mcap.reader import make_reader
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..core.config_checks import ConfigError
from ..core.yaml_safe import BAG_METADATA_LIMITS, parse_yaml
from ..io import BagReadError
from ..io.bag_files import bag_files, has_footer
from .recorder import message_class

__all__ = ['build_parser', 'BagIndex', 'TopicInfo', 'open_bag', 'recorded_qos', 'republished_name', 'GLOBAL_TOPICS', 'Player',
           'main', 'entry']

GLOBAL_TOPICS = frozenset({'/clock', '/tf', '/tf_static', '/diagnostics', '/rosout', '/parameter_events'})
"""ROS-wide topics: republished under their absolute names, whatever the namespace."""

EXAMPLES = """\
examples:
  replay bags/run1                                  # real time, all topics, /clock from the log times
  replay bags/run1 --rate 5 --loop                  # five times faster, over and over
  replay bags/run1 --start 3.5 --topics '^/drone_' '^/monitor/'
  replay bags/run1 --exclude '^/monitor/'  --ros-args -r __node:=replay2
  # then, e.g.: ros2 run drone_density_ros rerun_bridge --ros-args -p use_sim_time:=true
"""


def build_parser() -> argparse.ArgumentParser:
    """The command-line options of ``replay`` (everything before ``--ros-args``)."""
    p = argparse.ArgumentParser(prog='replay', description=__doc__.split('\n\n')[0].replace('``', ''),
                                epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('bag', help='bag folder (with metadata.yaml) or .mcap file')
    p.add_argument('--rate', type=float, default=1.0, help='playback speed factor (2 = twice as fast; default 1)')
    p.add_argument('--loop', action='store_true', help='start over at the end (the clock jumps back)')
    p.add_argument('--start', type=float, default=0.0, metavar='S', help='skip the first S seconds of the bag [s]')
    p.add_argument('--topics', nargs='+', default=None, metavar='REGEX',
                   help='only topics matching one of these regular expressions (re.search)')
    p.add_argument('--exclude', nargs='+', default=[], metavar='REGEX', help='never these topics (wins over --topics)')
    p.add_argument('--delay', type=float, default=1.0, metavar='S',
                   help='wall time to wait before playing, so subscribers can connect [s] (default 1)')
    p.add_argument('--clock-hz', type=float, default=100.0, help='/clock messages per wall second between messages (default 100)')
    p.add_argument('--linger', type=float, default=1.0, metavar='S',
                   help='wall time to stay up after the last message (reliable delivery, latched topics) [s] (default 1)')
    p.add_argument('--no-clock', action='store_true', help='do not publish /clock')
    return p


@dataclass
class TopicInfo:
    """A topic of the bag.

    Attributes
    ----------
    name, type_name : str
        Topic and ``pkg/msg/Type``.
    profiles : list of dict
        The offered QoS profiles recorded in the channel metadata.
    count : int
        Messages in the bag.
    """

    name: str
    type_name: str
    profiles: list
    count: int


@dataclass
class BagIndex:
    """The topics and time span of a complete bag.

    Attributes
    ----------
    files : list of pathlib.Path
        Its MCAP files.
    topics : dict of str to TopicInfo
        By name.
    start_ns, end_ns : int
        First and last log time [ns].
    """

    files: list
    topics: dict
    start_ns: int
    end_ns: int


def open_bag(path: str | Path) -> BagIndex:
    """Index a complete bag (topics, QoS, counts, time span) from its summaries.

    Parameters
    ----------
    path : str or pathlib.Path
        Bag folder or ``.mcap`` file.

    Returns
    -------
    BagIndex
        The index.

    Raises
    ------
    BagReadError
        Missing path, not MCAP, truncated (with the recovery command), or an unreadable summary.
    """
    files = bag_files(path)
    topics: dict[str, TopicInfo] = {}
    start = end = None
    for f in files:
        if not has_footer(f):
            raise BagReadError(f, f'the bag is truncated (recorder killed or disk full); repair it first: '
                                  f'bag_check {path} --recover NEW_FOLDER')
        try:
            with open(f, 'rb') as stream:
                summary = make_reader(stream).get_summary()
        except Exception as exc:  # the mcap library raises many kinds
            raise BagReadError(f, f'the summary cannot be read: {type(exc).__name__}: {exc}') from None
        if summary is None or summary.statistics is None:
            raise BagReadError(f, 'the file has no summary statistics; rewrite it with bag_check --recover')
        st = summary.statistics
        if st.message_count:
            start = st.message_start_time if start is None else min(start, st.message_start_time)
            end = st.message_end_time if end is None else max(end, st.message_end_time)
        for cid, ch in summary.channels.items():
            schema = summary.schemas.get(ch.schema_id)
            if schema is None or schema.encoding != 'ros2msg' or ch.message_encoding != 'cdr':
                continue
            info = topics.setdefault(ch.topic, TopicInfo(ch.topic, schema.name, _profiles(ch.metadata), 0))
            info.count += st.channel_message_counts.get(cid, 0)
    return BagIndex(files, topics, start or 0, end or 0)


def _profiles(metadata: dict) -> list:
    """The offered QoS profiles stored in a channel's metadata (empty if absent or unreadable)."""
    try:
        items = parse_yaml(metadata.get('offered_qos_profiles', '') or '[]', 'offered_qos_profiles', BAG_METADATA_LIMITS)
    except ConfigError:
        return []
    return [p for p in items or [] if isinstance(p, dict)]


def recorded_qos(profiles: list) -> QoSProfile:
    """The publisher QoS that reproduces the recorded publishers.

    Parameters
    ----------
    profiles : list of dict
        rosbag2 QoS dicts (``reliability``, ``durability``, ``depth``, ...).

    Returns
    -------
    rclpy.qos.QoSProfile
        Keep-last; reliable unless every recorded publisher was best effort; transient local
        (latched) when every recorded publisher was; depth = the largest recorded depth, or 1 for
        latched / 10 otherwise when the middleware did not report one.
    """
    rel = [str(p.get('reliability', 'reliable')) for p in profiles]
    dur = [str(p.get('durability', 'volatile')) for p in profiles]
    latched = bool(dur) and all(d == 'transient_local' for d in dur)
    best_effort = bool(rel) and all(r == 'best_effort' for r in rel)
    depth = max([int(p.get('depth', 0) or 0) for p in profiles] or [0])
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth or (1 if latched else 10),
                      reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def republished_name(topic: str) -> str:
    """The name a recorded topic is republished under: relative (resolved in the player's namespace), except the
    ROS-wide :data:`GLOBAL_TOPICS`.
    """
    return topic if topic in GLOBAL_TOPICS else topic.lstrip('/')


def _messages(files: list, topics: set[str]):
    """(log_time, topic, data) of the selected topics of all files, in log-time order."""
    def one(f):
        with open(f, 'rb') as stream:
            for _, channel, message in make_reader(stream).iter_messages(topics=sorted(topics), log_time_order=True):
                yield message.log_time, channel.topic, message.data
    return heapq.merge(*(one(f) for f in files), key=lambda item: item[0])


class Player:
    """Publishes a bag's messages and ``/clock`` on a node, paced by wall time.

    Parameters
    ----------
    node : rclpy.node.Node
        The node to publish on.
    index : BagIndex
        The bag.
    topics : list of str
        Topics to republish.
    args : argparse.Namespace
        rate, loop, start, clock_hz, no_clock.
    """

    def __init__(self, node, index: BagIndex, topics: list[str], args):
        from rosgraph_msgs.msg import Clock

        self.node, self.index, self.args = node, index, args
        self.Clock = Clock
        self.pubs = {}
        for name in topics:
            info = index.topics[name]
            self.pubs[name] = node.create_publisher(message_class(info.type_name), republished_name(name),
                                                    recorded_qos(info.profiles))
        self.latched = {n for n in topics
                        if recorded_qos(index.topics[n].profiles).durability == DurabilityPolicy.TRANSIENT_LOCAL}
        self.clock_pub = None if args.no_clock else node.create_publisher(
            Clock, '/clock', QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.published = dict.fromkeys(topics, 0)
        self.last_clock_ns = -1

    def _clock(self, t_ns: int) -> None:
        if self.clock_pub is None or t_ns == self.last_clock_ns:
            return
        msg = self.Clock()
        msg.clock.sec, msg.clock.nanosec = t_ns // 1_000_000_000, t_ns % 1_000_000_000
        self.clock_pub.publish(msg)
        self.last_clock_ns = t_ns

    def play_once(self, ok) -> bool:
        """One pass over the bag; returns False if ``ok()`` turned false (shutdown) meanwhile."""
        a = self.args
        t0 = self.index.start_ns + int(round(a.start * 1e9))
        step = 1.0 / a.clock_hz
        early: dict[str, bytes] = {}
        wall0 = None
        for log_time, topic, data in _messages(self.index.files, set(self.pubs)):
            if log_time < t0:
                if topic in self.latched:
                    early[topic] = data
                continue
            if wall0 is None:
                wall0 = time.monotonic()
                self._clock(t0)
                for name, payload in early.items():
                    self.pubs[name].publish(payload)
                    self.published[name] += 1
            target = wall0 + (log_time - t0) * 1e-9 / a.rate
            while True:
                if not ok():
                    return False
                now = time.monotonic()
                if now >= target:
                    break
                time.sleep(min(step, target - now))
                now = time.monotonic()
                self._clock(min(log_time, t0 + int((now - wall0) * a.rate * 1e9)))
            self._clock(log_time)
            self.pubs[topic].publish(data)
            self.published[topic] += 1
        if wall0 is None:                          # nothing after --start: still deliver the latched state
            self._clock(t0)
            for name, payload in early.items():
                self.pubs[name].publish(payload)
                self.published[name] += 1
        return True


def _select(index: BagIndex, include: list[str] | None, exclude: list[str]) -> list[str]:
    """The topics to republish (never /clock); raises ValueError for a bad regular expression."""
    inc = [re.compile(r) for r in include] if include else None
    exc = [re.compile(r) for r in exclude]
    out = []
    for name in sorted(index.topics):
        if name == '/clock':
            continue
        if inc is not None and not any(r.search(name) for r in inc):
            continue
        if any(r.search(name) for r in exc):
            continue
        out.append(name)
    return out


def main(argv=None) -> int:
    """Run ``replay``; returns the exit status (0 done, 2 bad input)."""
    argv = list(sys.argv if argv is None else argv)
    user = argv[1:argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    args = build_parser().parse_args(user)
    if not args.rate > 0 or not args.clock_hz > 0 or args.start < 0 or args.delay < 0 or args.linger < 0:
        print('error: replay: --rate and --clock-hz must be positive, --start, --delay and --linger non-negative',
              file=sys.stderr)
        return 2
    try:
        index = open_bag(args.bag)
        topics = _select(index, args.topics, args.exclude)
    except BagReadError as exc:
        print(f'error: replay: {exc}', file=sys.stderr)
        return 2
    except re.error as exc:
        print(f'error: replay: bad regular expression {exc.pattern!r}: {exc}', file=sys.stderr)
        return 2
    missing = [t for t in topics if message_class(index.topics[t].type_name) is None]
    for t in missing:
        print(f'warning: replay: {t}: type {index.topics[t].type_name} is not installed; not replayed', file=sys.stderr)
    topics = [t for t in topics if t not in missing]
    if not topics:
        print(f'error: replay: no topic of {args.bag} to replay (topics in the bag: {", ".join(sorted(index.topics)) or "none"})',
              file=sys.stderr)
        return 2
    return _run(args, index, topics, argv)


def _run(args, index: BagIndex, topics: list[str], argv: list[str]) -> int:
    """The ROS part of :func:`main`: the node and the playback loop.

    The node is never spun: it only publishes, and a second thread waiting in an executor while a
    signal shuts the context down is a crash risk (seen as SIGSEGV at exit). SIGINT / SIGTERM shut
    the context down (rclpy's handlers); the loop notices through ``rclpy.ok()``.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from .common import GraphNode

    rclpy.init(args=argv)
    node = GraphNode('replay', start_parameter_services=False)
    log = node.get_logger()
    code = 0
    try:
        player = Player(node, index, topics, args)
        span = (index.end_ns - index.start_ns) * 1e-9
        log.info(f'replaying {sum(index.topics[t].count for t in topics)} messages on {len(topics)} topics, '
                 f'{index.start_ns * 1e-9:.3f}..{index.end_ns * 1e-9:.3f} s ({span:.2f} s) from {args.start:g} s '
                 f'at rate {args.rate:g}{", looping" if args.loop else ""}')
        ok = rclpy.ok
        _sleep(args.delay, ok)
        passes = 0
        while ok():
            if not player.play_once(ok):
                break
            passes += 1
            if not args.loop:
                break
            log.info(f'pass {passes} done; starting over (the clock jumps back to {index.start_ns * 1e-9 + args.start:.3f} s)')
        if ok():
            _sleep(args.linger, ok)
            # reliable subscribers that lag behind (a busy machine) still get every message before the writers go
            from rclpy.duration import Duration
            deadline = time.monotonic() + ACK_TIMEOUT_S
            unacked = [name for name, pub in player.pubs.items()
                       if not pub.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))]
            if unacked:
                log.warning(f'{len(unacked)} topics not acknowledged by every subscriber within {ACK_TIMEOUT_S:g} s: '
                            f'{unacked[:5]}')
            log.info(f'replayed {sum(player.published.values())} messages on {len(topics)} topics in {passes} pass(es)')
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except BagReadError as exc:
        print(f'error: replay: {exc}', file=sys.stderr)
        code = 2
    except Exception:
        if rclpy.ok():
            raise
        # a signal shut the context down between the check and a publish: a normal stop
    finally:
        for step in (node.destroy_node, rclpy.try_shutdown):
            try:
                step()
            except KeyboardInterrupt:              # a signal delivered late: we are stopping anyway
                pass
    return code


ACK_TIMEOUT_S = 10.0
"""After the last message: how long [s of wall time] reliable publishers wait for every subscriber's acknowledgement."""


def _sleep(seconds: float, ok) -> None:
    """Sleep [s of wall time] in small steps, returning early on shutdown."""
    end = time.monotonic() + seconds
    while ok() and time.monotonic() < end:
        time.sleep(min(0.05, max(0.0, end - time.monotonic())))


def entry():
    """Console-script entry (a Ctrl-C before the node is up exits quietly with 130)."""
    try:
        code = main()
    except KeyboardInterrupt:
        code = 130
    raise SystemExit(code)
