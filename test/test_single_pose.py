"""The single-pose path against the batch path, field by field, bit for bit.

``SinglePoseEvaluator.evaluate`` builds its ``PoseResult`` without the batch type (the compiled
backend decodes the kernel's row directly); every field must still be the one the batch path
(``local_max_errors`` and ``PoseErrors.pose_result``) gives, for OK poses, poses whose ``auto``
values come from the refined edges, and invalid, unreachable and singular ones, on both
backends: the compiled kernel, and numpy in a process where ``PARERR_NO_NUMBA=1``.
"""

import json

import pytest
from support import json_from_child_without_numba, mixed_design, mixed_poses, single_pose_mismatches

from parerr_ros.accuracy import (
    MethodUsed,
    Status,
    compiled_available,
    load_design,
)

OK, INVALID, UNREACHABLE = Status.OK, Status.INVALID, Status.UNREACHABLE
SINGULAR, NO_CONVERGENCE = Status.SINGULAR, Status.NO_CONVERGENCE

#: (design, method, phi [deg], grid step [m], statuses and methods used the poses must include).
CASES = [
    ("paper-3prr", "auto", 0.0, 0.03, {OK, INVALID, UNREACHABLE}, {MethodUsed.CORNERS}),
    ("paper-3prr", "corners", 10.0, 0.03, {OK, INVALID, UNREACHABLE}, {MethodUsed.CORNERS}),
    ("paper-3rpr", "auto", 0.0, 0.05, {OK, INVALID}, {MethodUsed.EDGES_REFINED}),
    ("paper-3rpr", "edges", 60.0, 0.01, {OK, SINGULAR, NO_CONVERGENCE}, {MethodUsed.EDGES}),
    ("paper-3rpr", "corners", 90.0, 0.01, {OK, INVALID, SINGULAR}, {MethodUsed.CORNERS}),
    ("mixed", "edges", 30.0, 0.0025, {OK, INVALID, UNREACHABLE}, {MethodUsed.EDGES}),
    ("mixed", "auto", 30.0, 0.005, {OK, INVALID, UNREACHABLE}, {MethodUsed.CORNERS}),
]


def _design(name):
    return mixed_design() if name == "mixed" else load_design(name)


@pytest.mark.skipif(not compiled_available(), reason="numba missing or disabled")
@pytest.mark.parametrize(("name", "method", "phi_deg", "step", "statuses", "methods"), CASES)
def test_compiled_single_pose_is_the_batch_result_field_by_field(
    name, method, phi_deg, step, statuses, methods
):
    design = _design(name)
    poses = mixed_poses(design, phi_deg, step)
    backend, mismatches, seen, used = single_pose_mismatches(design, poses, method, "compiled")
    assert backend == "compiled"
    assert not mismatches, mismatches[:5]
    assert statuses <= seen and methods | {MethodUsed.NONE} <= used  # else it could not fail


_CHILD = """
import json, sys
sys.path.insert(0, "test")
import support
from parerr_ros.accuracy import compiled_available, load_design
out = {"available": compiled_available(), "cases": []}
for name, method, phi_deg, step in json.loads(sys.argv[1]):
    design = support.mixed_design() if name == "mixed" else load_design(name)
    poses = support.mixed_poses(design, phi_deg, step)
    backend, mismatches, statuses, used = support.single_pose_mismatches(design, poses, method)
    out["cases"].append({"backend": backend, "poses": len(poses), "mismatches": mismatches[:5],
                         "statuses": sorted(int(s) for s in statuses)})
print(json.dumps(out))
"""


@pytest.mark.process
@pytest.mark.slow
def test_numpy_single_pose_is_the_batch_result_field_by_field():
    """With PARERR_NO_NUMBA=1 the evaluator and the batch path both run numpy: the same
    fields, bit for bit, as the pose alone through the batch path (numpy's vectorized solves
    may round a pose beside others differently in the last bit, as they always did)."""
    # numpy takes milliseconds a pose: every case on a coarser grid
    cases = [(name, method, phi_deg, 4 * step) for name, method, phi_deg, step, *_ in CASES]
    child = json_from_child_without_numba(_CHILD, json.dumps(cases))
    assert child["available"] is False
    statuses = set()
    for case in child["cases"]:
        assert case["backend"] == "numpy"
        assert not case["mismatches"], case["mismatches"]
        statuses.update(case["statuses"])
    assert {int(status) for status in (OK, INVALID, UNREACHABLE, SINGULAR)} <= statuses
