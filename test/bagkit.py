# SPDX-License-Identifier: Apache-2.0
"""A bag writer for rclpy message objects of any type, for the bag tests.

The package writes the loop's messages with its own codecs (:mod:`vtolft_ros.wire`: exact bytes);
the bag writer/reader tests also need arbitrary types (variable-length sequences, bounded strings,
nested types), serialized by rclpy. ``serialize_message`` (rmw_fastrtps ``rmw_serialize``) reports a
buffer up to 12 bytes longer than the CDR data for messages with float64 sequences, with an
uninitialised tail that rosbags rejects; :func:`cdr_size` walks the message's type support to cut
it to the exact CDR size.
"""

from __future__ import annotations

import functools
import importlib
import os
from typing import Any, Iterable

from rclpy.serialization import serialize_message

from vtolft_ros.bag.writer import BagWriter, qos_profiles_yaml
from vtolft_ros.errors import BagError
from vtolft_ros.topics import is_latched


def type_name_of(msg_or_class: Any) -> str:
    """ROS type name of an rclpy message object or class: ``Odometry()`` -> ``"nav_msgs/msg/Odometry"``."""
    cls = msg_or_class if isinstance(msg_or_class, type) else type(msg_or_class)
    module = getattr(cls, "__module__", "") or ""
    parts = module.split(".")
    if len(parts) < 2 or parts[1] not in ("msg", "srv", "action") or not hasattr(cls, "_TYPE_SUPPORT"):
        raise BagError(f"{cls!r} is not a generated ROS message class (module {module!r}); pass an rclpy "
                       "message such as nav_msgs.msg.Odometry()")
    return f"{parts[0]}/{parts[1]}/{cls.__name__}"


_PRIMITIVE_SIZES = {"boolean": 1, "octet": 1, "char": 1, "uint8": 1, "int8": 1, "uint16": 2, "int16": 2, "wchar": 2,
                    "uint32": 4, "int32": 4, "float": 4, "uint64": 8, "int64": 8, "double": 8, "long double": 16}


class _UnsupportedCdr(Exception):
    pass


def _align(pos: int, n: int) -> int:
    return (pos + n - 1) // n * n


def _cdr_struct_end(msg: Any, pos: int) -> int:
    cls = type(msg)
    slots = getattr(cls, "SLOT_TYPES", None)
    if slots is None:
        raise _UnsupportedCdr(cls)
    if not slots:  # empty messages carry one uint8 placeholder
        return pos + 1
    for name, slot in zip(cls.get_fields_and_field_types(), slots):
        pos = _cdr_value_end(getattr(msg, name), slot, pos)
    return pos


@functools.lru_cache(maxsize=1)
def _rosidl_types() -> tuple:
    from rosidl_parser.definition import AbstractSequence, AbstractString, Array, BasicType, NamespacedType
    return AbstractSequence, AbstractString, Array, BasicType, NamespacedType


def _cdr_value_end(value: Any, slot: Any, pos: int) -> int:
    AbstractSequence, AbstractString, Array, BasicType, NamespacedType = _rosidl_types()
    if isinstance(slot, BasicType):
        n = _PRIMITIVE_SIZES[slot.typename]
        return _align(pos, min(n, 8)) + n
    if isinstance(slot, AbstractString):
        # rosidl C strings end at the first NUL (rclpy's conversion uses strlen)
        return _align(pos, 4) + 4 + len(value.encode("utf-8").split(b"\0", 1)[0]) + 1
    if isinstance(slot, NamespacedType):
        return _cdr_struct_end(value, pos)
    if isinstance(slot, (Array, AbstractSequence)):
        if isinstance(slot, AbstractSequence):
            pos = _align(pos, 4) + 4
        inner = slot.value_type
        if isinstance(inner, BasicType):
            n = _PRIMITIVE_SIZES[inner.typename]
            return (_align(pos, min(n, 8)) + n * len(value)) if len(value) else pos
        for item in value:
            pos = _cdr_value_end(item, inner, pos)
        return pos
    raise _UnsupportedCdr(slot)


def _has_sequence(cls: type, _seen: frozenset = frozenset()) -> bool:
    """Whether messages of ``cls`` contain a sequence (directly or in nested types)."""
    AbstractSequence, _s, Array, _b, NamespacedType = _rosidl_types()
    for slot in getattr(cls, "SLOT_TYPES", ()):
        inner = slot.value_type if isinstance(slot, Array) else slot
        if isinstance(slot, AbstractSequence):
            return True
        if isinstance(inner, NamespacedType):
            name = "/".join(inner.namespaces + [inner.name])
            if name in _seen:
                continue
            try:
                sub = getattr(importlib.import_module(".".join(inner.namespaces)), inner.name)
            except (ImportError, AttributeError):
                return True
            if _has_sequence(sub, _seen | {name}):
                return True
    return False


def cdr_size(msg: Any) -> int | None:
    """Exact CDR (XCDR1) size in bytes of an rclpy message incl. the 4-byte encapsulation header, or
    None for field kinds not handled (wstring)."""
    try:
        return 4 + _cdr_struct_end(msg, 0)
    except (_UnsupportedCdr, KeyError, AttributeError, TypeError):
        return None


class MessageBagWriter(BagWriter):
    """A :class:`BagWriter` that takes rclpy message objects of any type and serializes them itself.

    ``rclpy.serialization.serialize_message`` needs no ``rclpy.init()`` (it only uses the type
    support)::

        with MessageBagWriter(out_dir) as bag:
            bag.write_message("/vtol/odometry", odom_msg, t_ns)   # topic added on first use

    Topics are added on first use with the message's type and ``qos_profiles_yaml`` (default
    :data:`DEFAULT_QOS_PROFILES_YAML`) unless :meth:`add_topic` was called before.

    ``serialize_message`` (rmw_fastrtps ``rmw_serialize``) reports a buffer up to 12 bytes longer
    than the CDR data for messages with float64 sequences (e.g. a JointState with an empty
    ``velocity``); the tail is uninitialised. mcap_ros2 ignores it but rosbags rejects such messages
    ("CDR message size mismatch"), and what DDS puts on the wire is exact. So the bytes are cut to
    the exact CDR size computed from the message (:func:`cdr_size`).
    """

    def __init__(self, path: str | os.PathLike, *, qos_profiles_yaml: str | None = None, **kwargs: Any):
        super().__init__(path, **kwargs)
        self._default_qos = qos_profiles_yaml
        self._trim_needed: dict[type, bool] = {}
        self._serialize = serialize_message

    def write_message(self, topic: str, msg: Any, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        if not self.has_topic(topic):
            qos = self._default_qos
            if qos is None:
                if is_latched(topic):
                    qos = qos_profiles_yaml(depth=1, durability="transient_local")
            self.add_topic(topic, type_name_of(msg), qos)
        try:
            data = self._serialize(msg)
        except Exception as e:  # rclpy raises TypeError/ValueError/RuntimeError for bad field values
            raise BagError(f"cannot serialize the message for {topic!r} ({type(msg).__name__}): {e}") from e
        cls = type(msg)
        check = self._trim_needed.get(cls)
        if check is None or check:
            exact = cdr_size(msg)
            if exact is not None and 4 < exact < len(data):
                data = data[:exact]
            if check is None:  # types without sequences are exact; check the first one and remember
                self._trim_needed[cls] = _has_sequence(cls) or exact != len(data)
        self.write(topic, data, log_time_ns, publish_time_ns)

    def write_messages(self, items: Iterable[tuple[str, Any, int]]) -> None:
        for topic, msg, t_ns in items:
            self.write_message(topic, msg, t_ns)
