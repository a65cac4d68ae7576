""":func:`recover_bag`: the complete records of an unfinished bag into a new, finished one."""

from __future__ import annotations

import os
from pathlib import Path

import yaml
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from uav_rompc.mcap_bag.format import METADATA_FILE, BagError
from uav_rompc.mcap_bag.reader import mcap_file
from uav_rompc.mcap_bag.writer import BagWriter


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
