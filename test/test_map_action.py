"""The ``~/error_map`` action (ros/map_action.ErrorMapAction) with rclpy's ActionClient.

The server is hosted by a test node here, with the node's own check (the service's) and a
worker process; the figures (feedback rate, cancel latency) are printed for the report, and
bounded generously (speed is for bench/, this only catches a cancel that is not honoured).
"""

import math
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

pytestmark = pytest.mark.process

CANCEL_BOUND = 1.0  # [s] generous; the target is 200 ms, measured figures are printed


@pytest.fixture(scope="module")
def server(prr):
    import rclpy
    from rclpy.action import ActionClient
    from rclpy.callback_groups import ReentrantCallbackGroup
    from rclpy.executors import SingleThreadedExecutor

    from parerr_msgs.action import ComputeErrorMap
    from parerr_ros.ros import services
    from parerr_ros.ros.map_action import ErrorMapAction

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("parerr", context=context)
    settings = SimpleNamespace(design=prr, edge_points=21, method="auto", map_resolution=0.005)

    def check(goal):
        method = goal.method or settings.method
        step = goal.resolution or settings.map_resolution
        return method, step, services.map_request_problems(goal, settings, method, step)

    delivered = []
    action = ErrorMapAction(
        node, settings, check, lambda *args: delivered.append(args), ReentrantCallbackGroup()
    )
    client_node = rclpy.create_node("map_action_client", context=context)
    client = ActionClient(client_node, ComputeErrorMap, "/parerr/error_map")
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(client_node)
    threading.Thread(target=executor.spin, daemon=True).start()
    assert client.wait_for_server(timeout_sec=30)
    time.sleep(3.0)  # the worker warms up (kernels, matplotlib)
    yield SimpleNamespace(client=client, Action=ComputeErrorMap, delivered=delivered)
    action.close()
    executor.shutdown(timeout_sec=2)
    rclpy.try_shutdown(context=context)


def wait(future, timeout=120.0):
    deadline = time.monotonic() + timeout
    while not future.done():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.001)
    return future.result()


def send(server, feedback, tag, **goal):
    def on_feedback(message):
        feedback.append((tag, time.monotonic(), message.feedback))

    future = server.client.send_goal_async(
        server.Action.Goal(**goal), feedback_callback=on_feedback
    )
    handle = wait(future)
    assert handle.accepted
    return handle


def test_feedback_rate_and_result_equal_to_an_independent_map(server, prr):
    from action_msgs.msg import GoalStatus

    from parerr_ros.maps import compute_error_map

    feedback = []
    handle = send(server, feedback, "A", phi=0.1, resolution=0.0007, method="edges")
    outcome = wait(handle.get_result_async())
    assert outcome.status == GoalStatus.STATUS_SUCCEEDED
    result = outcome.result
    running = [(t, f) for _, t, f in feedback if not f.queued]
    times = np.array([t for t, _ in running])
    assert result.computation_time > 1.5, "the map must last a few seconds for this test"
    gaps = np.diff(times)
    print(
        f"feedback: {len(running)} messages over {result.computation_time:.2f} s, "
        f"largest gap {gaps.max() * 1e3:.0f} ms"
    )
    assert gaps.max() <= 0.5  # >= 2 Hz
    fractions = [f.fraction_done for _, f in running]
    assert fractions == sorted(fractions) and fractions[-1] > 0.5
    # The worst-so-far errors never exceed the final maxima and grow to them.
    worst = [f.worst_position_error for _, f in running if not math.isnan(f.worst_position_error)]
    assert worst and max(worst) <= result.max_position_error_value
    # Same grid as an independent map (the offline function, not the node's code path).
    expected = compute_error_map(prr, 0.1, 0.0007, "edges", 21)
    got = np.asarray(result.max_position_error).reshape(expected.max_position_error.shape)
    np.testing.assert_allclose(got, expected.max_position_error, rtol=1e-12, equal_nan=True)
    assert np.array_equal(np.asarray(result.status), expected.status.reshape(-1))
    assert result.width == len(expected.xs) and result.height == len(expected.ys)


def test_cancel_is_honoured_and_goals_run_in_order(server):
    from action_msgs.msg import GoalStatus

    feedback = []
    # A is long on any machine (about 10x the nodes of the 0.0007 m map above, which lasts
    # over 1.5 s): the cancel must reach it while it runs, not after it has finished.
    first = send(server, feedback, "A", phi=0.0, resolution=0.0003, method="edges")
    second = send(server, feedback, "B", phi=0.0, resolution=0.005, method="corners")
    deadline = time.monotonic() + 30.0
    while not (
        any(tag == "A" and not f.queued for tag, _, f in feedback)
        and any(tag == "B" and f.queued for tag, _, f in feedback)
    ):
        assert time.monotonic() < deadline, "A never ran, or B never reported its place"
        time.sleep(0.01)
    queued = [f for tag, _, f in feedback if tag == "B" and f.queued]
    assert queued and queued[-1].goals_ahead == 1
    assert not any(tag == "B" and not f.queued for tag, _, f in feedback), "B ran before A"
    canceled_at = time.monotonic()
    wait(first.cancel_goal_async())
    outcome = wait(first.get_result_async())
    latency = time.monotonic() - canceled_at
    second_started = (
        min(t for tag, t, f in feedback if tag == "B" and not f.queued)
        if any(tag == "B" and not f.queued for tag, _, f in feedback)
        else None
    )
    outcome_b = wait(second.get_result_async())
    print(f"cancel to canceled result: {latency * 1e3:.0f} ms")
    assert outcome.status == GoalStatus.STATUS_CANCELED
    assert outcome.result.message == "canceled"
    assert latency < CANCEL_BOUND
    assert outcome_b.status == GoalStatus.STATUS_SUCCEEDED and outcome_b.result.success
    if second_started is not None:
        print(
            f"next goal's first running feedback {(second_started - canceled_at) * 1e3:.0f} ms "
            "after the cancel"
        )
