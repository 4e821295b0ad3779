"""Property-based tests of the numerical core (hypothesis; issue #9).

- Random valid designs of the three leg types (RPR with actuated revolute or prismatic joint,
  PRR, RRR), eps up to 0.05, poses whose box is singularity-free (checked independently along
  fine paths to the corners): every method converges and IK(DKP(q)) = q.
- Corner maxima never exceed the exhaustive search's (relative 1e-9).
- Any input (NaN, +-inf, 1e308, denormals, huge eps): a valid status, never an exception.
- A polygon workspace's grid mask equals its point-by-point test.
- The design loader: random mutations of the shipped designs are valid or refused with a
  DesignError whose problems name field paths.
"""

import copy
import math

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from parerr_ros.accuracy import (
    DesignError,
    RobotDesign,
    Status,
    builtin_robots,
    compiled_available,
    design_from_mapping,
    kinematics,
    local_max_errors,
)
from parerr_ros.accuracy.box import box_corners, solve_box
from parerr_ros.accuracy.workspace import PolygonWorkspace, grid_points, polygon_area

BACKENDS = ["numpy"] + (["compiled"] if compiled_available() else [])
FAST = settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
LEG_KINDS = [("RPR", 0), ("RPR", 1), ("PRR", 0), ("RRR", 0)]


@st.composite
def designs(draw) -> dict:
    """A design mapping whose legs reach the pose (0, 0, 0): each leg is built around it."""
    base_radius = draw(st.floats(0.2, 0.5))
    platform_radius = draw(st.floats(0.05, 0.15))
    legs = []
    for angle in (210.0, 330.0, 90.0):
        kind = draw(st.sampled_from(LEG_KINDS))
        jitter = draw(st.floats(-20.0, 20.0))
        a = math.radians(angle + jitter)
        base = [base_radius * math.cos(a), base_radius * math.sin(a)]
        b = math.radians(angle + draw(st.floats(-20.0, 20.0)))
        platform = [platform_radius * math.cos(b), platform_radius * math.sin(b)]
        leg = {"type": kind[0], "actuated": kind[1], "base": base, "platform": platform}
        leg["mode"] = draw(st.sampled_from([1, -1]))
        offset = np.subtract(platform, base)  # C - A at the pose (0, 0, 0)
        if kind == ("PRR", 0):
            guide_angle = math.atan2(offset[1], offset[0]) + draw(st.floats(-1.2, 1.2))
            guide = np.array([math.cos(guide_angle), math.sin(guide_angle)])
            slider = draw(st.floats(0.05, 0.8)) * float(np.hypot(*offset))
            leg["guide"] = guide.tolist()
            leg["link_length"] = float(np.hypot(*(offset - slider * guide)))
        elif kind == ("RRR", 0):
            proximal = draw(st.floats(0.3, 0.7)) * float(np.hypot(*offset))
            elbow = math.atan2(offset[1], offset[0]) + draw(st.floats(-1.0, 1.0))
            leg["proximal_length"] = proximal
            leg["distal_length"] = float(
                np.hypot(*(offset - proximal * np.array([math.cos(elbow), math.sin(elbow)])))
            )
        legs.append(leg)
    return {
        "name": "random",
        "eps": draw(st.floats(1e-6, 0.05)),
        "legs": legs,
        "workspace": {"type": "disk", "center": [0.0, 0.0], "radius": 0.05},
    }


def _singularity_free_box(design: RobotDesign, pose: np.ndarray) -> bool:
    """Independent check: fine Newton paths from the nominal pose to the 8 corners keep det A
    and the Type 1 measures within a factor 2 of their nominal values (well above the
    thresholds), and the nominal pose is well conditioned."""
    q0 = kinematics.inverse_kinematics(design, pose)
    if not np.all(np.isfinite(q0)):
        return False
    _, a0, b0 = kinematics.constraint_jacobians(design, pose, q0)
    type2 = kinematics.type2_measure(design, a0)
    type1 = kinematics.type1_measure(design, a0, b0)
    if abs(type2) < 0.05 or np.abs(type1).min() < 0.05:
        return False
    dq = box_corners() * design.eps
    current = np.repeat(pose[None], 8, axis=0)
    for t in np.linspace(0.0, 1.0, 41)[1:]:
        q = q0 + t * dq
        current, converged = kinematics.direct_kinematics_newton(design, q, current)
        if not converged.all():
            return False
        _, a, b = kinematics.constraint_jacobians(design, current, q)
        ratio2 = kinematics.type2_measure(design, a) / type2
        ratio1 = kinematics.type1_measure(design, a, b) / type1
        if not (np.all((ratio2 > 0.5) & (ratio2 < 2)) and np.all((ratio1 > 0.5) & (ratio1 < 2))):
            return False
    return True


poses_near_centre = st.tuples(
    st.floats(-0.02, 0.02), st.floats(-0.02, 0.02), st.floats(-0.1, 0.1)
).map(np.array)


@pytest.mark.slow
@settings(FAST, max_examples=30)
@given(mapping=designs(), pose=poses_near_centre)
def test_singularity_free_boxes_converge_and_invert(mapping, pose):
    design = design_from_mapping(mapping)
    assume(_singularity_free_box(design, pose))
    for backend in BACKENDS:
        for method in ("corners", "auto"):
            result = local_max_errors(design, pose, method, 5, backend=backend)
            assert result.status[0] == Status.OK, (backend, method, result.details)
    # IK(DKP(q)) = q at the corners, DKP as the methods solve it.
    q0 = kinematics.inverse_kinematics(design, pose[None])
    _, a0, b0 = kinematics.constraint_jacobians(design, pose[None], q0)
    jacobian = kinematics.forward_jacobian(a0, b0)
    box = solve_box(design, pose[None], q0, jacobian, box_corners())
    assert box.converged.all()
    back = kinematics.inverse_kinematics(design, box.poses[0])
    np.testing.assert_allclose(back, q0 + box_corners() * design.eps, rtol=0, atol=1e-11)


@pytest.mark.slow
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mapping=designs(), pose=poses_near_centre)
def test_corners_never_exceed_exhaustive(mapping, pose):
    design = design_from_mapping(mapping)
    corners = local_max_errors(design, pose, "corners", backend="numpy")
    assume(corners.status[0] == Status.OK)
    exhaustive = local_max_errors(design, pose, "exhaustive")
    # The exhaustive check's own Newton may fail in very large boxes (eps up to 0.05 rad,
    # links of a few cm) where the corners converge: nothing to compare there.
    assume(exhaustive.status[0] == Status.OK)
    for name in ("max_position_error", "max_orientation_error"):
        assert getattr(corners, name)[0] <= getattr(exhaustive, name)[0] * (1 + 1e-9)


special = st.sampled_from(
    [math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -5e-324, 2.2e-308, 0.0, -0.0]
)
anything = st.one_of(special, st.floats(allow_nan=True, allow_infinity=True), st.floats(-1, 1))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper-3rpr", "paper-3prr"])
@FAST
@given(values=st.lists(st.tuples(anything, anything, anything), min_size=1, max_size=4))
def test_any_pose_gets_a_valid_status(name, values):
    design = design_from_mapping(yaml.safe_load(builtin_robots()[name].read_text()))
    poses = np.array(values, dtype=float)
    for backend in BACKENDS:
        for method in ("corners", "auto"):
            result = local_max_errors(design, poses, method, 5, backend=backend)
            assert set(result.status.tolist()) <= {int(s) for s in Status}
            ok = result.status == Status.OK
            assert np.all(np.isfinite(result.max_position_error[ok]))
            assert np.all(np.isfinite(result.max_orientation_error[ok]))
            bad = ~np.all(np.isfinite(poses), axis=1)
            assert np.all(result.status[bad] == Status.INVALID)


@FAST
@given(
    mapping=designs(),
    eps=st.one_of(special, st.floats(1e-300, 1e3)),
    pose=st.tuples(anything, anything, anything),
)
@pytest.mark.slow
def test_any_eps_and_pose_gets_a_valid_status(mapping, eps, pose):
    mapping["eps"] = eps
    try:
        design = design_from_mapping(mapping)
    except DesignError as error:  # non-finite or non-positive eps
        assert [path for path, _ in error.problems] == ["eps"]
        return
    for backend in BACKENDS:
        result = local_max_errors(design, np.array(pose), "auto", 5, backend=backend)
        assert int(result.status[0]) in {int(s) for s in Status}


# ------------------------------------------------------------------ the design loader

SHIPPED = {name: yaml.safe_load(path.read_text()) for name, path in builtin_robots().items()}
TOP_LEVEL = {"name", "description", "eps", "legs", "workspace", "orientations", "analysis"}
replacement = st.one_of(
    st.none(),
    st.booleans(),
    st.text(max_size=5),
    st.integers(-(10**30), 10**30),
    special,
    st.floats(allow_nan=True, allow_infinity=True),
    st.lists(st.floats(allow_nan=True), max_size=4),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)


def _paths(value, prefix=()):
    """Every key/index path inside a nested mapping/list."""
    yield prefix
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _paths(item, (*prefix, key))
    elif isinstance(value, list):
        for index, item in enumerate(value):
            yield from _paths(item, (*prefix, index))


@st.composite
def mutated_designs(draw):
    data = copy.deepcopy(SHIPPED[draw(st.sampled_from(sorted(SHIPPED)))])
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(data) if p]
        path = draw(st.sampled_from(paths))
        parent = data
        for key in path[:-1]:
            parent = parent[key]
        old = parent[path[-1]]
        action = draw(st.sampled_from(["delete", "replace", "scale", "grow", "shrink"]))
        if action == "delete":
            del parent[path[-1]]
        elif action == "replace":
            parent[path[-1]] = draw(replacement)
        elif action == "scale" and isinstance(old, int | float) and not isinstance(old, bool):
            parent[path[-1]] = old * draw(st.sampled_from([-1.0, 0.0, 1e300, 1e-300, math.nan]))
        elif action == "grow" and isinstance(old, list):
            old.append(copy.deepcopy(old[-1]) if old else 0.0)
        elif action == "shrink" and isinstance(old, list) and old:
            old.pop()
        if not isinstance(data, dict):
            break
    return data


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=mutated_designs())
def test_mutated_designs_are_valid_or_refused_with_field_paths(data):
    try:
        design = design_from_mapping(data)
    except DesignError as error:
        assert error.problems
        for path, reason in error.problems:
            assert isinstance(path, str) and isinstance(reason, str) and reason
            root = path.split(".")[0].split("[")[0]
            assert root in TOP_LEVEL | {"<root>"} or root in map(str, data), path
        return
    assert isinstance(design, RobotDesign)
    result = local_max_errors(design, np.zeros(3), "corners", backend="numpy")
    assert int(result.status[0]) in {int(s) for s in Status}


@settings(FAST, max_examples=80)
@given(
    mapping=designs(),
    pose=poses_near_centre,
    direction=st.tuples(*[st.floats(-1.0, 1.0)] * 3),
    size=st.floats(-13.0, -4.0),
)
def test_newton_step_bound_holds(mapping, pose, direction, size):
    """The stopping rule's bound (kinematics.newton_next_step_bound) is never below the next
    Newton step actually taken, from starts 1e-13 to 1e-4 away from a solution, for every leg
    model (checked by taking that step with the closure equations)."""
    design = design_from_mapping(mapping)
    q = kinematics.inverse_kinematics(design, pose)
    assume(np.all(np.isfinite(q)))
    start = pose + 10.0**size * np.array(direction)
    residual, a_matrix, _ = kinematics.constraint_jacobians(design, start, q)
    assume(abs(kinematics.det3(a_matrix)) > 1e-6)
    step = kinematics.solve3(a_matrix, residual)
    bound, contraction = kinematics.newton_next_step_bound(
        abs(step[0]) + abs(step[1]),
        abs(step[2]),
        np.abs(a_matrix[:, :2]).sum(axis=1).max(),
        kinematics.inverse_norm3(a_matrix),
        design.platform_lever,
        kinematics.closure_curvature(design),
        design.platform_scale,
    )
    assume(contraction <= 0.5)
    after = start - step
    residual, a_matrix, _ = kinematics.constraint_jacobians(design, after, q)
    following = kinematics.solve3(a_matrix, residual)
    taken = np.abs(following[:2]).max() + design.platform_scale * abs(following[2])
    rounding = 1e-16 * (1.0 + np.abs(after).max()) * (1.0 + kinematics.inverse_norm3(a_matrix))
    assert taken <= bound + rounding, (taken, bound)


@st.composite
def polygons_and_grids(draw):
    """A simple star-shaped polygon (3-9 vertices, some snapped to grid nodes so that edges
    run through nodes, some edges horizontal or vertical) and a grid step about it [m]."""
    count = draw(st.integers(3, 9))
    angles = np.sort(draw(st.lists(st.floats(0.0, 2 * math.pi), min_size=count, max_size=count)))
    assume(np.all(np.diff(angles) > 1e-3))
    radii = np.array(draw(st.lists(st.floats(0.01, 0.1), min_size=count, max_size=count)))
    vertices = np.column_stack([radii * np.cos(angles), radii * np.sin(angles)])
    step = draw(st.sampled_from([0.0005, 0.001, 0.0025]))
    if draw(st.booleans()):
        vertices = np.round(vertices / step) * step  # on nodes: edges through nodes
    if draw(st.booleans()):
        vertices[1, 1] = vertices[0, 1]  # a horizontal edge
    if draw(st.booleans()):
        vertices[2, 0] = vertices[1, 0]  # a vertical edge
    edges = np.roll(vertices, -1, axis=0) - vertices
    assume(np.all(np.hypot(edges[:, 0], edges[:, 1]) > 0.0))  # no repeated vertex
    assume(abs(polygon_area(vertices)) > 1e-6)
    return vertices, step


@settings(FAST, max_examples=150)
@given(case=polygons_and_grids())
def test_polygon_grid_mask_is_the_pointwise_test(case):
    """PolygonWorkspace.grid_mask (runs of parity per row, intervals near the edges) gives
    the same bits as the point-by-point contains() at every node of the grid."""
    vertices, step = case
    workspace = PolygonWorkspace(vertices)
    xs, ys, inside = grid_points(workspace, step)
    gx, gy = np.meshgrid(xs, ys)
    pointwise = workspace.contains(np.stack([gx.ravel(), gy.ravel()], axis=1)).reshape(gx.shape)
    assert np.array_equal(inside, pointwise)
