"""parerr_node's command line, checked before rclpy reads it: ``--help``, arguments outside
``--ros-args``, params files (bounded, regular files, an entry for the node), parameter names.

rcl reads ``--params-file`` with an unbounded parser (a FIFO blocks it, nested aliases blow it
up), ignores a file with no entry for the node, and rclpy ignores parameters the node does not
declare and arguments outside ``--ros-args``: each of these would start the node on its
defaults without a word. :func:`check_command_line` refuses them first, each in one line:

- ``-h`` / ``--help`` (outside ``--ros-args``): the usage, with every parameter's default,
  unit and range;
- any other argument outside ``--ros-args`` (``-p robot:=x`` without it, above all): refused
  with the command that would work;
- each ``--params-file``: a regular file (no FIFO, device or folder), at most
  :data:`MAX_PARAMS_FILE_BYTES`, YAML within the bounds of
  :func:`~parerr_ros.accuracy.yaml_bounds.load_bounded_yaml`, a mapping of node names to
  ``ros__parameters``;
- a params file with no entry that applies to the node (its name, ``parerr`` or with its
  namespace ``/ns/parerr``, or a ``*`` / ``**`` wildcard that matches it), and parameter names
  the node does not know in an entry that names the node or in a ``-p``: errors while
  ``strict`` is true (the default), warnings with ``-p strict:=false`` (or ``strict: false``
  in the node's entry).
  Unknown names in a wildcard entry (``/**``, shared by several nodes) are only warned about.
"""

from __future__ import annotations

import difflib
import fnmatch
from dataclasses import dataclass, field

from ..accuracy.yaml_bounds import YamlBoundsError, load_bounded_yaml
from .parameters import BOUNDS, NODE_NAME, PARAMETERS

#: Largest params file read [bytes]: a node's file is a few hundred bytes.
MAX_PARAMS_FILE_BYTES = 1_000_000

#: Parameters rclpy declares on every node itself.
RCLPY_PARAMETERS = ("use_sim_time", "start_type_description_service")

_ROS_FLAGS_WITH_VALUE = {
    "-p",
    "--param",
    "-r",
    "--remap",
    "--params-file",
    "-e",
    "--enclave",
    "--log-level",
    "--log-config-file",
    "--log-file-name",
}


class ArgumentError(ValueError):
    """A command line the node must not start on (one line)."""


@dataclass
class CommandLine:
    """What ``parerr_node``'s arguments say, as rcl would read them."""

    params_files: list[str] = field(default_factory=list)
    overrides: dict[str, str] = field(default_factory=dict)  # -p name:=value, value as text
    node_name: str = NODE_NAME
    namespace: str = "/"
    outside: list[str] = field(default_factory=list)  # arguments not in a --ros-args section


def usage() -> str:
    """The ``--help`` text: how to start the node, every parameter with default and range."""
    lines = [
        "usage: parerr_node [--ros-args [-p NAME:=VALUE]... [--params-file FILE]... "
        "[-r FROM:=TO]...]",
        "",
        "The parerr ROS 2 node: local maximum errors for commanded poses (SI units: m, rad).",
        "Every parameter is read-only; give it with -p or in a params file keyed by the node's",
        f"name ({NODE_NAME}:) or /**:, under ros__parameters.",
        "",
        "parameters (default):",
    ]
    for name, (default, text) in PARAMETERS.items():
        bounds = f", range {BOUNDS[name][0]}..{BOUNDS[name][1]}" if name in BOUNDS else ""
        lines.append(f"  {name} ({default!r}{bounds})")
        lines.append(f"      {text}")
    lines += [
        "",
        "exit status: 0 after Ctrl-C or SIGTERM while running, 2 for a bad argument, params",
        "file or parameter, 130 for Ctrl-C during start-up.",
    ]
    return "\n".join(lines)


def split_command_line(argv: list[str]) -> CommandLine:
    """Sort ``argv`` (without the program name) as rcl would: ``--ros-args`` sections (ended by
    ``--`` or the end) and the arguments outside them."""
    line = CommandLine()
    in_ros, i = False, 0
    while i < len(argv):
        argument = argv[i]
        i += 1
        if argument == "--ros-args":
            in_ros = True
            continue
        if not in_ros:
            line.outside.append(argument)
            continue
        if argument == "--":
            in_ros = False
            continue
        if argument not in _ROS_FLAGS_WITH_VALUE:
            continue  # rcl's own flags without a value, or its error to report
        if i >= len(argv):
            raise ArgumentError(f"{argument} needs a value")
        value = argv[i]
        i += 1
        if argument == "--params-file":
            line.params_files.append(value)
        elif argument in ("-p", "--param"):
            name, separator, text = value.partition(":=")
            if not separator:
                raise ArgumentError(f"-p {value}: write NAME:=VALUE (e.g. -p robot:=paper-3rpr)")
            line.overrides[name] = text
        elif argument in ("-r", "--remap"):
            source, _, target = value.partition(":=")
            if source == "__node":
                line.node_name = target
            elif source == "__ns":
                line.namespace = target if target.startswith("/") else "/" + target
    return line


def check_command_line(argv: list[str]) -> tuple[int | None, list[str]]:
    """``(exit status or None to start, lines to print)`` for ``argv`` (without the program).

    Status 0 with the usage for ``--help``; 2 with one line per problem for a command line the
    node must not start on; None with warnings (possibly none) otherwise.
    """
    try:
        line = split_command_line(argv)
    except ArgumentError as error:
        return 2, [f"parerr_node: {error}"]
    if any(argument in ("-h", "--help") for argument in line.outside):
        return 0, [usage()]
    if line.outside:
        return 2, [_outside_message(line.outside)]
    problems, warnings = [], []
    entries = []  # (file, key, ros__parameters) that apply to the node
    for path in line.params_files:
        try:
            document = load_bounded_yaml(path, max_bytes=MAX_PARAMS_FILE_BYTES)
        except YamlBoundsError as error:
            return 2, [f"parerr_node: params file {error}"]
        try:
            matching = entries_for_node(document, line.node_name, line.namespace)
        except ArgumentError as error:
            return 2, [f"parerr_node: params file {path}: {error}"]
        if not matching:
            keys = ", ".join(f"{key}:" for key in document) if document else "nothing"
            problems.append(
                f"params file {path} has no entry for node {_fqn(line)} (it has {keys}); "
                f"key it {line.node_name}: or /**:"
            )
        entries += [(path, key, values) for key, values in matching]
    strict = _strict(line, entries)
    known = set(PARAMETERS) | {"strict", *RCLPY_PARAMETERS}
    for path, key, values in entries:
        unknown = sorted(name for name in values if not _known(name, known))
        if unknown:
            text = f"params file {path}, {key}: unknown parameter(s) {_names(unknown, known)}"
            (warnings if "*" in key else problems).append(text)
    unknown = sorted(name for name in line.overrides if not _known(name, known))
    if unknown:
        problems.append(f"-p: unknown parameter(s) {_names(unknown, known)}")
    if problems and strict:
        hint = " (parerr_node --help lists the parameters; -p strict:=false makes these warnings)"
        return 2, [f"parerr_node: {problem}" for problem in problems[:-1]] + [
            f"parerr_node: {problems[-1]}{hint}"
        ]
    return None, [f"parerr_node: warning: {text}" for text in problems + warnings]


def _names(unknown: list, known: set[str]) -> str:
    """The unknown names, each with the known one it is closest to (a typo's fix)."""
    texts = []
    for name in unknown:
        close = difflib.get_close_matches(str(name), sorted(known), n=1)
        texts.append(f"{name} (did you mean {close[0]}?)" if close else str(name))
    return ", ".join(texts)


def _outside_message(outside: list[str]) -> str:
    shown = " ".join(outside)
    if len(shown) > 200:
        shown = shown[:197] + "..."
    if any(argument in _ROS_FLAGS_WITH_VALUE for argument in outside):
        return (
            f"parerr_node: {shown}: ROS arguments go after --ros-args, "
            f"e.g. parerr_node --ros-args {shown}"
        )
    return f"parerr_node: unexpected argument(s) {shown} (parerr_node --help for the usage)"


def _fqn(line: CommandLine) -> str:
    return line.namespace.rstrip("/") + "/" + line.node_name


def entries_for_node(document, node_name: str, namespace: str) -> list[tuple[str, dict]]:
    """The ``(key, flat parameters)`` of the params file's entries that apply to the node."""
    if not isinstance(document, dict):
        raise ArgumentError("must be a mapping of node names to ros__parameters")
    target = [token for token in (namespace.strip("/") + "/" + node_name).split("/") if token]
    matching = []
    for key, entry in document.items():
        if not isinstance(key, str):
            raise ArgumentError(f"node name {key!r} is not a string")
        if not _matches([token for token in key.split("/") if token], target):
            continue
        if not isinstance(entry, dict) or not isinstance(entry.get("ros__parameters"), dict):
            raise ArgumentError(f"{key}: needs a ros__parameters mapping")
        matching.append((key, _flatten(entry["ros__parameters"])))
    return matching


def _matches(pattern: list[str], tokens: list[str]) -> bool:
    """rcl's node-name match: ``**`` any number of tokens, ``*`` within one token; a name
    without a namespace (``parerr``) is the node in the root namespace."""
    if not pattern:
        return not tokens
    if pattern[0] == "**":
        return any(_matches(pattern[1:], tokens[i:]) for i in range(len(tokens) + 1))
    return (
        bool(tokens)
        and fnmatch.fnmatchcase(tokens[0], pattern[0])
        and _matches(pattern[1:], tokens[1:])
    )


def _flatten(parameters: dict, prefix: str = "") -> dict:
    flat = {}
    for name, value in parameters.items():
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{prefix}{name}."))
        else:
            flat[f"{prefix}{name}"] = value
    return flat


def _known(name, known: set[str]) -> bool:
    return isinstance(name, str) and (name in known or name.startswith("qos_overrides."))


def _strict(line: CommandLine, entries) -> bool:
    """``strict`` as the node will read it: -p over the files, later files over earlier."""
    if "strict" in line.overrides:
        return line.overrides["strict"].strip().lower() not in ("false", "0", "no", "off")
    value = True
    for _, _, values in entries:
        if "strict" in values:
            value = values["strict"] is not False
    return value
