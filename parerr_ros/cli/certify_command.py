"""``parerr certify``: the certified worst case of the local maximum errors over a region.

Exit codes: 0 when the relative gap is reached on both errors with no flagged cell; 1 otherwise
(the answer is still printed); 2 for bad input.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from .arguments import add_force_option
from .output import check_new_outputs, load_design_warned, new_outputs
from .progress import ProgressBar


def add_commands(commands) -> dict:
    """Add ``certify`` to the ``parerr`` sub-parsers."""
    parser = commands.add_parser(
        "certify",
        help="certified lower and upper bounds of the worst local maximum errors over a region",
        description="Bound, over every nominal pose of a region, every orientation of a range "
        "and every joint-error vector of the input-error box, the local maximum position and "
        "orientation errors: a lower bound L attained at a pose and joint errors (the exact "
        "method), and an upper bound U that holds for the model (interval arithmetic with "
        "outward rounding and Krawczyk's test; docs/certified-bound.md). Cells are refined "
        "until (U - L) / L <= GAP; cells where no bound can be made (Type 1 or Type 2 "
        "singularity, unreachable pose, joint limits crossed, assembly mode not provable) are "
        "flagged with their reason and area, and U covers the rest. Exit 0: gap reached, "
        "nothing flagged; 1: otherwise (answer printed); 2: bad input.",
    )
    parser.add_argument(
        "--robot",
        default="paper-3prr",
        help="built-in design name or YAML file (default paper-3prr)",
    )
    phi = parser.add_mutually_exclusive_group()
    phi.add_argument("--phi-deg", type=float, metavar="A", help="one orientation [degrees]")
    phi.add_argument(
        "--phi-range-deg",
        type=float,
        nargs=2,
        metavar=("A", "B"),
        help="orientation range [degrees] (default: the design's orientations, lowest to highest)",
    )
    parser.add_argument(
        "--region",
        type=Path,
        metavar="FILE",
        help="YAML file with a `workspace` entry in the design schema (disk, polygon, "
        "rectangle; m); default: the design's workspace",
    )
    parser.add_argument(
        "--gap", type=float, default=0.01, help="relative gap (U - L) / L to reach (default 0.01)"
    )
    parser.add_argument(
        "--max-seconds",
        type=float,
        default=600.0,
        help="time budget [s] (default 600); past it the bounds so far are printed, exit 1",
    )
    parser.add_argument("--json", action="store_true", help="print the answer as JSON (SI units)")
    parser.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="write DIR/certify.json and DIR/certify.png (cells coloured by their upper bound, "
        "flagged cells black)",
    )
    add_force_option(parser)
    return {"certify": cmd_certify}


def cmd_certify(args, parser) -> int:
    from ..accuracy import units
    from ..accuracy.design import load_region
    from ..maps.certify import certify

    if not (args.gap > 0.0 and math.isfinite(args.gap)):
        parser.error(f"--gap must be a positive number (got {args.gap})")
    if not (args.max_seconds > 0.0):
        parser.error("--max-seconds must be positive")
    design = load_design_warned(args.robot)
    region = load_region(args.region) if args.region is not None else design.workspace
    if args.phi_deg is not None:
        phi_range = (math.radians(args.phi_deg),) * 2
    elif args.phi_range_deg is not None:
        low, high = sorted(args.phi_range_deg)
        phi_range = (math.radians(low), math.radians(high))
    else:
        phi_range = (min(design.orientations), max(design.orientations))
    outputs = [args.out / "certify.json", args.out / "certify.png"] if args.out else []
    check_new_outputs(outputs, args.force)

    bar = ProgressBar(f"certify {design.name}")
    bound = certify(
        design,
        region,
        phi_range,
        gap=args.gap,
        max_seconds=args.max_seconds,
        progress=lambda fraction, _text: bar(int(fraction * 1000), 1000),
    )
    bar(1000, 1000)
    summary = {
        "robot": design.name,
        "region": region.describe(),
        "phi_range": list(phi_range),
        **bound.summary(),
    }
    if outputs:
        from ..plots.certify import save_certify_png

        with new_outputs(outputs, args.force) as (json_path, png_path):
            json_path.write_text(json.dumps(summary, indent=2) + "\n")
            save_certify_png(bound, region, design.name, png_path)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(_text(design.name, region.describe(), phi_range, bound, units))
        if outputs:
            print("wrote " + ", ".join(str(path) for path in outputs))
    return 0 if bound.reached else 1


def _text(name, region, phi_range, bound, units) -> str:
    def line(label, lower, upper, convert, unit, digits):
        gap = bound.relative_gap(lower.value, upper)
        where = ""
        if lower.pose is not None:
            x, y, phi = lower.pose
            where = f"  (L at x = {x:.6g} m, y = {y:.6g} m, phi = {units.degrees(phi):.6g} deg)"
        return (
            f"  {label}: L = {convert(lower.value):.{digits}f} {unit}, "
            f"U = {convert(upper):.{digits}f} {unit}, gap {gap:.3%}{where}"
        )

    low, high = (units.degrees(v) for v in phi_range)
    lines = [
        f"{name} over {region}, phi {low:.6g} to {high:.6g} deg "
        f"({bound.seconds:.1f} s, {bound.items} cell bounds):",
        line(
            "max position error   ",
            bound.position_lower,
            bound.position_upper,
            units.micrometres,
            "µm",
            4,
        ),
        line(
            "max orientation error",
            bound.orientation_lower,
            bound.orientation_upper,
            units.degrees,
            "deg",
            6,
        ),
        f"  cells: {bound.certified_cells} certified, {bound.flagged_cells} flagged "
        f"({bound.flagged_fraction:.3%} of the region)",
    ]
    for reason, entry in bound.flagged_reasons.items():
        lines.append(f"    {reason}: {entry['cells']} cells, {entry['area_fraction']:.3%}")
    gap_reached = max(bound.position_gap, bound.orientation_gap) <= bound.gap
    verdict = "gap reached" if gap_reached else "gap NOT reached"
    if bound.flagged_cells:
        verdict += f", {bound.flagged_cells} cells flagged (not bounded)"
    if not bound.complete:
        verdict += " (stopped by the time or work budget)"
    lines.append(f"  {verdict} (target {bound.gap:.2%})")
    return "\n".join(lines)
