"""Sections of the node's life that a Ctrl-C must not interrupt half-way, such as spawning its
worker process (a child left half-started reads its parent's closed queues and prints a
traceback): inside one, the node's SIGINT handler (:mod:`.entry`) only records the Ctrl-C,
which start-up then acts on at its next check. Standard library only: :mod:`.entry` imports it
before anything else."""

from __future__ import annotations

import contextlib

_depth = 0


def active() -> bool:
    """True inside a :func:`section`."""
    return _depth > 0


@contextlib.contextmanager
def section():
    """A block during which a Ctrl-C is recorded, not raised."""
    global _depth
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
