#!/usr/bin/env python3
"""Rewrite build-machine paths in the ROS wheels' exported CMake files.

The ros-python-wheels packages ship CMake export files
(``<prefix>/share/*/cmake/*.cmake``) that hard-code the wheel build machine's
interpreter paths, e.g.::

    /opt/python/cp311-cp311/include/python3.11
    /opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include

CMake's generate step rejects targets whose INTERFACE_INCLUDE_DIRECTORIES name
non-existent paths, so building our own rosidl interfaces fails.  This script
replaces the two prefixes with the include dir and site-packages of the
interpreter running it (run it with the venv's python).

Idempotent: once rewritten, the old prefixes no longer occur and nothing is
written.  Usage: ``.venv-jazzy/bin/python tools/fix_ros_wheel_cmake.py [PREFIX]``
(PREFIX defaults to ``sys.prefix``, i.e. the venv).
"""

from __future__ import annotations

import sys
import sysconfig
from pathlib import Path

OLD_INCLUDE = "/opt/python/cp311-cp311/include/python3.11"
OLD_SITE_PACKAGES = "/opt/python/cp311-cp311/lib/python3.11/site-packages"


def main(argv: list[str]) -> int:
    prefix = Path(argv[1] if len(argv) > 1 else sys.prefix)
    # In a venv, "include" points at the base interpreter's headers (Python.h)
    # and "purelib" at the venv's own site-packages (where numpy lives).
    new_include = sysconfig.get_path("include")
    new_site_packages = sysconfig.get_path("purelib")
    for label, path in (("include", new_include), ("site-packages", new_site_packages)):
        if not Path(path).is_dir():
            print(f"fix_ros_wheel_cmake: {label} dir {path} does not exist", file=sys.stderr)
            return 1
    if not (Path(new_include) / "Python.h").is_file():
        print(f"fix_ros_wheel_cmake: no Python.h in {new_include}", file=sys.stderr)
        return 1

    changed = 0
    leftovers = []
    for cmake_file in sorted(prefix.glob("share/*/cmake/*.cmake")):
        text = cmake_file.read_text(encoding="utf-8")
        new = text.replace(OLD_INCLUDE, new_include).replace(OLD_SITE_PACKAGES, new_site_packages)
        if new != text:
            cmake_file.write_text(new, encoding="utf-8")
            changed += 1
        if "/opt/python/" in new:
            leftovers.append(cmake_file)

    print(
        f"fix_ros_wheel_cmake: rewrote {changed} file(s) under {prefix}/share "
        f"(include={new_include}, site-packages={new_site_packages})"
    )
    for f in leftovers:
        # Not fatal: report so a future wheel with new hard-coded paths is noticed.
        print(f"fix_ros_wheel_cmake: warning: /opt/python/ path left in {f}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
