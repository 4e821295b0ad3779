"""The columnar batch reply: every column equals an independent per-pose computation.

The reference is :class:`SinglePoseEvaluator` (the node's one-pose path) called pose by pose,
not the batch code's own output; the node test checks the same through
``~/compute_pose_errors`` of a running node.
"""

import math
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from support import call_answered

from parerr_ros.accuracy import SinglePoseEvaluator, Status
from parerr_ros.ros.worker_jobs import batch_in_worker

COLUMNS_3 = ("nominal_joints", "position_worst_joint_errors", "orientation_worst_joint_errors")


def batch_poses() -> np.ndarray:
    """OK poses inside the 3-PRR triangle, then unreachable and NaN poses."""
    rng = np.random.default_rng(7)
    inside = np.column_stack(
        [rng.uniform(-0.08, 0.08, 40), rng.uniform(-0.08, 0.08, 40), rng.uniform(-0.1, 0.1, 40)]
    )
    return np.vstack([inside, [[0.45, 0.45, 0.0], [math.nan, 0.0, 0.0], [0.0, 0.0, math.inf]]])


def expected_columns(design, poses: np.ndarray, method: str) -> dict[str, np.ndarray]:
    """The columns built pose by pose from the single-pose evaluator."""
    evaluator = SinglePoseEvaluator(design, method, 21)
    results = [evaluator.evaluate(*pose) for pose in poses]
    return {
        "max_position_error": np.array([r.max_position_error for r in results]),
        "max_orientation_error": np.array([r.max_orientation_error for r in results]),
        "status": np.array([int(r.status) for r in results]),
        "position_method": np.array([int(r.position_method) for r in results]),
        "orientation_method": np.array([int(r.orientation_method) for r in results]),
        "min_singularity_measure": np.array([r.min_singularity_measure for r in results]),
        **{name: np.array([getattr(r, name) for r in results]).reshape(-1) for name in COLUMNS_3},
        "details": {i: r.status_detail for i, r in enumerate(results) if r.status_detail},
    }


def assert_columns_equal(fields, expected, poses) -> None:
    for name in ("x", "y", "phi"):
        got = np.asarray(fields[name])
        column = poses[:, ("x", "y", "phi").index(name)]
        assert np.array_equal(got, column, equal_nan=True), name
    for name, want in expected.items():
        if name == "details":
            continue
        got = np.asarray(fields[name], dtype=float)
        np.testing.assert_allclose(got, want.astype(float), rtol=1e-9, atol=0, err_msg=name)
    details = dict(zip(np.asarray(fields["detail_poses"]).tolist(), fields["details"], strict=True))
    assert details == expected["details"]


@pytest.mark.slow
@pytest.mark.parametrize("method", ["corners", "auto"])
def test_batch_columns_equal_single_pose_results(prr, method):
    poses = batch_poses()
    columns = batch_in_worker(prr, poses, method, 21)
    expected = expected_columns(prr, poses, method)
    assert columns.n_poses == len(poses)
    assert set(expected["status"][-3:]) == {Status.UNREACHABLE, Status.INVALID}
    assert (expected["status"][:40] == Status.OK).sum() > 30  # the test covers OK poses
    assert_columns_equal(columns.fields, expected, poses)


@pytest.mark.process
def test_node_batch_reply_is_columnar_and_matches_single_poses(tmp_path, prr):
    import rclpy

    from parerr_msgs.srv import ComputePoseErrors

    poses = batch_poses()
    process = subprocess.Popen(
        [str(Path(sys.executable).parent / "parerr_node"), "--ros-args", "-p", "method:=auto"]
    )
    rclpy.init()
    try:
        node = rclpy.create_node("batch_columnar_test")
        client = node.create_client(ComputePoseErrors, "/parerr/compute_pose_errors")
        assert client.wait_for_service(timeout_sec=60)

        def done(future, seconds):
            rclpy.spin_until_future_complete(node, future, timeout_sec=seconds)
            return future.done()

        small = ComputePoseErrors.Request(x=[0.0], y=[0.0], phi=[0.0])
        assert call_answered(client, small, done).success  # matched: see its doc
        request = ComputePoseErrors.Request(method="auto")
        request.x.frombytes(poses[:, 0].tobytes())
        request.y.frombytes(poses[:, 1].tobytes())
        request.phi.frombytes(poses[:, 2].tobytes())
        future = client.call_async(request)
        rclpy.spin_until_future_complete(node, future, timeout_sec=120)
        response = future.result()
        assert response.success, response.message
        fields = {
            name: getattr(response, name)
            for name in ComputePoseErrors.Response.get_fields_and_field_types()
        }
        assert_columns_equal(fields, expected_columns(prr, poses, "auto"), poses)
        assert response.method == "auto"
        # Too many poses: refused with the field and the limit named, no reply arrays.
        big = ComputePoseErrors.Request()
        big.x.frombytes(np.zeros(1_000_001).tobytes())
        big.y.frombytes(np.zeros(1_000_001).tobytes())
        big.phi.frombytes(np.zeros(1_000_001).tobytes())
        future = client.call_async(big)
        rclpy.spin_until_future_complete(node, future, timeout_sec=120)
        assert not future.result().success
        assert "1000001 poses" in future.result().message
        assert len(future.result().x) == 0
    finally:
        process.send_signal(signal.SIGINT)
        process.wait(timeout=60)
        rclpy.try_shutdown()
    assert process.returncode == 0
