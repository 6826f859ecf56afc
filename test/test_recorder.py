"""The `recorder` executable against real publishers over DDS: contents read back by three readers, kills, bad folders.

Every test uses its own ROS_DOMAIN_ID (``ros_domains``: per xdist worker, a counter) with LOCALHOST discovery, in
the test process and in every subprocess. Also holds the process / ROS helpers the other
recording tests import.
"""

import array
import json
import os
import shutil
import signal
import subprocess
import threading
import time
from contextlib import contextmanager
from itertools import zip_longest
from pathlib import Path

import numpy as np
import pytest
import rclpy
import yaml
from conftest import ROOT
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped, PoseStamped, TransformStamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from ros_domains import next_domain
from std_msgs.msg import Float64, String
from tf2_msgs.msg import TFMessage

from drone_density_ros.io import check_bag, read_bag, type_hash
from drone_density_ros.nodes.common import LATCHED

pytestmark = pytest.mark.ros

BIN = ROOT / 'install' / 'drone_density_ros' / 'lib' / 'drone_density_ros'


# -- helpers shared with test_replay_analyze / test_rerun_browser -------------------------------

def ros_env(domain):
    """The subprocess environment for a domain (also exported to the test process, which creates nodes)."""
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return dict(os.environ, PYTHONUNBUFFERED='1', RCUTILS_COLORIZED_OUTPUT='0')


def start(exe, args, env, log_dir, name=None):
    """Start an installed executable; stdout/stderr go to files in log_dir (see `output`)."""
    name = name or exe
    out = open(Path(log_dir) / f'{name}.out', 'w')
    err = open(Path(log_dir) / f'{name}.err', 'w')
    proc = subprocess.Popen([str(BIN / exe), *args], stdout=out, stderr=err, env=env, cwd=log_dir)
    proc.log_files = (Path(log_dir) / f'{name}.out', Path(log_dir) / f'{name}.err')
    return proc


def output(proc):
    """(stdout, stderr) of a process started with `start`, so far."""
    return tuple(p.read_text() for p in proc.log_files)


def stop(proc, sig=signal.SIGINT, timeout=30):
    """Signal a process and wait for it; returns its exit status."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(10)
        raise AssertionError(f'{proc.args[0]} did not stop within {timeout} s after {sig!r}: {output(proc)}') from None


def wait_for(cond, timeout, what):
    """Poll cond() until true; fail with `what` (a string, or a callable giving one) after timeout [s of wall time]."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(0.02)
    raise AssertionError(f'timed out after {timeout} s waiting for {what() if callable(what) else what}')


@contextmanager
def ros_node(domain, name='test_node', sim_time=False):
    """A node of the test process on its own context and domain, spun by a background executor."""
    ros_env(domain)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    overrides = [Parameter('use_sim_time', value=True)] if sim_time else []
    node = Node(name, context=ctx, parameter_overrides=overrides)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        yield node
    finally:
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()
        ctx.try_shutdown()
        thread.join(5.0)


def qos(depth=1000, reliable=True, latched=False):
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def clock_msg(t_ns):
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = t_ns // 1_000_000_000, t_ns % 1_000_000_000
    return msg


class StatusWatch:
    """The latest /recorder/status JSON and /diagnostics recorder status seen by a node."""

    def __init__(self, node):
        self.status = None
        self.diag = None
        node.create_subscription(String, '/recorder/status', self._on_status, LATCHED)
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)

    def _on_status(self, msg):
        self.status = json.loads(msg.data)

    def _on_diag(self, msg):
        for st in msg.status:
            if st.name == 'recorder':
                self.diag = st

    def written(self, topic):
        return (self.status or {}).get('topics', {}).get(topic, {}).get('written', 0)


def plain(obj, template):
    """Field values of a decoded message (rclpy, rosbags or mcap_ros2), following the rclpy template's fields."""
    if hasattr(template, 'get_fields_and_field_types'):
        return {name: plain(getattr(obj, name), getattr(template, name)) for name in template.get_fields_and_field_types()}
    if isinstance(template, bytes) and len(template) == 1:  # a `byte` scalar is bytes in rclpy, int elsewhere
        return obj[0] if isinstance(obj, (bytes, bytearray)) else int(obj)
    if isinstance(template, (list, tuple, np.ndarray, array.array, bytes, bytearray)):
        return [plain(o, t) for o, t in zip_longest(list(obj), list(template))]
    if template is None:
        return repr(obj)
    return obj.item() if isinstance(obj, np.generic) else obj


# -- the messages of the main test -----------------------------------------------------------

T0_NS = 1_000_000_000_000          # sim time of the first /clock message: 1000 s
STEP_NS = 20_000_000               # 50 Hz


def stamp_of(t_ns):
    from builtin_interfaces.msg import Time
    return Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


def make(topic, k, t_ns):
    if topic == '/drone_0/odom':
        m = Odometry()
        m.header.stamp, m.header.frame_id, m.child_frame_id = stamp_of(t_ns), 'world', 'drone_0/base_link'
        m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z = 0.01 * k, -0.5 * k, 2.0 + k
        m.pose.pose.orientation.w = 1.0
        m.pose.covariance = [float(k + j) for j in range(36)]
        m.twist.twist.linear.x = 2.5 - 0.125 * k
        return m
    if topic == '/tf':
        t = TransformStamped()
        t.header.stamp, t.header.frame_id, t.child_frame_id = stamp_of(t_ns), 'world', 'drone_0/base_link'
        t.transform.translation.x, t.transform.translation.y = float(k), 0.25 * k
        t.transform.rotation.w = 1.0
        return TFMessage(transforms=[t])
    if topic == '/drone_0/cmd_accel':
        m = AccelStamped()
        m.header.stamp, m.header.frame_id = stamp_of(t_ns), 'world'
        m.accel.linear.x, m.accel.linear.y, m.accel.linear.z = 3.0 * k, -1.5, float(k % 7)
        return m
    if topic == '/coordinator/stats':
        return String(data=json.dumps({'tick': k, 't': t_ns * 1e-9, 'status': 'solved', 'solve_time_ms': 1.5 * k}))
    if topic == '/monitor/min_margin_m':
        return Float64(data=0.001 * k - 0.05)
    raise AssertionError(topic)


TYPES = {'/drone_0/odom': 'nav_msgs/msg/Odometry', '/tf': 'tf2_msgs/msg/TFMessage',
         '/drone_0/cmd_accel': 'geometry_msgs/msg/AccelStamped', '/coordinator/stats': 'std_msgs/msg/String',
         '/monitor/min_margin_m': 'std_msgs/msg/Float64', '/drone_0/goal': 'geometry_msgs/msg/PoseStamped',
         '/clock': 'rosgraph_msgs/msg/Clock'}
CLASSES = {'/drone_0/odom': Odometry, '/tf': TFMessage, '/drone_0/cmd_accel': AccelStamped, '/coordinator/stats': String,
           '/monitor/min_margin_m': Float64, '/drone_0/goal': PoseStamped, '/clock': Clock}
EARLY = ('/drone_0/odom', '/tf')                                            # publishers before the recorder starts
LATE = ('/drone_0/cmd_accel', '/coordinator/stats', '/monitor/min_margin_m')  # publishers after it runs
STEPS = 200


def goal_msg():
    g = PoseStamped()
    g.header.frame_id = 'world'
    g.pose.position.x, g.pose.position.y, g.pose.position.z = 1.5, 2.5, 3.5
    g.pose.orientation.w = 1.0
    return g


@pytest.fixture(scope='module')
def recording(tmp_path_factory):
    """Record 5 topics x 200 messages at 50 Hz, a latched goal and /clock (sim time from 1000 s)."""
    tmp = tmp_path_factory.mktemp('recorder')
    domain = next_domain()
    env = ros_env(domain)
    published = {t: [] for t in TYPES}
    with ros_node(domain) as node:
        watch = StatusWatch(node)
        clock_pub = node.create_publisher(Clock, '/clock', qos(100))
        goal_pub = node.create_publisher(PoseStamped, '/drone_0/goal', LATCHED)
        pubs = {t: node.create_publisher(CLASSES[t], t, qos()) for t in EARLY}
        goal_pub.publish(goal_msg())                      # before the recorder exists: only latching delivers it
        published['/drone_0/goal'].append((None, goal_msg()))
        rec = start('recorder', ['--ros-args', '-p', 'use_sim_time:=true', '-p', f'output_dir:={tmp}', '-p', 'bag_name:=run',
                                 '-p', "exclude:=['^/rosout$', '^/parameter_events$']", '-p', 'status_period_s:=0.2',
                                 '-p', 'max_chunk_age_s:=0.5'], env, tmp)
        try:
            wait_for(lambda: clock_pub.get_subscription_count() >= 2 and goal_pub.get_subscription_count() >= 1
                     and all(p.get_subscription_count() >= 1 for p in pubs.values()), 60, 'the recorder to subscribe')
            clock_pub.publish(clock_msg(T0_NS))
            published['/clock'].append((T0_NS, clock_msg(T0_NS)))
            for t in LATE:
                pubs[t] = node.create_publisher(CLASSES[t], t, qos(reliable=t != '/monitor/min_margin_m'))
            wait_for(lambda: all(pubs[t].get_subscription_count() >= 1 for t in LATE), 60, 'the late topics to be found')
            next_wall = time.monotonic()
            for k in range(STEPS):
                t_ns = T0_NS + (k + 1) * STEP_NS
                clock_pub.publish(clock_msg(t_ns))
                published['/clock'].append((t_ns, clock_msg(t_ns)))
                for topic, pub in pubs.items():
                    msg = make(topic, k, t_ns)
                    pub.publish(msg)
                    published[topic].append((t_ns, msg))
                next_wall += STEP_NS * 1e-9
                time.sleep(max(0.0, next_wall - time.monotonic()))
            wait_for(lambda: all(watch.written(t) >= STEPS for t in pubs), 30, 'the recorder to write every message')
            status_before_stop = dict(watch.status)
        finally:
            rc = stop(rec)
    return {'bag': tmp / 'run', 'published': published, 'rc': rc, 'status': status_before_stop, 'proc': rec}


def test_recorder_exits_cleanly_with_a_complete_bag(recording):
    assert recording['rc'] == 0, output(recording['proc'])
    report = check_bag(recording['bag'])
    assert report.complete and not report.problems, str(report)
    assert (recording['bag'] / 'metadata.yaml').is_file() and (recording['bag'] / 'run_0.mcap').is_file()
    out = subprocess.run([str(BIN / 'bag_check'), str(recording['bag'])], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and 'complete' in out.stdout, out
    out = subprocess.run([shutil.which('rerun'), 'mcap', 'check', str(recording['bag'] / 'run_0.mcap')], capture_output=True,
                         text=True, timeout=120)                     # rerun's own MCAP validator
    assert out.returncode == 0 and '/drone_0/odom' in out.stdout, out


def test_counts_equal_what_was_published(recording):
    report = check_bag(recording['bag'])
    for topic, items in recording['published'].items():
        assert report.messages.get(topic) == len(items), (topic, report.messages.get(topic), len(items))
        assert report.types[topic] == TYPES[topic]
    assert recording['status']['state'] == 'recording'
    for topic in EARLY + LATE:
        assert recording['status']['topics'][topic] == {'type': TYPES[topic], 'received': STEPS, 'written': STEPS}


def assert_same_messages(got, recording):
    """Decoded messages (any reader) per topic equal the published ones, field by field, in order."""
    assert sorted(got) == sorted(recording['published'])
    for topic, items in recording['published'].items():
        assert len(got[topic]) == len(items), topic
        for decoded, (_, msg) in zip(got[topic], items):
            assert plain(decoded, msg) == plain(msg, msg), topic


def test_rosbags_reads_what_was_published(recording):
    store = get_typestore(Stores.ROS2_JAZZY)
    got = {}
    with RosbagsReader(recording['bag']) as reader:
        for conn in reader.connections:
            assert conn.msgtype == TYPES.get(conn.topic, conn.msgtype)
            assert conn.digest == type_hash(conn.msgtype)
        for conn, _, raw in reader.messages():
            if conn.topic in TYPES:
                got.setdefault(conn.topic, []).append(store.deserialize_cdr(raw, conn.msgtype))
    assert_same_messages(got, recording)


def test_mcap_ros2_reads_what_was_published(recording):
    got = {}
    with open(recording['bag'] / 'run_0.mcap', 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, decoded in reader.iter_decoded_messages(log_time_order=True):
            if channel.topic in TYPES:
                got.setdefault(channel.topic, []).append(decoded)
    assert_same_messages(got, recording)


def test_rclpy_deserializes_the_recorded_bytes(recording):
    got = {}
    with open(recording['bag'] / 'run_0.mcap', 'rb') as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
            if channel.topic in TYPES:
                got.setdefault(channel.topic, []).append(deserialize_message(message.data, CLASSES[channel.topic]))
    for topic, items in recording['published'].items():
        assert got[topic] == [m for _, m in items], topic


def test_log_times_are_sim_time(recording):
    log_times = {}
    for m in read_bag(recording['bag']):
        log_times.setdefault(m.topic, []).append(m.log_time_ns)
    # the latched goal arrived before any /clock: held back and logged at the first clock time
    assert log_times['/drone_0/goal'] == [T0_NS]
    lags = []
    for topic in EARLY + LATE:
        assert log_times[topic] == sorted(log_times[topic]), topic
        for (t_ns, _), logged in zip(recording['published'][topic], log_times[topic]):
            lags.append((logged - t_ns) // STEP_NS)     # in /clock ticks: received before / after later ticks
    lags = np.array(lags)
    # Receive time in sim time: the /clock time of the message's own step, or later by the recorder's
    # processing lag (seconds on a loaded machine); a message may also overtake its step's /clock message.
    assert lags.min() >= -1 and lags.max() <= 250, np.bincount(lags - lags.min())
    assert min(min(v) for v in log_times.values()) >= T0_NS       # nothing at ROS time 0 or wall time


def test_qos_metadata_and_latching(recording):
    with open(recording['bag'] / 'run_0.mcap', 'rb') as f:
        channels = {c.topic: c for c in make_reader(f).get_summary().channels.values()}
    qos_of = {t: yaml.safe_load(c.metadata['offered_qos_profiles']) for t, c in channels.items()}
    assert qos_of['/drone_0/goal'][0]['durability'] == 'transient_local'
    assert qos_of['/drone_0/odom'][0]['reliability'] == 'reliable'
    assert qos_of['/monitor/min_margin_m'][0]['reliability'] == 'best_effort'
    for topic in TYPES:
        assert channels[topic].metadata['topic_type_hash'] == type_hash(TYPES[topic])
    meta = yaml.safe_load((recording['bag'] / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['starting_time']['nanoseconds_since_epoch'] >= T0_NS
    assert meta['duration']['nanoseconds'] <= (STEPS + 2) * STEP_NS


def test_sigkill_keeps_the_flushed_chunks_and_bag_check_tells_what_was_lost(tmp_path):
    domain = next_domain()
    env = ros_env(domain)
    with ros_node(domain) as node:
        watch = StatusWatch(node)
        pubs = {t: node.create_publisher(String, t, qos()) for t in ('/a', '/b')}
        rec = start('recorder', ['--ros-args', '-p', f'output_dir:={tmp_path}', '-p', 'bag_name:=killed',
                                 '-p', "include:=['^/a$', '^/b$']", '-p', 'max_chunk_age_s:=2.0',
                                 '-p', 'status_period_s:=0.1'], env, tmp_path)
        try:
            wait_for(lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()), 60, 'the recorder to subscribe')
            for k in range(100):
                for t, p in pubs.items():
                    p.publish(String(data=f'{t} A {k}'))
            wait_for(lambda: watch.status and watch.status['messages_flushed'] == 200, 30, 'batch A to be flushed')
            for k in range(50):
                for t, p in pubs.items():
                    p.publish(String(data=f'{t} B {k}'))
            wait_for(lambda: all(watch.written(t) == 150 for t in pubs), 30, 'batch B to be written (unflushed)')
            assert watch.status['messages_flushed'] == 200
        finally:
            rc = stop(rec, signal.SIGKILL)
    assert rc == -signal.SIGKILL
    bag = tmp_path / 'killed'
    out = subprocess.run([str(BIN / 'bag_check'), str(bag)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 1, out
    assert 'TRUNCATED' in out.stdout and '/a [std_msgs/msg/String]: 100' in out.stdout and \
        '/b [std_msgs/msg/String]: 100' in out.stdout, out.stdout
    assert 'lost: the messages of the chunk still open' in out.stdout and 'recover with' in out.stdout, out.stdout
    fixed = tmp_path / 'fixed'
    out = subprocess.run([str(BIN / 'bag_check'), str(bag), '--recover', str(fixed)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 1 and f'recovered 200 messages on 2 topics to {fixed} (complete)' in out.stdout, out
    assert subprocess.run([str(BIN / 'bag_check'), str(fixed)], capture_output=True, timeout=60).returncode == 0
    texts = {}
    for m in read_bag(fixed):
        texts.setdefault(m.topic, []).append(m.msg.data)
    assert texts == {t: [f'{t} A {k}' for k in range(100)] for t in ('/a', '/b')}


def test_sigterm_finishes_a_complete_bag(tmp_path):
    domain = next_domain()
    env = ros_env(domain)
    with ros_node(domain) as node:
        watch = StatusWatch(node)
        pub = node.create_publisher(Float64, '/x', qos())
        rec = start('recorder', ['--ros-args', '-p', f'output_dir:={tmp_path}', '-p', 'bag_name:=term', '-p', "include:=['^/x$']",
                                 '-p', 'status_period_s:=0.1'], env, tmp_path)
        try:
            wait_for(lambda: pub.get_subscription_count() >= 1, 60, 'the recorder to subscribe')
            for k in range(20):
                pub.publish(Float64(data=float(k)))
            wait_for(lambda: watch.written('/x') == 20, 30, 'the messages to be written')
        finally:
            rc = stop(rec, signal.SIGTERM)
    assert rc == 0, output(rec)
    report = check_bag(tmp_path / 'term')
    assert report.complete and report.messages == {'/x': 20}, str(report)


def test_unwritable_folder_is_reported_at_once_and_the_recorder_stays_up(tmp_path):
    blocker = tmp_path / 'a_file'
    blocker.write_text('not a folder')
    out_dir = blocker / 'bags'
    domain = next_domain()
    env = ros_env(domain)
    with ros_node(domain) as node:
        watch = StatusWatch(node)
        rec = start('recorder', ['--ros-args', '-p', f'output_dir:={out_dir}', '-p', 'bag_name:=run'], env, tmp_path)
        try:
            wait_for(lambda: str(out_dir / 'run') in output(rec)[1], 60, 'the error on stderr')
            assert 'ERROR' in output(rec)[1] and 'Not a directory' in output(rec)[1], output(rec)
            wait_for(lambda: watch.status is not None and watch.diag is not None, 30, '/recorder/status and /diagnostics')
            assert watch.status['state'] == 'failed' and str(out_dir / 'run') in watch.status['error']
            assert watch.diag.level == b'\x02' and str(out_dir / 'run') in watch.diag.message
            time.sleep(1.0)
            assert rec.poll() is None, 'the recorder exited instead of staying up'
        finally:
            rc = stop(rec)
    assert rc == 3, output(rec)                           # no bag could be written


def _can_mount_tmpfs(path):
    if os.geteuid() != 0 or shutil.which('mount') is None:
        return False
    path.mkdir()
    ok = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=192k', 'tmpfs', str(path)], capture_output=True).returncode == 0
    return ok


def test_full_disk_is_reported_and_the_flushed_part_stays_readable(tmp_path):
    disk = tmp_path / 'small_disk'
    if not _can_mount_tmpfs(disk):
        pytest.skip('needs root and `mount -t tmpfs` to simulate a full disk')
    domain = next_domain()
    env = ros_env(domain)
    try:
        with ros_node(domain) as node:
            watch = StatusWatch(node)
            pub = node.create_publisher(String, '/big', qos())
            rec = start('recorder', ['--ros-args', '-p', f'output_dir:={disk}', '-p', 'bag_name:=full',
                                     '-p', "include:=['^/big$']", '-p', 'chunk_size:=16384', '-p', 'status_period_s:=0.1'],
                        env, tmp_path)
            try:
                wait_for(lambda: pub.get_subscription_count() >= 1, 60, 'the recorder to subscribe')
                rng = np.random.default_rng(0)
                k = 0
                while (watch.status is None or watch.status['state'] != 'failed') and k < 400:
                    pub.publish(String(data=rng.bytes(3000).hex()))          # incompressible
                    k += 1
                    time.sleep(0.01)
                wait_for(lambda: watch.status and watch.status['state'] == 'failed', 30, 'the full disk to be reported')
                assert 'No space left on device' in watch.status['error'] and str(disk / 'full') in watch.status['error']
                assert 'No space left on device' in output(rec)[1]
                time.sleep(0.5)
                assert rec.poll() is None, 'the recorder exited instead of staying up'
                flushed = watch.status['messages_flushed']
            finally:
                rc = stop(rec)
        assert rc == 3, output(rec)                       # the bag is cut short (the flushed part stays readable)
        report = check_bag(disk / 'full')
        assert report.messages['/big'] >= flushed > 0, (str(report), flushed)
    finally:
        subprocess.run(['umount', str(disk)], capture_output=True)


def test_recorder_runs_composed_in_another_process(tmp_path):
    from drone_density_ros.nodes.recorder import Recorder

    domain = next_domain()
    ros_env(domain)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    executor = SingleThreadedExecutor(context=ctx)
    try:
        rec = Recorder(context=ctx, parameter_overrides=[Parameter('output_dir', value=str(tmp_path)),
                                                          Parameter('bag_name', value='composed'),
                                                          Parameter('include', value=['^/c$'])])
        talker = Node('talker', context=ctx)
        pub = talker.create_publisher(Float64, '/c', qos())
        executor.add_node(rec)
        executor.add_node(talker)
        thread = threading.Thread(target=executor.spin, daemon=True)
        thread.start()
        wait_for(lambda: pub.get_subscription_count() >= 1, 60, 'the composed recorder to subscribe')
        for k in range(30):
            pub.publish(Float64(data=float(k)))
        wait_for(lambda: '/c' in rec.topics and rec.topics['/c'].written == 30, 30, 'the messages to be written')
        rec.close()
        assert rec.status()['state'] == 'closed'
    finally:
        executor.shutdown(timeout_sec=2.0)
        ctx.try_shutdown()
    assert [m.msg.data for m in read_bag(tmp_path / 'composed')] == [float(k) for k in range(30)]


def test_recorder_help_and_bad_parameters(tmp_path):
    out = subprocess.run([str(BIN / 'recorder'), '--help'], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and 'max_chunk_age_s' in out.stdout and 'example' in out.stdout
    env = ros_env(next_domain())
    out = subprocess.run([str(BIN / 'recorder'), '--ros-args', '-p', "include:=['(']", '-p', f'output_dir:={tmp_path}'],
                         capture_output=True, text=True, timeout=60, env=env)
    assert out.returncode == 2 and 'Traceback' not in out.stderr and "parameter 'include'" in out.stderr, out
