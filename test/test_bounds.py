"""Bounded inputs of the core (issue #9, point 4): design file size, points per edge."""

import time

import pytest

from parerr_ros.accuracy import (
    MAX_DESIGN_FILE_BYTES,
    MAX_EDGE_POINTS,
    DesignError,
    load_design,
    resolve_method,
)


def test_a_huge_design_file_is_refused_unread(tmp_path):
    path = tmp_path / "huge.yaml"
    with path.open("wb") as stream:  # sparse: 2 GB on paper, nothing on disk
        stream.truncate(2 * 1024**3)
    start = time.perf_counter()
    with pytest.raises(DesignError) as caught:
        load_design(path)
    assert time.perf_counter() - start < 0.5  # reading 2 GB would take seconds
    assert caught.value.source == str(path)
    assert str(path) in str(caught.value)
    assert f"larger than {MAX_DESIGN_FILE_BYTES} bytes" in str(caught.value)
    assert caught.value.problems[0][0] == "<file>"


def test_a_design_file_within_the_bound_is_read(tmp_path):
    path = tmp_path / "padded.yaml"
    path.write_text("# " + "x" * (MAX_DESIGN_FILE_BYTES - 20) + "\nname: 1\n")
    with pytest.raises(DesignError) as caught:  # read, then refused for its content
        load_design(path)
    assert "larger than" not in str(caught.value)
    assert "name" in dict(caught.value.problems)


@pytest.mark.parametrize("value", [MAX_EDGE_POINTS + 1, 100_000_000, -3, 1, 2.5, True])
def test_edge_points_out_of_range_are_refused(rpr, value):
    with pytest.raises(ValueError, match=f">= 2 and <= {MAX_EDGE_POINTS}"):
        resolve_method(rpr, "edges", value)


def test_edge_points_bounds_are_accepted(rpr):
    assert MAX_EDGE_POINTS == 201  # the node's parameter range is 2..201
    assert resolve_method(rpr, "edges", MAX_EDGE_POINTS) == ("edges", MAX_EDGE_POINTS)
    assert resolve_method(rpr, "edges", 2) == ("edges", 2)
