"""Command-line options shared by several ``parerr`` commands."""

from __future__ import annotations

import argparse
import math

from ..accuracy import METHODS

DEFAULT_MAP_STEP = 0.005  # m


def add_robot_options(parser: argparse.ArgumentParser) -> None:
    """``--robot``, ``--method`` and ``--edge-points``."""
    parser.add_argument(
        "--robot",
        default="paper-3prr",
        help="built-in design name or YAML file (default paper-3prr)",
    )
    parser.add_argument(
        "--method",
        choices=METHODS,
        default=None,
        help="error method (default: the design's, normally auto)",
    )
    parser.add_argument(
        "--edge-points",
        type=int,
        default=None,
        help="points per box edge incl. corners (default 21)",
    )


def add_phi_options(parser: argparse.ArgumentParser, required: bool) -> None:
    """``--phi-deg`` [degrees] or ``--phi`` [rad], mutually exclusive."""
    group = parser.add_mutually_exclusive_group(required=required)
    group.add_argument("--phi-deg", type=float, help="platform orientation [degrees]")
    group.add_argument("--phi", type=float, help="platform orientation [rad]")


def phi_of(args: argparse.Namespace) -> float | None:
    """The orientation given by ``--phi`` or ``--phi-deg``, in rad (None if neither)."""
    if args.phi is not None:
        return args.phi
    return math.radians(args.phi_deg) if args.phi_deg is not None else None


def add_force_option(parser: argparse.ArgumentParser) -> None:
    """``--force``: the one way to let a command replace files that exist."""
    parser.add_argument(
        "--force",
        action="store_true",
        help="replace output files that already exist (default: refuse, before any work)",
    )
