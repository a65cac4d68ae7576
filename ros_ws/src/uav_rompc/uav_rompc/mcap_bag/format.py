"""What the bag format fixes: constants, complete message definitions, type hashes, the
offered-QoS layout (rosbag2 metadata version 9, ROS 2 Jazzy; the package docstring).
"""

from __future__ import annotations

import json
import os
import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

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


def split_type_name(type_name: str) -> tuple[str, str, str]:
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
    package, namespace, name = split_type_name(type_name)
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
        package, _, _ = split_type_name(name)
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
        package, namespace, short = split_type_name(name)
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


def dump_yaml(data: Any) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=False, width=1000)


def serialize_qos_profiles(profiles: Sequence[Mapping[str, Any]]) -> str:
    """Serialize offered QoS profiles for the channel metadata (a YAML list, ``[]`` if none)."""
    return dump_yaml([dict(p) for p in profiles]).strip()
