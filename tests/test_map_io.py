"""map_server / Nav2 map files: saving, loading other tools' maps, and refusing bad ones."""

import dataclasses

import cv2
import numpy as np
import pytest
import yaml

from datasets.errors import MapFileError
from datasets.map_io import load_map, read_map_metadata, save_map
from datasets.records import OccupancyGrid


def sample_grid() -> OccupancyGrid:
    data = np.full((6, 9), -1, dtype=np.int8)
    data[1:5, 1:8] = 0
    data[2, 2:7] = 100
    data[0, 0] = 100  # the origin cell, lowest y, lowest x
    return OccupancyGrid(data, 0.05, (-1.25, 3.5), frame="odom")


def write_map(tmp_path, pixels: np.ndarray, name="other.png", **keys) -> str:
    assert cv2.imwrite(str(tmp_path / name), pixels)
    doc = {"image": name, "resolution": 0.1, "origin": [2.0, -1.0, 0.0], "negate": 0,
           "occupied_thresh": 0.65, "free_thresh": 0.196}
    doc.update(keys)
    doc = {k: v for k, v in doc.items() if v is not None}
    path = tmp_path / "other.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_a_saved_map_has_exactly_the_map_server_keys_and_a_relative_image(tmp_path):
    save_map(dataclasses.replace(sample_grid(), frame="map"), tmp_path / "map.yaml")
    doc = yaml.safe_load((tmp_path / "map.yaml").read_text())
    assert doc == {"image": "map.pgm", "mode": "trinary", "resolution": 0.05, "origin": [-1.25, 3.5, 0.0],
                   "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}


def test_a_map_in_another_frame_than_map_carries_it_as_one_more_key(tmp_path):
    save_map(sample_grid(), tmp_path / "map.yaml")
    doc = yaml.safe_load((tmp_path / "map.yaml").read_text())
    assert doc == {"image": "map.pgm", "mode": "trinary", "resolution": 0.05, "origin": [-1.25, 3.5, 0.0],
                   "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196, "frame": "odom"}
    assert load_map(tmp_path / "map.yaml").frame == "odom"
    assert load_map(tmp_path / "map.yaml", frame="map").frame == "map"


def test_a_map_without_the_key_is_in_the_frame_of_the_orchard_map_run_beside_it_else_map(tmp_path):
    save_map(dataclasses.replace(sample_grid(), frame="map"), tmp_path / "map.yaml")
    assert load_map(tmp_path / "map.yaml").frame == "map"
    (tmp_path / "summary.json").write_text('{"frame": "odom", "site": "orchard"}')
    assert load_map(tmp_path / "map.yaml").frame == "odom"


def test_a_frame_key_that_names_no_frame_is_refused(tmp_path):
    path = write_map(tmp_path, np.full((2, 2), 254, np.uint8), frame=3)
    with pytest.raises(MapFileError, match=r"map file .*: 'frame' must name a frame, got 3$"):
        load_map(path)


def test_the_saved_image_is_0_occupied_254_free_205_unknown_with_the_origin_at_the_lower_left(tmp_path):
    save_map(sample_grid(), tmp_path / "map.yaml")
    pixels = cv2.imread(str(tmp_path / "map.pgm"), cv2.IMREAD_UNCHANGED)
    assert pixels.shape == (6, 9) and pixels.dtype == np.uint8
    assert set(np.unique(pixels)) == {0, 205, 254}
    assert pixels[5, 0] == 0  # grid row 0 is the bottom image row
    assert pixels[0, 0] == 205
    assert (pixels[3, 2:7] == 0).all() and pixels[3, 1] == 254


def test_a_saved_map_loads_back_to_the_same_cells_and_geometry(tmp_path):
    grid = sample_grid()
    save_map(grid, tmp_path / "map.yaml")
    loaded = load_map(tmp_path / "map.yaml", frame="odom")
    np.testing.assert_array_equal(loaded.data, grid.data)
    assert loaded.resolution_m == 0.05 and loaded.origin_xy == (-1.25, 3.5) and loaded.frame == "odom"


def test_saving_a_loaded_map_rewrites_both_files_byte_for_byte(tmp_path):
    grid = OccupancyGrid(sample_grid().data, 0.1 + 0.2, (0.1 + 0.7, -1.0 / 3.0))
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    save_map(grid, tmp_path / "a" / "map.yaml")
    save_map(load_map(tmp_path / "a" / "map.yaml"), tmp_path / "b" / "map.yaml")
    for name in ("map.yaml", "map.pgm"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def test_intermediate_probabilities_are_saved_with_the_map_saver_thresholds(tmp_path):
    data = np.array([[0, 10, 20, 21, 64, 65, 100, -1]], dtype=np.int8)
    save_map(OccupancyGrid(data, 0.05), tmp_path / "map.yaml")
    pixels = cv2.imread(str(tmp_path / "map.pgm"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(pixels[0], [254, 254, 254, 205, 205, 0, 0, 205])


def test_a_grey_png_from_another_tool_loads_with_its_rows_flipped(tmp_path):
    image = np.array([[0, 254, 205], [254, 254, 0]], dtype=np.uint8)
    grid = load_map(write_map(tmp_path, image))
    np.testing.assert_array_equal(grid.data, [[0, 0, 100], [100, 0, -1]])
    assert grid.resolution_m == 0.1 and grid.origin_xy == (2.0, -1.0) and grid.frame == "map"
    assert tuple(grid.world_to_grid(np.array([2.05, -0.95]))) == (0, 0)


def test_the_nav2_default_free_threshold_reads_grey_205_as_free(tmp_path):
    grid = load_map(write_map(tmp_path, np.array([[205]], dtype=np.uint8), free_thresh=0.25))
    assert grid.data[0, 0] == 0


def test_negate_makes_white_pixels_occupied(tmp_path):
    grid = load_map(write_map(tmp_path, np.array([[0, 255]], dtype=np.uint8), negate=1))
    np.testing.assert_array_equal(grid.data, [[0, 100]])


def test_colour_pixels_are_judged_by_the_mean_of_their_channels(tmp_path):
    bgr = np.array([[[0, 0, 0], [255, 255, 255], [255, 0, 0], [255, 255, 0]]], dtype=np.uint8)
    grid = load_map(write_map(tmp_path, bgr))
    # means 0, 255, 85 (occ 0.67 > 0.65) and 170 (occ 0.33: unknown)
    np.testing.assert_array_equal(grid.data, [[100, 0, 100, -1]])


def test_trinary_mode_averages_alpha_in_the_way_nav2_does(tmp_path):
    bgra = np.array([[[0, 0, 0, 255], [0, 0, 0, 0], [255, 255, 255, 0], [254, 254, 254, 255]]], dtype=np.uint8)
    grid = load_map(write_map(tmp_path, bgra))
    # shades (0+0+0+255)/4, 0, 3*255/4, 254: occ 0.75, 1.0, 0.25, 0.004
    np.testing.assert_array_equal(grid.data, [[100, 100, -1, 0]])


def test_scale_mode_maps_between_the_thresholds_and_leaves_transparent_pixels_unknown(tmp_path):
    bgra = np.array([[[128, 128, 128, 255], [0, 0, 0, 255], [255, 255, 255, 255], [128, 128, 128, 254]]],
                    dtype=np.uint8)
    grid = load_map(write_map(tmp_path, bgra, mode="scale", free_thresh=0.25))
    occ = 1.0 - 128 / 255
    expected = int(np.rint((occ - 0.25) / (0.65 - 0.25) * 100))
    assert expected == 62
    np.testing.assert_array_equal(grid.data, [[62, 100, 0, -1]])


def test_raw_mode_takes_pixel_values_up_to_100_and_the_rest_as_unknown(tmp_path):
    grid = load_map(write_map(tmp_path, np.array([[0, 42, 100, 101, 255]], dtype=np.uint8), mode="raw"))
    np.testing.assert_array_equal(grid.data, [[0, 42, 100, -1, -1]])


def test_sixteen_bit_images_are_scaled_to_their_full_range(tmp_path):
    image = np.array([[0, 65535, 30000]], dtype=np.uint16)
    grid = load_map(write_map(tmp_path, image))
    np.testing.assert_array_equal(grid.data, [[100, 0, -1]])


def write_pgm(tmp_path, values: np.ndarray, maxval: int, comment=b"") -> str:
    """A binary PGM of `values` (one row) with the given maxval, as other tools write them."""
    pixels = values.astype(">u2" if maxval > 255 else np.uint8)
    header = b"P5\n" + comment + f"{values.size} 1\n{maxval}\n".encode()
    (tmp_path / "other.pgm").write_bytes(header + pixels.tobytes())
    return write_map(tmp_path, np.zeros((1, 1), np.uint8), name="unused.png", image="other.pgm")


@pytest.mark.parametrize("maxval", [100, 1000, 255, 65535])
def test_a_pgm_is_scaled_by_its_own_maxval(tmp_path, maxval):
    # white, black and mid-grey on the file's own scale: free, occupied, unknown
    values = np.rint(np.array([1.0, 0.0, 0.5]) * maxval)
    grid = load_map(write_pgm(tmp_path, values, maxval, comment=b"# written by another tool\n"))
    np.testing.assert_array_equal(grid.data, [[0, 100, -1]])


def test_a_non_zero_yaw_loads_with_a_warning_that_it_is_ignored(tmp_path):
    path = write_map(tmp_path, np.array([[0]], dtype=np.uint8), origin=[1.0, 2.0, 0.5])
    with pytest.warns(UserWarning, match="origin yaw 0.5 rad is ignored"):
        grid = load_map(path)
    assert grid.origin_xy == (1.0, 2.0)
    assert read_map_metadata(path).origin_yaw_rad == 0.5


def test_an_absolute_image_path_is_used_as_it_is(tmp_path):
    (tmp_path / "elsewhere").mkdir()
    image_path = tmp_path / "elsewhere" / "m.pgm"
    cv2.imwrite(str(image_path), np.array([[0, 254]], dtype=np.uint8))
    path = write_map(tmp_path, np.array([[0]], dtype=np.uint8), image=str(image_path))
    np.testing.assert_array_equal(load_map(path).data, [[100, 0]])


def test_a_missing_yaml_file_is_named(tmp_path):
    with pytest.raises(MapFileError, match=r"^map file not found: .*nothing\.yaml$"):
        load_map(tmp_path / "nothing.yaml")


def test_a_missing_image_is_named(tmp_path):
    path = write_map(tmp_path, np.array([[0]], dtype=np.uint8))
    (tmp_path / "other.png").unlink()
    with pytest.raises(MapFileError, match=r"^map image not found: .*other\.png$"):
        load_map(path)


def test_an_image_that_is_a_folder_is_named_as_one(tmp_path):
    path = write_map(tmp_path, np.array([[0]], dtype=np.uint8))
    (tmp_path / "other.png").unlink()
    (tmp_path / "other.png").mkdir()
    with pytest.raises(MapFileError, match=r"^map image .*other\.png is a folder, not an image file$"):
        load_map(path)


def test_an_unreadable_image_is_named(tmp_path):
    path = write_map(tmp_path, np.array([[0]], dtype=np.uint8))
    (tmp_path / "other.png").write_bytes(b"not an image at all")
    with pytest.raises(MapFileError, match=r"^map image .*other\.png cannot be read as an image$"):
        load_map(path)


def test_a_cut_off_pgm_is_named_and_opencv_prints_nothing_besides(tmp_path, capfd):
    # Before, OpenCV's own "[ERROR:0@1.8] global loadsave.cpp:1412 imdecode_ ... Unexpected end of
    # input stream" and a blank line came before the one-line error.
    save_map(sample_grid(), tmp_path / "map.yaml")
    pgm = tmp_path / "map.pgm"
    pgm.write_bytes(pgm.read_bytes()[:30])
    with pytest.raises(MapFileError, match=r"^map image .*map\.pgm cannot be read as an image$"):
        load_map(tmp_path / "map.yaml")
    assert capfd.readouterr().err == ""


def test_an_empty_image_file_is_unreadable(tmp_path):
    path = write_map(tmp_path, np.array([[0]], dtype=np.uint8))
    (tmp_path / "other.png").write_bytes(b"")
    with pytest.raises(MapFileError, match="cannot be read as an image"):
        load_map(path)


@pytest.mark.parametrize("free, occupied", [(0.7, 0.65), (0.5, 0.5), (-0.1, 0.65), (0.2, 1.5)])
def test_thresholds_out_of_order_or_range_are_refused(tmp_path, free, occupied):
    path = write_map(tmp_path, np.array([[0]], dtype=np.uint8), free_thresh=free, occupied_thresh=occupied)
    with pytest.raises(MapFileError, match=rf"thresholds must satisfy 0 <= free_thresh < occupied_thresh <= 1, "
                                           rf"got free_thresh {free} and occupied_thresh {occupied}$"):
        load_map(path)


@pytest.mark.parametrize("key", ["image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh"])
def test_a_missing_key_is_named(tmp_path, key):
    path = write_map(tmp_path, np.array([[0]], dtype=np.uint8), **{key: None})
    with pytest.raises(MapFileError, match=rf"^map file .*other\.yaml lacks '{key}'$"):
        load_map(path)


def test_the_mode_defaults_to_trinary_when_absent(tmp_path):
    path = write_map(tmp_path, np.array([[0]], dtype=np.uint8))
    assert read_map_metadata(path).mode == "trinary"


@pytest.mark.parametrize("keys, message", [
    ({"mode": "binary"}, r"'mode' must be one of trinary, scale, raw, got 'binary'"),
    ({"origin": [1.0, 2.0]}, r"'origin' must be \[x, y, yaw\], got \[1.0, 2.0\]"),
    ({"resolution": 0}, r"'resolution' must be positive, got 0.0"),
    ({"resolution": "fine"}, r"'resolution' must be a finite number, got 'fine'"),
    ({"negate": 2}, r"'negate' must be 0 or 1, got 2"),
    ({"image": ""}, r"'image' must name an image file, got ''"),
])
def test_bad_values_are_named(tmp_path, keys, message):
    path = write_map(tmp_path, np.array([[0]], dtype=np.uint8), **keys)
    with pytest.raises(MapFileError, match=message):
        load_map(path)


def test_a_yaml_file_that_is_not_yaml_is_refused(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("image: [unclosed\n")
    with pytest.raises(MapFileError, match=r"^map file .*broken\.yaml is not valid YAML: "):
        load_map(path)


def test_a_yaml_file_without_a_mapping_is_refused(tmp_path):
    path = tmp_path / "list.yaml"
    path.write_text("- 1\n- 2\n")
    with pytest.raises(MapFileError, match="must hold a mapping of map_server keys"):
        load_map(path)


def test_saving_into_a_missing_folder_is_refused(tmp_path):
    with pytest.raises(MapFileError, match=r"^cannot save map: folder .*nowhere does not exist$"):
        save_map(sample_grid(), tmp_path / "nowhere" / "map.yaml")


def test_saving_needs_a_yaml_file_name(tmp_path):
    with pytest.raises(MapFileError, match=r"^map file name must end in \.yaml, got .*map\.pgm$"):
        save_map(sample_grid(), tmp_path / "map.pgm")
