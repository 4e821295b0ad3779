"""A small terminal progress bar for long computations (error maps).

It draws on stderr, and only when both stdout and stderr are terminals, so ``--json`` output,
pipes, redirections and test runs stay clean. Use it as the ``progress(done, total)`` callback
of :func:`parerr_ros.maps.compute_error_map`.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


def interactive(stdout: TextIO | None = None, stderr: TextIO | None = None) -> bool:
    """True when both streams are terminals."""
    streams = (stdout or sys.stdout, stderr or sys.stderr)
    return all(getattr(stream, "isatty", lambda: False)() for stream in streams)


class ProgressBar:
    """``bar(done, total)`` redraws ``label [#####.....]  42 %  1234/2938 poses  3.1 s``.

    Args:
        label: text before the bar.
        enabled: draw at all; None = :func:`interactive`.
        stream: where to draw (default stderr).
        width: bar width in characters.
        min_interval: least seconds between redraws (the final state is always drawn).
    """

    def __init__(
        self,
        label: str = "",
        *,
        enabled: bool | None = None,
        stream: TextIO | None = None,
        width: int = 30,
        min_interval: float = 0.1,
    ) -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = interactive(stderr=self.stream) if enabled is None else enabled
        self.width = width
        self.min_interval = min_interval
        self.started = time.monotonic()
        self._last_draw = -float("inf")
        self._finished = False

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled or self._finished:
            return
        now = time.monotonic()
        final = done >= total
        if not final and now - self._last_draw < self.min_interval:
            return
        self._last_draw = now
        fraction = 1.0 if total <= 0 else min(max(done / total, 0.0), 1.0)
        filled = int(round(fraction * self.width))
        bar = "#" * filled + "." * (self.width - filled)
        text = (
            f"\r{self.label} [{bar}] {fraction * 100:3.0f} %  {done}/{total} poses  "
            f"{now - self.started:.1f} s"
        )
        self.stream.write(text + ("\n" if final else ""))
        self.stream.flush()
        self._finished = final

    def close(self) -> None:
        """End the line if the bar was drawn but never reached 100 % (e.g. on Ctrl-C)."""
        if self.enabled and not self._finished and self._last_draw > -float("inf"):
            self.stream.write("\n")
            self.stream.flush()
        self._finished = True

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
