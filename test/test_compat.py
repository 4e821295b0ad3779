"""parerr_ros.ros.compat on the distribution of this venv (make test ROS_DISTRO=jazzy / kilted).

Each claim the module makes about the installed rclpy is checked against the real thing here, so
running the suite on both distributions checks the table in the README.
"""

import importlib.metadata
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest
import rclpy
from rcl_interfaces.srv import GetParameters
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from parerr_ros.ros import compat

needs_events = pytest.mark.skipif(
    not compat.events_executor_available(), reason="no rclpy.experimental.EventsExecutor"
)


@pytest.fixture
def context():
    context = rclpy.Context()
    rclpy.init(context=context)
    yield context
    rclpy.try_shutdown(context=context)


def test_rclpy_major_version_is_the_installed_one():
    try:
        wheel = importlib.metadata.version("ros-rclpy")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("rclpy not installed from the PyPI wheels")
    assert compat.rclpy_major_version() == int(wheel.split(".")[0])
    assert compat.rclpy_major_version() in (7, 9)  # the two distributions with pins


def test_create_executor_kinds(context):
    assert isinstance(compat.create_executor("single", context=context), SingleThreadedExecutor)
    assert not compat.is_events_executor(compat.create_executor("single", context=context))
    with pytest.raises(ValueError, match="executor kind"):
        compat.create_executor("multi", context=context)
    if compat.events_executor_available():
        assert compat.is_events_executor(compat.create_executor("events", context=context))
    else:
        with pytest.raises(RuntimeError):
            compat.create_executor("events", context=context)


@pytest.mark.parametrize("kind", ["single", pytest.param("events", marks=needs_events)])
def test_spin_echoes_raw_and_stops_at_shutdown(context, kind):
    """Raw subscription republished as serialized bytes, a timer, then shutdown ends spin."""
    node = rclpy.create_node(f"echo_{kind}", context=context)
    out = node.create_publisher(String, "/compat_out", 100)
    node.create_subscription(String, "/compat_in", out.publish, 100, raw=True)
    got: list[str] = []
    node.create_subscription(String, "/compat_out", lambda m: got.append(m.data), 100)
    source = node.create_publisher(String, "/compat_in", 100)
    sent = iter(range(20))

    def tick():
        k = next(sent, None)
        if k is not None:
            source.publish(serialize_message(String(data=f"m{k}")))
        elif len(got) == 20:
            context.shutdown()

    node.create_timer(0.01, tick)
    executor = compat.create_executor(kind, context=context)
    executor.add_node(node)
    ended: list[str] = []

    def run():
        try:
            compat.spin(executor, context=context)
            ended.append("returned")
        except ExternalShutdownException:
            ended.append("ExternalShutdownException")

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(timeout=15)
    assert not thread.is_alive(), f"spin did not stop at shutdown (echoed {len(got)}/20)"
    assert got == [f"m{k}" for k in range(20)]
    assert ended
    node.destroy_node()


@needs_events
def test_events_executor_coroutine_callbacks_as_claimed(context):
    """A coroutine service awaiting a Future completed from another thread (the node's map
    service does this): answered on Kilted's EventsExecutor, refused on Jazzy's."""
    node = rclpy.create_node("coroutines", context=context)

    async def serve(request, response):
        done = rclpy.task.Future(executor=node.executor)
        threading.Timer(0.05, done.set_result, args=(None,)).start()
        await done
        return response

    coroutines = []

    def on_request(request, response):  # the executors look at what the callback returns
        coroutines.append(serve(request, response))
        return coroutines[-1]

    node.create_service(GetParameters, "/compat_coroutine", on_request)
    client = node.create_client(GetParameters, "/compat_coroutine")
    executor = compat.create_executor("events", context=context)
    executor.add_node(node)
    future = client.call_async(GetParameters.Request())
    errors = []
    deadline = time.monotonic() + 5
    while not future.done() and time.monotonic() < deadline:
        try:
            executor.spin_once(timeout_sec=0.05)
        except TypeError as error:  # Jazzy: the coroutine object handed to send_response
            errors.append(error)
            break
    for coroutine in coroutines:
        coroutine.close()  # Jazzy never awaited it: no "never awaited" warning at exit
    assert future.done() == compat.events_executor_runs_coroutines(), errors
    node.destroy_node()


SIGNAL_CHILD = textwrap.dedent(
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from std_msgs.msg import String
    from parerr_ros.ros import compat

    rclpy.init()
    node = rclpy.create_node("compat_signal")
    out = node.create_publisher(String, "/compat_signal_out", 10)
    node.create_subscription(String, "/compat_signal_in", out.publish, 10, raw=True)
    executor = compat.create_executor("events")
    executor.add_node(node)
    print("ready", flush=True)
    try:
        compat.spin(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    print("clean exit", flush=True)
    """
)


@needs_events
@pytest.mark.process
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_events_executor_spin_stops_on_signal(sig):
    child = subprocess.Popen(
        [sys.executable, "-c", SIGNAL_CHILD], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    try:
        assert child.stdout.readline().strip() == b"ready"
        time.sleep(0.3)
        child.send_signal(sig)
        out, err = child.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        child.kill()
        raise AssertionError(f"EventsExecutor loop did not stop on {sig.name}") from None
    assert child.returncode == 0, err.decode()
    assert b"clean exit" in out
    assert b"Traceback" not in err, err.decode()
