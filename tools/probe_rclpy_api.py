#!/usr/bin/env python3
"""Probe which rclpy APIs this venv's ROS 2 distribution has, and how they behave.

Run it with each distribution's venv (``make probe ROS_DISTRO=jazzy`` / ``kilted``, or
``.venv-<distro>/bin/python tools/probe_rclpy_api.py``); it prints one line per API: ``yes``,
``no`` or what happened. Not part of the test suite (it starts several node processes, about
15 s); ``test/test_compat.py`` tests what ``parerr_ros.ros.compat`` builds on these facts.

The executor probe starts a minimal echo node in a child process (subscribe on one topic,
republish on another) spinning on the executor under test, checks that it answers, then sends
it SIGINT or SIGTERM and checks that it stops (within 5 s, and how: exit code, traceback).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import os
import random
import signal
import subprocess
import sys
import threading
import time

MESSAGES = 50
# "events-spin-once": EventsExecutor driven by `while rclpy.ok(): spin_once(timeout_sec=0.1)`.
EXECUTORS = ("single", "events", "events-spin-once")


def echo_main(executor_kind: str, raw: bool) -> int:
    """Child process: echo std_msgs/String from /probe_in to /probe_out on one executor."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from std_msgs.msg import String

    rclpy.init()
    node = rclpy.create_node("probe_echo")
    publisher = node.create_publisher(String, "/probe_out", 100)
    node.create_subscription(String, "/probe_in", publisher.publish, 100, raw=raw)
    if executor_kind.startswith("events"):
        from rclpy.experimental import EventsExecutor

        executor = EventsExecutor()
    else:
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    print("ready", flush=True)
    try:
        if executor_kind == "events-spin-once":
            while rclpy.ok():
                executor.spin_once(timeout_sec=0.1)
        else:
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        print("stopped by exception", flush=True)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    print("clean exit", flush=True)
    return 0


def probe_executor(executor_kind: str, sig: signal.Signals, raw: bool, verbose=False) -> str:
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from std_msgs.msg import String

    child = subprocess.Popen(
        [sys.executable, __file__, "--echo", executor_kind] + (["--raw"] if raw else []),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("probe_driver", context=context)
    got: list[str] = []
    node.create_subscription(String, "/probe_out", lambda m: got.append(m.data), 100)
    publisher = node.create_publisher(String, "/probe_in", 100)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)

    def spin():
        try:
            executor.spin()
        except ExternalShutdownException:
            pass  # the context is shut down below, before the thread is joined

    # Joined before exit: a spinning thread left at interpreter exit aborts the process
    # ("terminate called without an active exception").
    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and (
            publisher.get_subscription_count() == 0 or node.count_publishers("/probe_out") == 0
        ):
            if child.poll() is not None:
                break
            time.sleep(0.05)
        time.sleep(0.5)
        for k in range(MESSAGES):
            publisher.publish(String(data=f"m{k}"))
            time.sleep(0.002)
        deadline = time.monotonic() + 5
        while len(got) < MESSAGES and time.monotonic() < deadline:
            time.sleep(0.05)
        answered = f"answered {len(got)}/{MESSAGES}"
        child.send_signal(sig)
        try:
            out, err = child.communicate(timeout=5)
            how = f"stopped on {sig.name} (rc {child.returncode}"
            how += ", clean exit" if "clean exit" in out else ""
            how += ", traceback" if "Traceback" in err else ""
            how += ")"
        except subprocess.TimeoutExpired:
            child.kill()
            out, err = child.communicate()
            how = f"did NOT stop on {sig.name} within 5 s (killed)"
            if verbose:
                print(f"--- child stdout:\n{out}--- child stderr:\n{err}---", file=sys.stderr)
        if child.returncode not in (0, None) and "Error" in err and not got:
            how += ": " + err.strip().splitlines()[-1][:120]
        return f"{answered}; {how}"
    finally:
        rclpy.try_shutdown(context=context)
        spinner.join(timeout=5)
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()


def probe_in_process() -> list[tuple[str, str]]:
    import rclpy
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    from rclpy.parameter import Parameter
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    rows = []
    try:
        from rclpy.experimental import EventsExecutor  # noqa: F401

        rows.append(("rclpy.experimental.EventsExecutor importable", "yes"))
    except ImportError as error:
        rows.append(("rclpy.experimental.EventsExecutor importable", f"no ({error})"))

    context = rclpy.Context()
    rclpy.init(context=context, args=["--ros-args", "-p", "i:=3", "-p", "f:=2"])
    try:
        node = rclpy.create_node("probe", context=context)
        for name in ("resolve_service_name", "resolve_topic_name"):
            fn = getattr(node, name, None)
            rows.append(
                (f"Node.{name}", f"yes: '~/x' -> {fn('~/x')}" if fn else "no (not an attribute)")
            )
        descriptor = ParameterDescriptor(
            description="d",
            additional_constraints="c",
            read_only=True,
            integer_range=[IntegerRange(from_value=0, to_value=10, step=1)],
        )
        p = node.declare_parameter("i", 1, descriptor)
        got = node.describe_parameter("i")
        rows.append(
            (
                "declare_parameter(name, default, ParameterDescriptor(...)) + describe_parameter",
                f"yes: override -> {p.value!r}, description {got.description!r}, "
                f"read_only {got.read_only}, integer_range {len(got.integer_range)}",
            )
        )
        try:
            node.set_parameters([Parameter("i", value=4)])
            result = node.set_parameters([Parameter("i", value=4)])[0]
            rows.append(("set_parameters on read_only", f"successful={result.successful}"))
        except Exception as error:  # noqa: BLE001 - report whatever it is
            rows.append(("set_parameters on read_only", f"raises {type(error).__name__}"))
        fdesc = ParameterDescriptor(
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=5.0, step=0.0)]
        )
        try:
            fp = node.declare_parameter("f", 1.0, fdesc)
            rows.append(("float parameter overridden by int '2'", f"accepted: {fp.value!r}"))
        except Exception as error:  # noqa: BLE001
            rows.append(("float parameter overridden by int '2'", f"raises {type(error).__name__}"))
        dyn = ParameterDescriptor(dynamic_typing=True)
        node.declare_parameter("dyn", 1, dyn)
        result = node.set_parameters([Parameter("dyn", value="text")])[0]
        rows.append(("ParameterDescriptor(dynamic_typing=True)", f"successful={result.successful}"))

        publisher = node.create_publisher(String, "/probe_bytes", 10)
        try:
            publisher.publish(serialize_message(String(data="x")))
            rows.append(("Publisher.publish(bytes) (serialized message)", "yes"))
        except Exception as error:  # noqa: BLE001
            rows.append(("Publisher.publish(bytes)", f"raises {type(error).__name__}: {error}"))
        try:
            node.create_subscription(String, "/probe_bytes", lambda m: None, 10, raw=True)
            rows.append(("create_subscription(..., raw=True)", "yes"))
        except TypeError as error:
            rows.append(("create_subscription(..., raw=True)", f"no: {error}"))
        from rclpy.executors import ExternalShutdownException  # noqa: F401

        rows.append(("rclpy.executors.ExternalShutdownException", "yes"))
        rows.append(("Future(executor=...)", "yes" if _future_takes_executor() else "no"))
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    return rows


def _future_takes_executor() -> bool:
    from rclpy.task import Future

    try:
        Future(executor=None)
        return True
    except TypeError:
        return False


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--echo", choices=EXECUTORS, help=argparse.SUPPRESS)
    parser.add_argument("--raw", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--no-processes", action="store_true", help="skip the executor probe")
    args = parser.parse_args()
    if args.echo:
        return echo_main(args.echo, args.raw)

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(101, 200)))
    version = importlib.metadata.version("ros-rclpy")
    print(f"rclpy {version} (ROS_DISTRO={os.environ.get('ROS_DISTRO', '?')}), {sys.executable}")
    for what, result in probe_in_process():
        print(f"  {what}: {result}")
    if args.no_processes:
        return 0
    for kind in EXECUTORS:
        for raw in (False, True):
            for sig in (signal.SIGINT, signal.SIGTERM):
                extra = ", raw=True + publish(bytes)" if raw else ""
                label = f"echo node on {kind} executor{extra}"
                print(f"  {label}, {sig.name}: {probe_executor(kind, sig, raw)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
