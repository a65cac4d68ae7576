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

Modules: :mod:`~uav_rompc.mcap_bag.format` (constants, message definitions, type hashes,
QoS layout), :mod:`~uav_rompc.mcap_bag.writer` (:class:`BagWriter`),
:mod:`~uav_rompc.mcap_bag.reader` (:func:`read_bag`, :func:`iter_bag`),
:mod:`~uav_rompc.mcap_bag.recovery` (:func:`recover_bag`); this package exports their
public names.
"""

from uav_rompc.mcap_bag.format import (
    DEFINITION_DELIMITER,
    INFINITE_DURATION,
    LIBRARY,
    MCAP_METADATA_NAME,
    METADATA_FILE,
    METADATA_VERSION,
    PRIMITIVE_TYPES,
    ROS_DISTRO,
    STORAGE_IDENTIFIER,
    BagError,
    ament_prefixes,
    cdr_leading_stamp_ns,
    interface_file,
    message_definition,
    qos_dict,
    serialize_qos_profiles,
    stamp_is_first,
    type_description_hash,
)
from uav_rompc.mcap_bag.reader import BagMessage, iter_bag, mcap_file, read_bag, read_metadata
from uav_rompc.mcap_bag.recovery import recover_bag
from uav_rompc.mcap_bag.writer import BagWriter

__all__ = [
    "DEFINITION_DELIMITER",
    "INFINITE_DURATION",
    "LIBRARY",
    "MCAP_METADATA_NAME",
    "METADATA_FILE",
    "METADATA_VERSION",
    "PRIMITIVE_TYPES",
    "ROS_DISTRO",
    "STORAGE_IDENTIFIER",
    "BagError",
    "BagMessage",
    "BagWriter",
    "ament_prefixes",
    "cdr_leading_stamp_ns",
    "interface_file",
    "iter_bag",
    "mcap_file",
    "message_definition",
    "qos_dict",
    "read_bag",
    "read_metadata",
    "recover_bag",
    "serialize_qos_profiles",
    "stamp_is_first",
    "type_description_hash",
]
