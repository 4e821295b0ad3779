"""``parerr call-map``'s client of the node's ``~/error_map`` action: send the goal, draw the
feedback as a progress bar, cancel the goal on Ctrl-C.

rclpy is started without its signal handlers (the caller's ``rclpy.init``), so its context
still works after a Ctrl-C and the cancel request can be sent before the command exits. The
Ctrl-C itself is only recorded (:class:`CtrlC`) and raised as ``KeyboardInterrupt`` between two
short spins (:func:`spin_until`, :func:`wait_available`): raised wherever the main thread was,
it could land inside a constructor of rclpy's (a ``Future`` in Kilted), whose ``__del__`` then
prints a traceback when the half-built object is collected.
"""

from __future__ import annotations

import signal
import sys
import time
import uuid

#: How long a canceled goal may take to confirm [s] before the command exits anyway.
CANCEL_WAIT = 3.0
#: How long the goal's acceptance may take [s] before the goal is sent once more: a request
#: sent just after discovery can lose its answer while the middleware still matches the
#: client's reply reader (seen with Fast DDS); the node answers a goal in milliseconds.
ACCEPT_WAIT = 10.0
#: Longest spin between two looks at a recorded Ctrl-C [s].
SPIN_STEP = 0.05


class CtrlC:
    """While entered, SIGINT is recorded (``pressed``), not raised; :func:`spin_until` and
    :func:`wait_available` raise ``KeyboardInterrupt`` at their next step."""

    def __init__(self) -> None:
        self.pressed = False
        self._previous = None

    def __enter__(self) -> CtrlC:
        self._previous = signal.signal(signal.SIGINT, self._on_sigint)
        return self

    def __exit__(self, *exc) -> None:
        signal.signal(signal.SIGINT, self._previous)

    def _on_sigint(self, signum, frame) -> None:
        self.pressed = True

    def check(self) -> None:
        """KeyboardInterrupt if Ctrl-C was pressed."""
        if self.pressed:
            raise KeyboardInterrupt


def spin_until(node, future, timeout: float | None = None, ctrl_c: CtrlC | None = None) -> None:
    """Spin ``node`` until ``future`` is done or ``timeout`` seconds passed (None: no limit),
    in steps of :data:`SPIN_STEP`; ``ctrl_c``'s recorded Ctrl-C is raised between two steps."""
    import rclpy

    deadline = None if timeout is None else time.monotonic() + timeout
    while not future.done():
        if ctrl_c is not None:
            ctrl_c.check()
        step = SPIN_STEP if deadline is None else min(SPIN_STEP, deadline - time.monotonic())
        if step <= 0.0:
            return
        rclpy.spin_until_future_complete(node, future, timeout_sec=step)


def wait_available(is_ready, timeout: float, ctrl_c: CtrlC | None = None) -> bool:
    """``is_ready(seconds)`` (a client's ``wait_for_service`` or ``wait_for_server``) in steps of
    :data:`SPIN_STEP` up to ``timeout`` seconds; ``ctrl_c``'s Ctrl-C is raised between them."""
    deadline = time.monotonic() + timeout
    while True:
        if ctrl_c is not None:
            ctrl_c.check()
        left = deadline - time.monotonic()
        if is_ready(max(min(SPIN_STEP, left), 0.0)):
            return True
        if left <= 0.0:
            return False


class GoalInterruptedError(Exception):
    """Ctrl-C during the goal; ``canceled`` says whether the node confirmed the cancel."""

    def __init__(self, canceled: bool) -> None:
        super().__init__("interrupted")
        self.canceled = canceled


def run_map_goal(
    node, action_name: str, goal, timeout: float, progress, ctrl_c: CtrlC | None = None
) -> tuple[int, object]:
    """Send ``goal`` to ``action_name`` and wait for its result.

    ``progress(done, total)`` is called with the feedback; a queued goal prints one line on
    stderr when ``progress`` draws. Returns ``(status, result)`` (``action_msgs/GoalStatus``
    value and the ``ComputeErrorMap.Result``), ``(None, None)`` when no server answered within
    ``timeout`` seconds, ``(0, None)`` when the goal was rejected.

    Raises:
        GoalInterruptedError: on Ctrl-C (``ctrl_c``'s, or a KeyboardInterrupt), after asking
            the node to cancel the goal.
    """
    from rclpy.action import ActionClient
    from unique_identifier_msgs.msg import UUID

    from parerr_msgs.action import ComputeErrorMap

    client = ActionClient(node, ComputeErrorMap, action_name)
    if not wait_available(lambda seconds: client.wait_for_server(seconds), timeout, ctrl_c):
        return None, None
    said_queued = False

    def on_feedback(message) -> None:
        nonlocal said_queued
        feedback = message.feedback
        if feedback.queued:
            if not said_queued and getattr(progress, "enabled", False):
                print(f"parerr: map queued behind {feedback.goals_ahead} goal(s)", file=sys.stderr)
            said_queued = True
            return
        if feedback.n_poses:
            progress(feedback.poses_done, feedback.n_poses)

    handle = None
    goal_ids = []  # of every goal sent, for a Ctrl-C before any acceptance came back
    try:
        for _ in range(3):
            goal_ids.append(UUID(uuid=list(uuid.uuid4().bytes)))
            sent = client.send_goal_async(
                goal, feedback_callback=on_feedback, goal_uuid=goal_ids[-1]
            )
            spin_until(node, sent, ACCEPT_WAIT, ctrl_c)
            if sent.done():
                break
        else:
            return None, None  # no answer to three goals: as if no server
        handle = sent.result()
        if handle is None or not handle.accepted:
            return 0, None
        result = handle.get_result_async()
        spin_until(node, result, None, ctrl_c)
        return result.result().status, result.result().result
    except KeyboardInterrupt:
        if handle is not None:
            goal_ids = [handle.goal_id] if handle.accepted else []
        raise GoalInterruptedError(cancel_goals(node, client, goal_ids)) from None


def cancel_goals(node, client, goal_ids: list) -> bool:
    """Ask the server to cancel the goals ``goal_ids`` of ``client``; whether it confirmed a
    cancel within :data:`CANCEL_WAIT`. By id, not through a goal handle: a Ctrl-C can come
    before the goal's acceptance (on Kilted, in about one run of four while the node already
    computed it), and the goal must not run on unasked."""
    from rclpy.action.client import ClientGoalHandle

    from parerr_msgs.action import ComputeErrorMap

    accepted = ComputeErrorMap.Impl.SendGoalService.Response(accepted=True)
    cancels = [
        ClientGoalHandle(client, goal_id, accepted).cancel_goal_async() for goal_id in goal_ids
    ]
    deadline = time.monotonic() + CANCEL_WAIT
    for cancel in cancels:  # a second Ctrl-C only waits for them
        spin_until(node, cancel, max(deadline - time.monotonic(), 0.0))
    return any(cancel.done() and cancel.result().goals_canceling for cancel in cancels)
