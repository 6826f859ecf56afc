"""trajectory_msgs/MultiDOFJointTrajectory on the wire (CDR, XCDR1 as ROS 2's DDS middlewares write it), without rclpy.

The coordinator sends every drone a ``cmd_plan`` each tick (its certified input sequence to rest,
with the planned states: :func:`..nodes.common.input_plan_msg`); with 25 drones at 10 Hz that is 250
messages a second of 10-20 points, each point four nested Python message objects: about 2 ms to build
one (profiled in the composed real-time graph, 2026-12-24) and 0.95 ms for rclpy to deserialize one of 15
points. These functions write and read the same bytes directly: 175 us to write that plan, 370 us to read
and check it (:func:`..nodes.common.plan_from_wire`), measured in the same (slow) hour; the layout being

    encapsulation (4 bytes: 0x00, 0x01 little endian | 0x00 big endian, options)
    header.stamp.sec int32, header.stamp.nanosec uint32, header.frame_id string,
    joint_names: uint32 count, then each a string,
    points: uint32 count, then each point:
        transforms: uint32 count, then each translation (3 float64), rotation (4 float64: x, y, z, w)
        velocities: uint32 count, then each linear (3 float64), angular (3 float64)
        accelerations: uint32 count, then each linear, angular (as velocities)
        time_from_start.sec int32, time_from_start.nanosec uint32

Every field is aligned to its own size from the end of the encapsulation (float64 to 8, the rest to 4); a
string is a uint32 length that counts its terminating NUL, the bytes and the NUL. The tests check both
directions against rclpy's own serialisation. What a plan must satisfy to be *obeyed* (frame, evenly
spaced points, ...) is not decided here: :func:`..nodes.common.plan_from_wire`.
"""

from __future__ import annotations

import operator
import struct
from dataclasses import dataclass

__all__ = ['PlanCodecError', 'PlanPoint', 'PlanWire', 'encode_plan', 'decode_plan']

_ENDIAN = {b'\x00\x01': '<', b'\x00\x00': '>'}      # CDR_LE, CDR_BE (plain CDR; the options bytes are ignored)
_IDENTITY = (0.0, 0.0, 0.0, 1.0)                    # quaternion x, y, z, w
_MIN_POINT_BYTES = 4 * 3 + 8                        # three empty sequences and a Duration


class PlanCodecError(ValueError):
    """A byte string that is not a serialized trajectory_msgs/MultiDOFJointTrajectory."""


@dataclass(frozen=True)
class PlanPoint:
    """One point as sent: ``transforms`` (translation x, y, z, rotation x, y, z, w) [m], ``velocities`` and
    ``accelerations`` (linear x, y, z, angular x, y, z) [m/s, m/s^2; rad/s, rad/s^2] as tuples of floats, each a
    tuple of entries (one per joint, or none), and ``time_from_start_ns`` [ns, an integer].
    """

    transforms: tuple
    velocities: tuple
    accelerations: tuple
    time_from_start_ns: int


@dataclass(frozen=True)
class PlanWire:
    """A decoded message: header stamp [ns, an integer], ``frame_id``, ``joint_names`` and the points."""

    stamp_ns: int
    frame_id: str
    joint_names: tuple
    points: tuple


def _split_ns(ns: int) -> tuple[int, int]:
    ns = operator.index(ns)                              # an integer (float seconds are a TypeError)
    return ns // 1_000_000_000, ns % 1_000_000_000


def encode_plan(stamp_ns: int, frame_id: str, joint_names, accelerations, step_ns: int, positions=None,
                velocities=None) -> bytes:
    """The serialized message (little endian) of an input plan: header (``stamp_ns`` [ns], ``frame_id``),
    ``joint_names``, and point k (k = 0..K-1) with ``time_from_start`` = k ``step_ns`` [ns] and one acceleration,
    linear = ``accelerations[k]`` (K rows of 3 floats) [m/s^2], angular zero; with ``positions`` and
    ``velocities`` (K rows of 3 floats each, or both None) also one transform (translation = ``positions[k]``,
    rotation identity) and one velocity (linear = ``velocities[k]``, angular zero), else none of either --
    the bytes rclpy writes for :func:`..nodes.common.input_plan_msg`'s message.
    """
    out = bytearray(b'\x00\x01\x00\x00')

    def pad(n):
        out.extend(b'\x00' * (-(len(out) - 4) % n))

    def string(text):
        raw = text.encode('utf-8') + b'\x00'
        pad(4)
        out.extend(struct.pack('<I', len(raw)))
        out.extend(raw)

    out.extend(struct.pack('<iI', *_split_ns(stamp_ns)))
    string(frame_id)
    names = list(joint_names)
    pad(4)
    out.extend(struct.pack('<I', len(names)))
    for name in names:
        string(name)
    acc = [tuple(float(v) for v in row) for row in accelerations]
    with_states = positions is not None
    if with_states:
        pos = [tuple(float(v) for v in row) for row in positions]
        vel = [tuple(float(v) for v in row) for row in velocities]
    step = operator.index(step_ns)
    pad(4)
    out.extend(struct.pack('<I', len(acc)))
    for k, a in enumerate(acc):
        pad(4)
        if with_states:
            out.extend(struct.pack('<I', 1))
            pad(8)
            out.extend(struct.pack('<7d', *pos[k], *_IDENTITY))
            out.extend(struct.pack('<I', 1))            # 56 bytes of doubles: still 8-aligned, no padding
            pad(8)
            out.extend(struct.pack('<6d', *vel[k], 0.0, 0.0, 0.0))
        else:
            out.extend(struct.pack('<II', 0, 0))
        out.extend(struct.pack('<I', 1))
        pad(8)
        out.extend(struct.pack('<6d', *a, 0.0, 0.0, 0.0))
        out.extend(struct.pack('<iI', *_split_ns(k * step)))
    return bytes(out)


class _Reader:
    """Bounds-checked reads of a CDR payload (offsets from the end of the encapsulation)."""

    def __init__(self, buf, endian: str):
        self.buf, self.end, self.pos = buf, endian, 0

    def _at(self, align: int, size: int, what: str) -> int:
        self.pos += -self.pos % align
        start = 4 + self.pos
        if start + size > len(self.buf):
            raise PlanCodecError(f'MultiDOFJointTrajectory: {len(self.buf)} bytes end inside {what} (byte {start})')
        self.pos += size
        return start

    def unpack(self, fmt: str, align: int, what: str):
        return struct.unpack_from(self.end + fmt, self.buf, self._at(align, struct.calcsize('<' + fmt), what))

    def count(self, what: str, min_bytes: int) -> int:
        (n,) = self.unpack('I', 4, what)
        if n * min_bytes > len(self.buf) - 4 - self.pos:          # no allocation for a count the bytes cannot hold
            raise PlanCodecError(f'MultiDOFJointTrajectory: {what} claims {n} entries in {len(self.buf)} bytes')
        return n

    def string(self, what: str) -> str:
        (n,) = self.unpack('I', 4, what)
        start = self._at(1, n, what) if n else None
        if n < 1 or self.buf[start + n - 1] != 0:
            raise PlanCodecError(f'MultiDOFJointTrajectory: {what} is not a NUL-terminated string (length {n})')
        try:
            return bytes(self.buf[start:start + n - 1]).decode('utf-8')
        except UnicodeDecodeError:
            raise PlanCodecError(f'MultiDOFJointTrajectory: {what} is not UTF-8') from None

    def entries(self, what: str, doubles: int) -> tuple:
        n = self.count(what, 8 * doubles)
        return tuple(self.unpack(f'{doubles}d', 8, what) for _ in range(n))


def decode_plan(buf) -> PlanWire:
    """Serialized MultiDOFJointTrajectory -> :class:`PlanWire`, every field as sent.

    Raises :class:`PlanCodecError` (a ValueError) naming the problem for bytes that are not such a message:
    not CDR, cut short, a count larger than the bytes could hold (so a hostile length allocates nothing), a
    string without its NUL or not UTF-8.
    """
    end = _ENDIAN.get(bytes(buf[:2]))
    if end is None or len(buf) < 12:
        raise PlanCodecError(f'MultiDOFJointTrajectory: not a CDR message (first bytes {bytes(buf[:4])!r})')
    r = _Reader(buf, end)
    sec, nsec = r.unpack('iI', 4, 'header.stamp')
    frame = r.string('header.frame_id')
    joints = tuple(r.string(f'joint_names[{k}]') for k in range(r.count('joint_names', 5)))
    points = []
    for k in range(r.count('points', _MIN_POINT_BYTES)):
        transforms = r.entries(f'points[{k}].transforms', 7)
        velocities = r.entries(f'points[{k}].velocities', 6)
        accelerations = r.entries(f'points[{k}].accelerations', 6)
        t_sec, t_nsec = r.unpack('iI', 4, f'points[{k}].time_from_start')
        points.append(PlanPoint(transforms, velocities, accelerations, t_sec * 1_000_000_000 + t_nsec))
    return PlanWire(sec * 1_000_000_000 + nsec, frame, joints, tuple(points))
