"""Reading a user's YAML file (a design, a study spec, a params file) within bounds.

A YAML file of a few hundred bytes can describe a structure of billions of nodes through nested
anchors and aliases ("billion laughs"), or nest deep enough to overflow Python's stack; a path
can name a FIFO or a device, which blocks or never ends. :func:`load_bounded_yaml` refuses each
of these with one line naming the file and the reason, before it costs time or memory:

- only regular files are read (checked with ``os.stat`` before opening, and again on the opened
  descriptor; opened with ``O_NONBLOCK``, so a FIFO swapped in meanwhile cannot block);
- at most ``max_bytes`` bytes are read (:data:`MAX_YAML_FILE_BYTES` by default);
- while the document is composed: at most :data:`MAX_YAML_DEPTH` nested collections, at most
  :data:`MAX_YAML_ALIASES` aliases, and at most :data:`MAX_YAML_NODES` nodes with every alias
  counted as the whole structure it stands for (its expanded size); an alias of a collection
  that contains it (a recursive structure) is refused.

The parsed object is plain Python (``yaml.SafeLoader`` types). Messages about its values
should still show them through :func:`.field_check.short_repr`, never ``repr``.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any

#: Largest YAML file read [bytes] unless the caller gives its own bound (designs: 1 MB).
MAX_YAML_FILE_BYTES = 1_000_000
#: Deepest nesting of collections (mappings, lists) accepted; a design needs 4.
MAX_YAML_DEPTH = 64
#: Most aliases (``*name``) accepted in one file.
MAX_YAML_ALIASES = 1_000
#: Most nodes accepted, each alias counted as the size of the structure it repeats. A design
#: has about 100; PyYAML's pure-Python composer takes ~60 µs per node, so ~1 s at the bound.
MAX_YAML_NODES = 20_000


class YamlBoundsError(ValueError):
    """A YAML file refused before or while it was parsed: ``path`` and ``reason``; ``str()``
    is one line naming both."""

    def __init__(self, path: str | Path, reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


def read_regular_file(path: str | Path, max_bytes: int) -> bytes:
    """The bytes of ``path`` if it is a regular file of at most ``max_bytes`` bytes.

    Raises:
        YamlBoundsError: missing or unreadable, not a regular file (FIFO, device, folder,
            socket), or larger than ``max_bytes`` (also when it grows while being read).
    """
    try:
        info = os.stat(path)
    except OSError as error:
        raise YamlBoundsError(path, f"cannot read: {error.strerror or error}") from error
    _check_regular(path, info, max_bytes)
    try:
        descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as error:
        raise YamlBoundsError(path, f"cannot read: {error.strerror or error}") from error
    with os.fdopen(descriptor, "rb") as stream:
        _check_regular(path, os.fstat(descriptor), max_bytes)  # the file that was opened
        data = stream.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise YamlBoundsError(path, f"larger than {max_bytes} bytes, the bound on this file")
    return data


def _check_regular(path, info: os.stat_result, max_bytes: int) -> None:
    if not stat.S_ISREG(info.st_mode):
        kind = (
            "a FIFO"
            if stat.S_ISFIFO(info.st_mode)
            else "a device"
            if stat.S_ISCHR(info.st_mode) or stat.S_ISBLK(info.st_mode)
            else "a folder"
            if stat.S_ISDIR(info.st_mode)
            else "not a regular file"
        )
        raise YamlBoundsError(path, f"is {kind}; only a regular file is read")
    if info.st_size > max_bytes:
        raise YamlBoundsError(
            path, f"{info.st_size} bytes: larger than {max_bytes} bytes, the bound on this file"
        )


def load_bounded_yaml(
    path: str | Path,
    *,
    max_bytes: int = MAX_YAML_FILE_BYTES,
    max_depth: int = MAX_YAML_DEPTH,
    max_aliases: int = MAX_YAML_ALIASES,
    max_nodes: int = MAX_YAML_NODES,
) -> Any:
    """Parse the YAML file ``path`` (one document, safe types) within the bounds above.

    Raises:
        YamlBoundsError: the file is not a regular file, too large, not UTF-8, not YAML, or
            its document exceeds a bound; the message is one line naming the file and reason.
    """
    data = read_regular_file(path, max_bytes)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise YamlBoundsError(
            path, f"not UTF-8 text ({error.reason} at byte {error.start})"
        ) from None
    return parse_bounded_yaml(
        text, str(path), max_depth=max_depth, max_aliases=max_aliases, max_nodes=max_nodes
    )


def parse_bounded_yaml(
    text: str,
    source: str = "<yaml>",
    *,
    max_depth: int = MAX_YAML_DEPTH,
    max_aliases: int = MAX_YAML_ALIASES,
    max_nodes: int = MAX_YAML_NODES,
) -> Any:
    """Parse YAML ``text`` within the composition bounds (see :func:`load_bounded_yaml`);
    ``source`` names it in messages."""
    import yaml  # only where a file is read: the numerics stay numpy-only

    loader = _bounded_loader_class(yaml)(text)
    loader.bounds = (max_depth, max_aliases, max_nodes)
    loader.source = source
    try:
        return loader.get_single_data()
    except YamlBoundsError:
        raise
    except yaml.YAMLError as error:
        raise YamlBoundsError(source, f"cannot read YAML: {_one_line(error)}") from None
    except RecursionError:  # a bound above Python's stack would have to be lowered
        raise YamlBoundsError(source, "nested too deeply") from None
    finally:
        loader.dispose()


def _one_line(error: Exception) -> str:
    text = " ".join(str(error).split())
    return text if len(text) <= 300 else text[:297] + "..."


_LOADER_CLASS = None


def _bounded_loader_class(yaml):
    """A ``yaml.SafeLoader`` that counts depth, aliases and expanded nodes while composing.

    PyYAML's composer is recursive (one ``compose_node`` frame per nesting level) and shares
    an aliased node instead of copying it, so the counts are kept in ``compose_node``: each
    composed node records its expanded size (itself plus its children, an alias counting as
    the size of its anchor's node), and the running total is checked as it grows.
    """
    global _LOADER_CLASS
    if _LOADER_CLASS is not None:
        return _LOADER_CLASS

    class BoundedSafeLoader(yaml.SafeLoader):
        bounds = (MAX_YAML_DEPTH, MAX_YAML_ALIASES, MAX_YAML_NODES)
        source = "<yaml>"

        def __init__(self, stream):
            super().__init__(stream)
            self._depth = 0
            self._aliases = 0
            self._expanded = 0
            self._sizes: dict[int, int] = {}  # id(node) -> expanded size, once composed

        def compose_node(self, parent, index):
            max_depth, max_aliases, max_nodes = self.bounds
            if self.check_event(yaml.AliasEvent):
                anchor = self.peek_event().anchor
                node = self.anchors.get(anchor)
                if node is not None:  # an unknown anchor: PyYAML's own error below
                    self._aliases += 1
                    if self._aliases > max_aliases:
                        self._refuse(f"more than {max_aliases} aliases")
                    size = self._sizes.get(id(node))
                    if size is None:
                        self._refuse(f"alias *{anchor} refers to a structure that contains it")
                    self._grow(size, max_nodes, alias=True)
                return super().compose_node(parent, index)
            self._depth += 1
            if self._depth > max_depth:
                self._refuse(f"nested deeper than {max_depth} levels")
            start = self._expanded
            node = super().compose_node(parent, index)
            self._depth -= 1
            self._grow(1, max_nodes)
            self._sizes[id(node)] = self._expanded - start
            return node

        def _grow(self, size: int, max_nodes: int, alias: bool = False) -> None:
            self._expanded += size
            if self._expanded > max_nodes:
                self._refuse(
                    f"more than {max_nodes} nodes once its aliases are expanded "
                    "(nested anchors and aliases)"
                    if alias
                    else f"more than {max_nodes} nodes (values), far more than a design "
                    "or spec needs"
                )

        def _refuse(self, reason: str):
            mark = self.peek_event().start_mark if self.check_event() else None
            where = f" (line {mark.line + 1})" if mark is not None else ""
            raise YamlBoundsError(self.source, f"refused: {reason}{where}")

    _LOADER_CLASS = BoundedSafeLoader
    return BoundedSafeLoader
