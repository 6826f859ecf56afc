"""nav_msgs/Odometry read and written straight from CDR bytes, checked against rclpy's own serialisation; stamps
in integer nanoseconds (also at the wall-clock epoch, where float seconds resolve only ~240 ns)."""

import struct
import time

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message

from drone_density_ros.io.odom_cdr import OdomCodecError, OdomEncoder, decode_odom
from drone_density_ros.nodes.common import fill_odom, ns_to_stamp, report_ns, s_to_stamp, stamp_to_ns, stamp_to_s

EPOCH_NS = 1_800_000_000 * 10**9 + 7 * 10**8          # a wall-clock ROS time (about 2027), on the 0.1 s grid

FRAMES = ['', 'w', 'map', 'world', 'odom_', 'drone_7/base_link', 'drone_12/base_link', 'größe/ß', 'x' * 33]


def _foreign(rng, frame, child):
    """An Odometry with every field set (orientation, covariances, angular rates), as another stack sends it."""
    m = Odometry()
    m.header.frame_id, m.child_frame_id = frame, child
    m.header.stamp.sec, m.header.stamp.nanosec = int(rng.integers(0, 2**31 - 1)), int(rng.integers(0, 10**9))
    p, q, v, w = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist.linear, m.twist.twist.angular
    p.x, p.y, p.z, q.x, q.y, q.z, q.w, v.x, v.y, v.z, w.x, w.y, w.z = (float(a) for a in rng.normal(size=13) * 100)
    m.pose.covariance = rng.normal(size=36)
    m.twist.covariance = rng.normal(size=36)
    return m


@pytest.mark.parametrize('frame', FRAMES)
def test_decode_reads_what_rclpy_wrote_for_any_frames(frame):
    rng = np.random.default_rng(len(frame))
    for child in FRAMES:
        m = _foreign(rng, frame, child)
        t, f, c, x = decode_odom(serialize_message(m))
        assert (f, c) == (frame, child)
        assert type(t) is int and t == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        p, v = m.pose.pose.position, m.twist.twist.linear
        assert x.tolist() == [p.x, p.y, p.z, v.x, v.y, v.z]


@pytest.mark.parametrize('child', FRAMES)
def test_encoder_writes_what_rclpy_reads_and_fill_odom_writes(child):
    rng = np.random.default_rng(7)
    enc = OdomEncoder('world', child)
    for _ in range(20):
        state = rng.normal(size=6) * 10
        t = int(rng.integers(0, 2**31 * 10**9))
        got = deserialize_message(enc.encode(t, state), Odometry)
        want = fill_odom(Odometry(), state, ns_to_stamp(t), child)
        assert got == want                        # every field, covariances and orientation included
        assert decode_odom(enc.encode(t, state))[3].tolist() == state.tolist()


def test_big_endian_messages_are_read_too():
    def s(text):
        raw = text.encode() + b'\0'
        return struct.pack('>I', len(raw)) + raw
    body = struct.pack('>iI', 12, 500_000_000) + s('world')
    body += b'\0' * (-len(body) % 4) + s('drone_0/base_link')
    body += b'\0' * (-len(body) % 8)
    doubles = [1.0, 2.0, 3.0, 0, 0, 0, 1.0] + [0.0] * 36 + [4.0, 5.0, 6.0, 0, 0, 0] + [0.0] * 36
    buf = b'\x00\x00\x00\x00' + body + struct.pack('>85d', *doubles)
    t, f, c, x = decode_odom(buf)
    assert (t, f, c, x.tolist()) == (12_500_000_000, 'world', 'drone_0/base_link', [1.0, 2.0, 3.0, 4.0, 5.0, 6.0])


def test_stamps_at_the_wall_clock_epoch_survive_encode_and_decode_to_the_nanosecond():
    """Every nanosecond around a grid point at 1.8e9 s: encoded, read by rclpy, written by rclpy and decoded, the stamp
    comes back exactly (as float seconds it would not: they resolve 240 ns there)."""
    enc = OdomEncoder('world', 'drone_0/base_link')
    state = np.arange(6.0)
    for t in [EPOCH_NS + d for d in range(-300, 301)] + [0, 1, 10**9 - 1, 2**31 * 10**9 - 1]:
        got = deserialize_message(enc.encode(t, state), Odometry)
        assert stamp_to_ns(got.header.stamp) == t
        assert decode_odom(enc.encode(t, state))[0] == t
        assert decode_odom(serialize_message(fill_odom(Odometry(), state, ns_to_stamp(t), 'x')))[0] == t
    assert len({round((EPOCH_NS + d) * 1e-9, 9) for d in range(-300, 301)}) < 10      # what float seconds made of them
    with pytest.raises(TypeError):
        enc.encode(1.5, state)                                         # float seconds are not a stamp
    assert decode_odom(enc.encode(np.int64(EPOCH_NS), state))[0] == EPOCH_NS


def test_stamp_helpers_are_exact_in_integer_nanoseconds():
    for ns in (0, 1, 999_999_999, 10**9, 12_345_678_901, EPOCH_NS, EPOCH_NS + 1, EPOCH_NS - 1, 2**31 * 10**9 - 1):
        stamp = ns_to_stamp(ns)
        assert (stamp.sec, stamp.nanosec) == divmod(ns, 10**9) and stamp_to_ns(stamp) == ns
    with pytest.raises(TypeError):
        ns_to_stamp(1.5)
    assert stamp_to_ns(s_to_stamp(2.5)) == 2_500_000_000 and stamp_to_s(ns_to_stamp(2_500_000_000)) == 2.5
    assert stamp_to_ns(s_to_stamp((EPOCH_NS + 1) * 1e-9)) != EPOCH_NS + 1     # seconds (logs only) are not exact there
    # JSON reports: the integer field when there, else the seconds rounded; the first name the report has
    assert report_ns({'t': 1_800_000_000.7, 't_ns': EPOCH_NS}) == EPOCH_NS
    assert report_ns({'t': 0.3}) == 300_000_000 and report_ns({}) == 0
    assert report_ns({'t': 0.3, 't_start': 0.1}, 't_start', 't') == 100_000_000
    assert report_ns({'t': 0.3, 't_ns': 300_000_000}, 't_start', 't') == 300_000_000


def test_bad_bytes_are_refused_by_name():
    good = serialize_message(fill_odom(Odometry(), np.arange(6.0), s_to_stamp(1.0), 'drone_0/base_link'))
    for bad in (b'', b'\x00\x01\x00\x00', b'\x01\x02\x00\x00' + good[4:], good[:60], good[:-8],
                good[:12] + struct.pack('<I', 10**6) + good[16:], good[:12] + struct.pack('<I', 0) + good[16:],
                good[:14]):
        with pytest.raises(OdomCodecError, match='nav_msgs/Odometry'):
            decode_odom(bad)


@pytest.mark.ros
def test_subscribe_odom_delivers_world_odometry_and_drops_other_frames():
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from drone_density_ros.nodes.common import RELIABLE, GraphNode, subscribe_odom
    from rostest_util import isolated_env

    isolated_env()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = GraphNode('odom_reader', context=ctx)
    got = []
    subscribe_odom(node, 3, lambda i, t, x: got.append((i, t, x.tolist())), RELIABLE)
    pub = node.create_publisher(Odometry, '/drone_3/odom', RELIABLE)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        end = time.monotonic() + 20
        while pub.get_subscription_count() < 1 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        bad = fill_odom(Odometry(), np.ones(6), s_to_stamp(1.0), 'drone_3/base_link')
        bad.header.frame_id = 'map'
        pub.publish(bad)
        pub.publish(fill_odom(Odometry(), np.arange(6.0), s_to_stamp(2.5), 'drone_3/base_link'))
        while not got and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        for _ in range(10):
            ex.spin_once(timeout_sec=0.02)
        assert got == [(3, 2_500_000_000, [0.0, 1.0, 2.0, 3.0, 4.0, 5.0])] and type(got[0][1]) is int
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
