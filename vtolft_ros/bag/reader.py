# SPDX-License-Identifier: Apache-2.0
"""Read rosbag2 MCAP bags (ours or any other tool's) without rclpy, streaming, tolerant of truncation.

``open_bag(path)`` / ``BagReader(path)`` accept a bag directory (``metadata.yaml`` is used if present,
else the ``*.mcap`` files, else ``*.mcap.part`` files of a killed writer) or a bare ``.mcap`` /
``.mcap.part`` file. Messages are decoded with the schemas stored in the bag (``mcap_ros2``'s
``ros2msg`` decoder), so no message packages are needed to read.

Iteration (:meth:`BagReader.messages`) is in log-time order and streams: the file is split into
units (chunks, or loose messages of unchunked files) with their earliest log time, known from the
MCAP summary (chunk indexes) or, when there is none, from a first pass over the records; units are
then read in file order and a message is released once no later unit can hold an earlier one. For
files written in time order (as a recorder writes them) only one chunk is in memory at a time.

Truncation: a file that ends before its footer (writer killed), or a ``.part`` file, or a bag
directory without ``metadata.yaml`` gives ``truncated=True``; all records up to the last complete
one are used (a chunk must be complete and pass its CRC). Problems raise :class:`BagError` naming
the file and what to do; no raw ``mcap`` exception escapes.
"""

from __future__ import annotations

import heapq
import io
import os
import re
import struct
from dataclasses import dataclass
from itertools import accumulate
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import yaml
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, ChunkIndex, Footer, Header, Message, Schema, Statistics
from mcap.stream_reader import breakup_chunk

from vtolft_ros.errors import BagError

__all__ = ["BagReader", "open_bag", "McapScan", "read_series"]

MAGIC = b"\x89MCAP0\r\n"
_FOOTER_LEN = 1 + 8 + 20 + len(MAGIC)  # opcode, record length, footer body, magic
PART_SUFFIX = ".part"
METADATA_FILE = "metadata.yaml"


# ------------------------------------------------------------------------------------- one MCAP file

@dataclass
class _Unit:
    offset: int            #: file offset of the record
    kind: int              #: Opcode.CHUNK or Opcode.MESSAGE
    min_time: int          #: earliest log time inside
    channels: frozenset | None = None  #: channel ids inside (None = unknown)


class McapScan:
    """Index of one MCAP file: schemas, channels, counts, times and readable units.

    Uses the summary when the file is complete and indexed; otherwise scans the records (decompressing
    chunks once) up to the first incomplete or corrupt one. Attributes: ``schemas``, ``channels``
    (by id), ``channel_counts``, ``start_ns``/``end_ns`` (None if no messages), ``complete`` (the
    footer was reached), ``problem`` (why a scan stopped early).
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.profile = self.library = ""
        self.schemas, self.channels, self.channel_counts = {}, {}, {}
        self.start_ns = self.end_ns = None
        self.complete = False
        self.problem = ""
        self.units = []
        try:
            self._size = self.path.stat().st_size
            with open(self.path, "rb") as f:
                self._index(f)
        except OSError as e:
            raise BagError(f"cannot read {self.path}: {e.strerror or e}; check the path and permissions") from e

    # -- indexing -------------------------------------------------------------------------------------

    def _index(self, f) -> None:
        if self._size == 0:
            raise BagError(f"{self.path} is empty (0 bytes): the writer died before writing anything; "
                           "there is nothing to recover, record again")
        head = f.read(len(MAGIC))
        if head != MAGIC[: len(head)]:
            raise BagError(f"{self.path} is not an MCAP file (it does not start with the MCAP magic bytes); "
                           "give a rosbag2 bag directory or its .mcap file")
        if len(head) < len(MAGIC):
            raise BagError(f"{self.path} is truncated beyond recovery ({self._size} bytes, not even the MCAP "
                           "magic); record again")
        hdr = self._read_record_at(f, len(MAGIC))
        if hdr is None or hdr[0] != Opcode.HEADER:
            raise BagError(f"{self.path} is truncated beyond recovery (no complete MCAP header record); "
                           "record again")
        try:
            h = Header.read(ReadDataStream(io.BytesIO(hdr[1])))
            self.profile, self.library = h.profile, h.library
        except Exception as e:
            raise BagError(f"{self.path} has a corrupt MCAP header ({e}); it is not a readable bag") from e
        self._data_start = len(MAGIC) + 9 + len(hdr[1])
        if not self._index_from_summary(f):
            self._index_by_scan(f)

    def _read_record_at(self, f, offset: int) -> tuple[int, bytes] | None:
        """(opcode, body) of the record at ``offset``, or None if it runs past the end of the file."""
        if offset + 9 > self._size:
            return None
        f.seek(offset)
        opcode, length = struct.unpack("<BQ", f.read(9))
        return None if offset + 9 + length > self._size else (opcode, f.read(length))

    def _index_from_summary(self, f) -> bool:
        if self._size < len(MAGIC) * 2 + _FOOTER_LEN - len(MAGIC):
            return False
        f.seek(self._size - _FOOTER_LEN)
        tail = f.read(_FOOTER_LEN)
        if tail[-len(MAGIC):] != MAGIC or tail[0] != Opcode.FOOTER or struct.unpack("<Q", tail[1:9])[0] != 20:
            return False
        footer = Footer.read(ReadDataStream(io.BytesIO(tail[9:29])))
        footer_offset = self._size - _FOOTER_LEN
        if not footer.summary_start or not self._data_start <= footer.summary_start <= footer_offset:
            return False
        kinds = {Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel, Opcode.CHUNK_INDEX: ChunkIndex,
                 Opcode.STATISTICS: Statistics}
        records = []
        pos = footer.summary_start
        try:
            while pos < footer_offset:
                rec = self._read_record_at(f, pos)
                if rec is None:
                    return False
                if rec[0] in kinds:
                    records.append(kinds[rec[0]].read(ReadDataStream(io.BytesIO(rec[1]))))
                pos += 9 + len(rec[1])
        except Exception:
            return False
        schemas = {r.id: r for r in records if isinstance(r, Schema)}
        channels = {r.id: r for r in records if isinstance(r, Channel)}
        chunk_indexes = [r for r in records if isinstance(r, ChunkIndex)]
        stats = next((r for r in reversed(records) if isinstance(r, Statistics)), None)
        if stats is None:
            return False
        # Only trust the summary if the chunk indexes account for every message (no loose messages), channel
        # by channel: a corrupt count or channel id in the summary then reads the file by scanning, whose
        # counts are the messages it finds (a message index record: 15 bytes + 16 per message)
        indexed: dict[int, int] = {}
        for ci in chunk_indexes:
            if stats.message_count and ci.message_index_length == 0:
                return False
            by_offset = sorted(ci.message_index_offsets.items(), key=lambda kv: kv[1])
            bounds = [off for _cid, off in by_offset] + [ci.chunk_start_offset + ci.chunk_length
                                                         + ci.message_index_length]
            for (cid, a), b in zip(by_offset, bounds[1:]):
                indexed[cid] = indexed.get(cid, 0) + (b - a - 15) // 16
        counted = {cid: n for cid, n in stats.channel_message_counts.items() if n}
        if ({cid: n for cid, n in indexed.items() if n} != counted or sum(counted.values()) != stats.message_count
                or not set(counted) <= set(channels)):
            return False
        self.schemas, self.channels = schemas, channels
        self.channel_counts = {**dict.fromkeys(channels, 0), **stats.channel_message_counts}
        if stats.message_count:
            self.start_ns, self.end_ns = stats.message_start_time, stats.message_end_time
        self.units = [_Unit(ci.chunk_start_offset, Opcode.CHUNK, ci.message_start_time,
                            frozenset(ci.message_index_offsets))
                      for ci in sorted(chunk_indexes, key=lambda c: c.chunk_start_offset)]
        self.complete = True
        return True

    def _index_by_scan(self, f) -> None:
        pos = self._data_start
        while True:
            rec = self._read_record_at(f, pos)
            if rec is None:
                self.problem = (f"the last {self._size - pos} bytes are an incomplete record" if pos < self._size
                                else "the file ends without an MCAP footer")
                return
            op, body = rec
            try:
                if op == Opcode.CHUNK:
                    msgs = self._chunk_messages(body)
                    for m in msgs:
                        self._count(m)
                    if msgs:
                        self.units.append(_Unit(pos, Opcode.CHUNK, min(m.log_time for m in msgs),
                                                frozenset(m.channel_id for m in msgs)))
                elif op == Opcode.MESSAGE:
                    m = _message(body)
                    self._count(m)
                    self.units.append(_Unit(pos, Opcode.MESSAGE, m.log_time, frozenset((m.channel_id,))))
                elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
                    stream = ReadDataStream(io.BytesIO(body))
                    self._register(Schema.read(stream) if op == Opcode.SCHEMA else Channel.read(stream))
                elif op == Opcode.FOOTER:
                    self.complete = True
                    return
            except BagError:
                raise
            except Exception as e:
                self.problem = f"record at byte {pos} is corrupt ({type(e).__name__}: {e})"
                return
            pos += 9 + len(body)

    def _register(self, r: Any) -> None:
        if isinstance(r, Schema):
            self.schemas.setdefault(r.id, r)
        elif isinstance(r, Channel):
            self.channels.setdefault(r.id, r)
            self.channel_counts.setdefault(r.id, 0)

    def _chunk_messages(self, body: bytes) -> list[Message]:
        """The messages of a chunk record's ``body``; its schemas and channels are registered."""
        out = []
        for r in _chunk_records(body):
            if isinstance(r, Message):
                out.append(r)
            else:
                self._register(r)
        return out

    def _count(self, m: Message) -> None:
        self.channel_counts[m.channel_id] = self.channel_counts.get(m.channel_id, 0) + 1
        self.start_ns = m.log_time if self.start_ns is None else min(self.start_ns, m.log_time)
        self.end_ns = m.log_time if self.end_ns is None else max(self.end_ns, m.log_time)

    # -- iteration ------------------------------------------------------------------------------------

    def iter_raw(self, channel_ids: Iterable[int] | None = None, *, file_order: bool = False
                 ) -> Iterator[tuple[Channel, Message]]:
        """(channel, message) pairs in log-time order (ties: file order), or in file order."""
        wanted = None if channel_ids is None else frozenset(channel_ids)
        units = [u for u in self.units if wanted is None or u.channels is None or u.channels & wanted]
        if not units:
            return
        # the earliest log time in units[i + 1:] (None after the last): what units[i] may release
        later_min = list(accumulate((u.min_time for u in reversed(units[1:])), min))[::-1] + [None]
        heap: list[tuple[int, int, int, Message]] = []
        serial = 0
        try:
            with open(self.path, "rb") as f:
                for i, unit in enumerate(units):
                    for m in self._unit_messages(f, unit):
                        if m.channel_id not in self.channels or (wanted is not None and m.channel_id not in wanted):
                            continue
                        if file_order:
                            yield self.channels[m.channel_id], m
                            continue
                        heapq.heappush(heap, (m.log_time, serial, m.channel_id, m))
                        serial += 1
                    if file_order:
                        continue
                    limit = later_min[i]
                    while heap and (limit is None or heap[0][0] <= limit):
                        _, _, cid, m = heapq.heappop(heap)
                        yield self.channels[cid], m
        except OSError as e:
            raise BagError(f"cannot read {self.path}: {e.strerror or e}") from e

    def _unit_messages(self, f, unit: _Unit) -> list[Message]:
        rec = self._read_record_at(f, unit.offset)
        if rec is None or rec[0] != unit.kind:
            raise BagError(f"{self.path} changed or is corrupt: no complete record at byte {unit.offset}; "
                           "if a writer is still running, wait until it finishes")
        try:
            return [_message(rec[1])] if unit.kind == Opcode.MESSAGE else self._chunk_messages(rec[1])
        except BagError:
            raise
        except Exception as e:
            raise BagError(f"{self.path}: chunk at byte {unit.offset} is corrupt ({type(e).__name__}: {e}); "
                           "the file is damaged") from e


def _message(body: bytes) -> Message:
    return Message.read(ReadDataStream(io.BytesIO(body)), len(body))


def _chunk_records(body: bytes) -> list[Any]:
    chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
    if chunk.compression not in ("", "zstd", "lz4"):
        raise BagError(f"chunk compression {chunk.compression!r} is not supported (only none, zstd, lz4)")
    try:
        return breakup_chunk(chunk, validate_crc=True)
    except Exception as e:
        if type(e).__name__ == "UnsupportedCompressionError":
            raise BagError(f"the bag uses {chunk.compression} chunk compression but the Python package for it "
                           f"is missing; pip install {'zstandard' if chunk.compression == 'zstd' else 'lz4'}") from e
        raise


# ------------------------------------------------------------------------------------------ the bag

def _resolve(path: Path) -> tuple[list[Path], dict | None, bool]:
    """(mcap files, parsed metadata or None, is-directory)."""
    if not path.exists():
        raise BagError(f"bag {path} does not exist; give a rosbag2 bag directory or an .mcap file")
    if path.is_file():
        return [path], None, False
    if not path.is_dir():
        raise BagError(f"{path} is neither a file nor a directory; give a rosbag2 bag directory or an .mcap file")
    meta = None
    meta_path = path / METADATA_FILE
    files: list[Path] = []
    if meta_path.is_file():
        try:
            meta = yaml.safe_load(meta_path.read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
            if not isinstance(meta, dict):
                raise TypeError("rosbag2_bagfile_information is not a mapping")
            rel = [str(r) for r in list(meta.get("relative_file_paths") or [])]
        except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError, ValueError, RecursionError) as e:
            # ValueError: not UTF-8 (UnicodeDecodeError); RecursionError: absurdly deep nesting
            why = " ".join(f"{type(e).__name__}: {e}".split())[:200] if not isinstance(e, RecursionError) else \
                "RecursionError: nested too deeply"
            raise BagError(f"{meta_path} is not a valid rosbag2 metadata file ({why}); delete it and rebuild it "
                           "with vtolft_ros.bag.writer.write_metadata_from_mcap()") from None
        storage = meta.get("storage_identifier")
        if storage not in (None, "mcap"):
            raise BagError(f"bag {path} uses storage {storage!r}; only MCAP bags are supported (convert with "
                           "'ros2 bag convert' to mcap)")
        for r in rel:
            p = path / str(r)
            p = p if p.is_file() else p.with_name(p.name + PART_SUFFIX)     # (a killed writer's .part)
            if not p.is_file():
                raise BagError(f"bag {path}: metadata.yaml lists {r!r} but that file is missing; restore it, or "
                               "delete metadata.yaml to read the .mcap files that are there")
            files.append(p)
    if not files:
        files = sorted(path.glob("*.mcap"), key=split_order)
    if not files:
        files = sorted(path.glob("*.mcap" + PART_SUFFIX), key=split_order)
    if not files:
        raise BagError(f"{path} is not a bag: it contains no .mcap file (nor .mcap.part, nor metadata.yaml "
                       "listing one); give a directory written by the recorder or ros2 bag record -s mcap")
    return files, meta, True


def split_order(p: Path) -> tuple[int, str]:
    """Sort key of a bag's files: the split index N of ``<name>_N.mcap`` (or ``.mcap.part``), then the name."""
    m = re.search(r"_(\d+)\.mcap(\.part)?$", p.name)
    return (int(m.group(1)) if m else 0, p.name)


class BagReader:
    """A rosbag2 MCAP bag opened for reading (see the module docstring).

    Attributes: ``path``; ``files`` (MCAP paths); ``metadata`` (``rosbag2_bagfile_information`` dict
    or None); ``topics`` (name -> type); ``message_counts`` (name -> count, as found in the files);
    ``start_time_ns`` / ``end_time_ns`` (None if empty); ``truncated``; ``problems`` (why, if so).
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.files, self.metadata, is_dir = _resolve(self.path)
        self._scans = [McapScan(p) for p in self.files]
        self.problems: list[str] = []
        for p, s in zip(self.files, self._scans):
            if p.name.endswith(PART_SUFFIX):
                self.problems.append(f"{p.name} is a .part file (the writer did not finish)")
            if not s.complete:
                self.problems.append(f"{p.name}: {s.problem or 'no footer'}")
        if is_dir and self.metadata is None:
            self.problems.append("metadata.yaml is missing")
        self.truncated = bool(self.problems)
        self.topics, self.qos_profiles, self.type_hashes, self.schema_text = {}, {}, {}, {}   # str -> str
        self.message_counts: dict[str, int] = {}
        for s in self._scans:
            for cid, c in s.channels.items():
                schema = s.schemas.get(c.schema_id)
                type_name = schema.name if schema is not None else ""
                if c.topic in self.topics and self.topics[c.topic] != type_name:
                    raise BagError(f"bag {self.path}: topic {c.topic!r} has two types ({self.topics[c.topic]!r} and "
                                   f"{type_name!r}); this reader needs one type per topic")
                self.topics[c.topic] = type_name
                self.message_counts[c.topic] = self.message_counts.get(c.topic, 0) + s.channel_counts.get(cid, 0)
                self.qos_profiles.setdefault(c.topic, c.metadata.get("offered_qos_profiles", ""))
                self.type_hashes.setdefault(c.topic, c.metadata.get("topic_type_hash", ""))
                if schema is not None:
                    self.schema_text.setdefault(type_name, schema.data.decode("utf-8", "replace"))
        self.start_time_ns = min((s.start_ns for s in self._scans if s.start_ns is not None), default=None)
        self.end_time_ns = max((s.end_ns for s in self._scans if s.end_ns is not None), default=None)
        if self.truncated and not self.message_count:
            raise BagError(f"bag {self.path} is truncated beyond recovery: no complete message could be read "
                           f"({'; '.join(self.problems)}); the writer was stopped before its first chunk was "
                           "written, record again")

    @property
    def message_count(self) -> int:
        return sum(self.message_counts.values())

    def messages(self, topics: Iterable[str] | str | None = None, *, raw: bool = False
                 ) -> Iterator[tuple[str, int, Any]]:
        """Yield ``(topic, log_time_ns, message)`` in log-time order; ``raw=True`` gives the CDR bytes."""
        for topic, log_ns, _pub_ns, msg in self.timed_messages(topics, raw=raw):
            yield topic, log_ns, msg

    def timed_messages(self, topics: Iterable[str] | str | None = None, *, raw: bool = False
                       ) -> Iterator[tuple[str, int, int, Any]]:
        """Like :meth:`messages`, with the publish time: ``(topic, log_time_ns, publish_time_ns, message)``
        (rosbag2 since Jazzy and the vtolft recorder write the middleware's send timestamp there)."""
        wanted = self._check_topics(topics)
        for scan in self._scans:
            ids = [cid for cid, c in scan.channels.items() if wanted is None or c.topic in wanted]
            if not ids:
                continue
            decoders: dict[int, Callable[[bytes], Any]] = {}
            if not raw:
                from mcap_ros2.decoder import DecoderFactory
                factory = DecoderFactory()
            for channel, m in scan.iter_raw(ids):
                if raw:
                    yield channel.topic, m.log_time, m.publish_time, m.data
                    continue
                dec = decoders.get(channel.id)
                if dec is None:
                    dec = decoders[channel.id] = self._decoder(factory, scan, channel)
                try:
                    msg = dec(m.data)
                except Exception as e:
                    raise BagError(f"bag {self.path}: message on {channel.topic!r} at log time {m.log_time} ns does "
                                   f"not decode with its schema ({type(e).__name__}: {e}); the data or schema is "
                                   "corrupt") from e
                yield channel.topic, m.log_time, m.publish_time, msg

    def read_series(self, topics: Sequence[str], extract: Mapping[str, Callable[[Any], Any]]
                    ) -> dict[str, tuple[Any, Any]]:
        """For each topic, ``(t, values)`` numpy arrays: ``t`` = log time in seconds (float64, shape
        ``(n,)``), ``values`` = ``extract[topic](msg)`` stacked (float64, shape ``(n, k)``; ``(0, 0)`` if
        the topic has no messages). One streaming pass over the bag."""
        import numpy as np

        topics = list(topics)
        missing = [t for t in topics if t not in extract]
        if missing:
            raise BagError(f"read_series: no extract function for {missing}; pass extract={{topic: fn}} for each")
        times: dict[str, list[int]] = {t: [] for t in topics}
        values: dict[str, list[Any]] = {t: [] for t in topics}
        for topic, t_ns, msg in self.messages(topics):
            try:
                v = extract[topic](msg)
            except Exception as e:
                raise BagError(f"read_series: extracting {topic!r} at {t_ns} ns failed ({type(e).__name__}: {e}); "
                               "check the extract function against the message type "
                               f"{self.topics.get(topic)!r}") from e
            times[topic].append(t_ns)
            values[topic].append(np.atleast_1d(np.asarray(v, dtype=np.float64)))
        out = {}
        for t in topics:
            tt = np.asarray(times[t], dtype=np.int64).astype(np.float64) * 1e-9
            if values[t]:
                try:
                    vv = np.vstack(values[t])
                except ValueError as e:
                    raise BagError(f"read_series: the extract function for {t!r} returned tuples of different "
                                   f"lengths ({e}); return a fixed-length tuple") from e
            else:
                vv = np.zeros((0, 0))
            out[t] = (tt, vv)
        return out

    def __repr__(self) -> str:
        return (f"BagReader({str(self.path)!r}, topics={len(self.topics)}, messages={self.message_count}, "
                f"truncated={self.truncated})")

    # -- internals ------------------------------------------------------------------------------------

    def _check_topics(self, topics: Iterable[str] | str | None) -> set[str] | None:
        if topics is None:
            return None
        wanted = {topics} if isinstance(topics, str) else set(topics)
        missing = sorted(wanted - set(self.topics))
        if missing:
            raise BagError(f"bag {self.path} has no topic(s) {missing}; it has {sorted(self.topics)}")
        return wanted

    def _decoder(self, factory: Any, scan: McapScan, channel: Channel) -> Callable[[bytes], Any]:
        schema = scan.schemas.get(channel.schema_id)
        if schema is None:
            raise BagError(f"bag {self.path}: topic {channel.topic!r} has no schema, its messages cannot be decoded; "
                           "read it with raw=True")
        try:
            dec = factory.decoder_for(channel.message_encoding, schema)
        except Exception as e:
            raise BagError(f"bag {self.path}: the schema of {channel.topic!r} ({schema.name}) cannot be parsed "
                           f"({type(e).__name__}: {e})") from e
        if dec is None:
            raise BagError(f"bag {self.path}: topic {channel.topic!r} uses message encoding "
                           f"{channel.message_encoding!r} with schema encoding {schema.encoding!r}; only cdr + "
                           "ros2msg can be decoded here (read it with raw=True)")
        return dec


def open_bag(path: str | os.PathLike) -> BagReader:
    """Open a bag directory or an ``.mcap`` file for reading (see :class:`BagReader`)."""
    return BagReader(path)


def read_series(path: str | os.PathLike, topics: Sequence[str], extract: Mapping[str, Callable[[Any], Any]]
                ) -> dict[str, tuple[Any, Any]]:
    return open_bag(path).read_series(topics, extract)
