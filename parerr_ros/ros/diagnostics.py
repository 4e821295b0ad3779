"""What the node reports on ``/diagnostics``: worst level per period, counts, last errors.

The counts (``poses ok / warn / error``, ``poses dropped``, ``log messages dropped``) are
cumulative since the node started (``counted since node start [s]`` says over how long); the
level and the message are the period's. When no pose (and no drop) has come for two periods,
the status is OK, ``idle: no pose to answer for at least N s``, with the last figures still
shown: an alarm does not stick to a stream that has stopped. A failed log stays ERROR.
"""

from __future__ import annotations

import math
import threading
import time

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from parerr_msgs.msg import PoseError

from .parameters import NodeSettings

LEVEL_NAMES = ("ok", "warn", "error")

#: Publications without a pose or a drop after which the status says idle (OK).
IDLE_PERIODS = 2


class DiagnosticsState:
    """Worst level seen since the last /diagnostics publication, and running counts.

    Levels are the ints 0 (OK), 1 (WARN), 2 (ERROR) of ``DiagnosticStatus``. :meth:`update`
    runs once per pose, so it only compares numbers; the texts are built once per period.
    Dropped poses (see :mod:`.pose_stream`) make the period at least WARN; a failed log makes it
    ERROR until the node is restarted.
    """

    def __init__(self, settings: NodeSettings) -> None:
        self._settings = settings
        self._lock = threading.Lock()
        self.level = 0
        self.worst = None  # result that set the level this period
        self.counts = dict.fromkeys(LEVEL_NAMES, 0)
        self.dropped = 0
        self._dropped_reported = 0
        self.log_problem = ""
        self.log_dropped = 0  # log messages the writer could not keep (set by the node)
        self.last = None
        self._started = time.monotonic()
        self._seen_at_last_report = 0  # poses answered + dropped at the last publication
        self._quiet_periods = 0  # publications since the last pose or drop

    def update(self, result) -> None:
        """Fold one pose's result (a ``PoseResult`` or ``PoseError``) into the period."""
        level = pose_level_code(result, self._settings)
        with self._lock:
            self.counts[LEVEL_NAMES[level]] += 1
            if self.worst is None or level >= self.level:
                self.level, self.worst = level, result
            self.last = result

    def add_dropped(self, count: int) -> None:
        """Count commanded poses that never reached the node."""
        with self._lock:
            self.dropped += count

    def set_log_problem(self, text: str) -> None:
        """Report a failed log (ERROR from now on)."""
        with self._lock:
            self.log_problem = text

    def status_message(self, robot: str) -> DiagnosticStatus:
        """The period's status; the next period starts from the last pose's level."""
        with self._lock:
            status = DiagnosticStatus(name="parerr: pose accuracy", hardware_id=robot)
            level, message = 0, "no commanded pose yet"
            if self.worst is not None:
                level, message = pose_level(self.worst, self._settings)
            new_drops = self.dropped - self._dropped_reported
            if new_drops and level < 1:
                level, message = 1, f"{new_drops} commanded poses dropped (node overloaded)"
            seen = sum(self.counts.values()) + self.dropped
            quiet = seen == self._seen_at_last_report
            self._quiet_periods = self._quiet_periods + 1 if quiet else 0
            self._seen_at_last_report = seen
            if self._quiet_periods >= IDLE_PERIODS and self.last is not None:
                idle_s = self._quiet_periods * self._settings.diagnostics_period
                level, message = 0, f"idle: no pose to answer for at least {idle_s:.3g} s"
            if self.log_problem:
                level, message = 2, self.log_problem
            status.level = bytes([level])
            status.message = message
            values = [KeyValue(key=f"poses {k}", value=str(v)) for k, v in self.counts.items()]
            values.append(KeyValue(key="poses dropped", value=str(self.dropped)))
            values.append(KeyValue(key="log messages dropped", value=str(self.log_dropped)))
            counted_for = f"{time.monotonic() - self._started:.3f}"
            values.append(KeyValue(key="counted since node start [s]", value=counted_for))
            if self.last is not None:
                values += [
                    KeyValue(
                        key="last max position error [m]",
                        value=f"{self.last.max_position_error:.6g}",
                    ),
                    KeyValue(
                        key="last max orientation error [rad]",
                        value=f"{self.last.max_orientation_error:.6g}",
                    ),
                ]
                # A cleared alarm clears: the next period starts from the last pose's level.
                self.level = pose_level_code(self.last, self._settings)
                self.worst = self.last
            self._dropped_reported = self.dropped
            status.values = values
            return status


def pose_level_code(result, settings: NodeSettings) -> int:
    """Diagnostic level of one result: 2 not OK, 1 above a limit, 0 otherwise."""
    if result.status != PoseError.STATUS_OK:
        return 2
    position_limit = settings.position_error_limit
    orientation_limit = settings.orientation_error_limit
    if position_limit and result.max_position_error > position_limit:
        return 1
    if orientation_limit and result.max_orientation_error > orientation_limit:
        return 1
    return 0


def pose_level(result, settings: NodeSettings) -> tuple[int, str]:
    """Diagnostic level of one result and its text (see :func:`pose_level_code`)."""
    if result.status != PoseError.STATUS_OK:
        return 2, f"pose ({result.x:.6g}, {result.y:.6g}): {result.status_detail}"
    position_limit = settings.position_error_limit
    orientation_limit = settings.orientation_error_limit
    if position_limit and result.max_position_error > position_limit:
        return 1, (
            f"max position error {result.max_position_error * 1e6:.3f} µm above "
            f"{position_limit * 1e6:.3f} µm"
        )
    if orientation_limit and result.max_orientation_error > orientation_limit:
        return 1, (
            f"max orientation error {math.degrees(result.max_orientation_error):.5f} deg above "
            f"{math.degrees(orientation_limit):.5f} deg"
        )
    return 0, "within limits"
