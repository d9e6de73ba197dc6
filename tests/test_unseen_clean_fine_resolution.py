"""Cleaning maps finer than the cleanup's working resolution (1-10 mm a cell: a survey scanner's,
or a map resampled finer): the same map as at 5 cm, carried to the fine cells, in memory a few
times the map's own, and a map too large for the machine refused in one line before it is read."""

import tracemalloc

import numpy as np
import pytest
from typer.testing import CliRunner

from datasets.map_io import load_map, save_map
from datasets.records import OccupancyGrid
from mapping import cleanup, fine_cleanup, map_blocks
from mapping.cleanup import clean_map
from mapping.cli import clean_map_app
from mapping.config import CleanupConfig
from mapping.errors import MappingError
from mapping.working_grid import WorkingGrid
from tests.test_cleanup import RES, inject_noise, orchard_truth

# speckle and unknown islands are sized in cells: off, so that the passes sized in metres alone decide
METRE_PASSES = CleanupConfig(speckle_max_cells=0, unknown_island_max_cells=0)


def upsampled(data: np.ndarray, n: int) -> np.ndarray:
    return np.repeat(np.repeat(data, n, axis=0), n, axis=1)


@pytest.mark.parametrize("n", [2, 5])
def test_a_map_drawn_at_5_cm_and_upsampled_cleans_to_the_upsampled_clean_map(n):
    truth, lanes = orchard_truth()
    noisy, _ = inject_noise(truth)
    coarse, coarse_report = clean_map(OccupancyGrid(noisy, RES, (-3.0, 2.0)), METRE_PASSES,
                                      trajectory_xy=lanes + (-3, 2))
    fine, report = clean_map(OccupancyGrid(upsampled(noisy, n), RES / n, (-3.0, 2.0)), METRE_PASSES,
                             trajectory_xy=lanes + (-3, 2))
    np.testing.assert_array_equal(fine.data, upsampled(coarse.data, n))
    assert report["working_resolution_m"] == pytest.approx(RES)
    assert report["rows"] == coarse_report["rows"] and report["rows"]["rows"] == 4
    assert report["rounds"] == coarse_report["rounds"]
    assert report["passes"] == {name: cells * n * n for name, cells in coarse_report["passes"].items()}
    assert coarse_report["passes"]["leaks"] > 0 and coarse_report["passes"]["gaps"] > 0


def test_a_map_at_the_working_resolution_or_coarser_is_cleaned_as_before():
    truth, lanes = orchard_truth()
    noisy, _ = inject_noise(truth)
    for res in (0.05, 0.03):  # one working cell per map cell
        grid = OccupancyGrid(noisy, res)
        cleaned, report = clean_map(grid, CleanupConfig(), trajectory_xy=lanes * res / RES)
        assert "working_resolution_m" not in report and report["passes"]["speckle"] > 0


def test_the_passes_sized_in_cells_give_in_tiles_what_they_give_on_the_whole_map(monkeypatch):
    rng = np.random.default_rng(0)
    for trial in range(6):
        k = (2, 3, 5)[trial % 3]
        h, w = rng.integers(60, 140, 2)
        blocks = rng.choice(np.array([-1, 0, 100], np.int8), size=(h // k + 1, w // k + 1), p=[0.3, 0.5, 0.2])
        t = upsampled(blocks, k)[:h, :w].copy()
        noise = rng.random((h, w)) < (0.02 if trial < 3 else 0.5)
        t[noise] = rng.choice(np.array([-1, 0, 100], np.int8), size=int(noise.sum()))
        hits = rng.integers(0, 30, (h, w))
        for tile in (7, 16, 1000):
            monkeypatch.setattr(fine_cleanup, "tiles", lambda shape, halo, tile=tile: map_tiles(shape, halo, tile))
            for m in (1, 2, 12):
                work = WorkingGrid(t.copy(), k, OccupancyGrid(t, 0.01))
                changed = fine_cleanup.remove_speckle_in_tiles(work, m, hits >= 20)
                expected = cleanup.remove_speckle(t, m, hits, 20)
                np.testing.assert_array_equal(work.t, expected)
                assert changed == int((expected != t).sum())
                work = WorkingGrid(t.copy(), k, OccupancyGrid(t, 0.01))
                changed = fine_cleanup.fill_unknown_islands_in_tiles(work, 4 * m)
                expected = cleanup.fill_unknown_islands(t, 4 * m)
                np.testing.assert_array_equal(work.t, expected)
                assert changed == int((expected != t).sum())


def map_tiles(shape, halo, tile):
    from mapping.working_grid import tiles

    return tiles(shape, halo, tile)


def test_cleaning_a_1_cm_map_holds_a_few_bytes_a_cell():
    truth, lanes = orchard_truth()
    noisy, _ = inject_noise(truth)
    grid = OccupancyGrid(upsampled(noisy, 5), RES / 5)  # 1600 x 2600 cells
    clean_map(OccupancyGrid(upsampled(noisy[:100, :100], 5), RES / 5))  # the kernels loaded
    tracemalloc.start()
    try:
        cleaned, report = clean_map(grid, CleanupConfig(), trajectory_xy=lanes)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    cells = grid.data.size
    # the cells cleaned, their copy returned, and the labels of one tile (here the whole map): 6.1
    assert peak <= 8 * cells, f"{peak / cells:.1f} bytes a cell"
    assert report["rows"]["rows"] == 4 and report["passes"]["leaks"] > 0


def test_map_files_read_and_written_in_blocks_are_those_of_map_io(tmp_path, monkeypatch):
    truth, _ = orchard_truth()
    noisy, _ = inject_noise(truth)
    grid = OccupancyGrid(noisy, RES, (-1.5, 2.25), frame="odom")
    save_map(grid, tmp_path / "a.yaml")
    monkeypatch.setattr(map_blocks, "BLOCK_ROWS", 37)
    map_blocks.save_map_in_blocks(grid, tmp_path / "b.yaml")
    assert (tmp_path / "a.pgm").read_bytes() == (tmp_path / "b.pgm").read_bytes()
    assert (tmp_path / "a.yaml").read_text() == (tmp_path / "b.yaml").read_text().replace("b.pgm", "a.pgm")
    loaded = map_blocks.load_map_in_blocks(tmp_path / "b.yaml")
    expected = load_map(tmp_path / "a.yaml")
    np.testing.assert_array_equal(loaded.data, expected.data)
    assert (loaded.resolution_m, loaded.origin_xy, loaded.frame) == (expected.resolution_m, expected.origin_xy, "odom")


@pytest.mark.parametrize("maxval, mode", [(255, "trinary"), (100, "scale"), (1000, "raw"), (65535, "scale")])
def test_binary_pgm_pixels_read_from_the_file_give_the_cells_map_io_gives(tmp_path, maxval, mode):
    pixels = np.random.default_rng(maxval).integers(0, maxval + 1, (61, 47))
    data = pixels.astype(np.uint8 if maxval < 256 else ">u2").tobytes()
    (tmp_path / "m.pgm").write_bytes(f"P5\n# a comment\n47 61\n{maxval}\n".encode() + data)
    (tmp_path / "m.yaml").write_text(f"image: m.pgm\nmode: {mode}\nresolution: 0.002\norigin: [1.0, 2.0, 0.0]\n"
                                     "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    assert map_blocks._binary_pgm(tmp_path / "m.pgm") is not None
    np.testing.assert_array_equal(map_blocks.load_map_in_blocks(tmp_path / "m.yaml").data,
                                  load_map(tmp_path / "m.yaml").data)


def test_a_map_too_large_to_clean_is_refused_in_one_line_before_it_is_read(tmp_path):
    # a 1 mm map of a 200 m x 150 m site: 3e10 cells; only the header is written
    (tmp_path / "huge.pgm").write_bytes(b"P5\n200000 150000\n255\n" + bytes(1000))
    (tmp_path / "huge.yaml").write_text("image: huge.pgm\nresolution: 0.001\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
                                        "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    result = CliRunner().invoke(clean_map_app, [str(tmp_path / "huge.yaml"), "-o", str(tmp_path / "out.yaml")])
    assert result.exit_code == 1
    line = result.output.strip()
    assert "\n" not in line
    assert line.startswith(f"orchard-clean-map: error: map {tmp_path / 'huge.yaml'}: 200000 x 150000 cells at 0.001 m "
                           "(3e+10 cells) needs about 105.6 GB to clean, ")
    assert "available: resample it to " in line and line.endswith(" m or coarser")
    assert not (tmp_path / "out.yaml").exists()


def test_a_png_beyond_what_opencv_decodes_is_named_in_one_line(tmp_path):
    # only the header: 40000 x 30000 pixels (1.2e9), 8-bit grey
    header = b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR" + (40000).to_bytes(4, "big") + (30000).to_bytes(4, "big")
    (tmp_path / "big.png").write_bytes(header + b"\x08\x00\x00\x00\x00" + bytes(100))
    (tmp_path / "big.yaml").write_text("image: big.png\nresolution: 0.001\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
                                       "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    with pytest.raises(MappingError, match=r"^map image .*big.png: 40000 x 30000 pixels, more than OpenCV decodes "
                                           r"\(1\.07e\+09\): save it as a binary PGM \(P5\), which is read as stored$"):
        map_blocks.load_map_in_blocks(tmp_path / "big.yaml")


def test_a_fine_map_cleaned_from_its_file_gives_the_clean_map_and_a_picture_of_bounded_size(tmp_path):
    truth, lanes = orchard_truth()
    noisy, _ = inject_noise(truth)
    save_map(OccupancyGrid(upsampled(noisy, 10), RES / 10), tmp_path / "fine.yaml")  # 3200 x 5200 cells
    result = CliRunner().invoke(clean_map_app, [str(tmp_path / "fine.yaml"), "-o", str(tmp_path / "clean.yaml")])
    assert result.exit_code == 0, result.output
    cleaned = load_map(tmp_path / "clean.yaml")
    coarse, _ = clean_map(OccupancyGrid(noisy, RES), CleanupConfig())
    assert cleaned.shape == (3200, 5200) and cleaned.resolution_m == pytest.approx(0.005)
    # the passes sized in metres as at 5 cm; speckle of 5 cm cells is not speckle of 5 mm ones
    agree = (cleaned.data == upsampled(coarse.data, 10)).mean()
    assert agree >= 0.99, agree
    import cv2

    picture = cv2.imread(str(tmp_path / "clean.png"))
    assert max(picture.shape[:2]) <= 2 * 4096 + 10
