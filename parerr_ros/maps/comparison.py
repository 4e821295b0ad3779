"""Compare the classic indices with the exact local maxima: a JSON summary, findings, text.

Relative errors are (first-order - exact) / exact; correlations are Spearman's rho over the
poses that could be analysed. Input: an :class:`.indices.IndexMap`. numpy/scipy only.
"""

from __future__ import annotations

import math

import numpy as np

from parerr_ros.accuracy.units import (
    degrees,
    degrees_text,
    joint_bounds_text,
    micrometres,
    micrometres_text,
    millimetres,
    millimetres_text,
)

from .error_map import OUTSIDE
from .indices import IndexMap


def spearman(a: np.ndarray, b: np.ndarray) -> float | None:
    """Spearman rank correlation over the finite pairs; None if undefined (constant/too few)."""
    from scipy.stats import spearmanr

    a, b = np.ravel(a), np.ravel(b)
    keep = np.isfinite(a) & np.isfinite(b)
    if keep.sum() < 3 or np.ptp(a[keep]) == 0.0 or np.ptp(b[keep]) == 0.0:
        return None
    return float(spearmanr(a[keep], b[keep]).statistic)


def _location(imap: IndexMap, flat_index: int) -> dict:
    row, col = np.unravel_index(flat_index, imap.status.shape)
    return {"x": float(imap.xs[col]), "y": float(imap.ys[row])}


def _relative_stats(imap: IndexMap, relative: np.ndarray) -> dict:
    finite = np.isfinite(relative)
    if not finite.any():
        return {"n": 0}
    values = relative[finite]
    low = int(np.nanargmin(np.where(finite, relative, np.inf)))
    high = int(np.nanargmax(np.where(finite, relative, -np.inf)))
    magnitude = np.abs(values)
    return {
        "n": int(values.size),
        "min": float(relative.flat[low]),
        "min_at": _location(imap, low),
        "max": float(relative.flat[high]),
        "max_at": _location(imap, high),
        "median_abs": float(np.median(magnitude)),
        "fraction_under": float(np.mean(values < 0.0)),
        "fraction_abs_above_1pct": float(np.mean(magnitude > 0.01)),
        "fraction_abs_above_10pct": float(np.mean(magnitude > 0.10)),
    }


def _range(values: np.ndarray) -> dict:
    finite = values[np.isfinite(values)]
    if not finite.size:
        return {"min": None, "max": None}
    return {"min": float(finite.min()), "max": float(finite.max())}


def compare_summary(imap: IndexMap) -> dict:
    """JSON-ready comparison of the classic indices with the exact maxima (SI units).

    Relative errors are (first-order - exact) / exact: negative means eq. 1 under-estimates
    the true worst case. Correlations are Spearman's rho over the OK nodes.
    """
    ok = imap.ok & np.isfinite(imap.dexterity)
    exact_pos = np.where(ok, imap.max_position_error, np.nan)
    exact_ori = np.where(ok, imap.max_orientation_error, np.nan)
    dexterity = np.where(ok, imap.dexterity, np.nan)
    summary = {
        "robot": imap.robot,
        "phi": imap.phi,
        "eps": imap.eps.tolist(),
        "joint_units": list(imap.joint_units),
        "resolution": float(imap.xs[1] - imap.xs[0]) if len(imap.xs) > 1 else None,
        "n_poses": int((imap.status != OUTSIDE).sum()),
        "n_ok": int(ok.sum()),
        "characteristic_length": imap.characteristic_length,
        "exact_position_error": _range(exact_pos),
        "exact_orientation_error": _range(exact_ori),
        "first_order_position": _range(np.where(ok, imap.first_order_position, np.nan)),
        "first_order_orientation": _range(np.where(ok, imap.first_order_orientation, np.nan)),
        "dexterity": _range(dexterity),
        "condition": _range(np.where(ok, imap.condition, np.nan)),
        "condition_position": _range(np.where(ok, imap.condition_position, np.nan)),
        "relative_error_position": _relative_stats(
            imap, np.where(ok, imap.relative_position_error, np.nan)
        ),
        "relative_error_orientation": _relative_stats(
            imap, np.where(ok, imap.relative_orientation_error, np.nan)
        ),
        "spearman": {
            "dexterity_vs_exact_position": spearman(dexterity, exact_pos),
            "dexterity_vs_exact_orientation": spearman(dexterity, exact_ori),
            "condition_position_vs_exact_position": spearman(
                np.where(ok, imap.condition_position, np.nan), exact_pos
            ),
            "first_order_vs_exact_position": spearman(imap.first_order_position, exact_pos),
            "first_order_vs_exact_orientation": spearman(imap.first_order_orientation, exact_ori),
        },
    }
    if ok.any():
        best_dex = int(np.nanargmax(np.where(ok, dexterity, -np.inf)))
        best_pos = int(np.nanargmin(np.where(ok, exact_pos, np.inf)))
        best_ori = int(np.nanargmin(np.where(ok, exact_ori, np.inf)))
        where_dex, where_pos, where_ori = (
            _location(imap, best_dex),
            _location(imap, best_pos),
            _location(imap, best_ori),
        )
        summary["best_dexterity"] = {
            **where_dex,
            "dexterity": float(dexterity.flat[best_dex]),
            "exact_position_error": float(exact_pos.flat[best_dex]),
            "exact_orientation_error": float(exact_ori.flat[best_dex]),
            "position_error_percentile": float(
                100.0 * np.mean(exact_pos[ok] < exact_pos.flat[best_dex])
            ),
        }
        summary["most_accurate_position"] = {
            **where_pos,
            "exact_position_error": float(exact_pos.flat[best_pos]),
            "dexterity": float(dexterity.flat[best_pos]),
            "distance_to_best_dexterity": math.dist(where_pos.values(), where_dex.values()),
        }
        summary["most_accurate_orientation"] = {
            **where_ori,
            "exact_orientation_error": float(exact_ori.flat[best_ori]),
            "dexterity": float(dexterity.flat[best_ori]),
            "distance_to_best_dexterity": math.dist(where_ori.values(), where_dex.values()),
        }
    summary["findings"] = comparison_findings(summary)
    return summary


def _mm(point: dict) -> str:
    return f"({millimetres(point['x']):.0f}, {millimetres(point['y']):.0f}) mm"


def _rho_text(rho: float | None) -> str:
    return "undefined" if rho is None else f"{rho:+.2f}"


def comparison_findings(summary: dict) -> list[str]:
    """Short sentences on where the classic indices mislead, from :func:`compare_summary`."""
    findings = []
    if summary["n_ok"] == 0:
        return ["no analysable pose in the map"]
    for key, label in (("position", "position"), ("orientation", "orientation")):
        stats = summary[f"relative_error_{key}"]
        if not stats.get("n"):
            continue
        text = f"eq. 1 (first order) vs exact max {label} error: "
        parts = []
        if stats["min"] < 0:
            parts.append(
                f"under-estimates by up to {-stats['min'] * 100:.3g} % at {_mm(stats['min_at'])}"
            )
        if stats["max"] > 0:
            parts.append(
                f"over-estimates by up to {stats['max'] * 100:.3g} % at {_mm(stats['max_at'])}"
            )
        text += "; ".join(parts) or "identical"
        text += (
            f" (median |rel. error| {stats['median_abs'] * 100:.2g} %, "
            f"{stats['fraction_abs_above_1pct'] * 100:.0f} % of poses off by > 1 %, "
            f"{stats['fraction_under'] * 100:.0f} % under-estimated)"
        )
        findings.append(text)
    rho = summary["spearman"]
    dex, pos = summary["dexterity"], summary["exact_position_error"]
    findings.append(
        f"dexterity 1/cond ranges {dex['min']:.3g}..{dex['max']:.3g} "
        f"(x{dex['max'] / dex['min']:.3g}) while the exact max position error ranges "
        f"{micrometres(pos['min']):.4g}..{micrometres_text(pos['max'])} "
        f"(x{pos['max'] / pos['min']:.3g}); "
        f"Spearman rho(dexterity, position error) = "
        f"{_rho_text(rho['dexterity_vs_exact_position'])}, "
        f"rho(dexterity, orientation error) = {_rho_text(rho['dexterity_vs_exact_orientation'])} "
        f"(-1 would mean 'more dexterous = more accurate' holds everywhere)"
    )
    best, acc = summary["best_dexterity"], summary["most_accurate_position"]
    ori = summary["most_accurate_orientation"]
    findings.append(
        f"best dexterity {best['dexterity']:.3g} at {_mm(best)}: exact position error there "
        f"{micrometres_text(best['exact_position_error'])} "
        f"({best['position_error_percentile']:.0f} % of the map's poses are more accurate); "
        f"the most accurate position ({micrometres_text(acc['exact_position_error'])}, dexterity "
        f"{acc['dexterity']:.3g}) is at {_mm(acc)}, "
        f"{millimetres_text(acc['distance_to_best_dexterity'], '.0f')} away; the smallest "
        f"orientation error ({degrees_text(ori['exact_orientation_error'])}, dexterity "
        f"{ori['dexterity']:.3g}) is at {_mm(ori)}, "
        f"{millimetres_text(ori['distance_to_best_dexterity'], '.0f')} away"
    )
    return findings


def format_comparison(summary: dict) -> str:
    """Human-readable comparison (µm, degrees, %)."""
    eps_text = joint_bounds_text(summary["eps"], summary["joint_units"])
    lines = [
        f"{summary['robot']} at phi = {degrees_text(summary['phi'], '.4g')}, eps = {eps_text}, "
        f"{summary['n_ok']} of {summary['n_poses']} poses analysable",
    ]
    if summary["n_ok"]:
        pos, fpos = summary["exact_position_error"], summary["first_order_position"]
        ori, fori = summary["exact_orientation_error"], summary["first_order_orientation"]
        dex, cond = summary["dexterity"], summary["condition_position"]
        lines += [
            f"  exact max position error [µm]:      {micrometres(pos['min']):10.4f} .. "
            f"{micrometres(pos['max']):.4f}",
            f"  first-order estimate [µm]:          {micrometres(fpos['min']):10.4f} .. "
            f"{micrometres(fpos['max']):.4f}",
            f"  exact max orientation error [deg]:  {degrees(ori['min']):10.6f} .. "
            f"{degrees(ori['max']):.6f}",
            f"  first-order estimate [deg]:         {degrees(fori['min']):10.6f} .. "
            f"{degrees(fori['max']):.6f}",
            f"  dexterity 1/cond(J_h), L = {millimetres_text(summary['characteristic_length'])}: "
            f"{dex['min']:.4f} .. {dex['max']:.4f};  cond(J_xy): {cond['min']:.4f} .. "
            f"{cond['max']:.4f}",
        ]
    lines += [f"  - {finding}" for finding in summary["findings"]]
    return "\n".join(lines)
