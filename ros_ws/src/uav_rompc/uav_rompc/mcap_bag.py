"""ROS 2 bags in the rosbag2 MCAP storage format, written and read without rclpy.

The recorder node (:mod:`uav_rompc.recorder`) hands serialized CDR messages to
:class:`BagWriter`; plots, reports and tests read them back with :func:`read_bag`. Neither
needs rclpy, so offline tools can open a recording on a machine without ROS.

What a bag is (what ``ros2 bag record -s mcap`` of ROS 2 Jazzy writes)
------------------------------------------------------------------------
A directory ``<name>/`` holding ``<name>_0.mcap`` and ``metadata.yaml``.

``<name>_0.mcap``
    MCAP with profile ``ros2``; chunked, with message indexes and the full summary
    (schemas and channels repeated, statistics, chunk and metadata indexes, summary
    offsets), so readers can seek without scanning.

    - one Schema per message type: name ``pkg/msg/Type``, encoding ``ros2msg``, data the
      *complete* message definition: the type's ``.msg`` text, then for every nested type,
      depth first in sorted order and each once, a line of 80 ``=``, a line
      ``MSG: pkg/Type`` and that type's ``.msg`` text (rosbag2's
      ``LocalMessageDefinitionSource``, see :func:`message_definition`). The ``.msg`` files
      come from the installed interface packages (``share/<pkg>/msg/``), not from copies;
    - one Channel per topic: the fully qualified topic name, message encoding ``cdr``,
      metadata ``offered_qos_profiles`` (the publishers' QoS as a YAML list, policy names as
      strings as rosbag2 metadata version 9 does) and ``topic_type_hash`` (``RIHS01_...``);
    - Messages: the serialized CDR bytes exactly as received, ``log_time`` the receive time,
      ``publish_time`` the sender's time (see the recorder), ``sequence`` the publisher's
      sequence number where known;
    - a Metadata record ``rosbag2`` with key ``serialized_metadata``: the same content as
      ``metadata.yaml`` without the top-level key, which rosbag2's MCAP reader prefers
      over the file.

``metadata.yaml``
    ``rosbag2_bagfile_information`` with the fields of rosbag2 metadata version 9 (ROS 2
    Jazzy): ``version``, ``storage_identifier: mcap``, ``duration.nanoseconds``,
    ``starting_time.nanoseconds_since_epoch``, ``message_count``,
    ``topics_with_message_count`` (``topic_metadata``: ``name``, ``type``,
    ``serialization_format``, ``offered_qos_profiles``, ``type_description_hash``; and
    ``message_count``), ``compression_format`` and ``compression_mode`` (empty: chunk
    compression inside MCAP is not rosbag2 file compression), ``relative_file_paths``,
    ``files`` (``path``, ``starting_time``, ``duration``, ``message_count``),
    ``custom_data`` and ``ros_distro``. Starting time and duration span the log times.

The file is complete only after :meth:`BagWriter.close`: the summary and the footer are
written there, and ``metadata.yaml`` appears last (atomically), so its presence means the
recording was finished.

An unfinished file (the recorder killed with SIGKILL, a crash, a full disk) has no summary,
no footer and no ``metadata.yaml``, so no tool takes it for a finished recording. The
writer closes a chunk and hands it to the operating system at least every
``flush_period`` seconds (0.05 s), so such a file holds every message but those of the
last ``flush_period``; :func:`recover_bag` (``python -m uav_rompc.mcap_bag recover BAG``,
like ``mcap recover``) reads its complete records in order with MCAP's stream reader and
writes them to a new, finished bag.
"""

from __future__ import annotations

import json
import os
import re
import sys
import threading
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Self

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapWriter
from mcap_ros2.decoder import DecoderFactory

from msgs_util import cdr

#: rosbag2 metadata version written (ROS 2 Jazzy, rosbag2 0.26: QoS as a YAML list with
#: policy names as strings, ``ros_distro`` present).
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
STORAGE_IDENTIFIER = "mcap"
METADATA_FILE = "metadata.yaml"
#: Name of the MCAP Metadata record in which rosbag2 stores the bag metadata.
MCAP_METADATA_NAME = "rosbag2"
LIBRARY = "uav_rompc.mcap_bag"

#: Delimiter line of the ``ros2msg`` complete message definition (80 ``=``).
DEFINITION_DELIMITER = "=" * 80

#: Primitive types of the ``.msg`` format (rosbag2's list; no dependency lookup for these).
PRIMITIVE_TYPES = frozenset(
    {
        "bool",
        "byte",
        "char",
        "float32",
        "float64",
        "int8",
        "uint8",
        "int16",
        "uint16",
        "int32",
        "uint32",
        "int64",
        "uint64",
        "string",
    }
)

# Field types of a .msg text: the first word of a line, with an optional array suffix
# ("geometry_msgs/Point[] points", "float64[36] covariance"). The same expression as
# rosbag2_cpp's MSG_FIELD_TYPE_REGEX, so the dependency set (and the text) match.
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_TYPE_NAME = re.compile(
    r"^([a-zA-Z][a-zA-Z0-9_]*)/(?:([a-zA-Z][a-zA-Z0-9_]*)/)?([a-zA-Z][a-zA-Z0-9_]*)$"
)

#: Types whose CDR payload starts with a ``builtin_interfaces/Time`` (directly or as the
#: stamp of a leading ``std_msgs/Header``): their publish time can be read from the bytes.
_STAMP_FIRST_TYPES = ("std_msgs/msg/Header", "builtin_interfaces/msg/Time")

#: Infinite duration as rmw reports it (RMW_DURATION_INFINITE), as rosbag2 writes it.
INFINITE_DURATION = {"sec": 9223372036, "nsec": 854775807}


class BagError(RuntimeError):
    """A bag cannot be written or read; the message names the file and what is wrong."""


# ---------------------------------------------------------------------------------------
# Message definitions
# ---------------------------------------------------------------------------------------


def _split_type_name(type_name: str) -> tuple[str, str, str]:
    """Split ``pkg/msg/Type`` or ``pkg/Type`` into (package, namespace, type)."""
    match = _TYPE_NAME.match(type_name)
    if match is None:
        raise BagError(f"message type {type_name!r} is not of the form 'pkg/msg/Type'")
    package, namespace, name = match.groups()
    return package, namespace or "msg", name


def ament_prefixes() -> list[Path]:
    """Return the install prefixes searched for interface files, in priority order.

    ``AMENT_PREFIX_PATH`` (what ``ament_index`` uses on a ROS installation and what
    ``scripts/setup_env.sh`` exports for the virtual environment), then ``sys.prefix``.
    """
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(Path(sys.prefix))
    return prefixes


def interface_file(type_name: str, suffix: str, prefixes: Sequence[Path] | None = None) -> Path:
    """Return ``<prefix>/share/<pkg>/<ns>/<Type><suffix>`` of the first prefix that has it.

    Raises
    ------
    BagError
        If no prefix has the file (the interface package is not installed).
    """
    package, namespace, name = _split_type_name(type_name)
    searched = list(prefixes) if prefixes is not None else ament_prefixes()
    for prefix in searched:
        path = prefix / "share" / package / namespace / f"{name}{suffix}"
        if path.is_file():
            return path
    raise BagError(
        f"no {name}{suffix} of {type_name} under share/{package}/{namespace}/ of "
        f"{[str(p) for p in searched]} (is the {package} interface package installed?)"
    )


def _msg_dependencies(text: str, package: str) -> list[str]:
    """Return the non-primitive field types of a ``.msg`` text, sorted, as written.

    A type without a package (``KeyValue``) belongs to ``package`` (``pkg/KeyValue``).
    """
    found = set()
    for match in _MSG_FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in PRIMITIVE_TYPES:
            continue
        found.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return sorted(found)


def message_definition(type_name: str, prefixes: Sequence[Path] | None = None) -> str:
    """Return the complete ``ros2msg`` definition of a message type, as rosbag2 stores it.

    The type's ``.msg`` text first; then each nested type once, depth first with the
    dependencies of a definition in sorted order, each preceded by ``"\\n"``, a line of 80
    ``=`` and ``MSG: <pkg>/<Type>`` (the name as the field declares it). This reproduces
    ``rosbag2_cpp::LocalMessageDefinitionSource::get_full_text`` byte for byte.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type``, for example ``nav_msgs/msg/Odometry``.
    prefixes : sequence of Path, optional
        Install prefixes to search (default :func:`ament_prefixes`).
    """
    seen: set[str] = set()  # as rosbag2: by the name as declared, across the whole tree

    def text_of(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f"nesting too deep while resolving the definition of {type_name}")
        package, _, _ = _split_type_name(name)
        # The bytes as installed (no newline translation), as rosbag2 reads them.
        text = interface_file(name, ".msg", prefixes).read_bytes().decode("utf-8")
        result = text
        for dep in _msg_dependencies(text, package):
            if dep in seen:
                continue
            seen.add(dep)
            result += f"\n{DEFINITION_DELIMITER}\nMSG: {dep}\n" + text_of(dep, depth - 1)
        return result

    return text_of(type_name, 50)


def type_description_hash(type_name: str, prefixes: Sequence[Path] | None = None) -> str:
    """Return the ``RIHS01_...`` type hash of a message type from its installed ``.json``.

    The interface packages of Jazzy install ``share/<pkg>/msg/<Type>.json`` (the type
    description with ``type_hashes``); rosbag2 stores the same string as
    ``type_description_hash`` and as the channel's ``topic_type_hash``. Returns ``""``
    when the file is missing (older interface packages), as rosbag2 does.
    """
    try:
        path = interface_file(type_name, ".json", prefixes)
    except BagError:
        return ""
    description = json.loads(path.read_text(encoding="utf-8"))
    for entry in description.get("type_hashes", []):
        if entry.get("type_name") == type_name:
            return str(entry.get("hash_string", ""))
    return ""


def _first_field_type(text: str) -> str | None:
    """Return the type of the first field of a ``.msg`` text (comments and constants skipped)."""
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        words = line.split()
        if len(words) >= 2 and "=" not in line:
            return words[0]
    return None


def stamp_is_first(type_name: str, prefixes: Sequence[Path] | None = None) -> bool:
    """Tell whether a type's CDR payload begins with a ``builtin_interfaces/Time``.

    True for ``std_msgs/msg/Header``-first types (Odometry, WrenchStamped, DiagnosticArray)
    and for ``rosgraph_msgs/msg/Clock``; the recorder then reads the publish time from the
    first 12 bytes (:func:`cdr_leading_stamp_ns`).
    """
    name = type_name
    for _ in range(4):
        package, namespace, short = _split_type_name(name)
        full = f"{package}/{namespace}/{short}"
        if full in _STAMP_FIRST_TYPES:
            return True
        first = _first_field_type(interface_file(full, ".msg", prefixes).read_text("utf-8"))
        if first is None or first in PRIMITIVE_TYPES or "[" in first:
            return False
        name = first if "/" in first else f"{package}/{first}"
    return False


def cdr_leading_stamp_ns(data: bytes) -> int | None:
    """Return the time in ns of a CDR payload that begins with a ``builtin_interfaces/Time``.

    The payload is the 4-byte encapsulation header (``00 01``: little endian, ``00 00``: big
    endian) followed by ``int32 sec`` and ``uint32 nanosec``
    (:func:`msgs_util.cdr.read_leading_stamp`). Returns ``None`` for a payload too short or
    with another encapsulation.
    """
    try:
        sec, nanosec = cdr.read_leading_stamp(data)
    except cdr.CdrError:
        return None
    return sec * 1_000_000_000 + nanosec


# ---------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------


def qos_dict(
    history: str,
    depth: int,
    reliability: str,
    durability: str,
    liveliness: str = "automatic",
    deadline: Mapping[str, int] | None = None,
    lifespan: Mapping[str, int] | None = None,
    liveliness_lease_duration: Mapping[str, int] | None = None,
    avoid_ros_namespace_conventions: bool = False,
) -> dict[str, Any]:
    """Return one offered QoS profile in the layout of rosbag2 metadata version 9.

    Policy values are rmw's names (``keep_last``, ``reliable``, ``best_effort``,
    ``volatile``, ``transient_local``, ``automatic``, ``unknown``, ...); durations are
    ``{sec, nsec}`` with infinity as :data:`INFINITE_DURATION`.
    """
    return {
        "history": history,
        "depth": int(depth),
        "reliability": reliability,
        "durability": durability,
        "deadline": dict(deadline or INFINITE_DURATION),
        "lifespan": dict(lifespan or INFINITE_DURATION),
        "liveliness": liveliness,
        "liveliness_lease_duration": dict(liveliness_lease_duration or INFINITE_DURATION),
        "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions),
    }


def _dump_yaml(data: Any) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=False, width=1000)


def serialize_qos_profiles(profiles: Sequence[Mapping[str, Any]]) -> str:
    """Serialize offered QoS profiles for the channel metadata (a YAML list, ``[]`` if none)."""
    return _dump_yaml([dict(p) for p in profiles]).strip()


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
        _split_type_name(type_name)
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
            self._writer.add_metadata(MCAP_METADATA_NAME, {"serialized_metadata": _dump_yaml(meta)})
            self._writer.finish()
            self._stream.flush()
            os.fsync(self._stream.fileno())
            self._stream.close()
            text = _dump_yaml({"rosbag2_bagfile_information": meta})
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


# ---------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BagMessage:
    """One recorded message, decoded.

    Attributes
    ----------
    log_time, publish_time : int
        Receive and send time in ns.
    sequence : int
        Publisher sequence number (0 if unknown).
    message : object
        The decoded message (``mcap_ros2`` dynamic type: attribute access by field name),
        None when read with ``decode=False``.
    data : bytes
        The message as recorded (CDR), for the byte decoders of ``msgs_util.convert``.
    """

    log_time: int
    publish_time: int
    sequence: int
    message: Any
    data: bytes = b""


def mcap_file(path: str | os.PathLike) -> Path:
    """Return the MCAP file of a bag directory (or ``path`` itself if it is a file).

    A directory's file is taken from ``metadata.yaml`` (``relative_file_paths``) when the
    metadata exists, else it must hold exactly one ``*.mcap``.
    """
    path = Path(path)
    if path.is_file():
        return path
    if not path.is_dir():
        raise BagError(f"no bag at {path}")
    meta_file = path / METADATA_FILE
    if meta_file.is_file():
        files = read_metadata(path).get("relative_file_paths") or []
        if len(files) != 1:
            raise BagError(f"{meta_file}: expected one file in relative_file_paths, got {files}")
        return path / files[0]
    found = sorted(path.glob("*.mcap"))
    if len(found) != 1:
        raise BagError(f"{path}: expected one .mcap file, found {[f.name for f in found]}")
    return found[0]


def read_metadata(path: str | os.PathLike) -> dict[str, Any]:
    """Return the content of ``<bag>/metadata.yaml`` under ``rosbag2_bagfile_information``."""
    path = Path(path)
    meta_file = path / METADATA_FILE if path.is_dir() else path.parent / METADATA_FILE
    if not meta_file.is_file():
        raise BagError(f"{meta_file} does not exist (recording not finished?)")
    content = yaml.safe_load(meta_file.read_text(encoding="utf-8"))
    if not isinstance(content, dict) or "rosbag2_bagfile_information" not in content:
        raise BagError(f"{meta_file} has no rosbag2_bagfile_information")
    return content["rosbag2_bagfile_information"]


def iter_bag(
    path: str | os.PathLike,
    topics: Iterable[str] | None = None,
    log_time_order: bool = False,
    decode: bool = True,
) -> Iterator[tuple[str, Schema | None, BagMessage]]:
    """Yield ``(topic, schema, BagMessage)`` for every message of a bag.

    Parameters
    ----------
    path : path
        Bag directory or ``.mcap`` file.
    topics : iterable of str, optional
        Only these (fully qualified) topics.
    log_time_order : bool
        False (default): file order, the order the recorder wrote. True: sorted by log time.
    decode : bool
        True: ``message`` decoded by mcap_ros2 from the definitions stored in the bag (no
        ROS needed); False: only the recorded bytes (``data``), much faster.
    """
    file = mcap_file(path)
    wanted = list(topics) if topics is not None else None
    with open(file, "rb") as stream:
        if decode:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            records = reader.iter_decoded_messages(topics=wanted, log_time_order=log_time_order)
        else:
            reader = make_reader(stream)
            records = (
                (schema, channel, message, None)
                for schema, channel, message in reader.iter_messages(
                    topics=wanted, log_time_order=log_time_order
                )
            )
        for schema, channel, message, decoded in records:
            yield (
                channel.topic,
                schema,
                BagMessage(
                    message.log_time, message.publish_time, message.sequence, decoded, message.data
                ),
            )


def read_bag(
    path: str | os.PathLike, topics: Iterable[str] | None = None, decode: bool = True
) -> dict[str, list[BagMessage]]:
    """Read a finished bag into ``{topic: [BagMessage, ...]}`` in file (= recording) order:
    the one recording reader of the project (reports, benchmarks, tests; mcap and
    mcap_ros2, no rclpy). An unfinished bag (no summary) raises :class:`BagError`.

    Every channel of the file has an entry, also one without messages. Topic names are
    the recorded, fully qualified ones (``/measurement``, ``/clock``). ``decode``: as in
    :func:`iter_bag`.
    """
    file = mcap_file(path)
    unfinished = (
        f"{file} has no summary section (recording not finished properly; "
        f"python -m uav_rompc.mcap_bag recover {file.parent} gets its messages back)"
    )
    with open(file, "rb") as stream:
        try:
            summary = make_reader(stream).get_summary()
        except McapError:  # no footer at the end: the seeking reader finds garbage there
            raise BagError(unfinished) from None
    if summary is None:
        raise BagError(unfinished)
    wanted = set(topics) if topics is not None else None
    result: dict[str, list[BagMessage]] = {
        ch.topic: [] for ch in summary.channels.values() if wanted is None or ch.topic in wanted
    }
    for topic, _, msg in iter_bag(file, topics=topics, decode=decode):
        result[topic].append(msg)
    return result


def recover_bag(
    path: str | os.PathLike,
    out_dir: str | os.PathLike | None = None,
    overwrite: bool = False,
) -> tuple[Path, dict[str, int]]:
    """Write the complete records of an unfinished bag to a new, finished bag.

    ``path`` is a bag directory (or its ``.mcap`` file) whose recorder never closed it:
    killed, crashed, out of disk. MCAP's stream reader reads its records in file order
    until the first one that is cut off; every schema, channel and message read so far
    (the messages of every chunk that was written whole) goes into ``out_dir`` (default:
    the bag directory's name with ``_recovered``), through :class:`BagWriter`, so the
    result has the summary, the indexes and ``metadata.yaml`` of any finished bag. The
    original schemas (message definitions), channel metadata (offered QoS, type hash),
    log and publish times and sequence numbers are kept; ``custom_data`` (written only at
    close) is lost, ``recovered_from`` names the source. The source is not changed.

    Returns the new bag directory and the messages recovered per topic. Raises
    :class:`BagError` when ``path`` is not an MCAP file at all, or already finished
    (then there is nothing to recover: read it).
    """
    file = mcap_file(path)
    source_dir = file.parent
    if (source_dir / METADATA_FILE).is_file():
        raise BagError(
            f"{source_dir} is a finished bag ({METADATA_FILE} exists): nothing to recover"
        )
    out = (
        Path(out_dir)
        if out_dir is not None
        else source_dir.with_name(source_dir.name + "_recovered")
    )
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    complete = True
    with open(file, "rb") as stream:
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    messages.append(record)
        except McapError as exc:
            if not (schemas or channels or messages):
                raise BagError(f"{file} is not a readable MCAP file ({exc})") from None
            complete = False  # the expected end of a killed recording: the last record is cut
        except Exception:  # noqa: BLE001 - a cut-off compressed chunk (zstd/lz4 errors)
            complete = False
    if complete:
        raise BagError(f"{file} ends with a footer: it is finished, nothing to recover")
    counts: dict[str, int] = {}
    with BagWriter(
        out, custom_data={"recovered_from": str(file)}, overwrite=overwrite, flush_period=1.0
    ) as bag:
        for message in messages:
            channel = channels.get(message.channel_id)
            if channel is None:
                continue  # its channel record was cut off: cannot be decoded
            if channel.topic not in counts:
                schema = schemas.get(channel.schema_id)
                if schema is None:
                    continue
                profiles = yaml.safe_load(channel.metadata.get("offered_qos_profiles", "")) or []
                bag.add_topic(
                    channel.topic,
                    schema.name,
                    profiles if isinstance(profiles, list) else [],
                    type_hash=channel.metadata.get("topic_type_hash") or "",
                    definition=schema.data.decode("utf-8"),
                )
                counts[channel.topic] = 0
            bag.write(
                channel.topic,
                message.data,
                log_time=message.log_time,
                publish_time=message.publish_time,
                sequence=message.sequence,
            )
            counts[channel.topic] += 1
    return out, counts


def main(argv: list[str] | None = None) -> int:
    """``python -m uav_rompc.mcap_bag recover BAG [-o OUT] [--overwrite]`` (:func:`recover_bag`)."""
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m uav_rompc.mcap_bag",
        description="Tools for the recorder's rosbag2 MCAP bags.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser(
        "recover", help="write the complete records of an unfinished bag to a new bag"
    )
    rec.add_argument("bag", help="bag directory (or its .mcap file) of an unfinished recording")
    rec.add_argument("-o", "--out", help="new bag directory (default: BAG_recovered)")
    rec.add_argument("--overwrite", action="store_true", help="replace an earlier bag in OUT")
    args = parser.parse_args(argv)
    try:
        out, counts = recover_bag(args.bag, args.out, overwrite=args.overwrite)
    except BagError as exc:
        print(f"recover: {exc}", file=sys.stderr)
        return 2
    total = sum(counts.values())
    print(
        f"recovered {total} messages to {out}: " + ", ".join(f"{t} {n}" for t, n in counts.items())
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
