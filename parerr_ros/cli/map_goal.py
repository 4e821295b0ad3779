"""``parerr call-map``'s client of the node's ``~/error_map`` action: send the goal, draw the
feedback as a progress bar, cancel the goal on Ctrl-C.

rclpy is started without its signal handlers (the caller's ``rclpy.init``), so Ctrl-C raises
``KeyboardInterrupt`` here while the context still works, and the cancel request can be sent
before the command exits.
"""

from __future__ import annotations

import sys

#: How long a canceled goal may take to confirm [s] before the command exits anyway.
CANCEL_WAIT = 3.0
#: How long the goal's acceptance may take [s] before the goal is sent once more: a request
#: sent just after discovery can lose its answer while the middleware still matches the
#: client's reply reader (seen with Fast DDS); the node answers a goal in milliseconds.
ACCEPT_WAIT = 10.0


class GoalInterruptedError(Exception):
    """Ctrl-C during the goal; ``canceled`` says whether the node confirmed the cancel."""

    def __init__(self, canceled: bool) -> None:
        super().__init__("interrupted")
        self.canceled = canceled


def run_map_goal(node, action_name: str, goal, timeout: float, progress) -> tuple[int, object]:
    """Send ``goal`` to ``action_name`` and wait for its result.

    ``progress(done, total)`` is called with the feedback; a queued goal prints one line on
    stderr when ``progress`` draws. Returns ``(status, result)`` (``action_msgs/GoalStatus``
    value and the ``ComputeErrorMap.Result``), ``(None, None)`` when no server answered within
    ``timeout`` seconds, ``(0, None)`` when the goal was rejected.

    Raises:
        GoalInterruptedError: on Ctrl-C, after asking the node to cancel the goal.
    """
    import rclpy
    from rclpy.action import ActionClient

    from parerr_msgs.action import ComputeErrorMap

    client = ActionClient(node, ComputeErrorMap, action_name)
    if not client.wait_for_server(timeout_sec=timeout):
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
    try:
        for _ in range(3):
            sent = client.send_goal_async(goal, feedback_callback=on_feedback)
            rclpy.spin_until_future_complete(node, sent, timeout_sec=ACCEPT_WAIT)
            if sent.done():
                break
        else:
            return None, None  # no answer to three goals: as if no server
        handle = sent.result()
        if handle is None or not handle.accepted:
            return 0, None
        result = handle.get_result_async()
        rclpy.spin_until_future_complete(node, result)
        return result.result().status, result.result().result
    except KeyboardInterrupt:
        canceled = False
        if handle is not None and handle.accepted:
            cancel = handle.cancel_goal_async()
            rclpy.spin_until_future_complete(node, cancel, timeout_sec=CANCEL_WAIT)
            canceled = cancel.done() and bool(cancel.result().goals_canceling)
        raise GoalInterruptedError(canceled) from None
