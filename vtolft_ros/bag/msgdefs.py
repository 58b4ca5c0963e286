# SPDX-License-Identifier: Apache-2.0
"""Message definitions and type hashes, found the way rosbag2 finds them (no rclpy import).

``message_definition(type_name)`` returns the ``ros2msg`` text rosbag2 (Jazzy,
``rosbag2_cpp::LocalMessageDefinitionSource::get_full_text``) stores as the MCAP schema:

* the root type's ``.msg`` file verbatim (comments, constants, blank lines kept; nothing stripped),
* then, for each dependency, ``"\\n" + "=" * 80 + "\\n" + "MSG: <pkg>/<Type>\\n" + <its .msg text>``,
  depth first, each dependency's own dependencies right after it. A type's dependencies are the
  first tokens of its non-comment field lines (``pkg/Type``, ``Type`` in the same package, with an
  optional ``[...]`` array suffix) that are not primitives, visited in sorted order (a
  ``std::set``); a dependency already emitted anywhere is not emitted again. The name after
  ``MSG:`` is spelt as in the referring field (``std_msgs/Header``, no ``/msg/``).

``type_hash(type_name)`` returns the ``RIHS01_...`` hash from the ``<Type>.json`` rosidl writes next
to the ``.msg`` file (the same value rosbag2 records as ``type_description_hash``).

The ``.msg`` files are looked up in ``<prefix>/share/<pkg>/msg/`` for ``sys.prefix`` and every
entry of ``AMENT_PREFIX_PATH`` (rosbag2 uses the ament index, which is that same list).
"""

from __future__ import annotations

import functools
import json
import os
import re
import sys
from pathlib import Path

from vtolft_ros.errors import BagError

__all__ = ["message_definition", "type_hash", "normalize_type_name", "share_dirs", "find_interface_file",
           "DELIMITER"]

#: The line rosbag2 puts before every dependency block.
DELIMITER = "=" * 80

# Same expressions as rosbag2_cpp/local_message_definition_source.cpp.
_MSG_FIELD_TYPE_RE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
                         "int32", "uint32", "int64", "uint64", "string"})
_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_RE = re.compile(rf"^({_NAME})/(?:({_NAME})/)?({_NAME})$")
_MAX_DEPTH = 50


def share_dirs() -> list[Path]:
    """The ``share`` directories searched, in order: ``sys.prefix/share`` then ``AMENT_PREFIX_PATH``."""
    candidates = [sys.prefix] + [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    return list(dict.fromkeys(Path(prefix) / "share" for prefix in candidates))


def _split(type_name: str) -> tuple[str, str, str]:
    m = _TYPE_RE.match(type_name.strip())
    if not m:
        raise BagError(f"message type name {type_name!r} is not understood; use the form 'pkg/msg/Type' "
                       "(e.g. 'nav_msgs/msg/Odometry') or 'pkg/Type'")
    return m.group(1), m.group(2) or "msg", m.group(3)


def normalize_type_name(type_name: str) -> str:
    """``"nav_msgs/Odometry"`` or ``"nav_msgs/msg/Odometry"`` -> ``"nav_msgs/msg/Odometry"``."""
    pkg, ns, name = _split(type_name)
    return f"{pkg}/{ns}/{name}"


def find_interface_file(type_name: str, extension: str) -> Path:
    """Path of ``<pkg>/<ns>/<Type><extension>`` in the first share dir that has it, else BagError."""
    pkg, ns, name = _split(type_name)
    dirs = share_dirs()
    for d in dirs:
        p = d / pkg / ns / f"{name}{extension}"
        if p.is_file():
            return p
    looked = ", ".join(str(d / pkg / ns / f"{name}{extension}") for d in dirs)
    raise BagError(f"unknown message type {type_name!r}: no {name}{extension} found (looked in {looked}); "
                   f"install the package {pkg!r} (e.g. ros-jazzy-{pkg.replace('_', '-')}) or add its install "
                   "prefix to AMENT_PREFIX_PATH")


@functools.lru_cache(maxsize=None)
def _msg_text(type_name: str) -> str:
    path = find_interface_file(type_name, ".msg")
    try:
        # newline="" keeps the file byte-for-byte (rosbag2 reads it with istreambuf_iterator).
        with open(path, encoding="utf-8", newline="") as f:
            return f.read()
    except (OSError, UnicodeDecodeError) as e:
        raise BagError(f"cannot read the definition of {type_name!r} from {path}: {e}") from e


def _dependencies(text: str, package: str) -> list[str]:
    deps: set[str] = set()
    for m in _MSG_FIELD_TYPE_RE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        deps.add(t if "/" in t else f"{package}/{t}")
    return sorted(deps)


@functools.lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """The complete ``ros2msg`` definition of ``type_name``, concatenated as rosbag2 does.

    Raises BagError if the type (or one of its dependencies) cannot be found.
    """
    _split(type_name)
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f"message definition of {type_name!r} nests deeper than {_MAX_DEPTH} levels "
                           "(a recursive definition?); check the .msg files")
        pkg = _split(name)[0]
        try:
            text = _msg_text(name)
        except BagError as e:
            if name != type_name:
                raise BagError(f"definition of {type_name!r} needs {name!r}, which is missing: {e}") from e
            raise
        parts = [text]
        for dep in _dependencies(text, pkg):
            if dep not in seen:
                seen.add(dep)
                parts.append(f"\n{DELIMITER}\nMSG: {dep}\n")
                parts.append(append(dep, depth - 1))
        return "".join(parts)

    return append(type_name, _MAX_DEPTH)


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """The ``RIHS01_...`` type description hash of ``type_name`` (from its rosidl ``.json``)."""
    full = normalize_type_name(type_name)
    path = find_interface_file(full, ".json")
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
        for entry in doc["type_hashes"]:
            if entry["type_name"] == full:
                value = entry["hash_string"]
                if isinstance(value, str) and value.startswith("RIHS01_"):
                    return value
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise BagError(f"cannot read the type hash of {full!r} from {path}: {e}; the file should be "
                       "rosidl's type description JSON (key 'type_hashes')") from e
    raise BagError(f"{path} has no RIHS01 type hash for {full!r}; regenerate the interface package "
                   "with a Jazzy (or newer) rosidl")
