"""Malformed designs are refused with every problem named; bad poses get a status, not a crash."""

import math

import numpy as np
import pytest
import yaml

from parerr_ros.accuracy import (
    DesignError,
    Status,
    builtin_robots,
    design_from_mapping,
    load_design,
    local_max_errors,
)


def _paper_mapping(name="paper_3prr"):
    path = builtin_robots()[name.replace("_", "-")]
    return yaml.safe_load(path.read_text())


def _problems(mapping):
    with pytest.raises(DesignError) as caught:
        design_from_mapping(mapping)
    return dict(caught.value.problems), str(caught.value)


@pytest.mark.parametrize(
    ("change", "field", "reason"),
    [
        (lambda d: d.pop("eps"), "eps", "required"),
        (lambda d: d.update(eps=-1e-5), "eps", "positive"),
        (lambda d: d.update(eps=[1e-5, 1e-5]), "eps", "3"),
        (lambda d: d.update(eps="ten"), "eps", "number"),
        (lambda d: d["legs"].pop(), "legs", "exactly 3"),
        (lambda d: d["legs"][1].update(type="PPP"), "legs[1].type", "unsupported"),
        (lambda d: d["legs"][0].pop("link_length"), "legs[0].link_length", "required"),
        (lambda d: d["legs"][2].update(link_length=0.0), "legs[2].link_length", "positive"),
        (lambda d: d["legs"][0].update(guide=[0.0, 0.0]), "legs[0].guide", "non-zero"),
        (lambda d: d["legs"][0].update(base=[1.0]), "legs[0].base", "2 numbers"),
        (
            lambda d: d["legs"][0].update(platform=[0.0, float("nan")]),
            "legs[0].platform[1]",
            "finite",
        ),
        (lambda d: d["legs"][1].update(mode=0), "legs[1].mode", "1 or -1"),
        (lambda d: d["legs"][1].update(joint_limits=[0.3, -0.3]), "legs[1].joint_limits", "below"),
        (
            lambda d: d["legs"][1].update(proximal_length=0.3),
            "legs[1].proximal_length",
            "not a field",
        ),
        (
            lambda d: d.update(workspace={"type": "blob"}),
            "workspace.type",
            "disk, polygon or rectangle",
        ),
        (
            lambda d: d.update(workspace={"type": "disk", "radius": -1}),
            "workspace.radius",
            "positive",
        ),
        (
            lambda d: d.update(workspace={"type": "polygon", "vertices": [[0, 0], [1, 1]]}),
            "workspace.vertices",
            "at least 3",
        ),
        (
            lambda d: d.update(workspace={"type": "polygon", "vertices": [[0, 0], [1, 1], [2, 2]]}),
            "workspace.vertices",
            "zero area",
        ),
        (
            lambda d: d.update(workspace={"type": "rectangle", "lower": [0, 0], "upper": [0, 1]}),
            "workspace",
            "below",
        ),
        (  # a list as the type (from a YAML "type: []"): no TypeError from the lookup
            lambda d: d.update(workspace={"type": [], "center": [0, 0], "radius": 0.2}),
            "workspace.type",
            "disk, polygon or rectangle",
        ),
        (lambda d: d.update(orientations=[]), "orientations", "non-empty"),
        (lambda d: d.update(analysis={"method": "magic"}), "analysis.method", "one of"),
        (lambda d: d.update(analysis={"edge_points": 1}), "analysis.edge_points", ">= 2"),
        (lambda d: d.update(colour="red"), "colour", "unknown field"),
        (lambda d: d.update(name=""), "name", "non-empty"),
    ],
)
def test_each_malformed_field_is_named(change, field, reason):
    mapping = _paper_mapping()
    change(mapping)
    problems, message = _problems(mapping)
    assert field in problems, problems
    assert reason in problems[field]
    assert field in message


def test_absurd_lengths_give_a_design_or_a_named_problem():
    """A 1e200 m link (its square overflows a Python float) loads or is refused, never an
    OverflowError; a pose of it gets a status."""
    for name in ("paper-3prr", "paper-3rpr"):
        mapping = _paper_mapping(name)
        for leg in mapping["legs"]:
            leg.update({"link_length": 1e200} if "link_length" in leg else {"base": [1e200, 0]})
        try:
            design = design_from_mapping(mapping)
        except DesignError as error:
            assert error.problems
            continue
        result = local_max_errors(design, np.zeros(3), "corners", backend="numpy")
        assert int(result.status[0]) in {int(s) for s in Status}


def test_all_problems_are_reported_together():
    mapping = _paper_mapping()
    mapping["eps"] = 0
    mapping["legs"][0]["mode"] = 3
    mapping["workspace"]["type"] = "blob"
    problems, message = _problems(mapping)
    assert {"eps", "legs[0].mode", "workspace.type"} <= set(problems)
    assert "3 problem(s)" in message


def test_not_a_mapping_and_unknown_robot(tmp_path):
    with pytest.raises(DesignError, match="must be a mapping"):
        design_from_mapping([1, 2, 3])
    with pytest.raises(DesignError, match="neither a built-in design"):
        load_design("no-such-robot")
    broken = tmp_path / "broken.yaml"
    broken.write_text("legs: [\n")
    with pytest.raises(DesignError, match="cannot read YAML"):
        load_design(broken)


def test_builtin_designs_load_as_documented(rpr, prr):
    assert rpr.legs[0].kind == ("RPR", 0) and prr.legs[0].kind == ("PRR", 0)
    np.testing.assert_allclose(rpr.eps, 2e-4)
    np.testing.assert_allclose(prr.eps, 1e-5)
    for design in (rpr, prr):
        for leg, angle in zip(design.legs, (210, 330, 90), strict=True):
            radial = np.array([math.cos(math.radians(angle)), math.sin(math.radians(angle))])
            np.testing.assert_allclose(leg.base, 0.35 * radial, atol=1e-15)
            np.testing.assert_allclose(leg.platform, 0.1 * radial, atol=1e-15)
    for leg, angle in zip(prr.legs, (210, 330, 90), strict=True):
        tangent = np.array([-math.sin(math.radians(angle)), math.cos(math.radians(angle))])
        np.testing.assert_allclose(leg.guide, tangent, atol=1e-15)
        assert leg.link_length == 0.4 and leg.mode == -1
        assert leg.joint_limits[1] - leg.joint_limits[0] == pytest.approx(0.76)


def test_bad_poses_get_statuses(rpr, prr):
    poses = np.array(
        [
            [math.nan, 0.0, 0.0],
            [0.0, math.inf, 0.0],
            [0.0, 0.0, 0.0],
            [0.25, 0.0, 0.0],  # on the Type 2 circle
            [0.2499, 0.0, 0.0],  # inside, but the box reaches the circle's neighbourhood
        ]
    )
    result = local_max_errors(rpr, poses)
    assert list(result.status) == [
        Status.INVALID,
        Status.INVALID,
        Status.OK,
        Status.SINGULAR,
        Status.SINGULAR,
    ]
    assert np.isnan(result.max_position_error[[0, 1, 3, 4]]).all()
    assert "Type 2" in result.details[3]
    assert result.record(0)["status"] == "invalid" and result.record(0)["x"] is None

    poses = np.array(
        [
            [0.26, -0.15, 0.0],  # outside the triangle: leg 1 cannot reach
            [0.0, -0.16, 0.0],  # reachable, but joint 2 beyond the stroke
            [0.0, -0.14999999, 0.0],  # leg perpendicular to its guide: Type 1
            [0.0, 0.0, 0.0],
        ]
    )
    result = local_max_errors(prr, poses)
    assert list(result.status) == [
        Status.UNREACHABLE,
        Status.UNREACHABLE,
        Status.SINGULAR,
        Status.OK,
    ]
    assert "cannot reach" in result.details[0]
    assert "limits" in result.details[1]
    assert "Type 1" in result.details[2]


def test_bad_arguments_raise_clear_errors(prr):
    with pytest.raises(ValueError, match="method"):
        local_max_errors(prr, np.zeros(3), "magic")
    with pytest.raises(ValueError, match="shape"):
        local_max_errors(prr, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="edge_points"):
        local_max_errors(prr, np.zeros(3), "edges", 1)
