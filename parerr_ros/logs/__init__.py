"""ROS 2 MCAP logs written and read the way rosbag2's MCAP storage plugin does (no ROS graph).

The files open in ``ros2 bag info/play``, Foxglove/Lichtblick, ``rosbags`` and
``mcap-ros2-support``. The writer takes CDR bytes (what a publisher sends) or, for convenience,
message instances that it serializes with ``rclpy.serialization`` (imported when called);
definitions come from the installed ``.msg``/``.srv`` files. Checked against rosbag2's
``rosbag2_storage_mcap/src/mcap_storage.cpp`` and
``rosbag2_cpp/.../local_message_definition_source.cpp`` (Humble, Jazzy and rolling branches):
MCAP header profile ``ros2``, message encoding ``cdr``, one ``ros2msg`` schema per type, channel
metadata ``offered_qos_profiles`` and ``topic_type_hash``.

- :mod:`.types`: type names, message definitions (rosbag2's concatenation), RIHS01 hashes.
- :mod:`.qos`: the ``offered_qos_profiles`` YAML.
- :mod:`.writer`: :class:`McapLogWriter`, non-blocking (a bounded queue and a writer thread),
  flushing periodically, never raising a write error into the caller.
- :mod:`.reader`: :func:`read_log_info`, :func:`iter_messages`, :func:`iter_service_calls`, also
  for files whose writer was killed.
- :mod:`.recovery`: :func:`recover`, a finalized copy of such a file (or of a damaged one).
- :mod:`._scan`: the bounded reader under both: a non-MCAP file refused
  (:class:`NotMcapError`), damaged chunks skipped and counted, the read resumed at the next
  intact chunk; over :mod:`._records`: one record's bytes, lengths checked before anything is
  read, a record or a chunk's decompressed content over :data:`MAX_RECORD_BYTES` (128 MiB)
  refused (:class:`LogLimitError`).

Services: each service is logged as two plain topics, ``<service>/request`` typed
``<pkg>/srv/<Srv>_Request`` and ``<service>/response`` typed ``<pkg>/srv/<Srv>_Response``; a request
and its response carry the same MCAP ``sequence`` number (a per-service call counter), which
:func:`iter_service_calls` uses to pair them. The request is written when it arrives, so a call
that crashes the node is still in the log. Why not rosbag2's own convention (Jazzy+: topic
``<service>/_service_event``, type ``<pkg>/srv/<Srv>_Event``)? It was tried and fails the "two
independent readers" test: ``mcap-ros2-support`` (0.6.0, and its main branch in 2026) rejects any
type named ``*_Event`` ("invalid message name"; its vendored rosidl parser only allows the
``_Request``/``_Response`` suffixes), and rosbag2 itself stores the raw ``.srv`` text as the
schema of such topics (ros2/rosbag2#2365), which neither reader parses. ``_Request``/``_Response``
are real ROS 2 message types, so ``ros2 bag play`` can republish them, Foxglove shows them, and
``mcap-ros2-support`` decodes them. ``rosbags`` (0.11.9) has no notion of ``/srv/`` types: it
registers them under the normalised name ``pkg/srv/msg/<Srv>_Request``, so with rosbags
deserialize with ``reader.typestore.deserialize_cdr(raw, normalize_msgtype(conn.msgtype))``
(``rosbags.typesys.msg.normalize_msgtype``); ``reader.deserialize(raw, conn.msgtype)`` raises a
KeyError for these two topics (it would for any convention carrying service types).
"""

from ._records import MAX_RECORD_BYTES, LogFormatError, LogLimitError, NotMcapError
from .design_record import DESIGN_METADATA_KEYS, DESIGN_METADATA_NAME
from .qos import offered_qos_profiles
from .reader import (
    LoggedMessage,
    LogScan,
    ServiceCall,
    TruncatedLogWarning,
    iter_messages,
    iter_service_calls,
    read_log_info,
)
from .recovery import recover
from .types import message_class, message_definition, service_topics, type_hash, type_name_of
from .writer import (
    DEFAULT_CHUNK_SIZE,
    DEFAULT_FLUSH_INTERVAL_S,
    DEFAULT_MAX_QUEUE_BYTES,
    DEFAULT_MAX_QUEUE_MESSAGES,
    McapLogWriter,
)

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "DESIGN_METADATA_KEYS",
    "DESIGN_METADATA_NAME",
    "LogFormatError",
    "LogLimitError",
    "LogScan",
    "MAX_RECORD_BYTES",
    "NotMcapError",
    "DEFAULT_FLUSH_INTERVAL_S",
    "DEFAULT_MAX_QUEUE_BYTES",
    "DEFAULT_MAX_QUEUE_MESSAGES",
    "LoggedMessage",
    "McapLogWriter",
    "ServiceCall",
    "TruncatedLogWarning",
    "iter_messages",
    "iter_service_calls",
    "message_class",
    "message_definition",
    "offered_qos_profiles",
    "read_log_info",
    "recover",
    "service_topics",
    "type_hash",
    "type_name_of",
]
