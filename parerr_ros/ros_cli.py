"""``parerr`` commands that need ROS 2 or MCAP: call-map, replay, log-info.

ROS and MCAP modules are imported inside the commands, so the offline commands start fast and
work without them.
"""

from __future__ import annotations


def add_ros_commands(commands, register) -> None:
    """Add the ROS/MCAP subcommands to the ``parerr`` sub-parsers (filled in by the node work)."""
