"""The topics of a log being written: names, types, channel numbers and message numbers.

:class:`TopicTable` is :class:`~.writer.McapLogWriter`'s registry: it checks a topic when it is
registered (absolute name, one type per topic, an installed definition), numbers its channel and
hands the writer thread what the channel record needs (definition, offered QoS, type hash). Each
:class:`Topic` carries its last message ``sequence`` number. Not thread-safe: the writer calls it
under its lock.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from .qos import offered_qos_profiles
from .types import message_definition, normalize_type, type_hash


@dataclasses.dataclass
class Topic:
    """One registered topic."""

    key: int  # our channel number; the writer thread maps it to the MCAP channel id
    type_name: str
    sequence: int = 0  # the largest message sequence number written on it so far


class TopicTable:
    """Registered topics by name; ``announce`` takes each new channel's control item (the
    writer's sink queues it for its thread)."""

    def __init__(self, announce: Callable[[tuple], object]) -> None:
        self._announce = announce
        self._topics: dict[str, Topic] = {}

    def type_names(self) -> dict[str, str]:
        """Registered topics -> type names."""
        return {name: topic.type_name for name, topic in self._topics.items()}

    def get(self, topic: str) -> Topic | None:
        return self._topics.get(topic)

    def register(
        self, topic: str, type_name: str, qos_depth: int, reliable: bool, transient_local: bool
    ) -> Topic:
        """The topic, registered with ``type_name`` (normalized) unless it is already.

        Raises:
            ValueError: a relative name, or a topic registered with another type.
            LookupError: no installed definition of the type.
        """
        if (known := self._topics.get(topic)) is not None:
            if known.type_name != type_name:
                raise ValueError(f"topic {topic!r} is already logged as {known.type_name}")
            return known
        if not topic.startswith("/"):
            raise ValueError(f"topic names in a log are absolute: {topic!r}")
        definition = message_definition(type_name).encode("utf-8")  # LookupError if unknown
        metadata = {
            "offered_qos_profiles": offered_qos_profiles(qos_depth, reliable, transient_local),
            "topic_type_hash": type_hash(type_name),
        }
        entry = Topic(len(self._topics) + 1, type_name)
        self._announce(("topic", entry.key, topic, type_name, definition, metadata))
        self._topics[topic] = entry
        return entry

    def entry(self, topic: str, type_name: str | None) -> Topic:
        """The topic a message is written on: registered, or registered now with ``type_name``
        and default QoS.

        Raises:
            ValueError: an unregistered topic and no ``type_name``.
            TypeError: ``type_name`` is not the topic's type.
        """
        entry = self._topics.get(topic)
        if entry is None:
            if type_name is None:
                raise ValueError(f"topic {topic!r} is not registered: call add_topic first")
            return self.register(topic, normalize_type(type_name), 10, True, False)
        if type_name is not None and normalize_type(type_name) != entry.type_name:
            raise TypeError(f"topic {topic!r} is logged as {entry.type_name}, got {type_name}")
        return entry
