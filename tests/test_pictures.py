"""Pictures: north up, colours where the data are, axes that read the right way."""

import cv2
import numpy as np
import pytest

from datasets.errors import DatasetError
from datasets.pictures import colour_of, draw_top_view, grid_image, plot_series, side_by_side
from datasets.records import OccupancyGrid


def pixels_of(image, bgr):
    """(K, 2) (row, col) of the pixels with exactly this colour."""
    return np.argwhere((image == np.array(bgr, np.uint8)).all(axis=2))


def test_grid_image_puts_north_up_with_map_server_shades():
    data = np.full((10, 20), OccupancyGrid.FREE, np.int8)
    data[9, 3] = OccupancyGrid.OCCUPIED          # the northernmost row of the grid
    data[0, :] = OccupancyGrid.UNKNOWN           # the southernmost row
    image = grid_image(OccupancyGrid(data, 0.1))
    assert image.shape == (10, 20, 3) and image.dtype == np.uint8
    assert (image[0, 3] == 0).all()              # occupied: black, in the top image row
    assert (image[9, :] == 205).all()            # unknown: grey, in the bottom image row
    assert (image[5, 10] == 255).all()           # free: white


def test_top_view_draws_each_label_in_its_colour_north_up_and_east_right(tmp_path):
    north = np.column_stack([np.linspace(-10, 10, 50), np.full(50, 8.0)])
    south = np.column_stack([np.linspace(-10, 0, 50), np.full(50, -8.0)])
    path = tmp_path / "sub" / "top.png"
    image = draw_top_view(path, {"north": north, "south": south})
    assert path.is_file()
    assert (cv2.imread(str(path)) == image).all()
    rows_n = pixels_of(image, colour_of(0))
    rows_s = pixels_of(image, colour_of(1))
    assert len(rows_n) > 100 and len(rows_s) > 50
    h, w = image.shape[:2]
    # Legend swatches live in the top-right corner: look at the left half only.
    body_n = rows_n[rows_n[:, 1] < w / 2]
    assert np.median(body_n[:, 0]) < h / 2 < np.median(rows_s[:, 0])
    # The south line spans x in [-10, 0]: the left half of the picture.
    assert np.median(rows_s[:, 1]) < w / 2
    # Equal scale: 20 m wide, 16 m high plus equal padding.
    assert abs((w - 40) / (h - 40) - (20 + 2) / (16 + 2)) < 0.02


def test_top_view_draws_grid_cells_at_their_world_position(tmp_path):
    data = np.zeros((100, 100), np.int8)
    data[90:100, 0:10] = OccupancyGrid.OCCUPIED   # north-west corner block: x in [0,1], y in [9,10]
    grid = OccupancyGrid(data, 0.1, origin_xy=(0.0, 0.0))
    image = draw_top_view(tmp_path / "grid.png", {"path": np.array([[5.0, 5.0], [6.0, 5.0]])}, grid=grid)
    black = pixels_of(image, (0, 0, 0))
    h, w = image.shape[:2]
    block = black[(black[:, 0] < h / 2) & (black[:, 1] < w / 2)]
    assert len(block) > 0.8 * (w - 40) ** 2 / 100  # ~1 m^2 of a 10 m map
    # Points are drawn as grey dots where they are.
    image = draw_top_view(tmp_path / "pts.png", {}, points_xy=np.array([[0.0, 0.0], [10.0, 10.0]]))
    dots = pixels_of(image, (90, 90, 90))
    assert len(dots) == 2
    assert dots[0, 0] < dots[1, 0] or dots[0, 1] > dots[1, 1]  # (10,10) is up and right of (0,0)


def test_top_view_keeps_one_cell_obstacles_of_a_grid_finer_than_the_picture(tmp_path):
    data = np.zeros((4000, 4000), np.int8)   # 200 m at 5 cm: ~4 cells per pixel
    trunks = [(1000, 1000), (2000, 3000), (3500, 500)]
    for row, col in trunks:
        data[row, col] = OccupancyGrid.OCCUPIED
    grid = OccupancyGrid(data, 0.05)
    image = draw_top_view(tmp_path / "trunks.png", {}, grid=grid)
    black = pixels_of(image, (0, 0, 0))
    h = image.shape[0]
    for row, col in trunks:
        x, y = grid.grid_to_world(np.array([row, col]))
        # Pixel of the trunk (north up), allowing the few pixels of the min filter.
        u = 20 + (x - (-10.0)) * (image.shape[1] - 40) / 220.0
        v = 20 + (210.0 - y) * (h - 40) / 220.0
        near = np.abs(black[:, 1] - u) + np.abs(black[:, 0] - v) < 4
        assert near.any(), (row, col)


def test_top_view_with_nothing_to_draw_names_the_problem(tmp_path):
    with pytest.raises(DatasetError, match="top view: nothing to draw"):
        draw_top_view(tmp_path / "x.png", {"empty": np.zeros((0, 2))})


def test_plot_series_draws_a_rising_line_rising(tmp_path):
    t = np.linspace(0.0, 10.0, 100)
    image = plot_series(tmp_path / "plot.png", {"rising": (t, 2 * t), "flat": (t, np.full_like(t, 5.0))},
                        "time [s]", "error [m]", title="test")
    rising = pixels_of(image, colour_of(0))
    flat = pixels_of(image, colour_of(1))
    body = rising[rising[:, 0] > 120]  # below the legend box
    left = body[body[:, 1] < 300]
    right = body[body[:, 1] > 600]
    assert left[:, 0].mean() > right[:, 0].mean() + 100  # image rows grow downwards
    assert np.ptp(flat[flat[:, 1] < 700][:, 0]) <= 3
    # Axis frame and tick labels in black exist at the left and bottom of the plot area.
    black = pixels_of(image, (0, 0, 0))
    assert (black[:, 1] == 90).sum() > 300 and (black[:, 0] == 560 - 60).sum() > 600


def test_plot_series_rejects_mismatched_lengths(tmp_path):
    with pytest.raises(DatasetError, match="plot series 'bad': x has 3 values, y has 2"):
        plot_series(tmp_path / "p.png", {"bad": (np.arange(3), np.arange(2))}, "x", "y")


def test_side_by_side_scales_to_one_height_with_titles(tmp_path):
    a = np.zeros((50, 100, 3), np.uint8)
    b = np.full((100, 40), 128, np.uint8)
    cv2.imwrite(str(tmp_path / "b.png"), b)
    image = side_by_side(tmp_path / "both.png", [a, tmp_path / "b.png"], ["before", "after"])
    assert image.shape == (100 + 34, 200 + 10 + 40, 3)
    assert (image[34:, :200] == 0).all() and (image[34:, 210:] == 128).all()
    assert (image[:34] < 128).any()  # title text drawn
    with pytest.raises(DatasetError, match="side by side: 2 images but 1 titles"):
        side_by_side(tmp_path / "x.png", [a, a], ["one"])
