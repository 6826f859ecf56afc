"""nav_msgs/Odometry on the wire (CDR, XCDR1 as ROS 2's DDS middlewares write it), without rclpy.

The graph's hottest messages are odometry: with N = 25 drones at 50 Hz one process of the
composed graph takes 3750 of them per second. rclpy turns each into nested Python objects with
two 36-element covariance arrays (about 47 us); the controller, monitor, clock and bring-up
need only the stamp, the frames, the position and the linear velocity. These functions read
and write exactly those fields of the serialized message (about 2 us), the layout being

    encapsulation (4 bytes: 0x00, 0x01 little endian | 0x00 big endian, options)
    header.stamp.sec int32, header.stamp.nanosec uint32, header.frame_id string,
    child_frame_id string, then, aligned to 8 bytes from the end of the encapsulation:
    pose.pose.position (3 float64), pose.pose.orientation (4), pose.covariance (36),
    twist.twist.linear (3), twist.twist.angular (3), twist.covariance (36)

(a string is a uint32 length that counts its terminating NUL, the bytes and the NUL). The
tests check both directions against rclpy's own serialisation.
"""

from __future__ import annotations

import operator
import struct

import numpy as np

__all__ = ['OdomCodecError', 'decode_odom', 'OdomEncoder']

_HEADER = {b'\x00\x01': '<', b'\x00\x00': '>'}      # CDR_LE, CDR_BE (plain CDR; the options bytes are ignored)
_POSE_TO_TWIST = 8 * (3 + 4 + 36)                   # position, orientation, pose covariance [bytes]
_DOUBLES = 3 + 4 + 36 + 3 + 3 + 36                  # every float64 after the frames


class OdomCodecError(ValueError):
    """A byte string that is not a serialized nav_msgs/Odometry."""


def _string(buf, pos: int, end: str) -> tuple[str, int]:
    """A CDR string at ``pos`` (relative to the payload) -> (text, position after it)."""
    pos = (pos + 3) & ~3
    if 4 + pos + 4 > len(buf):
        raise OdomCodecError(f'nav_msgs/Odometry: {len(buf)} bytes end before the string at byte {4 + pos}')
    (n,) = struct.unpack_from(end + 'I', buf, 4 + pos)
    if n < 1 or 4 + pos + 4 + n > len(buf) or buf[4 + pos + 4 + n - 1] != 0:
        raise OdomCodecError(f'nav_msgs/Odometry: bad string of length {n} at byte {4 + pos}')
    return bytes(buf[4 + pos + 4:4 + pos + 4 + n - 1]).decode('utf-8'), pos + 4 + n


def decode_odom(buf) -> tuple[int, str, str, np.ndarray]:
    """Serialized nav_msgs/Odometry -> (stamp [ns, an integer], frame_id, child_frame_id, state).

    The stamp is ``sec * 10^9 + nanosec`` exactly (float seconds would resolve only about 240 ns
    near the wall-clock epoch). ``state`` is (position, linear velocity) [m, m/s], as :func:`..nodes.common.odom_to_state`
    reads it from the message object. Raises :class:`OdomCodecError` for anything shorter or
    otherwise not shaped like an Odometry message.
    """
    end = _HEADER.get(bytes(buf[:2]))
    if end is None or len(buf) < 16:
        raise OdomCodecError(f'nav_msgs/Odometry: not a CDR message (first bytes {bytes(buf[:4])!r})')
    sec, nsec = struct.unpack_from(end + 'iI', buf, 4)
    frame, pos = _string(buf, 8, end)
    child, pos = _string(buf, pos, end)
    pos = (pos + 7) & ~7
    if 4 + pos + 8 * _DOUBLES > len(buf):
        raise OdomCodecError(f'nav_msgs/Odometry: {len(buf)} bytes, too short for its {_DOUBLES} float64 fields')
    px, py, pz = struct.unpack_from(end + '3d', buf, 4 + pos)
    vx, vy, vz = struct.unpack_from(end + '3d', buf, 4 + pos + _POSE_TO_TWIST)
    return sec * 1_000_000_000 + nsec, frame, child, np.array([px, py, pz, vx, vy, vz])


class OdomEncoder:
    """Serialized nav_msgs/Odometry for one pair of frames (little endian), from a template.

    Orientation identity and zero covariances, like :func:`..nodes.common.fill_odom`; only
    the stamp, the position and the linear velocity change from message to message.
    """

    def __init__(self, frame_id: str, child_frame_id: str):
        body = bytearray(struct.pack('<iI', 0, 0))
        for text in (frame_id, child_frame_id):
            raw = text.encode('utf-8') + b'\x00'
            body += b'\x00' * (-len(body) % 4) + struct.pack('<I', len(raw)) + raw
        body += b'\x00' * (-len(body) % 8)
        self._pos = 4 + len(body)
        doubles = [0.0] * _DOUBLES
        doubles[6] = 1.0                                    # orientation w
        self._template = bytes(b'\x00\x01\x00\x00' + body + struct.pack(f'<{_DOUBLES}d', *doubles))

    def encode(self, stamp_ns: int, state) -> bytes:
        """The message stamped ``stamp_ns`` [ns, an integer: ``ns_to_stamp``'s sec and nanosec] with state
        (position, velocity) [m, m/s; world].
        """
        ns = operator.index(stamp_ns)                      # an integer (float seconds are a TypeError)
        out = bytearray(self._template)
        struct.pack_into('<iI', out, 4, ns // 1_000_000_000, ns % 1_000_000_000)
        struct.pack_into('<3d', out, self._pos, float(state[0]), float(state[1]), float(state[2]))
        struct.pack_into('<3d', out, self._pos + _POSE_TO_TWIST, float(state[3]), float(state[4]), float(state[5]))
        return bytes(out)
