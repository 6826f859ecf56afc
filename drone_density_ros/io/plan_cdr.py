"""trajectory_msgs/MultiDOFJointTrajectory on the wire (CDR, XCDR1 as ROS 2's DDS middlewares write it), without rclpy.

The coordinator sends every drone a ``cmd_plan`` each tick (its certified input sequence to rest,
with the planned states: :func:`..nodes.common.input_plan_msg`); with 25 drones at 10 Hz that is 250
messages a second of 10-20 points, each point four nested Python message objects: about 2 ms to build
one (profiled in the composed real-time graph, 2026-12-24) and 0.95 ms for rclpy to deserialize one of 15
points. These functions write and read the same bytes directly, the points of the regular layout (one
transform, velocity and acceleration each, or one acceleration) as one numpy record array: 31-33 us to write
that plan, 100-140 us to read and check it (:func:`..nodes.common.plan_from_wire`; point by point 130-210 and
190-350 us, alternating in the same minutes of a noisy hour, 2026-12-24); the layout being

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

import functools
import operator
import struct
from dataclasses import dataclass

import numpy as np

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
                velocities=None, fast: bool = True) -> bytes:
    """The serialized message (little endian) of an input plan: header (``stamp_ns`` [ns], ``frame_id``),
    ``joint_names``, and point k (k = 0..K-1) with ``time_from_start`` = k ``step_ns`` [ns] and one acceleration,
    linear = ``accelerations[k]`` (K rows of 3 floats) [m/s^2], angular zero; with ``positions`` and
    ``velocities`` (K rows of 3 floats each, or both None) also one transform (translation = ``positions[k]``,
    rotation identity) and one velocity (linear = ``velocities[k]``, angular zero), else none of either --
    the bytes rclpy writes for :func:`..nodes.common.input_plan_msg`'s message. The points are written at once
    (``fast``; else one by one: the same bytes).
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
    acc, pos, vel = accelerations, positions, velocities
    with_states = pos is not None
    step = operator.index(step_ns)
    pad(4)
    out.extend(struct.pack('<I', len(acc)))
    tried = not fast                                 # the fast path is tried once, at the first 8-aligned point
    for k in range(len(acc)):
        if not tried and (len(out) - 4) % 8 == 0:    # the rest are records of one layout (:func:`_record`)
            tried = True
            rest = _regular_bytes(acc[k:], pos[k:] if with_states else None, vel[k:] if with_states else None, k, step)
            if rest is not None:
                out.extend(rest)
                break
        pad(4)
        if with_states:
            out.extend(struct.pack('<I', 1))
            pad(8)
            out.extend(struct.pack('<7d', *(float(v) for v in pos[k]), *_IDENTITY))
            out.extend(struct.pack('<I', 1))            # 56 bytes of doubles: still 8-aligned, no padding
            pad(8)
            out.extend(struct.pack('<6d', *(float(v) for v in vel[k]), 0.0, 0.0, 0.0))
        else:
            out.extend(struct.pack('<II', 0, 0))
        out.extend(struct.pack('<I', 1))
        pad(8)
        out.extend(struct.pack('<6d', *(float(v) for v in acc[k]), 0.0, 0.0, 0.0))
        out.extend(struct.pack('<iI', *_split_ns(k * step)))
    return bytes(out)


def _regular_bytes(acc, pos, vel, k0: int, step_ns: int) -> bytes | None:
    """Points k0, k0 + 1, ... of :func:`encode_plan` (``acc``, ``pos``, ``vel``: rows of 3 numbers, or ``pos`` and
    ``vel`` both None) written at once, starting 8-aligned: the bytes the point-by-point loop writes
    (``test_io_plan_cdr`` compares the two); None for rows not of 3 numbers or a time from start that does not fit
    the message's int32 seconds (the loop then refuses them).
    """
    try:
        rows = [np.asarray(x, dtype=float) for x in ((acc,) if pos is None else (acc, pos, vel))]
    except (TypeError, ValueError):
        return None
    if any(r.shape != (len(acc), 3) for r in rows) or not 0 <= step_ns < 2 ** 40:
        return None
    t_ns = np.arange(k0, k0 + len(acc), dtype=np.int64) * step_ns
    if t_ns[-1] // 1_000_000_000 >= 2 ** 31:
        return None
    a = np.zeros(len(acc), _record('<', pos is not None))
    a['n_acc'] = 1
    a['acc'][:, :3] = rows[0]
    if pos is not None:
        a['n_tf'], a['n_vel'] = 1, 1
        a['tf'][:, :3] = rows[1]
        a['tf'][:, 6] = 1.0                           # rotation identity (x, y, z, w)
        a['vel'][:, :3] = rows[2]
    a['sec'], a['nsec'] = t_ns // 1_000_000_000, t_ns % 1_000_000_000
    return a.tobytes()


class _Reader:
    """Bounds-checked reads of a CDR payload (offsets from the end of the encapsulation).

    ``what`` names the field for an error message: a string, or a (format, index) pair formatted only when the
    read fails (a plan of 15 points reads 60 fields; formatting every name cost a third of the decode).
    """

    def __init__(self, buf, endian: str):
        self.buf, self.end, self.pos = buf, endian, 0
        self.structs: dict[str, struct.Struct] = {}

    def _at(self, align: int, size: int, what) -> int:
        self.pos += -self.pos % align
        start = 4 + self.pos
        if start + size > len(self.buf):
            raise PlanCodecError(f'MultiDOFJointTrajectory: {len(self.buf)} bytes end inside {_name(what)} (byte {start})')
        self.pos += size
        return start

    def unpack(self, fmt: str, align: int, what):
        st = self.structs.get(fmt)
        if st is None:
            st = self.structs[fmt] = struct.Struct(self.end + fmt)
        return st.unpack_from(self.buf, self._at(align, st.size, what))

    def count(self, what, min_bytes: int) -> int:
        (n,) = self.unpack('I', 4, what)
        if n * min_bytes > len(self.buf) - 4 - self.pos:          # no allocation for a count the bytes cannot hold
            raise PlanCodecError(f'MultiDOFJointTrajectory: {_name(what)} claims {n} entries in {len(self.buf)} bytes')
        return n

    def string(self, what) -> str:
        (n,) = self.unpack('I', 4, what)
        start = self._at(1, n, what) if n else None
        if n < 1 or self.buf[start + n - 1] != 0:
            raise PlanCodecError(f'MultiDOFJointTrajectory: {_name(what)} is not a NUL-terminated string (length {n})')
        try:
            return bytes(self.buf[start:start + n - 1]).decode('utf-8')
        except UnicodeDecodeError:
            raise PlanCodecError(f'MultiDOFJointTrajectory: {_name(what)} is not UTF-8') from None

    def entries(self, what, doubles: int) -> tuple:
        n = self.count(what, 8 * doubles)
        fmt = f'{doubles}d'
        return tuple(self.unpack(fmt, 8, what) for _ in range(n))


def _name(what) -> str:
    """A field's name for an error message: ``what`` itself, or a (format, index) pair formatted."""
    return what if isinstance(what, str) else what[0].format(what[1])


def decode_plan(buf, fast: bool = True) -> PlanWire:
    """Serialized MultiDOFJointTrajectory -> :class:`PlanWire`, every field as sent.

    Points in the regular layout (:func:`encode_plan`'s) are read at once (``fast``; 2x faster at 15 points,
    measured 2026-12-24), others entry by entry: the same result either way.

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
    joints = tuple(r.string(('joint_names[{}]', k)) for k in range(r.count('joint_names', 5)))
    n = r.count('points', _MIN_POINT_BYTES)
    points = []
    tried = not fast                    # the fast path is tried once (a retry after every point would be quadratic)
    while len(points) < n:
        if not tried and points and r.pos % 8 == 0:
            tried = True
            rest = _regular_points(r, points[-1], n - len(points))
            if rest is not None:
                points.extend(rest)
                break
        k = len(points)
        transforms = r.entries(('points[{}].transforms', k), 7)
        velocities = r.entries(('points[{}].velocities', k), 6)
        accelerations = r.entries(('points[{}].accelerations', k), 6)
        t_sec, t_nsec = r.unpack('iI', 4, ('points[{}].time_from_start', k))
        points.append(PlanPoint(transforms, velocities, accelerations, t_sec * 1_000_000_000 + t_nsec))
    return PlanWire(sec * 1_000_000_000 + nsec, frame, joints, tuple(points))


@functools.cache
def _record(end: str, with_states: bool) -> np.dtype:
    """One point of the regular layout (:func:`encode_plan`'s: one transform, velocity and acceleration each, or one
    acceleration alone) starting 8-aligned: every such point then has the same bytes, these fields.
    """
    u4, i4, f8 = end + 'u4', end + 'i4', end + 'f8'
    if with_states:
        return np.dtype({'names': ['n_tf', 'tf', 'n_vel', 'vel', 'n_acc', 'acc', 'sec', 'nsec'],
                         'formats': [u4, (f8, 7), u4, (f8, 6), u4, (f8, 6), i4, u4],
                         'offsets': [0, 8, 64, 72, 120, 128, 176, 180], 'itemsize': 184})
    return np.dtype({'names': ['n_tf', 'n_vel', 'n_acc', 'acc', 'sec', 'nsec'],
                     'formats': [u4, u4, u4, (f8, 6), i4, u4], 'offsets': [0, 4, 8, 16, 64, 68], 'itemsize': 72})


def _regular_points(r: _Reader, last: PlanPoint, count: int) -> list | None:
    """The next ``count`` points read at once when they are all in the layout of ``last`` (the point before them)
    and that layout is the regular one; None otherwise (the caller reads them entry by entry). The same points as
    entry-by-entry reading: a fast path, not another decoder (``test_io_plan_cdr`` compares the two).
    """
    shape = (len(last.transforms), len(last.velocities), len(last.accelerations))
    if shape not in ((1, 1, 1), (0, 0, 1)):
        return None
    rec = _record(r.end, shape == (1, 1, 1))
    start = 4 + r.pos
    if start + count * rec.itemsize > len(r.buf):
        return None
    a = np.frombuffer(r.buf, rec, count, start)
    if not (np.all(a['n_tf'] == shape[0]) and np.all(a['n_vel'] == shape[1]) and np.all(a['n_acc'] == 1)):
        return None
    r.pos += count * rec.itemsize
    t_ns = (a['sec'].astype(np.int64) * 1_000_000_000 + a['nsec']).tolist()
    acc = [(tuple(row),) for row in a['acc'].tolist()]
    if shape == (0, 0, 1):
        return [PlanPoint((), (), ak, tk) for ak, tk in zip(acc, t_ns)]
    return [PlanPoint((tuple(tf),), (tuple(v),), ak, tk)
            for tf, v, ak, tk in zip(a['tf'].tolist(), a['vel'].tolist(), acc, t_ns)]
