"""Error maps over a workspace, and the classic indices beside the exact maxima (no ROS).

- :mod:`.error_map`: grids of local maximum errors at one orientation, their summary, ``.npz``.
- :mod:`.indices`: first-order estimate (eq. 1), condition numbers, dexterity, singular loci.
- :mod:`.comparison`: where the classic indices mislead: a JSON summary, findings, text.
"""

from .comparison import compare_summary, comparison_findings, format_comparison, spearman
from .error_map import CHUNK_POSES, MAX_GRID_NODES, OUTSIDE, ErrorMap, compute_error_map
from .indices import (
    ClassicIndices,
    IndexMap,
    characteristic_length,
    classic_indices,
    condition_numbers,
    first_order_max_errors,
    homogenised_jacobian,
    index_map,
    singularity_grids,
    type1_points,
)

__all__ = [
    "CHUNK_POSES",
    "MAX_GRID_NODES",
    "OUTSIDE",
    "ClassicIndices",
    "ErrorMap",
    "IndexMap",
    "characteristic_length",
    "classic_indices",
    "compare_summary",
    "comparison_findings",
    "compute_error_map",
    "condition_numbers",
    "first_order_max_errors",
    "format_comparison",
    "homogenised_jacobian",
    "index_map",
    "singularity_grids",
    "spearman",
    "type1_points",
]
