""":class:`BagWriter`: a finished rosbag2 MCAP bag from serialized messages (package
docstring: what it writes, and when the file counts as finished).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Self

from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapWriter

from uav_rompc.mcap_bag.format import (
    LIBRARY,
    MCAP_METADATA_NAME,
    METADATA_FILE,
    METADATA_VERSION,
    ROS_DISTRO,
    STORAGE_IDENTIFIER,
    BagError,
    dump_yaml,
    message_definition,
    serialize_qos_profiles,
    split_type_name,
    type_description_hash,
)


@dataclass
class _Topic:
    name: str
    type_name: str
    channel_id: int
    qos_profiles: list[dict[str, Any]]
    type_hash: str
    message_count: int = 0


_COMPRESSION = {
    "none": CompressionType.NONE,
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
}


class BagWriter:
    """Write a rosbag2-format MCAP bag (see the module docstring for the layout).

    Thread safe: :meth:`add_topic`, :meth:`write` and :meth:`close` may be called from
    different threads (an executor's callbacks and a shutdown handler).

    Parameters
    ----------
    bag_dir : path
        Bag directory to create; its name names the file (``<name>_0.mcap``). It must not
        exist or be empty, unless ``overwrite`` is true: then an earlier bag in it (its
        ``metadata.yaml`` and ``*.mcap``) is removed first and nothing else is touched.
    compression : {"zstd", "lz4", "none"}
        Chunk compression inside the MCAP file (rosbag2's storage config ``compression``).
    chunk_size : int
        Uncompressed bytes per chunk at most; a chunk is written when full.
    flush_period : float
        Seconds: a chunk with messages is also written, and the file flushed to the
        operating system, once it is this old (:meth:`write`, :meth:`flush_if_due`), so an
        abnormal exit loses at most the messages of the last ``flush_period`` (and the
        summary, which :func:`recover_bag` rebuilds). ``0`` writes a chunk per message.
    custom_data : mapping of str to str, optional
        Stored as ``custom_data`` in the metadata (run mode, scenario, ...).
    prefixes : sequence of Path, optional
        Where to look for ``.msg`` files (default :func:`ament_prefixes`).
    """

    def __init__(
        self,
        bag_dir: str | os.PathLike,
        *,
        compression: str = "zstd",
        chunk_size: int = 1024 * 1024,
        flush_period: float = 0.05,
        custom_data: Mapping[str, str] | None = None,
        overwrite: bool = False,
        prefixes: Sequence[Path] | None = None,
    ) -> None:
        if not (isinstance(flush_period, int | float) and 0.0 <= flush_period < float("inf")):
            raise BagError(f"flush_period must be a number of seconds >= 0, got {flush_period!r}")
        if compression not in _COMPRESSION:
            raise BagError(
                f"compression must be one of {sorted(_COMPRESSION)}, got {compression!r}"
            )
        self.bag_dir = Path(bag_dir)
        if not self.bag_dir.name:
            raise BagError(f"bag directory {str(bag_dir)!r} has no name")
        _prepare_directory(self.bag_dir, overwrite)
        self.file_name = f"{self.bag_dir.name}_0.mcap"
        self.path = self.bag_dir / self.file_name
        self._custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._prefixes = prefixes
        self._lock = threading.Lock()
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._start: int | None = None
        self._end: int | None = None
        self._message_count = 0
        self._closed = False
        self._flush_period = float(flush_period)
        self._unflushed = 0  # messages in the open chunk
        self._chunk_opened = time.monotonic()
        self._stream = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = McapWriter(
            self._stream,
            chunk_size=chunk_size,
            compression=_COMPRESSION[compression],
            index_types=IndexType.ALL,
            repeat_channels=True,
            repeat_schemas=True,
            use_chunking=True,
            use_statistics=True,
            use_summary_offsets=True,
        )
        self._writer.start(profile=Profile.ROS2, library=LIBRARY)

    # -- topics -----------------------------------------------------------------------

    def has_topic(self, name: str) -> bool:
        """Tell whether a channel for topic ``name`` exists."""
        with self._lock:
            return name in self._topics

    def add_topic(
        self,
        name: str,
        type_name: str,
        qos_profiles: Sequence[Mapping[str, Any]] = (),
        type_hash: str | None = None,
        definition: str | None = None,
    ) -> None:
        """Register the schema (once per type) and the channel of a topic.

        Parameters
        ----------
        name : str
            Fully qualified topic name (``/measurement``).
        type_name : str
            ``pkg/msg/Type``.
        qos_profiles : sequence of mapping
            The publishers' offered QoS (:func:`qos_dict` layout); may be empty.
        type_hash : str, optional
            ``RIHS01_...``; looked up with :func:`type_description_hash` if not given.
        definition : str, optional
            The complete message definition to store (default :func:`message_definition`
            from the installed ``.msg`` files; :func:`recover_bag` passes the original).
        """
        split_type_name(type_name)
        with self._lock:
            self._check_open()
            if name in self._topics:
                known = self._topics[name].type_name
                if known != type_name:
                    raise BagError(f"topic {name} already recorded as {known}, not {type_name}")
                return
            schema_id = self._schemas.get(type_name)
            if schema_id is None:
                text = definition or message_definition(type_name, self._prefixes)
                schema_id = self._writer.register_schema(
                    name=type_name, encoding=SchemaEncoding.ROS2, data=text.encode("utf-8")
                )
                self._schemas[type_name] = schema_id
            if type_hash is None:
                type_hash = type_description_hash(type_name, self._prefixes)
            profiles = [dict(p) for p in qos_profiles]
            channel_id = self._writer.register_channel(
                topic=name,
                message_encoding=MessageEncoding.CDR,
                schema_id=schema_id,
                metadata={
                    "offered_qos_profiles": serialize_qos_profiles(profiles),
                    "topic_type_hash": type_hash,
                },
            )
            self._topics[name] = _Topic(name, type_name, channel_id, profiles, type_hash)

    # -- messages ---------------------------------------------------------------------

    def write(
        self,
        topic: str,
        data: bytes,
        log_time: int,
        publish_time: int | None = None,
        sequence: int = 0,
    ) -> None:
        """Append one serialized message of a registered topic.

        Parameters
        ----------
        topic : str
            A name given to :meth:`add_topic`.
        data : bytes
            The CDR payload, written as is.
        log_time : int
            Receive time in ns.
        publish_time : int, optional
            Send time in ns (default ``log_time``).
        sequence : int
            Publisher sequence number (uint32 in MCAP; taken modulo 2**32).
        """
        with self._lock:
            self._check_open()
            entry = self._topics.get(topic)
            if entry is None:
                raise BagError(f"topic {topic} was not added to {self.path}")
            self._writer.add_message(
                channel_id=entry.channel_id,
                log_time=int(log_time),
                data=bytes(data),
                publish_time=int(log_time if publish_time is None else publish_time),
                sequence=int(sequence) % (1 << 32),
            )
            entry.message_count += 1
            self._message_count += 1
            self._start = log_time if self._start is None else min(self._start, log_time)
            self._end = log_time if self._end is None else max(self._end, log_time)
            self._unflushed += 1
            self._flush_if_due()

    def flush_if_due(self) -> None:
        """Write the open chunk if it is ``flush_period`` old (the recorder calls this when
        idle, so the last messages of a run do not wait for the next one)."""
        with self._lock:
            if not self._closed:
                self._flush_if_due()

    def _flush_if_due(self) -> None:
        now = time.monotonic()
        if self._unflushed and now - self._chunk_opened >= self._flush_period:
            self._writer.flush()  # finishes the chunk, writes it, flushes the stream
            self._unflushed = 0
            self._chunk_opened = now
        elif not self._unflushed:
            self._chunk_opened = now

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        with self._lock:
            return {name: t.message_count for name, t in self._topics.items()}

    @property
    def flush_period(self) -> float:
        """Seconds after which an open chunk is written (constructor)."""
        return self._flush_period

    @property
    def closed(self) -> bool:
        """True once :meth:`close` has finished the file."""
        return self._closed

    # -- finishing --------------------------------------------------------------------

    def metadata(self) -> dict[str, Any]:
        """Return the bag metadata (the content under ``rosbag2_bagfile_information``)."""
        start = self._start or 0
        duration = (self._end - self._start) if self._start is not None else 0
        return {
            "version": METADATA_VERSION,
            "storage_identifier": STORAGE_IDENTIFIER,
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": self._message_count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.type_name,
                        "serialization_format": MessageEncoding.CDR,
                        "offered_qos_profiles": t.qos_profiles,
                        "type_description_hash": t.type_hash,
                    },
                    "message_count": t.message_count,
                }
                for t in self._topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.file_name],
            "files": [
                {
                    "path": self.file_name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": self._message_count,
                }
            ],
            "custom_data": dict(self._custom_data),
            "ros_distro": ROS_DISTRO,
        }

    def close(self) -> Path:
        """Finish the MCAP file (summary, indexes, footer), then write ``metadata.yaml``.

        Idempotent. Returns the bag directory.
        """
        with self._lock:
            if self._closed:
                return self.bag_dir
            meta = self.metadata()
            self._writer.add_metadata(MCAP_METADATA_NAME, {"serialized_metadata": dump_yaml(meta)})
            self._writer.finish()
            self._stream.flush()
            os.fsync(self._stream.fileno())
            self._stream.close()
            text = dump_yaml({"rosbag2_bagfile_information": meta})
            tmp = self.bag_dir / f".{METADATA_FILE}.tmp"
            tmp.write_text(text, encoding="utf-8")
            os.replace(tmp, self.bag_dir / METADATA_FILE)
            self._closed = True
            return self.bag_dir

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"{self.path} is already closed")

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _prepare_directory(bag_dir: Path, overwrite: bool) -> None:
    if bag_dir.exists() and not bag_dir.is_dir():
        raise BagError(f"bag directory {bag_dir} exists and is not a directory")
    if bag_dir.is_dir():
        entries = list(bag_dir.iterdir())
        if entries and not overwrite:
            raise BagError(
                f"bag directory {bag_dir} already exists and is not empty "
                "(choose another output directory or set overwrite)"
            )
        for entry in entries:
            if entry.is_file() and (entry.suffix == ".mcap" or entry.name == METADATA_FILE):
                entry.unlink()
    bag_dir.mkdir(parents=True, exist_ok=True)
