"""ROS 2 type names, message definitions and RIHS01 type hashes, as rosbag2 writes them.

Definitions come from the installed ``.msg``/``.srv`` files, found under ``AMENT_PREFIX_PATH``
(a sourced ROS install) or this interpreter's prefix (a venv holding ROS wheels). No ROS import
at module level: only :func:`message_class` (a message package) and :func:`serialize` /
:func:`deserialize` (``rclpy.serialization``) import ROS, when called; they are the one place
the logs package touches ROS, for the convenience API that takes message instances.

- One schema per type: name ``pkg/msg/Type``, encoding ``ros2msg``, data = the ``.msg`` file text,
  then each dependency (recursively, depth first, sorted, each once) preceded by ``"\\n"``, a
  line of 80 ``=`` and ``MSG: pkg/Type`` spelled as the field names it -- rosbag2's
  concatenation (``rosbag2_cpp/.../local_message_definition_source.cpp``). The files are copied
  verbatim, comments and default values included, as rosbag2 does; ``rosbags``'
  ``Typestore.generate_msgdef`` regenerates the text instead (no comments, no default values,
  another order), so it is not used here.
- ``topic_type_hash``: the ``RIHS01_...`` hash from the installed type description ``.json``
  (what the rmw announces and rosbag2 records), ``""`` when none is installed (Humble).
  ``rosbags``' ``hash_rihs01`` agrees for message types, but not for service parts (it files
  them as ``pkg/srv/msg/...``, which changes the hash), so the installed file stays the source.
"""

from __future__ import annotations

import importlib
import json
import os
import sys
from pathlib import Path
from typing import Any

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"

_SEPARATOR = "=" * 80
# rosbag2's PRIMITIVE_TYPES plus wstring (rosbag2 would look for a "pkg/wstring" definition).
_PRIMITIVES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 "
    "string wstring".split()
)
_SERVICE_PARTS = ("_Request", "_Response", "_Event")


def split_type(type_name: str) -> tuple[str, str, str]:
    """``pkg/msg/T``, ``pkg/srv/T`` or ``pkg/T`` -> (pkg, "msg"|"srv", T); ValueError otherwise."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] in ("msg", "srv") and all(parts):
        return parts[0], parts[1], parts[2]
    if len(parts) == 2 and all(parts):
        # Two-part names are how .msg files refer to types; they name messages, except the
        # generated service parts, which only exist under srv/.
        kind = "srv" if parts[1].endswith(_SERVICE_PARTS) else "msg"
        return parts[0], kind, parts[1]
    raise ValueError(f"not a ROS 2 message type name: {type_name!r} (want 'pkg/msg/Type')")


def normalize_type(type_name: str) -> str:
    """The three-part name ``pkg/msg/T`` (or ``pkg/srv/T``) of any accepted spelling."""
    pkg, kind, name = split_type(type_name)
    return f"{pkg}/{kind}/{name}"


def type_name_of(message_or_class: Any) -> str:
    """ROS 2 type name (``pkg/msg/Type``, ``pkg/srv/Srv_Request``) of a message class/instance."""
    cls = message_or_class if isinstance(message_or_class, type) else type(message_or_class)
    module = cls.__module__.split(".")  # e.g. geometry_msgs.msg._pose_stamped
    if len(module) < 2 or module[1] not in ("msg", "srv"):
        raise TypeError(f"{cls!r} is not a generated ROS 2 message class")
    return f"{module[0]}/{module[1]}/{cls.__name__}"


def message_class(type_name: str) -> type:
    """Import the ROS 2 Python class of a type (``pkg/msg/T``, ``pkg/srv/Srv_Request`` ...)."""
    pkg, kind, name = split_type(type_name)
    try:
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ImportError, AttributeError) as exc:
        raise LookupError(f"ROS 2 type {type_name!r} is not importable: {exc}") from exc


def serialize(message: Any) -> bytes:
    """The CDR bytes of a ROS 2 message instance (what a publisher sends)."""
    from rclpy.serialization import serialize_message  # heavy import, only when needed

    return serialize_message(message)


def deserialize(data: bytes, cls: type) -> Any:
    """A ROS 2 message instance of class ``cls`` from its CDR bytes."""
    from rclpy.serialization import deserialize_message

    return deserialize_message(data, cls)


def _share_dirs(pkg: str) -> list[Path]:
    """Candidate ``share/<pkg>`` directories: AMENT_PREFIX_PATH first (a sourced ROS install),
    then this interpreter's prefix (a venv holding ROS wheels sets no AMENT_PREFIX_PATH)."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes += [sys.prefix, sys.base_prefix]
    seen: list[Path] = []
    for prefix in prefixes:
        share = Path(prefix) / "share" / pkg
        if share not in seen and share.is_dir():
            seen.append(share)
    return seen


def _find_interface_file(pkg: str, kind: str, name: str, suffix: str) -> Path:
    for share in _share_dirs(pkg):
        path = share / kind / f"{name}{suffix}"
        if path.is_file():
            return path
    raise LookupError(
        f"no {kind}/{name}{suffix} for package {pkg!r} in AMENT_PREFIX_PATH or {sys.prefix}/share"
    )


def _service_base(name: str) -> tuple[str, str]:
    for part in _SERVICE_PARTS:
        if name.endswith(part) and len(name) > len(part):
            return name[: -len(part)], part
    raise LookupError(f"service type {name!r} is not one of <Srv>_Request/_Response/_Event")


def _own_definition(type_name: str) -> str:
    """The text of one type's own definition, without its dependencies."""
    pkg, kind, name = split_type(type_name)
    if kind == "msg":
        return _find_interface_file(pkg, "msg", name, ".msg").read_text(encoding="utf-8")
    base, part = _service_base(name)
    if part == "_Event":
        # The message rosidl generates for service introspection (see rosidl's service event
        # definition); two-part names because mcap-ros2-support only accepts those.
        return (
            "service_msgs/ServiceEventInfo info\n"
            f"{pkg}/{base}_Request[<=1] request\n"
            f"{pkg}/{base}_Response[<=1] response\n"
        )
    lines = _find_interface_file(pkg, "srv", base, ".srv").read_text(encoding="utf-8").split("\n")
    try:
        cut = next(i for i, line in enumerate(lines) if line.strip() == "---")
    except StopIteration:
        raise LookupError(f"{pkg}/srv/{base}.srv has no '---' separator") from None
    if part == "_Request":
        return "\n".join(lines[:cut]) + "\n"
    return "\n".join(lines[cut + 1 :])


def _dependencies(text: str, pkg: str) -> list[str]:
    """Non-primitive field types of a definition, sorted, spelled as rosbag2 spells them
    (``pkg/Type`` as written, bare ``Type`` prefixed with the owning package)."""
    deps: set[str] = set()
    for raw in text.split("\n"):
        line = raw.strip()
        if not line or line.startswith("#") or line == "---":
            continue
        field_type = line.split()[0].split("[")[0].split("<=")[0]
        if field_type in _PRIMITIVES:
            continue
        deps.add(field_type if "/" in field_type else f"{pkg}/{field_type}")
    return sorted(deps)


def message_definition(type_name: str) -> str:
    """The ``ros2msg`` schema text of a type, with its dependencies appended rosbag2-style.

    ``type_name`` is ``pkg/msg/Type`` (or ``pkg/Type``), or a service part
    ``pkg/srv/Srv_Request``, ``_Response``, ``_Event`` (the introspection message, synthesized:
    no file defines it). Raises :class:`LookupError` when a definition file is not installed.
    """
    seen = {normalize_type(type_name)}

    def with_dependencies(name: str, depth: int) -> str:
        if depth <= 0:  # a cycle cannot happen in valid interfaces; do not loop on broken ones
            raise LookupError(f"dependency depth exceeded resolving {type_name!r}")
        text = _own_definition(name)
        for dep in _dependencies(text, split_type(name)[0]):
            key = normalize_type(dep)
            if key in seen:
                continue
            seen.add(key)
            text += f"\n{_SEPARATOR}\nMSG: {dep}\n" + with_dependencies(dep, depth - 1)
        return text

    return with_dependencies(type_name, 50)


def type_hash(type_name: str) -> str:
    """The ``RIHS01_...`` type hash from the installed type description, or ``""`` if unknown
    (ROS 2 Humble installs none; rosbag2 then writes an empty ``topic_type_hash`` too)."""
    pkg, kind, name = split_type(type_name)
    file_name = name if kind == "msg" else _service_base(name)[0]
    try:
        path = _find_interface_file(pkg, kind, file_name, ".json")
        hashes = json.loads(path.read_text(encoding="utf-8")).get("type_hashes", [])
    except (LookupError, OSError, ValueError):
        return ""
    full = f"{pkg}/{kind}/{name}"
    return next((h["hash_string"] for h in hashes if h.get("type_name") == full), "")


def service_topics(service: str) -> tuple[str, str]:
    """The two topics a service is logged on: ``(<service>/request, <service>/response)``."""
    service = service.rstrip("/")
    return f"{service}/request", f"{service}/response"
