"""The PNG pictures: written, decodable, the expected size, and content where it should be."""

import io
import json
import math

import numpy as np
import pytest
from PIL import Image

from parerr_ros.accuracy import Status
from parerr_ros.cli import main, progress
from parerr_ros.maps import compute_error_map, index_map
from parerr_ros.maps import error_map as errormap_module
from parerr_ros.plots import save_compare_png, save_map_png


def rgb(path):
    with Image.open(path) as image:
        image.load()
        assert image.format == "PNG"
        return np.asarray(image.convert("RGB")).astype(int)


def patch(pixels, column, row, radius=3):
    return pixels[row - radius : row + radius + 1, column - radius : column + radius + 1]


def is_white(colour):
    return bool(np.all(colour >= 250))


def is_coloured(colour):
    """Clearly not white, grey or black: a colour-map colour."""
    return bool(colour.max() - colour.min() > 30 or (colour.max() < 200 and colour.max() > 5))


def has_red(region):
    r, g, b = region[..., 0], region[..., 1], region[..., 2]
    return bool(np.any((r > 200) & (g < 80) & (b < 80)))


@pytest.fixture(scope="module")
def rpr_map():
    from parerr_ros.accuracy import load_design

    design = load_design("paper-3rpr")
    return design, compute_error_map(design, 0.0, 0.01)


def test_map_png_size_panels_and_loci(tmp_path, rpr_map):
    design, error_map = rpr_map
    layout = save_map_png(error_map, design, tmp_path / "map.png")
    pixels = rgb(tmp_path / "map.png")
    assert pixels.shape == (layout.height, layout.width, 3) == (726, 1540, 3)
    assert set(layout.panels) == {"position", "orientation"}
    assert set(layout.colorbars) == {"position", "orientation"}
    left, right = layout.panels["position"], layout.panels["orientation"]
    assert left.bbox[2] < right.bbox[0]  # side by side
    for panel in layout.panels.values():
        # Inside the workspace: colour-map colours; in the view's corner (outside): white.
        assert is_coloured(pixels[panel.pixel(0.05, 0.03)[::-1]])
        assert is_coloured(pixels[panel.pixel(-0.1, -0.1)[::-1]])
        assert is_white(pixels[panel.pixel(-0.29, 0.29)[::-1]])
        # The Type 2 circle (r = 0.25 m at phi = 0) is drawn in red just outside the disk.
        for angle in (0.0, 1.0, 2.0, 4.0):
            column, row = panel.pixel(0.25 * math.cos(angle), 0.25 * math.sin(angle))
            assert has_red(patch(pixels, column, row)), angle
        # A Type 1 point (A_3 = B_3 at (0, 0.25) m) is marked by a yellow star.
        region = patch(pixels, *panel.pixel(0.0, 0.25), radius=5)
        assert np.any((region[..., 0] > 200) & (region[..., 1] > 200) & (region[..., 2] < 80))
    # Colour bars show a range of colours along their length.
    for left_px, top, right_px, bottom in layout.colorbars.values():
        column = int((left_px + right_px) / 2)
        strip = pixels[int(top) + 3 : int(bottom) - 3, column]
        assert len({tuple(c) for c in strip}) >= 6
    # Position error grows towards the singular circle: darker (viridis) in the centre.
    centre = pixels[left.pixel(0.0, 0.0)[::-1]].sum()
    rim = pixels[left.pixel(0.235, 0.0)[::-1]].sum()
    assert rim > centre


def test_map_png_marks_unreachable_poses(tmp_path, prr):
    error_map = compute_error_map(prr, math.radians(10), 0.01)
    unreachable = np.argwhere(error_map.status == Status.UNREACHABLE)
    assert len(unreachable)
    layout = save_map_png(error_map, prr, tmp_path / "prr.png")
    pixels = rgb(tmp_path / "prr.png")
    panel = layout.panels["position"]
    found = 0
    for row, col in unreachable:
        region = patch(pixels, *panel.pixel(error_map.xs[col], error_map.ys[row]), radius=2)
        grey = np.all(np.abs(region - 115) <= 25, axis=-1)  # marker colour 0.45 grey
        found += bool(grey.any())
    assert found >= 0.8 * len(unreachable)


def test_map_png_of_a_tiny_map_still_draws(tmp_path, prr):
    error_map = compute_error_map(prr, 0.0, 0.12)  # a handful of nodes: points, no contours
    layout = save_map_png(error_map, prr, tmp_path / "tiny.png")
    assert rgb(tmp_path / "tiny.png").shape == (layout.height, layout.width, 3)


@pytest.mark.slow
def test_compare_png_has_all_panels(tmp_path, rpr_map):
    design, error_map = rpr_map
    layout = save_compare_png(index_map(error_map, design), design, tmp_path / "cmp.png")
    pixels = rgb(tmp_path / "cmp.png")
    assert pixels.shape == (layout.height, layout.width, 3) == (945, 1980, 3)
    maps = {
        "exact_position",
        "first_order_position",
        "relative_position",
        "dexterity",
        "exact_orientation",
        "first_order_orientation",
        "relative_orientation",
    }
    assert set(layout.panels) == maps | {"scatter"}
    for name in maps:
        panel = layout.panels[name]
        assert is_coloured(pixels[panel.pixel(0.1, 0.05)[::-1]]), name
        assert is_white(pixels[panel.pixel(-0.29, 0.29)[::-1]]), name
    # Exact and first-order panels share their colour levels and look the same.
    exact, first = layout.panels["exact_position"], layout.panels["first_order_position"]
    for point in ((0.0, 0.0), (0.1, 0.05), (-0.15, -0.1)):
        difference = pixels[exact.pixel(*point)[::-1]] - pixels[first.pixel(*point)[::-1]]
        assert np.abs(difference).max() <= 10
    # The scatter plot has dots.
    left, top, right, bottom = (int(v) for v in layout.panels["scatter"].bbox)
    inner = pixels[top + 5 : bottom - 5, left + 5 : right - 5]
    assert (~np.all(inner >= 240, axis=-1)).sum() > 500


def test_map_cli_png_next_to_the_grids(tmp_path, capsys):
    out = tmp_path / "m"
    argv = ["map", "--robot", "paper-3prr", "--phi-deg", "0", "--step", "0.02"]
    assert main([*argv, "--out", str(out), "--png"]) == 0
    text = capsys.readouterr()
    assert "map.png" in text.out and text.err == ""
    assert {p.name for p in out.iterdir()} == {"errors.npz", "summary.json", "map.png"}
    assert rgb(out / "map.png").shape == (726, 1540, 3)
    assert main([*argv, "--out", str(tmp_path / "j"), "--json", "--png"]) == 0
    json.loads(capsys.readouterr().out)  # --json output stays pure JSON
    assert (tmp_path / "j" / "map.png").is_file()


# ---------------------------------------------------------------------------- progress


class FakeTerminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_bar_draws_only_on_a_terminal(monkeypatch):
    terminal = FakeTerminal()
    monkeypatch.setattr("sys.stdout", FakeTerminal())  # stdout and stderr both terminals
    bar = progress.ProgressBar("map", stream=terminal, min_interval=0.0)
    assert bar.enabled
    for done in (10, 50, 100):
        bar(done, 100)
    text = terminal.getvalue()
    assert text.count("\r") == 3 and text.endswith("\n") and "100 %" in text
    assert "100/100 poses" in text

    pipe = io.StringIO()
    quiet = progress.ProgressBar("map", stream=pipe)
    quiet(5, 10)
    quiet(10, 10)
    assert pipe.getvalue() == ""
    assert not progress.interactive(io.StringIO(), FakeTerminal())  # stdout piped
    monkeypatch.setattr("sys.stdout", io.StringIO())
    assert not progress.ProgressBar("map", stream=FakeTerminal()).enabled


def test_progress_bar_close_ends_an_unfinished_line():
    terminal = FakeTerminal()
    with progress.ProgressBar("x", stream=terminal, enabled=True, min_interval=0.0) as bar:
        bar(1, 4)
    assert terminal.getvalue().endswith("\n")


def test_map_cli_progress_on_a_terminal(tmp_path, capsys, monkeypatch, prr):
    monkeypatch.setattr(progress, "interactive", lambda *streams, **named: True)
    calls = []
    original = errormap_module.compute_error_map

    def spy(*args, **kwargs):
        calls.append(kwargs.get("chunk_poses") or errormap_module.CHUNK_POSES)
        return original(*args, **kwargs)

    monkeypatch.setattr("parerr_ros.cli.offline.compute_error_map", spy)
    argv = ["map", "--robot", "paper-3prr", "--phi-deg", "0", "--step", "0.004"]
    assert main([*argv, "--out", str(tmp_path / "a")]) == 0
    err = capsys.readouterr().err
    assert "100 %" in err and "\r" in err
    assert calls and calls[0] < errormap_module.CHUNK_POSES == 200_000  # restored afterwards
    # Chunking for the bar does not change the numbers.
    chunked = np.load(tmp_path / "a" / "errors.npz")
    reference = original(prr, 0.0, 0.004)
    np.testing.assert_array_equal(chunked["max_position_error"], reference.max_position_error)
    # Under --json the bar stays quiet even on a terminal.
    assert main([*argv, "--out", str(tmp_path / "b"), "--json"]) == 0
    assert capsys.readouterr().err == ""


# ---------------------------------------------------------------- the study's Pareto picture


def _study_rows(position_um, orientation_mdeg, feasible):
    return [
        {
            "design_id": f"d{k}",
            "status": "ok",
            "feasible": bool(f),
            "worst_position_error": p * 1e-6,
            "worst_orientation_error": math.radians(o * 1e-3),
        }
        for k, (p, o, f) in enumerate(zip(position_um, orientation_mdeg, feasible, strict=True))
    ]


def _plotted_points(axes):
    points = [c.get_offsets() for c in axes.collections if len(c.get_offsets())]
    points += [np.column_stack(line.get_data()) for line in axes.lines if len(line.get_xdata())]
    return np.unique(np.round(np.concatenate(points), 9), axis=0)


def test_pareto_picture_shows_every_design_and_says_which_are_on_the_front():
    from parerr_ros.studies.pareto import pareto_figure

    # 17 designs as a small study gives them: far-off infeasible ones, and designs whose
    # objectives coincide (a parameter that does not change them)
    position = [14.0, 14.5, 15.0, 16.0, 16.0, 16.0, 17.0, 17.0, 40.0, 90.0, 250.0] + [15.5] * 6
    orientation = [9.0, 8.0, 7.5, 7.0, 7.0, 7.0, 7.2, 7.2, 20.0, 60.0, 300.0] + [8.5] * 6
    feasible = [1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0] + [1] * 6
    rows = _study_rows(position, orientation, feasible)
    figure = pareto_figure(rows, "small study", best_id="d0", base_id="d3")
    axes = figure.axes[0]
    figure.canvas.draw()
    (x0, x1), (y0, y1) = axes.get_xlim(), axes.get_ylim()
    for row in rows:
        x = row["worst_position_error"] * 1e6
        y = math.degrees(row["worst_orientation_error"]) * 1e3
        assert x0 < x < x1 and y0 < y < y1, (row["design_id"], x, y)
    distinct = {(p, o) for p, o in zip(position, orientation, strict=True)}
    assert len(_plotted_points(axes)) >= len(distinct)
    texts = [t.get_text() for t in axes.texts]
    assert "×6" in texts and "×3" in texts and "×2" in texts  # coincident designs counted
    labels = [text.get_text() for text in figure.legends[0].get_texts()]
    assert any(label.startswith("Pareto front (") for label in labels)
    assert any(label.startswith("dominated, feasible (") for label in labels)
    assert any(label.startswith("infeasible (3)") for label in labels)
    assert "all 17 scored designs shown" in axes.get_title()


def test_pareto_picture_has_no_axis_offset_and_names_a_constant_objective():
    from parerr_ros.studies.pareto import pareto_figure

    # every design has the same orientation error: an offset axis made it look like a spread
    rows = _study_rows([5.7291, 5.7293, 5.7295], [3.0, 3.0, 3.0], [1, 1, 1])
    figure = pareto_figure(rows, "constant", best_id=None, base_id=None)
    axes = figure.axes[0]
    figure.canvas.draw()
    assert axes.xaxis.get_major_formatter().get_offset() == ""
    assert axes.yaxis.get_major_formatter().get_offset() == ""
    text = " ".join(t.get_text() for t in [*axes.texts, *figure.texts])
    assert "orientation error is the same for every design" in text


# ---------------------------------------------------------------- the node's map images


def test_map_image_scale_spreads_a_wide_range_and_keeps_nan_black():
    from parerr_ros.plots.images import colour_image, colour_scale

    # a 3-RPR-like map: 70 µm in most of it, up to 3 mm near the singular circle
    grid = np.array([[70e-6, 80e-6, 90e-6, 3e-3], [75e-6, np.nan, 85e-6, 1e-3]])
    assert colour_scale(grid) == (70e-6, 3e-3, "log")
    assert colour_scale(grid, "linear")[2] == "linear"
    assert colour_scale(np.array([[1.0, 2.0]]))[2] == "linear"  # narrow: linear by default
    assert colour_scale(np.full((2, 2), np.nan)) is None
    log_image, linear_image = colour_image(grid, scale="log"), colour_image(grid, scale="linear")
    assert log_image.shape == grid.shape + (3,)
    flipped = grid[::-1]
    assert (log_image[np.isnan(flipped)] == 0).all()  # black where no value
    # the 70..90 µm nodes: distinct colours on the log scale, close to one colour on linear
    row = np.flatnonzero(~np.isnan(flipped[1]))[:3]
    spread = lambda image: np.abs(np.diff(image[1, row].astype(int), axis=0)).sum()  # noqa: E731
    assert spread(log_image) > 5 * spread(linear_image)


def test_map_image_colour_bar_is_labelled_with_units():
    from parerr_ros.plots.images import colour_bar_figure, colour_bar_image

    figure = colour_bar_figure(70.0, 3000.0, "max position error [µm]", "log")
    axes = figure.axes[0]
    assert axes.get_ylabel() == "max position error [µm] (log scale)"
    assert axes.get_yscale() == "log"
    (low, high) = axes.get_ylim()
    assert math.isclose(low, 70.0) and math.isclose(high, 3000.0)
    image = colour_bar_image(0.0057, 0.0092, "max orientation error [deg]")
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 50  # a colour ramp, not blank
