"""``io/plan_cdr.py``: trajectory_msgs/MultiDOFJointTrajectory written and read without rclpy, checked against
rclpy's own serialisation in both directions (messages built here field by field with rclpy's message classes),
and against hostile bytes: every truncation, impossible counts, corrupted bytes."""

import random
import struct
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Quaternion, Transform, Twist, Vector3
from rclpy.serialization import deserialize_message, serialize_message
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from drone_density_ros.io.plan_cdr import PlanCodecError, decode_plan, encode_plan

EPOCH_NS = 1_800_000_000_700_000_001


def reference(stamp_ns, frame, joints, acc, step_ns, pos=None, vel=None):
    """The message encode_plan describes, built with rclpy's classes."""
    msg = MultiDOFJointTrajectory()
    msg.header.stamp = Time(sec=stamp_ns // 10 ** 9, nanosec=stamp_ns % 10 ** 9)
    msg.header.frame_id = frame
    msg.joint_names = list(joints)
    for k, a in enumerate(acc):
        ns = k * step_ns
        pt = MultiDOFJointTrajectoryPoint(accelerations=[Twist(linear=Vector3(x=a[0], y=a[1], z=a[2]))],
                                          time_from_start=Duration(sec=ns // 10 ** 9, nanosec=ns % 10 ** 9))
        if pos is not None:
            pt.transforms = [Transform(translation=Vector3(x=pos[k][0], y=pos[k][1], z=pos[k][2]),
                                       rotation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))]
            pt.velocities = [Twist(linear=Vector3(x=vel[k][0], y=vel[k][1], z=vel[k][2]))]
        msg.points.append(pt)
    return msg


@pytest.mark.parametrize('seed', range(12))
def test_written_bytes_are_the_message_rclpy_reads(seed):
    rng = np.random.default_rng(seed)
    k = int(rng.integers(1, 40))
    acc = rng.normal(0, 3, (k, 3)).tolist()
    states = seed % 2 == 0
    pos = rng.uniform(-1e4, 1e4, (k, 3)).tolist() if states else None
    vel = rng.normal(0, 2, (k, 3)).tolist() if states else None
    frame = ['world', 'map', 'wörld', ''][seed % 4]
    joints = [f'drone_{seed}/base_link'] + (['x' * (seed % 5)] if seed % 3 == 0 else [])
    step = int(rng.integers(1, 3 * 10 ** 9))
    stamp = EPOCH_NS + seed
    got = deserialize_message(encode_plan(stamp, frame, joints, acc, step, pos, vel), MultiDOFJointTrajectory)
    assert got == reference(stamp, frame, joints, acc, step, pos, vel)          # every field (rclpy's __eq__)


def test_read_fields_are_what_rclpy_wrote_whatever_the_counts():
    """Any number of transforms, velocities and accelerations per point (0, 1, 2), rotations and angular parts
    not zero, several joints, negative durations: every number comes back exactly."""
    rng = random.Random(5)
    msg = MultiDOFJointTrajectory()
    msg.header.stamp = Time(sec=1_800_000_000, nanosec=999_999_999)
    msg.header.frame_id = 'odom/ü'
    msg.joint_names = ['a', '', 'drone_12/base_link']
    want = []
    for k in range(9):
        tf = [tuple(rng.uniform(-9, 9) for _ in range(7)) for _ in range(k % 3)]
        vel = [tuple(rng.uniform(-9, 9) for _ in range(6)) for _ in range((k + 1) % 3)]
        acc = [tuple(rng.uniform(-9, 9) for _ in range(6)) for _ in range((k + 2) % 3)]
        sec, nsec = rng.randint(-5, 5), rng.randint(0, 999_999_999)
        pt = MultiDOFJointTrajectoryPoint(time_from_start=Duration(sec=sec, nanosec=nsec))
        pt.transforms = [Transform(translation=Vector3(x=t[0], y=t[1], z=t[2]),
                                   rotation=Quaternion(x=t[3], y=t[4], z=t[5], w=t[6])) for t in tf]
        pt.velocities = [Twist(linear=Vector3(x=v[0], y=v[1], z=v[2]), angular=Vector3(x=v[3], y=v[4], z=v[5]))
                         for v in vel]
        pt.accelerations = [Twist(linear=Vector3(x=a[0], y=a[1], z=a[2]), angular=Vector3(x=a[3], y=a[4], z=a[5]))
                            for a in acc]
        msg.points.append(pt)
        want.append((tuple(tf), tuple(vel), tuple(acc), sec * 10 ** 9 + nsec))
    wire = decode_plan(serialize_message(msg))
    assert (wire.stamp_ns, wire.frame_id, wire.joint_names) == (1_800_000_000_999_999_999, 'odom/ü',
                                                                 ('a', '', 'drone_12/base_link'))
    assert [(p.transforms, p.velocities, p.accelerations, p.time_from_start_ns) for p in wire.points] == want
    empty = decode_plan(serialize_message(MultiDOFJointTrajectory()))
    assert (empty.stamp_ns, empty.frame_id, empty.joint_names, empty.points) == (0, '', (), ())


def _valid_bytes():
    rng = np.random.default_rng(1)
    return encode_plan(EPOCH_NS, 'world', ['drone_0/base_link'], rng.normal(size=(6, 3)).tolist(), 10 ** 8,
                       rng.normal(size=(6, 3)).tolist(), rng.normal(size=(6, 3)).tolist())


def test_every_truncation_is_refused_with_a_codec_error():
    buf = _valid_bytes()
    decode_plan(buf)
    for n in range(len(buf)):
        with pytest.raises(PlanCodecError, match='MultiDOFJointTrajectory: '):
            decode_plan(buf[:n])


def test_an_impossible_count_is_refused_before_anything_is_allocated():
    buf = bytearray(_valid_bytes())
    # the points count sits after the stamp (8), frame 'world' (4 + 6, padded to 12) and one joint name
    # (4 + 4 + 18, padded to 28): at payload offset 48, byte 52
    assert int.from_bytes(buf[52:56], 'little') == 6
    for count in (7, 10 ** 6, 2 ** 32 - 1):
        buf[52:56] = count.to_bytes(4, 'little')
        t0 = time.perf_counter()
        with pytest.raises(PlanCodecError):
            decode_plan(bytes(buf))
        assert time.perf_counter() - t0 < 1.0
    with pytest.raises(PlanCodecError, match='not a CDR message'):
        decode_plan(b'\x07\x07' + bytes(_valid_bytes()[2:]))
    bad = bytearray(_valid_bytes())
    bad[16] = 0xff                                                  # inside 'world': not UTF-8
    with pytest.raises(PlanCodecError, match='not UTF-8'):
        decode_plan(bytes(bad))


def test_corrupted_bytes_give_a_message_or_a_codec_error_never_anything_else():
    buf = _valid_bytes()
    rng = random.Random(11)
    outcomes = {'decoded': 0, 'refused': 0}
    for _ in range(3000):
        b = bytearray(buf)
        for _ in range(rng.randint(1, 4)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        try:
            decode_plan(bytes(b))
            outcomes['decoded'] += 1
        except PlanCodecError:
            outcomes['refused'] += 1
    assert outcomes['decoded'] > 0 and outcomes['refused'] > 0, outcomes


def _both_ways(buf):
    """decode_plan's result (or its error message) reading the points at once where it can, and entry by entry."""
    out = []
    for fast in (True, False):
        try:
            out.append(decode_plan(buf, fast=fast))
        except PlanCodecError as exc:
            out.append(str(exc))
    return out


@pytest.mark.parametrize('seed', range(8))
def test_reading_the_points_at_once_is_reading_them_one_by_one(seed):
    """The regular layout's fast path against the entry-by-entry reader: random plans (the first point 8- or
    4-aligned after frames and joint names of every length mod 8, with and without states), the same plans with
    one point's counts changed (the layout breaks midway), cut short, and randomly corrupted: the same message
    or the same error."""
    rng = np.random.default_rng(seed)
    rnd = random.Random(seed)
    for case in range(40):
        k = int(rng.integers(1, 25))
        states = case % 2 == 0
        buf = encode_plan(EPOCH_NS + case, 'w' * (case % 9), ['j' * (seed % 8)] * (case % 3), rng.normal(size=(k, 3)),
                          10 ** 8, rng.normal(size=(k, 3)) if states else None, rng.normal(size=(k, 3)) if states else None)
        fast, slow = _both_ways(buf)
        assert fast == slow and not isinstance(fast, str)
        variants = [buf[:rnd.randrange(len(buf))]]
        for _ in range(6):
            b = bytearray(buf)
            for _ in range(rnd.randint(1, 3)):
                b[rnd.randrange(len(b))] = rnd.randrange(256)
            variants.append(bytes(b))
        for b in variants:
            fast, slow = _both_ways(b)
            assert fast == slow, (case, fast, slow)


def test_a_plan_whose_layout_changes_midway_reads_the_same_both_ways():
    acc = [Twist(linear=Vector3(x=float(k), y=1.0, z=2.0)) for k in range(12)]
    msg = MultiDOFJointTrajectory()
    msg.header.frame_id = 'world'
    for k in range(12):
        pt = MultiDOFJointTrajectoryPoint(accelerations=[acc[k]] * (2 if k == 7 else 1),
                                          time_from_start=Duration(sec=0, nanosec=k * 10 ** 8))
        msg.points.append(pt)
    fast, slow = _both_ways(serialize_message(msg))
    assert fast == slow and len(fast.points[7].accelerations) == 2 and fast.points[11].accelerations[0][0] == 11.0


@pytest.mark.parametrize('seed', range(4))
def test_writing_the_points_at_once_writes_the_bytes_of_the_point_by_point_loop(seed):
    rng = np.random.default_rng(seed)
    for case in range(30):
        k = int(rng.integers(1, 30))
        states = case % 2 == 1
        args = (EPOCH_NS + case, 'f' * (case % 11), ['j' * (seed + case % 7)] * (case % 3), rng.normal(0, 5, (k, 3)),
                int(rng.integers(0, 4 * 10 ** 9)), rng.normal(size=(k, 3)) if states else None,
                rng.normal(size=(k, 3)) if states else None)
        assert encode_plan(*args) == encode_plan(*args, fast=False)
    with pytest.raises(struct.error):            # seconds beyond int32, either way
        encode_plan(0, 'world', [], np.zeros((3, 3)), 2 ** 62)
    with pytest.raises(struct.error):
        encode_plan(0, 'world', [], np.zeros((3, 3)), 2 ** 62, fast=False)
