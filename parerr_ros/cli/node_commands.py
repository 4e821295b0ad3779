"""``parerr call-map``: ask a running node for an error map and save it.

ROS modules are imported inside the command, so the offline commands start fast without them.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ..accuracy import METHODS

DEFAULT_SERVICE = "/parerr/compute_error_map"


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
        "--service", default=DEFAULT_SERVICE, help=f"service name (default {DEFAULT_SERVICE})"
    )
    call.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the service")
    call.add_argument("--out", type=Path, help="folder for errors.npz and summary.json")
    call.add_argument("--json", action="store_true", help="print the summary as JSON (SI units)")
    call.add_argument("--png", action="store_true", help="also draw OUT/map.png (needs --out)")
    call.add_argument(
        "--robot", help="design the node runs, for the picture's singular loci (default: by name)"
    )

    return {"call-map": cmd_call_map}


def cmd_call_map(args, parser) -> int:
    import rclpy

    from parerr_msgs.srv import ComputeErrorMap

    from ..accuracy import load_design
    from ..ros.conversions import error_map_from_response
    from .output import format_map_summary, print_summary, save_map_outputs

    if args.png and args.out is None:
        parser.error("--png needs --out DIR")
    request = ComputeErrorMap.Request()
    request.phi = args.phi if args.phi is not None else math.radians(args.phi_deg)
    request.resolution = args.resolution
    request.method = args.method
    rclpy.init()
    try:
        node = rclpy.create_node("parerr_call_map")
        client = node.create_client(ComputeErrorMap, args.service)
        if not client.wait_for_service(timeout_sec=args.timeout):
            print(
                f"parerr: service {args.service} not available after {args.timeout} s "
                "(is parerr_node running, same ROS_DOMAIN_ID?)",
                file=sys.stderr,
            )
            return 1
        future = client.call_async(request)
        rclpy.spin_until_future_complete(node, future)
        response = future.result()
    except KeyboardInterrupt:
        return 130
    finally:
        rclpy.try_shutdown()
    if not response.success:
        print(f"parerr: map refused: {response.message}", file=sys.stderr)
        return 1
    error_map = error_map_from_response(response)
    summary = error_map.summary()
    written = []
    if args.out is not None:
        # The design only matters for the picture's loci; the grids come from the node.
        design = load_design(args.robot or response.robot) if args.png else None
        written = save_map_outputs(error_map, summary, design, args.out, args.png)
    print_summary(summary, args.json, format_map_summary(summary), written)
    return 0
