"""Work limits of the node's requests: an exhaustive map or batch beyond MAX_EXHAUSTIVE_POSES
is refused up front (it would hold the only worker for hours), an orientation of 1e308 is not
an angle."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

pytest.importorskip("rclpy")

from parerr_ros.accuracy import load_design  # noqa: E402
from parerr_ros.accuracy.workspace import grid_shape  # noqa: E402
from parerr_ros.ros import batch_server, services  # noqa: E402
from parerr_ros.ros.worker_jobs import MAX_EXHAUSTIVE_POSES  # noqa: E402


@pytest.fixture(scope="module")
def settings():
    return SimpleNamespace(design=load_design("paper-3prr"), edge_points=21, method="auto")


def _map_request(phi=0.0, resolution=0.005):
    return SimpleNamespace(phi=phi, resolution=resolution, certify=False, certify_gap=0.0)


def test_an_exhaustive_map_beyond_the_limit_is_refused(settings):
    step = 0.005
    height, width = grid_shape(settings.design.workspace, step)
    assert height * width > MAX_EXHAUSTIVE_POSES  # the default map is too large
    problems = services.map_request_problems(_map_request(), settings, "exhaustive", step)
    assert any("exhaustive" in p and str(MAX_EXHAUSTIVE_POSES) in p for p in problems)
    assert services.map_request_problems(_map_request(), settings, "auto", step) == []
    coarse = 0.02  # few enough nodes
    assert (
        grid_shape(settings.design.workspace, coarse)[0]
        * grid_shape(settings.design.workspace, coarse)[1]
        <= MAX_EXHAUSTIVE_POSES
    )
    assert services.map_request_problems(_map_request(), settings, "exhaustive", coarse) == []


def test_an_exhaustive_batch_beyond_the_limit_is_refused(settings):
    many = MAX_EXHAUSTIVE_POSES + 1
    request = SimpleNamespace(x=[0.0] * many, y=[0.0] * many, phi=[0.0] * many)
    problems = batch_server.batch_request_problems(request, settings, "exhaustive")
    assert any("exhaustive" in p for p in problems)
    assert batch_server.batch_request_problems(request, settings, "corners") == []


@pytest.mark.parametrize("phi", [1e308, float("nan"), float("inf")])
def test_a_map_orientation_that_is_no_angle_is_refused(settings, phi):
    problems = services.map_request_problems(_map_request(phi=phi), settings, "auto", 0.005)
    assert any(p.startswith("phi") for p in problems)
