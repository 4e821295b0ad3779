"""The node's two services: error maps and pose batches, both computed in the worker process.

Each service callback is a coroutine: it checks the request, hands the work to the
:class:`~.workers.ComputeWorker` and awaits it without holding the executor, so the pose stream
goes on being answered meanwhile. What is heavy about a reply (the grids, the map images) is
built in the worker too, as flat arrays the executor thread only copies.
"""

from __future__ import annotations

import array
import math
from dataclasses import dataclass

import numpy as np
from rclpy.task import Future
from sensor_msgs.msg import Image
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from ..accuracy import RobotDesign, local_max_errors, resolve_method
from ..accuracy.workspace import grid_shape
from ..maps import ErrorMap, compute_error_map
from . import conversions

#: A map request with more grid nodes than this is refused (memory and time).
MAX_MAP_NODES = 4_000_000
#: Finest map step accepted [m]; a finer one is refused (the grid would be absurd or empty).
MIN_MAP_RESOLUTION = 1e-5
#: Queue depth of both services: requests wait there only until the executor takes them.
SERVICE_QUEUE_DEPTH = 100
#: Requests that may wait for (or run in) the worker; one more is refused with a message.
MAX_WAITING_JOBS = 32
#: A batch with more poses than this is refused: its reply is one message per pose, which
#: rclpy converts on the executor thread (about 10 µs per pose).
MAX_BATCH_POSES = 20_000


class WorkerBusyError(RuntimeError):
    """Too many requests already wait for the worker."""


@dataclass
class MapReply:
    """A map and its two colour images (rgb8 rows, north up), built in the worker."""

    error_map: ErrorMap
    images: dict[str, tuple[int, int, bytes]]  # name -> (height, width, rgb8 bytes)


def map_in_worker(design: RobotDesign, phi: float, step: float, method: str, edge_points: int):
    """Worker-side: the error map and its images (runs in the worker process)."""
    from ..plots import colour_image

    error_map = compute_error_map(design, phi, step, method, edge_points)
    images = {}
    for name, grid, cmap in (
        ("position", error_map.max_position_error, "viridis"),
        ("orientation", error_map.max_orientation_error, "magma"),
    ):
        pixels = colour_image(grid, cmap)
        images[name] = (pixels.shape[0], pixels.shape[1], pixels.tobytes())
    return MapReply(error_map, images)


def batch_in_worker(design: RobotDesign, poses: np.ndarray, method: str, edge_points: int):
    """Worker-side: the core's result for a batch of poses."""
    return local_max_errors(design, poses, method, edge_points)


async def await_worker(executor, concurrent_future):
    """Await a ``concurrent.futures.Future`` inside an rclpy coroutine, executor left free."""
    finished = Future(executor=executor)
    # Setting the result from the worker's thread schedules the done callback, which wakes
    # the executor.
    finished.add_done_callback(lambda _: None)

    def forward(done) -> None:
        error = done.exception()
        if error is not None:
            finished.set_exception(error)
        else:
            finished.set_result(done.result())

    concurrent_future.add_done_callback(forward)
    return await finished


def map_request_problems(request, settings, method: str, step: float) -> list[str]:
    """Why a map request is refused (empty when it is accepted)."""
    problems = []
    try:
        resolve_method(settings.design, method, settings.edge_points)
    except ValueError as error:
        problems.append(f"method: {error}")
    if not math.isfinite(request.phi):
        problems.append(f"phi must be finite (got {request.phi})")
    if not (math.isfinite(step) and step >= MIN_MAP_RESOLUTION):
        problems.append(
            f"resolution must be >= {MIN_MAP_RESOLUTION} m, or 0 for the default "
            f"(got {request.resolution})"
        )
    else:
        height, width = grid_shape(settings.design.workspace, step)
        if height * width > MAX_MAP_NODES:
            problems.append(
                f"resolution {step} m gives {height * width} grid nodes, more than "
                f"{MAX_MAP_NODES}; use a coarser resolution"
            )
        elif not (height > 1 and width > 1):
            problems.append(f"resolution {step} m is coarser than the workspace")
    return problems


def batch_request_problems(request, settings, method: str) -> list[str]:
    """Why a batch request is refused (empty when it is accepted)."""
    problems = []
    lengths = {len(request.x), len(request.y), len(request.phi)}
    if len(lengths) != 1:
        problems.append(f"x, y and phi must have the same length (got {sorted(lengths)})")
    elif len(request.x) > MAX_BATCH_POSES:
        problems.append(
            f"{len(request.x)} poses in one call, more than {MAX_BATCH_POSES}; split the batch"
        )
    try:
        resolve_method(settings.design, method, settings.edge_points)
    except ValueError as error:
        problems.append(f"method: {error}")
    return problems


def map_messages(reply: MapReply, stamp, frame_id: str) -> dict[str, tuple]:
    """The latched map topics' messages: name -> (Image, Float64MultiArray)."""
    grids = {
        "position": (reply.error_map.max_position_error, "m"),
        "orientation": (reply.error_map.max_orientation_error, "rad"),
    }
    messages = {}
    for name, (grid, unit) in grids.items():
        height, width, pixels = reply.images[name]
        image = Image(height=height, width=width, encoding="rgb8", step=3 * width)
        image.header.stamp = stamp
        image.header.frame_id = frame_id
        image.data = array.array("B", pixels)  # array.array: copied, not checked per element
        raw = Float64MultiArray()
        raw.layout.dim = [
            MultiArrayDimension(label="rows: y [m] upward", size=grid.shape[0], stride=grid.size),
            MultiArrayDimension(
                label=f"columns: x [m]; values [{unit}]", size=grid.shape[1], stride=grid.shape[1]
            ),
        ]
        raw.data = conversions.float_array(grid)
        messages[name] = (image, raw)
    return messages
