# SPDX-License-Identifier: Apache-2.0
"""The loop's outgoing messages serialized straight to CDR bytes (no message objects).

``Publisher.publish(bytes)`` sends already-serialized data (``rcl_publish_serialized_message``):
building a message object and having rclpy convert and serialize it costs 15-40 us per message
(Odometry, with its two 36-element covariances, is the heaviest), a pack of precomputed pieces
costs 1-3 us. Every function here returns exactly the bytes ``rclpy.serialization.
serialize_message`` produces for the matching builder in :mod:`vtolft_ros.nodes.convert`
(``test_cdr_out`` checks it for random values), so subscribers, the recorder and the bag readers
see the same messages either way.

Layout: XCDR1 little-endian (encapsulation ``00 01 00 00``), every field aligned to its size
relative to the byte after the encapsulation header; strings are a uint32 length (with the NUL)
and the bytes with their NUL; sequences a uint32 count then the elements (an empty primitive
sequence has no padding). The frame ids and joint names are constants of the loop, so the bytes
between the variable fields are precomputed once per layout.
"""

from __future__ import annotations

import struct

from .convert import BODY, ROTORS, WORLD
from ..core.quaternion import rotate_inv

_ENC = b"\x00\x01\x00\x00"
_STAMP = struct.Struct("<iI")
_D3 = struct.Struct("<3d")
_D4 = struct.Struct("<4d")
_D7 = struct.Struct("<7d")
_D6 = struct.Struct("<6d")
_ZERO_COV = bytes(36 * 8)


class _Layout:
    """Accumulates constant CDR pieces at known offsets (offset 0 = the byte after the encapsulation)."""

    def __init__(self, offset: int = 0):
        self.buf = bytearray()
        self.offset = offset

    def align(self, n: int) -> "_Layout":
        r = self.offset % n
        if r:
            self.buf += bytes(n - r)
            self.offset += n - r
        return self

    def raw(self, b: bytes) -> "_Layout":
        self.buf += b
        self.offset += len(b)
        return self

    def u32(self, v: int) -> "_Layout":
        return self.align(4).raw(struct.pack("<I", v))

    def string(self, s: str) -> "_Layout":
        b = s.encode() + b"\x00"
        return self.u32(len(b)).raw(b)

    def take(self) -> bytes:
        out = bytes(self.buf)
        self.buf = bytearray()
        return out


def _split(t_ns: int):
    return t_ns // 1_000_000_000, t_ns % 1_000_000_000


# -- rosgraph_msgs/Clock --------------------------------------------------------------------------

def clock(t_ns: int) -> bytes:
    return _ENC + _STAMP.pack(*_split(t_ns))


# -- geometry_msgs/Vector3Stamped and QuaternionStamped -----------------------------------------

_AFTER_HEADER: dict = {}


def _header_tail(frame: str) -> bytes:
    """The frame_id string after the stamp, padded so that the next float64 is aligned."""
    b = _AFTER_HEADER.get(frame)
    if b is None:
        b = _AFTER_HEADER[frame] = _Layout(8).string(frame).align(8).take()
    return b


def vector3_stamped(t_ns: int, v, frame: str) -> bytes:
    return (_ENC + _STAMP.pack(*_split(t_ns)) + _header_tail(frame)
            + _D3.pack(float(v[0]), float(v[1]), float(v[2])))


def quaternion_stamped(t_ns: int, q, frame: str = WORLD) -> bytes:
    """``q`` = (w, x, y, z); the message's field order is x, y, z, w."""
    return (_ENC + _STAMP.pack(*_split(t_ns)) + _header_tail(frame)
            + _D4.pack(float(q[1]), float(q[2]), float(q[3]), float(q[0])))


# -- nav_msgs/Odometry ----------------------------------------------------------------------------

_ODOM_MID = _Layout(8).string(WORLD).string(BODY).align(8).take()


def odometry(t_ns: int, x) -> bytes:
    """As :func:`vtolft_ros.nodes.convert.odometry`: pose of base_link in world, twist in base_link,
    covariances zero."""
    q = (x[6], x[7], x[8], x[9])
    vb = rotate_inv(q, (x[3], x[4], x[5]))
    return b"".join((
        _ENC, _STAMP.pack(*_split(t_ns)), _ODOM_MID,
        _D7.pack(float(x[0]), float(x[1]), float(x[2]), float(q[1]), float(q[2]), float(q[3]), float(q[0])),
        _ZERO_COV,
        _D6.pack(float(vb[0]), float(vb[1]), float(vb[2]), float(x[10]), float(x[11]), float(x[12])),
        _ZERO_COV))


# -- sensor_msgs/JointState (the four rotors; effort or position) -------------------------------

def _joint_state_pieces(frame: str, which: str):
    lay = _Layout(8).string(frame).u32(len(ROTORS))
    for name in ROTORS:
        lay.string(name)
    # position, velocity, effort: the given one has 4 float64s, the others are empty
    pieces = []
    for field in ("position", "velocity", "effort"):
        if field == which:
            lay.u32(len(ROTORS)).align(8)
            pieces.append(lay.take())
            lay.offset += 8 * len(ROTORS)
        else:
            lay.u32(0)
    pieces.append(lay.take())
    return pieces[0], pieces[1]


_JS: dict = {}
_D4P = struct.Struct("<4d")


def joint_state(t_ns: int, frame: str = BODY, effort=None, position=None) -> bytes:
    """As :func:`vtolft_ros.nodes.convert.joint_state` with exactly one of ``effort``/``position``
    (4 values, rotor_1..rotor_4)."""
    which = "effort" if effort is not None else "position"
    values = effort if effort is not None else position
    if values is None or len(values) != len(ROTORS) or (effort is not None and position is not None):
        raise ValueError("cdr_out.joint_state takes exactly one of effort= or position= with 4 values")
    key = (frame, which)
    p = _JS.get(key)
    if p is None:
        p = _JS[key] = _joint_state_pieces(frame, which)
    return (_ENC + _STAMP.pack(*_split(t_ns)) + p[0]
            + _D4P.pack(float(values[0]), float(values[1]), float(values[2]), float(values[3])) + p[1])


# -- trajectory_msgs/MultiDOFJointTrajectory (the reference: one point) --------------------------

def _reference_pieces():
    lay = _Layout(8).string(WORLD).u32(1).string(BODY)
    lay.u32(1)                      # points
    lay.u32(1).align(8)             # transforms
    a = lay.take()
    # translation (3d) + rotation x, y, z, w (4d): 56 bytes, variable
    lay.offset += 56
    lay.u32(1).align(8)             # velocities: linear (3d) + angular (3d)
    b = lay.take()
    lay.offset += 48
    lay.u32(1).align(8)             # accelerations
    c = lay.take()
    lay.offset += 48
    lay.align(4).raw(_STAMP.pack(0, 0))   # time_from_start
    d = lay.take()
    return a, b, c, d


_REF = _reference_pieces()
_ZERO3 = _D3.pack(0.0, 0.0, 0.0)


def reference(t_ns: int, ref) -> bytes:
    """As :func:`vtolft_ros.nodes.convert.reference`: p0 (translation, identity rotation), p0'
    (linear velocity), p0'' (linear acceleration)."""
    a, b, c, d = _REF
    p, v, acc = ref[0], ref[1], ref[2]
    return b"".join((
        _ENC, _STAMP.pack(*_split(t_ns)), a,
        _D7.pack(float(p[0]), float(p[1]), float(p[2]), 0.0, 0.0, 0.0, 1.0), b,
        _D3.pack(float(v[0]), float(v[1]), float(v[2])), _ZERO3, c,
        _D3.pack(float(acc[0]), float(acc[1]), float(acc[2])), _ZERO3, d))
