# SPDX-License-Identifier: Apache-2.0
"""Fast extraction of the loop's message fields straight from CDR bytes (no message objects).

The generic schema decoder (``mcap_ros2``) builds a Python object per message (an Odometry with
its two 36-element covariances costs ~0.1 ms), which dominates the analysis of long bags. The
loop's types have fixed, simple layouts, so the few fields the analysis needs are read here with
``struct.unpack_from`` at offsets computed by the XCDR1 rules (little-endian, alignment relative
to the byte after the 4-byte encapsulation header; an empty primitive sequence has no padding).

Each ``parse_*`` takes the serialized message (with its encapsulation header) and returns
``(stamp_ns, values)`` where ``values`` has the same content and order as the matching generic
extractor in :mod:`vtolft_ros.analysis.rundata`. Anything unexpected raises :class:`CdrError`;
:func:`~vtolft_ros.analysis.rundata.load_run` then decodes that message with the schema decoder,
and it checks the first message of every topic against the schema decoder before trusting this
module for the rest of the topic.
"""

from __future__ import annotations

import struct

_HDR = struct.Struct("<iII")       # stamp sec, nanosec, frame_id length
_U32 = struct.Struct("<I")
_D3 = struct.Struct("<3d")
_D4 = struct.Struct("<4d")
_D6 = struct.Struct("<6d")
_D7 = struct.Struct("<7d")


class CdrError(ValueError):
    """The bytes do not have the layout this module expects (big-endian, other type, corrupt)."""


def _check(data) -> None:
    if len(data) < 16 or data[0] != 0 or data[1] != 1:
        raise CdrError("not little-endian plain CDR")


def _a(pos: int, n: int) -> int:
    """Align absolute offset ``pos`` to ``n`` (relative to the payload start at byte 4)."""
    r = (pos - 4) % n
    return pos + (n - r if r else 0)


def _header(data) -> tuple[int, int]:
    sec, nsec, n = _HDR.unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec, 16 + n


def _skip_string(data, pos: int) -> int:
    pos = _a(pos, 4)
    return pos + 4 + _U32.unpack_from(data, pos)[0]


def _string(data, pos: int) -> tuple[str, int]:
    pos = _a(pos, 4)
    n = _U32.unpack_from(data, pos)[0]
    pos += 4
    if pos + n > len(data):
        raise CdrError("string runs past the end")
    raw = bytes(data[pos:pos + n])
    return raw.split(b"\0", 1)[0].decode("utf-8", "replace"), pos + n


def _count(data, pos: int, limit: int = 1 << 20) -> tuple[int, int]:
    pos = _a(pos, 4)
    n = _U32.unpack_from(data, pos)[0]
    if n > limit:
        raise CdrError(f"implausible sequence length {n}")
    return n, pos + 4


def _doubles(data, pos: int) -> tuple[tuple, int]:
    n, pos = _count(data, pos)
    if not n:
        return (), pos
    pos = _a(pos, 8)
    end = pos + 8 * n
    if end > len(data):
        raise CdrError("float64 sequence runs past the end")
    return struct.unpack_from(f"<{n}d", data, pos), end


def _wrap(fn):
    def parse(data):
        _check(data)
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
    s, pos = _header(data)
    pos = _a(_skip_string(data, pos), 8)
    px, py, pz, qx, qy, qz, qw = _D7.unpack_from(data, pos)
    tw = _D6.unpack_from(data, pos + 56 + 288)
    return s, ((px, py, pz), (qw, qx, qy, qz), tw[0:3], tw[3:6])


@_wrap
def parse_vector3_stamped(data):
    """geometry_msgs/Vector3Stamped -> (stamp, (x, y, z))."""
    s, pos = _header(data)
    return s, _D3.unpack_from(data, _a(pos, 8))


@_wrap
def parse_quaternion_stamped(data):
    """geometry_msgs/QuaternionStamped -> (stamp, (w, x, y, z))."""
    s, pos = _header(data)
    x, y, z, w = _D4.unpack_from(data, _a(pos, 8))
    return s, (w, x, y, z)


def _joint_state(data):
    s, pos = _header(data)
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

    Missing velocities/accelerations are zeros; no point or no transform raises CdrError with
    ``empty = True`` (the generic path skips such messages too)."""
    s, pos = _header(data)
    n, pos = _count(data, pos)
    for _ in range(n):
        pos = _skip_string(data, pos)
    npts, pos = _count(data, pos)
    if not npts:
        raise _empty()
    ntr, pos = _count(data, pos)
    if not ntr:
        raise _empty()
    pos = _a(pos, 8)
    p0 = _D3.unpack_from(data, pos)
    pos += 56 * ntr
    out = [p0]
    for _k in range(2):   # velocities, accelerations
        nv, pos = _count(data, pos)
        if nv:
            pos = _a(pos, 8)
            out.append(_D3.unpack_from(data, pos))
            pos += 48 * nv
        else:
            out.append((0.0, 0.0, 0.0))
    return s, tuple(out)


def _empty():
    e = CdrError("reference has no point with a transform")
    e.empty = True
    return e


@_wrap
def parse_diagnostics(data):
    """diagnostic_msgs/DiagnosticArray -> (stamp, [(level, name, message, {key: value})])."""
    s, pos = _header(data)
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
