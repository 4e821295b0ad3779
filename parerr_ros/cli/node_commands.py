"""``parerr call-map``: ask a running node for an error map and save it.

ROS modules are imported inside the command, so the offline commands start fast without them.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ..accuracy import METHODS

DEFAULT_SERVICE = "/parerr/compute_error_map"
DEFAULT_ACTION = "/parerr/error_map"


def add_commands(commands) -> dict:
    """Add call-map to the ``parerr`` sub-parsers."""
    call = commands.add_parser(
        "call-map", help="call a running node's compute_error_map service and save the map"
    )
    phi = call.add_mutually_exclusive_group(required=True)
    phi.add_argument("--phi-deg", type=float, help="platform orientation [degrees]")
    phi.add_argument("--phi", type=float, help="platform orientation [rad]")
    call.add_argument(
        "--resolution", type=float, default=0.0, help="grid step [m]; 0 = node default"
    )
    call.add_argument(
        "--method",
        choices=("", *METHODS),
        default="",
        help="error method; empty = the node's default",
    )
    call.add_argument(
        "--certify",
        action="store_true",
        help="also ask for the certified bound of the errors over the whole workspace at this "
        "orientation (U >= every pose's local maximum; can take minutes)",
    )
    call.add_argument(
        "--certify-gap",
        type=float,
        default=0.0,
        help="relative gap (U - L) / L the certification aims at; 0 = the node's 0.01",
    )
    call.add_argument(
        "--action",
        default=DEFAULT_ACTION,
        help=f"error-map action name (default {DEFAULT_ACTION}): progress bar, Ctrl-C cancels",
    )
    call.add_argument(
        "--service",
        help=f"call this compute_error_map service instead of the action (e.g. "
        f"{DEFAULT_SERVICE}: no progress, no cancel)",
    )
    call.add_argument(
        "--timeout", type=float, default=10.0, help="seconds to wait for the action or service"
    )
    call.add_argument("--out", type=Path, help="folder for errors.npz and summary.json")
    call.add_argument("--json", action="store_true", help="print the summary as JSON (SI units)")
    call.add_argument("--png", action="store_true", help="also draw OUT/map.png (needs --out)")
    call.add_argument(
        "--robot",
        help="design the node runs (built-in name or YAML file), for the picture's workspace "
        "and singular loci; default: the node's robot parameter, checked before the map is "
        "computed",
    )
    call.add_argument(
        "--force", action="store_true", help="replace files that exist in --out (default: refuse)"
    )

    return {"call-map": cmd_call_map}


def cmd_call_map(args, parser) -> int:
    import rclpy
    from action_msgs.msg import GoalStatus
    from rclpy.signals import SignalHandlerOptions

    from parerr_msgs.srv import ComputeErrorMap

    from ..ros.conversions import error_map_from_response
    from .map_goal import CtrlC, GoalInterruptedError, run_map_goal, spin_until, wait_available
    from .output import (
        check_new_outputs,
        format_map_summary,
        load_design_warned,
        map_output_paths,
        print_summary,
        save_map_outputs,
    )
    from .progress import ProgressBar

    if args.png and args.out is None:
        parser.error("--png needs --out DIR")
    if args.out is not None:
        check_new_outputs(map_output_paths(args.out, args.png), args.force)
    # The design only matters for the picture (workspace, loci); the grids come from the node.
    design = load_design_warned(args.robot) if args.png and args.robot else None
    request = ComputeErrorMap.Request()
    request.phi = args.phi if args.phi is not None else math.radians(args.phi_deg)
    request.resolution = args.resolution
    request.method = args.method
    request.certify = args.certify
    request.certify_gap = args.certify_gap
    # No rclpy signal handlers: the context stays up after a Ctrl-C, so the goal can be
    # canceled before exiting; the Ctrl-C is raised between two spins (map_goal's doc).
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    name = args.service or args.action
    with CtrlC() as ctrl_c:
        try:
            node = rclpy.create_node("parerr_call_map")
            if args.service:
                client = node.create_client(ComputeErrorMap, args.service)
                ready = client.wait_for_service
            else:
                from rclpy.action import ActionClient

                from parerr_msgs.action import ComputeErrorMap as MapAction

                ready = ActionClient(node, MapAction, args.action).wait_for_server
            available = wait_available(
                lambda seconds: ready(timeout_sec=seconds), args.timeout, ctrl_c
            )
            if not available:
                kind = "service" if args.service else "action"
                print(
                    f"parerr: {kind} {name} not available after {args.timeout} s (is "
                    "parerr_node running, same ROS_DOMAIN_ID?)",
                    file=sys.stderr,
                )
                return 1
            if args.png and design is None:  # before the map is computed, not after
                design = _node_design(node, name, args.timeout, load_design_warned, ctrl_c)
                if design is None:
                    return 2
            if args.service:
                future = client.call_async(request)
                spin_until(node, future, None, ctrl_c)
                response = future.result()
            else:
                goal = MapAction.Goal(
                    phi=request.phi,
                    resolution=request.resolution,
                    method=request.method,
                    certify=request.certify,
                    certify_gap=request.certify_gap,
                )
                with ProgressBar("error map") as bar:
                    status, response = run_map_goal(
                        node, args.action, goal, args.timeout, bar, ctrl_c
                    )
                if response is None:
                    print(f"parerr: map goal rejected by {args.action}", file=sys.stderr)
                    return 1
                if status == GoalStatus.STATUS_CANCELED:
                    print("parerr: map goal canceled by the node", file=sys.stderr)
                    return 1
        except GoalInterruptedError as interrupted:
            state = "canceled" if interrupted.canceled else "cancel not confirmed"
            print(f"parerr: interrupted; map goal {state}", file=sys.stderr)
            return 130
        except KeyboardInterrupt:
            return 130
        finally:
            rclpy.try_shutdown()
    if not response.success:
        print(f"parerr: map refused: {response.message}", file=sys.stderr)
        return 1
    error_map = error_map_from_response(response)
    summary = error_map.summary()
    text = format_map_summary(summary)
    if args.certify:
        summary["certified"] = _certified(response)
        text += "\n" + _certified_text(summary["certified"])
    written = []
    if args.out is not None:
        written = save_map_outputs(error_map, summary, design, args.out, args.png, args.force)
    print_summary(summary, args.json, text, written)
    return 0


def _certified(response) -> dict:
    """The certification fields of a map response (SI units; None for NaN)."""

    def value(number: float):
        return number if math.isfinite(number) else None

    return {
        "position_error": {
            "lower": value(response.certified_position_lower),
            "upper": value(response.certified_position_upper),
        },
        "orientation_error": {
            "lower": value(response.certified_orientation_lower),
            "upper": value(response.certified_orientation_upper),
        },
        "flagged_area_fraction": value(response.certified_flagged_fraction),
        "status": response.certify_status,
    }


def _certified_text(certified: dict) -> str:
    """Human lines for :func:`_certified` (µm, degrees)."""
    from ..accuracy import units

    def span(part: dict, convert, digits: int) -> str:
        low, up = part["lower"], part["upper"]
        if up is None:
            return "no bound"
        low_text = f"{convert(low):.{digits}f}" if low is not None else "?"
        return f"{low_text} <= max <= {convert(up):.{digits}f}"

    fraction = certified["flagged_area_fraction"]
    return (
        f"  certified over the workspace: position [µm] "
        f"{span(certified['position_error'], units.micrometres, 3)}; orientation [deg] "
        f"{span(certified['orientation_error'], units.degrees, 6)}; flagged area "
        + (f"{fraction:.2%}" if fraction is not None else "?")
        + f" ({certified['status']})"
    )


def _node_design(node, service: str, timeout: float, load, ctrl_c=None):
    """The design named by the ``robot`` parameter of the node that offers ``service``,
    loaded here; None (with one line on stderr saying to pass --robot) if it cannot be."""
    from rcl_interfaces.srv import GetParameters

    from ..accuracy import DesignError
    from .map_goal import spin_until, wait_available

    owner = service.rsplit("/", 1)[0] or "/"
    client = node.create_client(GetParameters, f"{owner}/get_parameters")
    value = None

    def ready(seconds):
        return client.wait_for_service(timeout_sec=seconds)

    if wait_available(ready, timeout, ctrl_c):
        future = client.call_async(GetParameters.Request(names=["robot"]))
        spin_until(node, future, timeout, ctrl_c)
        if future.done() and future.result() is not None and future.result().values:
            value = future.result().values[0].string_value or None
    if value is None:
        print(
            f"parerr: --png: could not read the robot parameter of {owner}; "
            "pass --robot NAME_OR_FILE (the design the node runs)",
            file=sys.stderr,
        )
        return None
    try:
        return load(value)
    except DesignError as error:
        print(
            f"parerr: --png: the node's design {value!r} cannot be loaded here "
            f"({error.one_line()}); pass --robot FILE (the design the node runs)",
            file=sys.stderr,
        )
        return None
