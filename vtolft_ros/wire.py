# SPDX-License-Identifier: Apache-2.0
"""The loop's message codecs: CDR bytes written and read without message objects (no rclpy).

The nodes publish these bytes (``Publisher.publish(bytes)``) and read their inputs with the parsers; the
in-process run's bag (:mod:`vtolft_ros.bag.sim_bag`) is written with the same encoders, so a ``vtolft sim
--out`` bag holds byte for byte what the ROS loop publishes; the bag analysis reads with the parsers.

Why: a pack of precomputed pieces costs 1-3 us and is exact, where an rclpy message object costs
10-40 us (and rclpy's buffers end in uninitialised padding), and the schema decoder (``mcap_ros2``)
~0.1 ms per Odometry (docs/performance.md).

Layout: XCDR1 little-endian (encapsulation ``00 01 00 00``), every field aligned to its size
relative to the byte after the encapsulation header, padding zero; strings are a uint32 length
(with the NUL) and the bytes with their NUL; sequences a uint32 count then the elements (an empty
primitive sequence has no padding). The frame ids and joint names are constants of the loop, so the
bytes between the variable fields are precomputed once per layout.

Encoders (``odometry``, ``vector3_stamped``, ...) return exactly the bytes of the matching message
object of :mod:`vtolft_ros.nodes.convert` as rclpy would serialize it, with zero padding and no
trailing bytes (``test_cdr_out`` checks it for random values). Parsers (``parse_*``) take the
serialized message (with its encapsulation header) and return ``(stamp_ns, values)``; anything of
another layout (big-endian, other type, truncated) raises :class:`CdrError` and the caller decodes it
the slow way (rclpy's deserialisation, the schema decoder).

Frames: ``world`` is ENU (REP 103), ``base_link`` body FLU; Odometry follows REP 105 (pose of
``base_link`` in ``world``, twist in ``base_link``). Stamps are sim time in integer nanoseconds.
"""

from __future__ import annotations

import struct
from typing import Mapping, Sequence

from .core.quaternion import rotate_inv

WORLD = "world"
BODY = "base_link"
ROTORS = ("rotor_1", "rotor_2", "rotor_3", "rotor_4")

ENCAPSULATION = b"\x00\x01\x00\x00"
#: a header stamp (int32 sec, uint32 nanosec); in a stamped message it starts at byte 4
STAMP = struct.Struct("<iI")
_HEAD = struct.Struct("<4siI")     # encapsulation, stamp: the first 12 bytes of every message here
_NS = 1_000_000_000
_U32 = struct.Struct("<I")
_HDR = struct.Struct("<iII")       # stamp sec, nanosec, frame_id length
_D3 = struct.Struct("<3d")
_D4 = struct.Struct("<4d")
_D6 = struct.Struct("<6d")
_D7 = struct.Struct("<7d")
_ZERO_COV = bytes(36 * 8)


class CdrError(ValueError):
    """The bytes do not have the layout this module expects (big-endian, other type, corrupt)."""

    #: True for :class:`EmptyReference` (a message with nothing to use, not a decoding failure)
    empty = False


class EmptyReference(CdrError):
    """A well-formed reference without a point or a transform (the generic path skips those too)."""

    empty = True

    def __init__(self, message: str = "reference has no point with a transform"):
        super().__init__(message)


def to_ns(t: float) -> int:
    """Sim time t (s) -> integer nanoseconds (rounded)."""
    return int(round(t * 1e9))


# ================================================================================================
# encoders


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
        return self.align(4).raw(_U32.pack(v))

    def string(self, s: str) -> "_Layout":
        b = s.encode() + b"\x00"
        return self.u32(len(b)).raw(b)

    def take(self) -> bytes:
        out = bytes(self.buf)
        self.buf = bytearray()
        return out


# -- rosgraph_msgs/Clock --------------------------------------------------------------------------

def clock(t_ns: int) -> bytes:
    return _HEAD.pack(ENCAPSULATION, t_ns // _NS, t_ns % _NS)


# -- geometry_msgs/Vector3Stamped and QuaternionStamped -----------------------------------------

_AFTER_HEADER: dict[str, bytes] = {}


def _header_tail(frame: str) -> bytes:
    """The frame_id string after the stamp, padded so that the next float64 is aligned."""
    b = _AFTER_HEADER.get(frame)
    if b is None:
        b = _AFTER_HEADER[frame] = _Layout(8).string(frame).align(8).take()
    return b


def vector3_stamped(t_ns: int, v: Sequence[float], frame: str) -> bytes:
    return (_HEAD.pack(ENCAPSULATION, t_ns // _NS, t_ns % _NS) + _header_tail(frame)
            + _D3.pack(float(v[0]), float(v[1]), float(v[2])))


def quaternion_stamped(t_ns: int, q: Sequence[float], frame: str = WORLD) -> bytes:
    """``q`` = (w, x, y, z); the message's field order is x, y, z, w."""
    return (_HEAD.pack(ENCAPSULATION, t_ns // _NS, t_ns % _NS) + _header_tail(frame)
            + _D4.pack(float(q[1]), float(q[2]), float(q[3]), float(q[0])))


# -- nav_msgs/Odometry ----------------------------------------------------------------------------

_ODOM_MID = _Layout(8).string(WORLD).string(BODY).align(8).take()


def odometry(t_ns: int, x: Sequence[float]) -> bytes:
    """From a 13-element plant state (p world m, v world m/s, q scalar-first, w body rad/s): pose of
    base_link in world, twist in base_link (REP 105), covariances zero."""
    q = (x[6], x[7], x[8], x[9])
    vb = rotate_inv(q, (x[3], x[4], x[5]))
    return b"".join((
        _HEAD.pack(ENCAPSULATION, t_ns // _NS, t_ns % _NS), _ODOM_MID,
        _D7.pack(float(x[0]), float(x[1]), float(x[2]), float(q[1]), float(q[2]), float(q[3]), float(q[0])),
        _ZERO_COV,
        _D6.pack(float(vb[0]), float(vb[1]), float(vb[2]), float(x[10]), float(x[11]), float(x[12])),
        _ZERO_COV))


# -- sensor_msgs/JointState (the four rotors; position and/or effort) ---------------------------

def _joint_state_pieces(frame: str, given: tuple[bool, bool, bool]) -> tuple[bytes, ...]:
    """Constant pieces around the variable arrays: for each of position, velocity, effort that is
    ``given`` a 4-float64 block follows, the others are empty sequences."""
    lay = _Layout(8).string(frame).u32(len(ROTORS))
    for name in ROTORS:
        lay.string(name)
    pieces = []
    for has in given:
        if has:
            lay.u32(len(ROTORS)).align(8)
            pieces.append(lay.take())
            lay.offset += 8 * len(ROTORS)
        else:
            lay.u32(0)
    pieces.append(lay.take())
    return tuple(pieces)


_JS: dict[tuple[str, bool, bool], tuple[bytes, ...]] = {}


def joint_state(t_ns: int, frame: str = BODY, effort: Sequence[float] | None = None,
                position: Sequence[float] | None = None) -> bytes:
    """The four rotors (rotor_1..rotor_4) with ``effort`` and/or ``position`` (4 values each), velocity empty."""
    arrays = [a for a in (position, effort) if a is not None]
    if not arrays or any(len(a) != len(ROTORS) for a in arrays):
        raise ValueError("wire.joint_state takes effort= and/or position= with 4 values each")
    key = (frame, position is not None, effort is not None)
    pieces = _JS.get(key)
    if pieces is None:
        pieces = _JS[key] = _joint_state_pieces(frame, (key[1], False, key[2]))
    out = [_HEAD.pack(ENCAPSULATION, t_ns // _NS, t_ns % _NS)]
    for piece, values in zip(pieces, arrays):
        out += (piece, _D4.pack(float(values[0]), float(values[1]), float(values[2]), float(values[3])))
    out.append(pieces[-1])
    return b"".join(out)


# -- trajectory_msgs/MultiDOFJointTrajectory (the reference: one point) --------------------------

def _reference_pieces() -> tuple[bytes, bytes, bytes, bytes]:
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
    lay.align(4).raw(STAMP.pack(0, 0))   # time_from_start
    d = lay.take()
    return a, b, c, d


_REF = _reference_pieces()
_ZERO3 = _D3.pack(0.0, 0.0, 0.0)


def reference(t_ns: int, ref: Sequence[Sequence[float]]) -> bytes:
    """One point: p0 (translation m, identity rotation), p0' (linear velocity m/s), p0'' (linear
    acceleration m/s^2), all in world."""
    a, b, c, d = _REF
    p, v, acc = ref[0], ref[1], ref[2]
    return b"".join((
        _HEAD.pack(ENCAPSULATION, t_ns // _NS, t_ns % _NS), a,
        _D7.pack(float(p[0]), float(p[1]), float(p[2]), 0.0, 0.0, 0.0, 1.0), b,
        _D3.pack(float(v[0]), float(v[1]), float(v[2])), _ZERO3, c,
        _D3.pack(float(acc[0]), float(acc[1]), float(acc[2])), _ZERO3, d))


# -- diagnostic_msgs/DiagnosticArray (one status; not on the hot path) ---------------------------

def diagnostics(t_ns: int, name: str, level: int, message: str, values: Mapping[str, object],
                hardware_id: str = "vtolft_ros") -> bytes:
    """One DiagnosticStatus (level 0 OK, 1 WARN, 2 ERROR, 3 STALE) with ``values`` as key/value strings;
    header frame_id empty."""
    lay = _Layout(8).string("").u32(1).raw(bytes([int(level)]))
    lay.string(name).string(message).string(hardware_id).u32(len(values))
    for k, v in values.items():
        lay.string(str(k)).string(str(v))
    return _HEAD.pack(ENCAPSULATION, t_ns // _NS, t_ns % _NS) + lay.take()


# ================================================================================================
# parsers (``pos + (4 - pos) % n``: the absolute offset ``pos`` aligned to ``n`` relative to the payload
# start at byte 4, written out: these run on every message the nodes read)


def header(data) -> tuple[int, int]:
    """(stamp ns, offset after the frame_id) of a message that starts with a std_msgs/Header."""
    sec, nsec, n = _HDR.unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec, 16 + n


def _skip_string(data, pos: int) -> int:
    pos += (4 - pos) % 4
    return pos + 4 + _U32.unpack_from(data, pos)[0]


def _string(data, pos: int) -> tuple[str, int]:
    pos += (4 - pos) % 4
    n = _U32.unpack_from(data, pos)[0]
    pos += 4
    if pos + n > len(data):
        raise CdrError("string runs past the end")
    raw = bytes(data[pos:pos + n])
    return raw.split(b"\0", 1)[0].decode("utf-8", "replace"), pos + n


def _count(data, pos: int, limit: int = 1 << 20) -> tuple[int, int]:
    pos += (4 - pos) % 4
    n = _U32.unpack_from(data, pos)[0]
    if n > limit:
        raise CdrError(f"implausible sequence length {n}")
    return n, pos + 4


def _doubles(data, pos: int) -> tuple[tuple[float, ...], int]:
    n, pos = _count(data, pos)
    if not n:
        return (), pos
    pos += (4 - pos) % 8
    end = pos + 8 * n
    if end > len(data):
        raise CdrError("float64 sequence runs past the end")
    return struct.unpack_from(f"<{n}d", data, pos), end


def _wrap(fn):
    def parse(data):
        if len(data) < 16 or data[0] != 0 or data[1] != 1:
            raise CdrError("not little-endian plain CDR")
        try:
            return fn(data)
        except struct.error as e:
            raise CdrError(str(e)) from None
    parse.__name__ = fn.__name__
    parse.__doc__ = fn.__doc__
    return parse


@_wrap
def parse_odometry(data):
    """nav_msgs/Odometry -> (stamp, ((px,py,pz), (qw,qx,qy,qz), (vx,vy,vz) body, (wx,wy,wz)))."""
    s, pos = header(data)
    pos = _skip_string(data, pos)
    pos += (4 - pos) % 8
    px, py, pz, qx, qy, qz, qw = _D7.unpack_from(data, pos)
    tw = _D6.unpack_from(data, pos + 56 + 288)
    return s, ((px, py, pz), (qw, qx, qy, qz), tw[0:3], tw[3:6])


@_wrap
def parse_vector3_stamped(data):
    """geometry_msgs/Vector3Stamped -> (stamp, (x, y, z))."""
    s, pos = header(data)
    return s, _D3.unpack_from(data, pos + (4 - pos) % 8)


@_wrap
def parse_quaternion_stamped(data):
    """geometry_msgs/QuaternionStamped -> (stamp, (w, x, y, z))."""
    s, pos = header(data)
    x, y, z, w = _D4.unpack_from(data, pos + (4 - pos) % 8)
    return s, (w, x, y, z)


def _joint_state(data):
    s, pos = header(data)
    n, pos = _count(data, pos)
    for _ in range(n):
        pos = _skip_string(data, pos)
    position, pos = _doubles(data, pos)
    _velocity, pos = _doubles(data, pos)
    effort, pos = _doubles(data, pos)
    return s, position, effort


@_wrap
def parse_joint_state_effort(data):
    """sensor_msgs/JointState -> (stamp, effort)."""
    s, _p, e = _joint_state(data)
    return s, e


@_wrap
def parse_joint_state_position_effort(data):
    """sensor_msgs/JointState -> (stamp, (*position, *effort)) (the fault estimate: v^ and confidence)."""
    s, p, e = _joint_state(data)
    return s, (*p, *e)


@_wrap
def parse_joint_state_position(data):
    """sensor_msgs/JointState -> (stamp, position)."""
    s, p, _e = _joint_state(data)
    return s, p


@_wrap
def parse_reference(data):
    """trajectory_msgs/MultiDOFJointTrajectory -> (stamp, (p0, p0', p0'')) of the first point.

    Missing velocities/accelerations are zeros; no point or no transform raises :class:`EmptyReference`."""
    s, pos = header(data)
    n, pos = _count(data, pos)
    for _ in range(n):
        pos = _skip_string(data, pos)
    npts, pos = _count(data, pos)
    if not npts:
        raise EmptyReference()
    ntr, pos = _count(data, pos)
    if not ntr:
        raise EmptyReference()
    pos += (4 - pos) % 8
    p0 = _D3.unpack_from(data, pos)
    pos += 56 * ntr
    out = [p0]
    for _k in range(2):   # velocities, accelerations
        nv, pos = _count(data, pos)
        if nv:
            pos += (4 - pos) % 8
            out.append(_D3.unpack_from(data, pos))
            pos += 48 * nv
        else:
            out.append((0.0, 0.0, 0.0))
    return s, tuple(out)


@_wrap
def parse_diagnostics(data):
    """diagnostic_msgs/DiagnosticArray -> (stamp, [(level, name, message, {key: value})])."""
    s, pos = header(data)
    n, pos = _count(data, pos, 1 << 16)
    out = []
    for _ in range(n):
        if pos >= len(data):
            raise CdrError("status runs past the end")
        level = data[pos]
        pos += 1
        name, pos = _string(data, pos)
        message, pos = _string(data, pos)
        _hw, pos = _string(data, pos)
        nkv, pos = _count(data, pos, 1 << 16)
        kv = {}
        for _k in range(nkv):
            k, pos = _string(data, pos)
            v, pos = _string(data, pos)
            kv[k] = v
        out.append((level, name, message, kv))
    return s, out
