"""BagWriter / read_bag / check_bag / recover_bag against three independent readers, truncation and kills."""

import array
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from itertools import zip_longest

import numpy as np
import pytest
import yaml
from builtin_interfaces.msg import Duration, Time
from conftest import ROOT, repo_env
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import AccelStamped, Point, TransformStamped
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosgraph_msgs.msg import Clock
from std_msgs.msg import ColorRGBA, Float64
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker, MarkerArray, UVCoordinate

from drone_density_ros.io import (
    BagReadError,
    BagWriteError,
    BagWriter,
    MessageDefinitionError,
    check_bag,
    read_bag,
    recover_bag,
    topic_summary,
    type_hash,
)
from drone_density_ros.io.bag_files import read_metadata_yaml

CLASSES = {'nav_msgs/msg/Odometry': Odometry, 'geometry_msgs/msg/AccelStamped': AccelStamped,
           'tf2_msgs/msg/TFMessage': TFMessage, 'visualization_msgs/msg/MarkerArray': MarkerArray,
           'diagnostic_msgs/msg/DiagnosticArray': DiagnosticArray, 'rosgraph_msgs/msg/Clock': Clock,
           'std_msgs/msg/Float64': Float64}
TOPICS = {'/drone_0/odom': 'nav_msgs/msg/Odometry', '/drone_0/accel': 'geometry_msgs/msg/AccelStamped',
          '/tf': 'tf2_msgs/msg/TFMessage', '/markers': 'visualization_msgs/msg/MarkerArray',
          '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray', '/clock': 'rosgraph_msgs/msg/Clock',
          '/density': 'std_msgs/msg/Float64'}
BEST_EFFORT = {'history': 'keep_last', 'depth': 10, 'reliability': 'best_effort', 'durability': 'volatile',
               'deadline': {'sec': 0, 'nsec': 0}, 'lifespan': {'sec': 0, 'nsec': 0}, 'liveliness': 'automatic',
               'liveliness_lease_duration': {'sec': 0, 'nsec': 0}, 'avoid_ros_namespace_conventions': False}

# Odometry generator shared (as source) by the test process and the writer subprocesses.
ODOM_SRC = textwrap.dedent('''\
    def odom(i):
        from nav_msgs.msg import Odometry
        m = Odometry()
        m.header.stamp.sec, m.header.stamp.nanosec = i // 10, (i % 10) * 100_000_000
        m.header.frame_id, m.child_frame_id = 'world', f'drone_{i % 7}'
        m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z = i * 0.5, -i * 0.25, 1.0 + i
        m.pose.pose.orientation.w = 1.0
        m.pose.covariance = [float(i + k) for k in range(36)]
        m.twist.twist.linear.x = 2.5 - i * 0.125
        return m
    ''')
_ns: dict = {}
exec(ODOM_SRC, _ns)
odom = _ns['odom']


# -- message builders (float32 fields get values exact in float32) ----------------------------------

def stamp(i):
    return Time(sec=100 + i, nanosec=1000 * i)


def make_message(type_name, i):
    if type_name == 'nav_msgs/msg/Odometry':
        return odom(i)
    if type_name == 'geometry_msgs/msg/AccelStamped':
        m = AccelStamped()
        m.header.stamp, m.header.frame_id = stamp(i), 'world'
        m.accel.linear.x, m.accel.linear.y, m.accel.linear.z = 3.0 * i, -1.5, 0.1 * i
        m.accel.angular.z = -0.75 * i
        return m
    if type_name == 'tf2_msgs/msg/TFMessage':
        tfs = []
        for k in range(2):
            t = TransformStamped()
            t.header.stamp, t.header.frame_id, t.child_frame_id = stamp(i), 'world', f'drone_{k}/base_link'
            t.transform.translation.x, t.transform.translation.y = i + 0.5 * k, -float(k)
            t.transform.rotation.z, t.transform.rotation.w = 0.6, 0.8
            tfs.append(t)
        return TFMessage(transforms=tfs)
    if type_name == 'visualization_msgs/msg/MarkerArray':
        markers = []
        for k in range(2):
            mk = Marker()
            mk.header.stamp, mk.header.frame_id = stamp(i), 'world'
            mk.ns, mk.id, mk.type, mk.action = 'safety_balls', k, Marker.SPHERE if k == 0 else Marker.LINE_STRIP, Marker.ADD
            mk.pose.position.x, mk.pose.orientation.w = 1.0 + i, 1.0
            mk.scale.x = mk.scale.y = mk.scale.z = 2.0
            mk.color = ColorRGBA(r=1.0, g=0.5, b=0.25, a=0.75)
            mk.lifetime = Duration(sec=1, nanosec=500)
            mk.frame_locked = bool(k)
            mk.points = [Point(x=float(j), y=2.0 * j, z=-1.0) for j in range(k * 3)]
            mk.colors = [ColorRGBA(r=0.125 * j, g=0.0, b=1.0, a=1.0) for j in range(k * 3)]
            mk.uv_coordinates = [UVCoordinate(u=0.5, v=0.25)] * k
            mk.text = f'drone {k} at step {i}'
            mk.mesh_file.filename = 'ball.stl'
            mk.mesh_file.data = array.array('B', [1, 2, 3, 250])
            markers.append(mk)
        return MarkerArray(markers=markers)
    if type_name == 'diagnostic_msgs/msg/DiagnosticArray':
        d = DiagnosticArray()
        d.header.stamp = stamp(i)
        d.status = [DiagnosticStatus(level=DiagnosticStatus.WARN, name='mpc', message=f'solve {i}', hardware_id='cpu0',
                                     values=[KeyValue(key='solve_ms', value=str(1.5 * i)), KeyValue(key='ok', value='true')])]
        return d
    if type_name == 'rosgraph_msgs/msg/Clock':
        return Clock(clock=stamp(i))
    if type_name == 'std_msgs/msg/Float64':
        return Float64(data=0.1 * i - 3.0)
    raise AssertionError(type_name)


def plain(obj, template):
    """Field values of any decoded message (rclpy, rosbags, mcap_ros2), following the rclpy template's fields."""
    if hasattr(template, 'get_fields_and_field_types'):
        return {name: plain(getattr(obj, name), getattr(template, name)) for name in template.get_fields_and_field_types()}
    if isinstance(template, bytes) and len(template) == 1:  # a `byte` scalar is bytes in rclpy, int elsewhere
        return obj[0] if isinstance(obj, (bytes, bytearray)) else int(obj)
    if isinstance(template, (list, tuple, np.ndarray, array.array, bytes, bytearray)):
        return [plain(o, t) for o, t in zip_longest(list(obj), list(template))]
    if template is None:  # obj has more elements than the template: make the mismatch visible
        return repr(obj)
    return obj.item() if isinstance(obj, np.generic) else obj


def expected_messages(steps):
    out = []
    for i in range(steps):
        for k, (topic, type_name) in enumerate(TOPICS.items()):
            out.append((topic, type_name, 1_000_000_000 + i * 100_000_000 + k, make_message(type_name, i)))
    return out


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    folder = tmp_path_factory.mktemp('bags') / 'run1'
    written = expected_messages(12)
    with BagWriter(folder, chunk_size=4 * 1024, custom_data={'scenario': 'cube5_antipodal_n6'}) as w:
        for topic, type_name in TOPICS.items():
            w.add_topic(topic, type_name, [BEST_EFFORT] if topic == '/drone_0/odom' else None)
        for topic, _, t, msg in written:
            w.write(topic, serialize_message(msg), t, publish_time_ns=t - 5)
    return folder, written


def by_topic(items):
    out = {}
    for topic, t, value in items:
        out.setdefault(topic, []).append((t, value))
    return out


def expected_plain(written):
    return by_topic((topic, t, plain(msg, msg)) for topic, _, t, msg in written)


# -- three independent readers ---------------------------------------------------------------

def test_rosbags_reads_the_bag_folder(bag):
    folder, written = bag
    store = get_typestore(Stores.ROS2_JAZZY)
    got = []
    with RosbagsReader(folder) as reader:
        assert reader.message_count == len(written)
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        for conn in reader.connections:
            assert conn.msgcount == 12
            assert conn.digest == type_hash(conn.msgtype) == store.hash_rihs01(conn.msgtype)
            own = get_typestore(Stores.EMPTY)  # the schema stored in the bag alone yields the same hash
            own.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
            assert own.hash_rihs01(conn.msgtype) == conn.digest
        odom_qos = next(c for c in reader.connections if c.topic == '/drone_0/odom').ext.offered_qos_profiles
        assert odom_qos[0].reliability.name == 'BEST_EFFORT' and odom_qos[0].depth == 10
        for conn, t, raw in reader.messages():
            got.append((conn.topic, t, store.deserialize_cdr(raw, conn.msgtype)))
    templates = {topic: make_message(TOPICS[topic], 0) for topic in TOPICS}
    assert by_topic((topic, t, plain(m, templates[topic])) for topic, t, m in got) == expected_plain(written)


def test_mcap_ros2_decoder_reads_the_file(bag):
    folder, written = bag
    templates = {topic: make_message(TOPICS[topic], 0) for topic in TOPICS}
    got = []
    with open(folder / 'run1_0.mcap', 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert schema.name == TOPICS[channel.topic]
            assert message.publish_time == message.log_time - 5
            got.append((channel.topic, message.log_time, plain(decoded, templates[channel.topic])))
    assert by_topic(got) == expected_plain(written)


def test_rclpy_deserializes_the_raw_bytes(bag):
    folder, written = bag
    got = []
    with open(folder / 'run1_0.mcap', 'rb') as f:
        for schema, channel, message in make_reader(f).iter_messages():
            msg = deserialize_message(message.data, CLASSES[schema.name])
            got.append((channel.topic, message.log_time, msg))
    want = {(topic, t): msg for topic, _, t, msg in written}
    assert len(got) == len(want)
    for topic, t, msg in got:
        assert msg == want[(topic, t)], (topic, t)


def test_read_bag_and_topic_summary(bag):
    folder, written = bag
    templates = {topic: make_message(TOPICS[topic], 0) for topic in TOPICS}
    items = list(read_bag(folder))
    assert [m.log_time_ns for m in items] == sorted(t for *_, t, _ in written)  # log-time order
    assert all(m.type_name == TOPICS[m.topic] for m in items)
    assert by_topic((m.topic, m.log_time_ns, plain(m.msg, templates[m.topic])) for m in items) == expected_plain(written)
    assert [m.topic for m in read_bag(folder / 'run1_0.mcap', topics=['/clock'])] == ['/clock'] * 12
    assert topic_summary(folder) == {topic: (type_name, 12) for topic, type_name in TOPICS.items()}


# -- layout ----------------------------------------------------------------------------------

def test_metadata_yaml_has_rosbag2_version_9_content(bag):
    folder, written = bag
    meta = yaml.safe_load((folder / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    times = [t for *_, t, _ in written]
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap' and meta['ros_distro'] == 'jazzy'
    assert meta['message_count'] == len(written)
    assert meta['starting_time'] == {'nanoseconds_since_epoch': min(times)}
    assert meta['duration'] == {'nanoseconds': max(times) - min(times)}
    assert meta['relative_file_paths'] == ['run1_0.mcap']
    assert meta['files'] == [{'path': 'run1_0.mcap', 'starting_time': meta['starting_time'],
                              'duration': meta['duration'], 'message_count': len(written)}]
    assert meta['compression_format'] == '' and meta['compression_mode'] == ''
    assert meta['custom_data'] == {'scenario': 'cube5_antipodal_n6'}
    topics = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    assert list(topics) == list(TOPICS)
    for name, entry in topics.items():
        tm = entry['topic_metadata']
        assert entry['message_count'] == 12
        assert (tm['type'], tm['serialization_format']) == (TOPICS[name], 'cdr')
        assert tm['type_description_hash'] == type_hash(TOPICS[name])
        assert isinstance(tm['offered_qos_profiles'], list) and len(tm['offered_qos_profiles']) == 1
    assert topics['/drone_0/odom']['topic_metadata']['offered_qos_profiles'] == [BEST_EFFORT]
    assert topics['/clock']['topic_metadata']['offered_qos_profiles'][0]['reliability'] == 'reliable'


def test_mcap_layout_is_rosbag2s(bag):
    folder, written = bag
    meta_file = yaml.safe_load((folder / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    with open(folder / 'run1_0.mcap', 'rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        records = list(reader.iter_metadata())
    assert header.profile == 'ros2' and 'mcap' in header.library
    assert sorted(s.name for s in summary.schemas.values()) == sorted(TOPICS.values())
    assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
    for channel in summary.channels.values():
        assert channel.message_encoding == 'cdr'
        assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
        assert channel.metadata['topic_type_hash'] == type_hash(TOPICS[channel.topic])
        qos = yaml.safe_load(channel.metadata['offered_qos_profiles'])
        entry = next(t for t in meta_file['topics_with_message_count'] if t['topic_metadata']['name'] == channel.topic)
        assert qos == entry['topic_metadata']['offered_qos_profiles']  # channel string == metadata.yaml list
    assert summary.statistics.message_count == len(written)
    assert set(summary.statistics.channel_message_counts.values()) == {12}
    assert len(summary.chunk_indexes) > 3  # 4 KiB chunks
    assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
    assert all(c.message_index_offsets and c.message_index_length > 0 for c in summary.chunk_indexes)
    assert [m.name for m in summary.metadata_indexes] == ['rosbag2']
    (record,) = records
    assert record.name == 'rosbag2' and record.metadata['ROS_DISTRO'] == 'jazzy'
    assert yaml.safe_load(record.metadata['serialized_metadata']) == meta_file


def test_check_bag_on_a_complete_bag(bag):
    folder, written = bag
    report = check_bag(folder)
    assert report.complete and not report.truncated and report.has_summary and not report.problems, str(report)
    assert report.messages == {topic: 12 for topic in TOPICS} == report.expected
    assert report.compressions == ['zstd'] and report.message_indexes >= report.chunks > 3
    assert report.readable_bytes == report.size == (folder / 'run1_0.mcap').stat().st_size


def test_provisional_metadata_and_flushed_chunks_are_on_disk_while_writing(tmp_path):
    w = BagWriter(tmp_path / 'live', chunk_size=1 << 20, max_chunk_age_s=0.05, metadata_interval_s=0.0)
    meta = read_metadata_yaml(tmp_path / 'live')
    assert meta['message_count'] == 0 and meta['topics_with_message_count'] == []
    w.add_topic('/drone_0/odom', 'nav_msgs/msg/Odometry')
    assert read_metadata_yaml(tmp_path / 'live')['topics_with_message_count'][0]['message_count'] == 0
    w.write('/drone_0/odom', serialize_message(odom(0)), 10)
    assert w.durable_message_count == 0 and not w.flush_if_due()  # younger than 0.05 s
    time.sleep(0.1)
    assert w.flush_if_due() and w.durable_message_count == 1
    live = check_bag(tmp_path / 'live')  # the writer is still open: no summary yet, the chunk is readable
    assert live.truncated and not live.complete and live.messages == {'/drone_0/odom': 1}
    assert read_metadata_yaml(tmp_path / 'live')['message_count'] == 1
    w.write('/drone_0/odom', serialize_message(odom(1)), 11)  # opens a new chunk: it is the oldest message
    assert w.durable_message_count == 1
    time.sleep(0.06)
    w.write('/drone_0/odom', serialize_message(odom(2)), 12)  # the chunk is now too old: flushed by this write
    assert w.durable_message_count == 3
    w.close()
    assert check_bag(tmp_path / 'live').complete


def test_size_bound_closes_chunks(tmp_path):
    payload = serialize_message(odom(3))
    with BagWriter(tmp_path / 'sized', chunk_size=4 * len(payload), max_chunk_age_s=3600) as w:
        w.add_topic('/o', 'nav_msgs/msg/Odometry')
        for i in range(40):
            w.write('/o', payload, i)
            assert w.durable_message_count == 4 * ((i + 1) // 4)
    assert check_bag(tmp_path / 'sized').chunks == 10


# -- truncation, SIGKILL, full disk -----------------------------------------------------------

def write_odom_bag(folder, n, chunk_size=2048):
    with BagWriter(folder, chunk_size=chunk_size, max_chunk_age_s=3600) as w:
        w.add_topic('/drone_0/odom', 'nav_msgs/msg/Odometry')
        w.add_topic('/density', 'std_msgs/msg/Float64')
        w.add_topic('/never', 'rosgraph_msgs/msg/Clock')
        for i in range(n):
            topic, msg = ('/density', Float64(data=float(i))) if i % 3 == 2 else ('/drone_0/odom', odom(i))
            w.write(topic, serialize_message(msg), i)


def assert_prefix_decodes(messages, n):
    """``messages`` (topic, log_time, decoded) are exactly steps 0..n-1 of write_odom_bag, values intact."""
    assert sorted(t for _, t, _ in messages) == list(range(n))
    for topic, t, m in messages:
        if t % 3 == 2:
            assert topic == '/density' and m.data == float(t)
        else:
            assert topic == '/drone_0/odom' and plain(m, odom(t)) == plain(odom(t), odom(t))


def test_truncated_file_keeps_its_complete_chunks_and_can_be_recovered(tmp_path):
    write_odom_bag(tmp_path / 'full', 600)
    with open(tmp_path / 'full' / 'full_0.mcap', 'rb') as f:
        last = max(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    n_ok = last.message_start_time  # log time == step, so the chunks before the last hold steps 0..n_ok-1
    assert n_ok > 300
    cut = tmp_path / 'cut'
    cut.mkdir()
    data = (tmp_path / 'full' / 'full_0.mcap').read_bytes()[:last.chunk_start_offset + last.chunk_length // 2]
    (cut / 'cut_0.mcap').write_bytes(data)  # as a SIGKILL in the middle of writing the last chunk leaves it

    report = check_bag(cut)
    assert report.truncated and not report.complete and not report.has_summary
    assert report.message_count == n_ok and report.messages['/never'] == 0
    assert any('truncated' in p for p in report.problems), report.problems
    assert 'TRUNCATED' in str(report)

    # mcap's own stream reader delivers every message before the cut, then reaches the end of the file.
    seen = []
    with pytest.raises(McapError):
        with open(cut / 'cut_0.mcap', 'rb') as f:
            for record in StreamReader(f).records:
                if type(record).__name__ == 'Message':
                    seen.append(record.log_time)
    assert seen == list(range(n_ok))

    with pytest.raises(BagReadError, match='truncated.*recover_bag'):
        read_bag(cut)
    with pytest.raises(BagReadError, match='truncated'):
        topic_summary(cut)
    assert_prefix_decodes([(m.topic, m.log_time_ns, m.msg) for m in read_bag(cut, allow_truncated=True)], n_ok)
    assert topic_summary(cut, allow_truncated=True)['/never'] == ('rosgraph_msgs/msg/Clock', 0)

    fixed = recover_bag(cut, tmp_path / 'fixed')
    assert fixed.complete and fixed.message_count == n_ok and not fixed.problems, str(fixed)
    store = get_typestore(Stores.ROS2_JAZZY)
    with RosbagsReader(tmp_path / 'fixed') as reader:
        assert reader.message_count == n_ok and len(reader.connections) == 3
        got = [(c.topic, t, store.deserialize_cdr(raw, c.msgtype)) for c, t, raw in reader.messages()]
    assert_prefix_decodes(got, n_ok)


WRITER_CHILD = ODOM_SRC + textwrap.dedent('''\
    import json, sys
    from rclpy.serialization import serialize_message
    from drone_density_ros.io import BagWriter, BagWriteError
    mode, folder = sys.argv[1], sys.argv[2]
    if mode == 'fsize':
        import resource, signal
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # get EFBIG from write() instead of a signal
        resource.setrlimit(resource.RLIMIT_FSIZE, (80_000, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))
    w = BagWriter(folder, chunk_size=16 * 1024, max_chunk_age_s=0.02)
    w.add_topic('/drone_0/odom', 'nav_msgs/msg/Odometry')
    durable, i = 0, 0
    try:
        while True:
            w.write('/drone_0/odom', serialize_message(odom(i)), i)
            i += 1
            if w.durable_message_count != durable:
                durable = w.durable_message_count
                print(durable, flush=True)
    except BagWriteError as err:
        try:
            w.write('/drone_0/odom', b'x', i)
        except BagWriteError as again:
            second = str(again)
        w.close()
        print(json.dumps({'error': str(err), 'second': second, 'durable': w.durable_message_count,
                          'accepted': w.message_count}))
    ''')


def test_sigkilled_writer_leaves_a_readable_bag(tmp_path):
    folder = tmp_path / 'killed'
    proc = subprocess.Popen([sys.executable, '-c', WRITER_CHILD, 'kill', str(folder)], cwd=ROOT, env=repo_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        reported = []
        deadline = time.monotonic() + 30
        while len(reported) < 5 and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            reported.append(int(line))
        assert len(reported) == 5, proc.stderr.read()
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    report = check_bag(folder)
    assert report.truncated and not report.complete
    n = report.messages['/drone_0/odom']
    assert n >= reported[-1] > 0
    got = [(m.topic, m.log_time_ns, m.msg) for m in read_bag(folder, allow_truncated=True)]
    assert sorted(t for _, t, _ in got) == list(range(n))
    assert all(plain(m, odom(t)) == plain(odom(t), odom(t)) for _, t, m in got)
    meta = read_metadata_yaml(folder)  # provisional metadata.yaml: parseable, counts only flushed messages
    assert meta['version'] == 9 and meta['topics_with_message_count'][0]['message_count'] <= n
    assert recover_bag(folder, tmp_path / 'recovered').complete


def test_full_disk_raises_at_once_and_keeps_flushed_data(tmp_path):
    folder = tmp_path / 'full_disk'
    out = subprocess.run([sys.executable, '-c', WRITER_CHILD, 'fsize', str(folder)], cwd=ROOT, env=repo_env(),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert 'File too large' in result['error'] and 'full_disk_0.mcap' in result['error']
    assert 'stay readable' in result['error'] and 'failed earlier' in result['second']
    report = check_bag(folder)
    assert report.truncated
    # the chunk being flushed may have reached the disk whole (then the failure hit its index)
    assert 0 < result['durable'] <= report.messages['/drone_0/odom'] <= result['accepted']
    assert read_metadata_yaml(folder)['message_count'] == result['durable']
    fixed = recover_bag(folder, tmp_path / 'fixed')
    assert fixed.complete and fixed.message_count == report.message_count


# -- bad input ---------------------------------------------------------------------------------

def test_read_errors_name_the_path_and_the_problem(tmp_path):
    cases = {}
    cases['missing'] = (tmp_path / 'nope', 'no such file or directory')
    (tmp_path / 'text.mcap').write_text('hello, I am not an MCAP file\n')
    cases['text'] = (tmp_path / 'text.mcap', 'not an MCAP file: it does not start with the MCAP magic')
    (tmp_path / 'empty.mcap').write_bytes(b'')
    cases['empty'] = (tmp_path / 'empty.mcap', 'not an MCAP file: the file is empty')
    (tmp_path / 'emptydir').mkdir()
    cases['emptydir'] = (tmp_path / 'emptydir', 'contains no .mcap file')
    (tmp_path / 'magic_only.mcap').write_bytes(b'\x89MCAP0\r\n')
    cases['magic'] = (tmp_path / 'magic_only.mcap', 'truncated')
    (tmp_path / 'lost').mkdir()
    (tmp_path / 'lost' / 'metadata.yaml').write_text(yaml.safe_dump(
        {'rosbag2_bagfile_information': {'storage_identifier': 'mcap', 'relative_file_paths': ['lost_0.mcap']}}))
    cases['lost'] = (tmp_path / 'lost', 'metadata.yaml lists files that do not exist')
    (tmp_path / 'sqlite').mkdir()
    (tmp_path / 'sqlite' / 'metadata.yaml').write_text(yaml.safe_dump(
        {'rosbag2_bagfile_information': {'storage_identifier': 'sqlite3', 'relative_file_paths': ['x.db3']}}))
    cases['sqlite'] = (tmp_path / 'sqlite', "storage 'sqlite3'")
    for name, (path, words) in cases.items():
        for func in (read_bag, topic_summary):
            with pytest.raises(BagReadError) as info:
                func(path)
            assert str(path) in str(info.value) and words in str(info.value), (name, func.__name__, str(info.value))
            assert info.value.path == str(path)
        if name not in ('magic',):
            with pytest.raises(BagReadError, match='cannot read bag'):
                check_bag(path)
    assert check_bag(tmp_path / 'magic_only.mcap').truncated


def test_write_errors_are_immediate_and_clear(tmp_path):
    (tmp_path / 'a_file').write_text('x')
    with pytest.raises(BagWriteError, match='Not a directory') as info:
        BagWriter(tmp_path / 'a_file' / 'bag')
    assert str(tmp_path / 'a_file' / 'bag') in str(info.value)
    with pytest.raises(BagWriteError, match='exists and is not a directory'):
        BagWriter(tmp_path / 'a_file')
    (tmp_path / 'used').mkdir()
    (tmp_path / 'used' / 'old.mcap').write_bytes(b'')
    with pytest.raises(BagWriteError, match='not empty.*old.mcap'):
        BagWriter(tmp_path / 'used')
    (tmp_path / 'empty_ok').mkdir()
    w = BagWriter(tmp_path / 'empty_ok')
    with pytest.raises(BagWriteError, match="unknown topic '/x'; call add_topic"):
        w.write('/x', b'', 0)
    with pytest.raises(MessageDefinitionError, match="package 'no_such_msgs'"):
        w.add_topic('/x', 'no_such_msgs/msg/Thing')
    w.add_topic('/x', 'std_msgs/msg/Float64')
    assert w.add_topic('/x', 'std_msgs/msg/Float64') == 1
    with pytest.raises(BagWriteError, match='already has type'):
        w.add_topic('/x', 'rosgraph_msgs/msg/Clock')
    with pytest.raises(ValueError, match='log_time_ns'):
        w.write('/x', serialize_message(Float64()), -1)
    w.write(1, serialize_message(Float64(data=2.0)), 5)  # by channel id
    w.close()
    w.close()
    with pytest.raises(BagWriteError, match='closed'):
        w.write('/x', b'', 0)
    assert [m.msg.data for m in read_bag(tmp_path / 'empty_ok')] == [2.0]


def test_empty_bag_is_valid(tmp_path):
    with BagWriter(tmp_path / 'nothing') as w:
        w.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
    assert check_bag(tmp_path / 'nothing').complete
    assert topic_summary(tmp_path / 'nothing') == {'/clock': ('rosgraph_msgs/msg/Clock', 0)}
    with RosbagsReader(tmp_path / 'nothing') as reader:
        assert reader.message_count == 0 and [c.topic for c in reader.connections] == ['/clock']
    shutil.rmtree(tmp_path / 'nothing')
