"""Reading a bag: :func:`read_bag`, the project's one recording reader, and
:func:`iter_bag` (mcap and mcap_ros2; no rclpy).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

from uav_rompc.mcap_bag.format import METADATA_FILE, BagError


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
