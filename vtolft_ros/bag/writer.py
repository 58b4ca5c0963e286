# SPDX-License-Identifier: Apache-2.0
"""Write rosbag2 (Jazzy) MCAP bags without rosbag2: what ``ros2 bag record -s mcap`` writes.

A bag is a directory ``<dir>/`` holding ``<dir-name>_0.mcap`` and ``metadata.yaml``:

* MCAP profile ``ros2``; one schema per type (name ``pkg/msg/Type``, encoding ``ros2msg``, data the
  complete definition from :func:`vtolft_ros.bag.msgdefs.message_definition`); one channel per
  topic (message encoding ``cdr``, metadata ``offered_qos_profiles`` = the QoS list as a YAML string,
  ``topic_type_hash`` = the ``RIHS01_`` hash); messages carry the CDR bytes, ``log_time`` = receive
  time, ``publish_time`` = send time (ns). Chunks are uncompressed, as rosbag2's default. At close a
  ``rosbag2`` metadata record with ``serialized_metadata`` (the bag metadata as YAML) is written, as
  rosbag2's ``update_metadata`` does, then the summary (schemas, channels, statistics, indexes).
* ``metadata.yaml``: ``rosbag2_bagfile_information`` version 9 (Jazzy), where a topic's
  ``offered_qos_profiles`` is a YAML *list* (in the MCAP channel metadata it stays a string).

Crash safety: the MCAP is written as ``<name>_0.mcap.part`` and renamed to ``<name>_0.mcap`` on
:meth:`BagWriter.close`; ``metadata.yaml`` is written last (temporary file + rename), so a bag with a
``metadata.yaml`` is always complete. The open chunk is written out (and the file flushed to the OS)
when it exceeds ``chunk_size`` (1 MiB) *or* when its first message is older than
``flush_interval_s`` (0.5 s wall time, checked on every write and by :meth:`BagWriter.maybe_flush`), so
a process killed with SIGKILL loses at most the last ~0.5 s of messages; everything before is in
complete chunks of the ``.part`` file, which :mod:`vtolft_ros.bag.reader` reads (``truncated=True``)
and :func:`write_metadata_from_mcap` turns back into a normal bag.

Memory stays flat over a long recording: the summary's chunk index records (one per chunk, i.e. per
``flush_interval``) wait for :meth:`BagWriter.close` in an anonymous temporary file beside the bag
(:class:`_ChunkIndexStore`), not in memory.
"""

from __future__ import annotations

import os
import re
import tempfile
import threading
import time
from contextlib import suppress
from pathlib import Path
from typing import Any, Mapping

import yaml
from mcap.data_stream import RecordBuilder
from mcap.writer import CompressionType, Writer as McapWriter

from vtolft_ros import __version__
from vtolft_ros.bag import msgdefs
from vtolft_ros.bag.reader import McapScan, split_order
from vtolft_ros.errors import BagError

__all__ = ["BagWriter", "write_metadata_from_mcap", "qos_profile", "qos_profiles_yaml",
           "parse_qos_profiles_yaml", "DEFAULT_QOS_PROFILES_YAML", "METADATA_VERSION", "ROS_DISTRO",
           "DEFAULT_CHUNK_SIZE", "DEFAULT_FLUSH_INTERVAL_S", "dump_metadata_yaml", "build_metadata"]

METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
STORAGE_IDENTIFIER = "mcap"
SERIALIZATION_FORMAT = "cdr"
PART_SUFFIX = ".part"
METADATA_FILE = "metadata.yaml"
DEFAULT_CHUNK_SIZE = 1024 * 1024
DEFAULT_FLUSH_INTERVAL_S = 0.5
LIBRARY = f"vtolft_ros {__version__} (python mcap writer, rosbag2 jazzy layout)"

#: RMW_DURATION_INFINITE (INT64_MAX ns) as rosbag2 writes it: sec 9223372036, nsec 854775807.
INFINITE_NS = 2**63 - 1

_HISTORY = ("system_default", "keep_last", "keep_all", "unknown")
_RELIABILITY = ("system_default", "reliable", "best_effort", "unknown", "best_available")
_DURABILITY = ("system_default", "transient_local", "volatile", "unknown", "best_available")
_LIVELINESS = ("system_default", "automatic", "manual_by_topic", "unknown", "best_available")


# ------------------------------------------------------------------------------------------- YAML

class _Dumper(yaml.SafeDumper):
    """PyYAML dumper that indents block sequences inside mappings like yaml-cpp does."""

    def increase_indent(self, flow: bool = False, indentless: bool = False):  # noqa: D401
        return super().increase_indent(flow, False)


def _represent_str(dumper: yaml.SafeDumper, data: str):
    return dumper.represent_scalar("tag:yaml.org,2002:str", "", style='"') if data == "" else dumper.represent_str(data)


def _represent_none(dumper: yaml.SafeDumper, _data: None):
    return dumper.represent_scalar("tag:yaml.org,2002:null", "~")


_Dumper.add_representer(str, _represent_str)
_Dumper.add_representer(type(None), _represent_none)


def _dump_block(value: Any) -> str:
    return yaml.dump(value, Dumper=_Dumper, sort_keys=False, default_flow_style=False, allow_unicode=True,
                     width=100000)


# ----------------------------------------------------------------------------------------------- QoS

def _duration(ns: int) -> dict[str, int]:
    return {"sec": int(ns) // 1_000_000_000, "nsec": int(ns) % 1_000_000_000}


def qos_profile(*, depth: int = 10, history: str = "keep_last", reliability: str = "reliable",
                durability: str = "volatile", deadline_ns: int = INFINITE_NS, lifespan_ns: int = INFINITE_NS,
                liveliness: str = "automatic", liveliness_lease_duration_ns: int = INFINITE_NS,
                avoid_ros_namespace_conventions: bool = False) -> dict[str, Any]:
    """One QoS profile as rosbag2 (metadata version 9) serialises it, keys in rosbag2's order.

    Defaults: what a default rclpy/rclcpp publisher offers (reliable, volatile, keep_last 10, unset
    deadline/lifespan/lease reported by the RMW as infinite, automatic liveliness).
    """
    for value, allowed, what in ((history, _HISTORY, "history"), (reliability, _RELIABILITY, "reliability"),
                                 (durability, _DURABILITY, "durability"), (liveliness, _LIVELINESS, "liveliness")):
        if value not in allowed:
            raise BagError(f"QoS {what} {value!r} is not one of {', '.join(allowed)}")
    if int(depth) < 0:
        raise BagError(f"QoS depth must be >= 0, got {depth}")
    return {
        "history": history,
        "depth": int(depth),
        "reliability": reliability,
        "durability": durability,
        "deadline": _duration(deadline_ns),
        "lifespan": _duration(lifespan_ns),
        "liveliness": liveliness,
        "liveliness_lease_duration": _duration(liveliness_lease_duration_ns),
        "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions),
    }


def qos_profiles_yaml(*profiles: Mapping[str, Any], **single: Any) -> str:
    """The ``offered_qos_profiles`` string of an MCAP channel: yaml-cpp's ``YAML::Dump`` of the list
    (block style, no trailing newline). ``qos_profiles_yaml(depth=100)`` gives the one-profile list of
    :func:`qos_profile` (keyword arguments as there); ``qos_profiles_yaml(p1, p2)`` serialises given
    profile dicts; no arguments and no keywords gives one default profile."""
    if profiles and single:
        raise BagError("give either profile dicts or qos_profile() keywords, not both")
    items = list(profiles) if profiles else [qos_profile(**single)]
    return _dump_block(items).rstrip("\n") if items else "[]"


def parse_qos_profiles_yaml(text: str | None) -> list[dict[str, Any]]:
    """Parse an ``offered_qos_profiles`` string (empty -> ``[]``); BagError if it is not a YAML list."""
    if text is None or not text.strip():
        return []
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise BagError(f"offered_qos_profiles is not valid YAML ({e}); pass the string from "
                       "qos_profiles_yaml()") from e
    if value is None:
        return []
    if not isinstance(value, list) or not all(isinstance(p, dict) for p in value):
        raise BagError(f"offered_qos_profiles must be a YAML list of QoS mappings, got {text[:80]!r}; "
                       "use qos_profiles_yaml()")
    return value


DEFAULT_QOS_PROFILES_YAML = qos_profiles_yaml()


# ------------------------------------------------------------------------------------ metadata YAML

def build_metadata(*, relative_file_paths: list[str], files: list[dict[str, Any]],
                   topics: list[dict[str, Any]]) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping (version 9), keys in rosbag2's order.

    ``files``: ``{"path", "start_ns", "end_ns", "message_count"}`` (start/end ``None`` if no
    messages); ``topics``: ``{"name", "type", "offered_qos_profiles" (list), "type_description_hash",
    "message_count"}``. A bag (or file) without messages gets starting time 0 and duration 0.
    """
    starts = [f["start_ns"] for f in files if f["start_ns"] is not None]
    ends = [f["end_ns"] for f in files if f["end_ns"] is not None]
    start = min(starts) if starts else 0
    duration = (max(ends) - start) if ends else 0
    return {
        "version": METADATA_VERSION,
        "storage_identifier": STORAGE_IDENTIFIER,
        "duration": {"nanoseconds": int(duration)},
        "starting_time": {"nanoseconds_since_epoch": int(start)},
        "message_count": int(sum(f["message_count"] for f in files)),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t["name"],
                    "type": t["type"],
                    "serialization_format": t.get("serialization_format", SERIALIZATION_FORMAT),
                    "offered_qos_profiles": list(t["offered_qos_profiles"]),
                    "type_description_hash": t["type_description_hash"],
                },
                "message_count": int(t["message_count"]),
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": list(relative_file_paths),
        "files": [
            {
                "path": f["path"],
                "starting_time": {"nanoseconds_since_epoch": int(f["start_ns"] or 0)},
                "duration": {"nanoseconds": int((f["end_ns"] - f["start_ns"]) if f["start_ns"] is not None else 0)},
                "message_count": int(f["message_count"]),
            }
            for f in files
        ],
        "custom_data": None,
        "ros_distro": ROS_DISTRO,
    }


def dump_metadata_yaml(info: Mapping[str, Any]) -> str:
    """Text of ``metadata.yaml`` for a ``rosbag2_bagfile_information`` mapping."""
    return _dump_block({"rosbag2_bagfile_information": dict(info)})


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename: never a 0-byte or half file (on
    failure the temporary file is removed and BagError says why)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise BagError(f"cannot write {path}: {e}; check that the directory is writable and not full") from e


def _fsync_dir(path: Path) -> None:
    with suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


# ----------------------------------------------------------------------------------------- BagWriter

class _Topic:
    __slots__ = ("name", "type", "channel_id", "qos_yaml", "qos_list", "type_hash", "count", "sequence")

    def __init__(self, name: str, type_name: str, channel_id: int, qos_yaml: str, qos_list: list, type_hash: str):
        self.name, self.type, self.channel_id = name, type_name, channel_id
        self.qos_yaml, self.qos_list, self.type_hash = qos_yaml, qos_list, type_hash
        self.count = 0
        self.sequence = 0


_TOPIC_RE = re.compile(r"^/[A-Za-z0-9_~{}/]*$")


class _ChunkIndexStore:
    """The summary's chunk index records, serialized as each chunk is written and kept out of memory.

    mcap's writer keeps one ``ChunkIndex`` per chunk until :meth:`BagWriter.close` writes the summary,
    which only calls each one's ``write`` (a long recording's memory growth; docs/performance.md). Here
    the records' bytes go to an anonymous temporary file next to the bag (nothing left behind by a kill)
    in blocks of :attr:`BLOCK` bytes; :meth:`write` gives the summary the same bytes, in order. Without
    the file (it cannot be created, or a write fails, e.g. disk full) the records stay in memory.
    """

    BLOCK = 16 * 1024

    def __init__(self, directory: Path) -> None:
        self.count = 0
        self._buf = bytearray()
        self._written = 0          # bytes of records in the file (from its start)
        try:
            self._file: Any = tempfile.TemporaryFile(dir=directory, prefix=".chunk-indexes-", buffering=0)
        except OSError:
            self._file = None

    def add(self, record: Any) -> None:
        builder = RecordBuilder()
        record.write(builder)
        self._buf += builder.end()
        self.count += 1
        if len(self._buf) >= self.BLOCK:
            self._spill()

    def _spill(self) -> None:
        if self._file is None or not self._buf:
            return
        view = memoryview(self._buf)
        try:
            self._file.seek(self._written)
            done = 0
            while done < len(view):
                done += self._file.write(view[done:])
        except OSError:     # e.g. the disk is full: they stay in memory, the next block tries again
            return
        finally:
            view.release()
        self._written += len(self._buf)
        self._buf = bytearray()

    def write(self, stream: Any) -> None:
        """Append every record, in order (what mcap's ``finish`` calls for its chunk-index list)."""
        if self._file is not None and self._written:
            self._file.seek(0)
            left = self._written
            while left:
                block = self._file.read(min(left, 1 << 20))
                if not block:
                    raise OSError(f"the chunk index file ended {left} bytes early")
                stream.write(block)
                left -= len(block)
        stream.write(bytes(self._buf))

    def close(self) -> None:
        if self._file is not None:
            with suppress(OSError):
                self._file.close()
            self._file = None


class BagWriter:
    """Write one rosbag2 MCAP bag directory. Not thread-safe beyond an internal lock per call.

    ``BagWriter(path)`` creates ``path/`` (it may exist only if empty). Then :meth:`add_topic` each
    topic, :meth:`write` serialized CDR messages, and :meth:`close` (or use ``with``). ``close`` is
    idempotent and returns the bag directory. With ``storage_tmp=False`` the MCAP is written under
    its final name directly (no ``.part`` + rename).
    """

    def __init__(self, path: str | os.PathLike, *, storage_tmp: bool = True, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 flush_interval_s: float | None = DEFAULT_FLUSH_INTERVAL_S):
        self.path = Path(path)
        if self.path.exists():
            if not self.path.is_dir():
                raise BagError(f"bag output {self.path} exists and is not a directory; choose a new directory "
                               "name (a rosbag2 bag is a directory)")
            if any(self.path.iterdir()):
                raise BagError(f"bag output directory {self.path} already exists and is not empty; choose a new "
                               "directory or remove the old bag first")
        name = self.path.resolve().name or "bag"
        self.mcap_name = f"{name}_0.mcap"
        self.mcap_path = self.path / self.mcap_name
        self.part_path = self.path / (self.mcap_name + PART_SUFFIX) if storage_tmp else self.mcap_path
        self.metadata_path = self.path / METADATA_FILE
        self._flush_interval = flush_interval_s
        self._lock = threading.RLock()
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._start: int | None = None
        self._end: int | None = None
        self._chunk_opened_at: float | None = None
        self._closed = False
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            self._file = open(self.part_path, "wb")
        except OSError as e:
            raise BagError(f"cannot create bag {self.path}: {e}; check the path and permissions") from e
        self._mcap = McapWriter(self._file, chunk_size=int(chunk_size), compression=CompressionType.NONE,
                                enable_crcs=True)
        self._mcap.start(profile="ros2", library=LIBRARY)
        self._file.flush()
        # the summary's chunk indexes, kept until close: serialized to a temporary file as each chunk is
        # written; mcap's list then holds only the store, whose write() gives the summary every record
        index = getattr(self._mcap, "_Writer__chunk_indices", None)
        self._chunk_indexes: list | None = index if isinstance(index, list) else None
        self._index_store = _ChunkIndexStore(self.path) if self._chunk_indexes is not None else None
        self._packed = 0

    # -- API ------------------------------------------------------------------------------------------

    @property
    def message_counts(self) -> dict[str, int]:
        return {t.name: t.count for t in self._topics.values()}

    def has_topic(self, name: str) -> bool:
        return name in self._topics

    def add_topic(self, name: str, type_name: str, qos_profiles_yaml: str | None = None) -> None:
        """Register ``name`` (absolute, e.g. ``/vtol/odometry``) with ROS type ``type_name``.

        ``qos_profiles_yaml``: the offered QoS list as a YAML string (see :func:`qos_profiles_yaml`);
        ``None`` = :data:`DEFAULT_QOS_PROFILES_YAML` (reliable, volatile, keep_last 10). The schema
        text and hash are looked up from the installed ``.msg``/``.json``.
        """
        with self._lock:
            self._check_open()
            if not isinstance(name, str) or not _TOPIC_RE.match(name) or name.endswith("/") and name != "/":
                raise BagError(f"topic name {name!r} is not an absolute ROS topic name; give it with its "
                               "namespace, e.g. '/vtol/odometry'")
            type_name = msgdefs.normalize_type_name(type_name)
            if name in self._topics:
                if self._topics[name].type != type_name:
                    raise BagError(f"topic {name!r} was already added with type {self._topics[name].type!r}, "
                                   f"cannot add it again as {type_name!r}")
                return
            qos_yaml = DEFAULT_QOS_PROFILES_YAML if qos_profiles_yaml is None else qos_profiles_yaml
            qos_list = parse_qos_profiles_yaml(qos_yaml)
            thash = msgdefs.type_hash(type_name)
            schema_id = self._schemas.get(type_name)
            if schema_id is None:
                schema_id = self._mcap.register_schema(name=type_name, encoding="ros2msg",
                                                       data=msgdefs.message_definition(type_name).encode("utf-8"))
                self._schemas[type_name] = schema_id
            channel_id = self._mcap.register_channel(
                topic=name, message_encoding=SERIALIZATION_FORMAT, schema_id=schema_id,
                metadata={"offered_qos_profiles": qos_yaml, "topic_type_hash": thash})
            self._topics[name] = _Topic(name, type_name, channel_id, qos_yaml, qos_list, thash)

    def write(self, topic: str, serialized_cdr: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one serialized message; ``log_time_ns`` is the receive time (ns since the epoch, or
        sim time), ``publish_time_ns`` the send time (defaults to ``log_time_ns``)."""
        with self._lock:
            self._check_open()
            t = self._topics.get(topic)
            if t is None:
                raise BagError(f"topic {topic!r} was not added to bag {self.path}; call add_topic() first")
            log_time = int(log_time_ns)
            pub_time = log_time if publish_time_ns is None else int(publish_time_ns)
            if log_time < 0 or pub_time < 0:
                raise BagError(f"negative timestamp for a message on {topic!r} (log {log_time}, publish "
                               f"{pub_time}); MCAP times are unsigned nanoseconds")
            self._mcap.add_message(channel_id=t.channel_id, log_time=log_time, data=bytes(serialized_cdr),
                                   publish_time=pub_time, sequence=t.sequence & 0xFFFFFFFF)
            t.sequence += 1
            t.count += 1
            if self._chunk_indexes is not None and len(self._chunk_indexes) > self._packed:
                self._pack_chunk_indexes()          # the message closed a full chunk
            self._start = log_time if self._start is None else min(self._start, log_time)
            self._end = log_time if self._end is None else max(self._end, log_time)
            now = time.monotonic()
            if self._chunk_opened_at is None:
                self._chunk_opened_at = now
            elif self._flush_interval is not None and now - self._chunk_opened_at >= self._flush_interval:
                self._flush_locked()

    def maybe_flush(self) -> None:
        """Write the open chunk out if its first message is older than ``flush_interval_s``."""
        with self._lock:
            if (not self._closed and self._chunk_opened_at is not None and self._flush_interval is not None
                    and time.monotonic() - self._chunk_opened_at >= self._flush_interval):
                self._flush_locked()

    def flush(self) -> None:
        """Write the open chunk (if any) and flush the file to the OS."""
        with self._lock:
            if not self._closed:
                self._flush_locked()

    def close(self) -> Path:
        """Finish the MCAP (summary, footer), rename the ``.part`` file, then write ``metadata.yaml``."""
        with self._lock:
            if self._closed:
                return self.path
            self._closed = True
            try:
                info = self._metadata()
                self._mcap.add_metadata("rosbag2", {"serialized_metadata": _dump_block(info).rstrip("\n")})
                self._mcap.finish()
                if self._index_store is not None:
                    self._index_store.close()
                self._file.flush()
                os.fsync(self._file.fileno())
                self._file.close()
                if self.part_path != self.mcap_path:
                    os.replace(self.part_path, self.mcap_path)
                _fsync_dir(self.path)
            except OSError as e:
                raise BagError(f"cannot finish bag {self.path}: {e}; the completed chunks are still in "
                               f"{self.part_path}, run write_metadata_from_mcap() on the directory") from e
            atomic_write_text(self.metadata_path, dump_metadata_yaml(info))
            return self.path

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort only; the .part stays readable anyway
        with suppress(Exception):
            if not self._closed:
                self._file.flush()

    # -- internals ------------------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"bag {self.path} is already closed; open a new BagWriter to write more")

    def _flush_locked(self) -> None:
        try:
            self._mcap.flush()
        except OSError as e:
            raise BagError(f"cannot write to {self.part_path}: {e}; check free disk space") from e
        self._chunk_opened_at = None
        self._pack_chunk_indexes()

    def _pack_chunk_indexes(self) -> None:
        """Move the chunk indexes mcap added since the last call into the store (see :class:`_ChunkIndexStore`).

        mcap's list then holds the store alone (``_packed`` = 1), which its ``finish`` writes as the
        records of every chunk, in order: the same summary, byte for byte.
        """
        index, store = self._chunk_indexes, self._index_store
        if index is None or store is None or len(index) <= self._packed:
            return
        for record in index[self._packed:]:
            store.add(record)
        index[:] = [store]
        self._packed = 1

    def _metadata(self) -> dict[str, Any]:
        files = [{"path": self.mcap_name, "start_ns": self._start, "end_ns": self._end,
                  "message_count": sum(t.count for t in self._topics.values())}]
        topics = [{"name": t.name, "type": t.type, "offered_qos_profiles": t.qos_list,
                   "type_description_hash": t.type_hash, "message_count": t.count} for t in self._topics.values()]
        return build_metadata(relative_file_paths=[self.mcap_name], files=files, topics=topics)


# ----------------------------------------------------------------------------------------- recovery

def _rewrite_part(part: Path, target: Path) -> None:
    """Copy the completed messages of a ``.part`` MCAP into a complete MCAP at ``target``."""
    scan = McapScan(part)
    tmp = target.with_name(target.name + ".recovering")
    try:
        with open(tmp, "wb") as f:
            w = McapWriter(f, chunk_size=DEFAULT_CHUNK_SIZE, compression=CompressionType.NONE)
            w.start(profile=scan.profile or "ros2", library=scan.library or LIBRARY)
            schema_map = {sid: w.register_schema(name=s.name, encoding=s.encoding, data=s.data)
                          for sid, s in scan.schemas.items()}
            channel_map = {cid: w.register_channel(topic=c.topic, message_encoding=c.message_encoding,
                                                   schema_id=schema_map.get(c.schema_id, 0), metadata=dict(c.metadata))
                           for cid, c in scan.channels.items()}
            for _channel, m in scan.iter_raw(file_order=True):
                w.add_message(channel_id=channel_map[m.channel_id], log_time=m.log_time, data=m.data,
                              publish_time=m.publish_time, sequence=m.sequence)
            w.finish()
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except OSError as e:
        raise BagError(f"cannot write the recovered bag file {target}: {e}") from e


def write_metadata_from_mcap(bagdir: str | os.PathLike) -> Path:
    """(Re)build ``bagdir/metadata.yaml`` by scanning the bag's MCAP file(s); returns its path.

    For recovery after a killed writer: a ``<name>.mcap.part`` without a matching ``<name>.mcap`` is
    first rewritten into a complete ``<name>.mcap`` (all messages of its completed chunks, with
    summary and indexes) and the ``.part`` file is then deleted. Topic QoS and type hashes are taken
    from the channel metadata (type hash from the installed ``.json`` if missing).
    """
    bag = Path(bagdir)
    if not bag.is_dir():
        raise BagError(f"{bag} is not a bag directory (it {'does not exist' if not bag.exists() else 'is a file'}); "
                       "give the directory that holds the .mcap file")
    for part in sorted(bag.glob("*.mcap" + PART_SUFFIX)):
        target = part.with_name(part.name[: -len(PART_SUFFIX)])
        if not target.exists():
            _rewrite_part(part, target)
            part.unlink()
    mcaps = sorted(bag.glob("*.mcap"), key=split_order)
    if not mcaps:
        raise BagError(f"{bag} contains no .mcap (or .mcap.part) file; nothing to build metadata.yaml from")
    files: list[dict[str, Any]] = []
    topics: dict[str, dict[str, Any]] = {}
    for path in mcaps:
        scan = McapScan(path)
        files.append({"path": path.name, "start_ns": scan.start_ns, "end_ns": scan.end_ns,
                      "message_count": sum(scan.channel_counts.values())})
        for cid, c in scan.channels.items():
            schema = scan.schemas.get(c.schema_id)
            entry = topics.get(c.topic)
            if entry is None:
                type_name = schema.name if schema is not None else ""
                thash = c.metadata.get("topic_type_hash", "")
                if not thash and type_name:
                    with suppress(BagError):
                        thash = msgdefs.type_hash(type_name)
                qos = []
                with suppress(BagError):
                    qos = parse_qos_profiles_yaml(c.metadata.get("offered_qos_profiles", ""))
                entry = {"name": c.topic, "type": type_name, "serialization_format": c.message_encoding,
                         "offered_qos_profiles": qos, "type_description_hash": thash, "message_count": 0}
                topics[c.topic] = entry
            entry["message_count"] += scan.channel_counts.get(cid, 0)
    info = build_metadata(relative_file_paths=[p.name for p in mcaps], files=files, topics=list(topics.values()))
    target = bag / METADATA_FILE
    atomic_write_text(target, dump_metadata_yaml(info))
    return target
