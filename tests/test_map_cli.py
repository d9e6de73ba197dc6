"""`orchard-clean-map`: files, JSON summary, config dump and one-line errors."""

import json

import cv2
import numpy as np
import yaml
from typer.testing import CliRunner

from datasets.map_io import load_map, save_map
from datasets.pictures import grid_image
from datasets.records import OccupancyGrid, Trajectory
from datasets.trajectory_io import write_tum
from mapping.cli import clean_map_app

runner = CliRunner()


def noisy_map(tmp_path):
    data = np.full((80, 120), -1, dtype=np.int8)
    data[10:70, 10:110] = 0
    data[10, 10:110] = data[69, 10:110] = 100
    data[10:70, 10] = data[10:70, 109] = 100
    data[40:42, 60:62] = 100  # a 0.1 m trunk
    data[25, 30] = data[55, 90] = 100  # speckle
    save_map(OccupancyGrid(data, 0.05, (1.0, 2.0)), tmp_path / "map.yaml")
    return tmp_path / "map.yaml"


def test_the_command_writes_the_cleaned_map_and_a_before_after_picture(tmp_path):
    result = runner.invoke(clean_map_app, [str(noisy_map(tmp_path)), "-o", str(tmp_path / "out" / "clean.yaml"),
                                           "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["passes"]["speckle"] == 2
    before = load_map(tmp_path / "map.yaml")
    cleaned = load_map(tmp_path / "out" / "clean.yaml")  # its clean.pgm decodes into the grid
    assert cleaned.shape == (80, 120) and cleaned.origin_xy == (1.0, 2.0)
    assert (cleaned.data[40:42, 60:62] == 100).all() and cleaned.data[25, 30] == 0
    # The summary counts the cells of the files it names.
    assert summary["shape"] == [80, 120] and summary["picture"] == str(tmp_path / "out" / "clean.png")
    for grid, key in ((before, "before"), (cleaned, "after")):
        counts = {"occupied": int((grid.data == 100).sum()), "free": int((grid.data == 0).sum()),
                  "unknown": int((grid.data < 0).sum())}
        assert summary[key] == counts, key
    # clean.png: a 34-pixel title band over the two maps at one pixel a cell, 10 pixels apart, each
    # panel exactly the grid's picture (no tree rows in this map, so nothing is drawn on the second).
    picture = cv2.imread(str(tmp_path / "out" / "clean.png"))
    assert picture is not None and picture.shape == (34 + 80, 120 + 10 + 120, 3)
    np.testing.assert_array_equal(picture[34:, :120], grid_image(before))
    np.testing.assert_array_equal(picture[34:, 130:], grid_image(cleaned))
    assert (picture[34:, 130:] == 0).all(axis=2).sum() == summary["after"]["occupied"]


def test_cleaning_the_output_again_changes_no_cell(tmp_path):
    first = tmp_path / "first.yaml"
    runner.invoke(clean_map_app, [str(noisy_map(tmp_path)), "-o", str(first)])
    result = runner.invoke(clean_map_app, [str(first), "-o", str(tmp_path / "second.yaml"), "--json"])
    assert result.exit_code == 0
    assert sum(json.loads(result.stdout)["passes"].values()) == 0
    assert (tmp_path / "first.pgm").read_bytes() == (tmp_path / "second.pgm").read_bytes()


def test_a_trajectory_and_keep_out_polygons_are_honoured(tmp_path):
    traj = tmp_path / "traj.tum"
    poses = np.tile(np.eye(4), (3, 1, 1))
    poses[:, 0, 3] = [2.0, 3.0, 4.0]
    poses[:, 1, 3] = 3.5
    write_tum(traj, Trajectory(np.arange(3) * 10**9, poses, "map"))
    (tmp_path / "zones.yaml").write_text("keep_out:\n  - [[3.0, 3.0], [3.5, 3.0], [3.5, 3.5], [3.0, 3.5]]\n")
    out = tmp_path / "clean.yaml"
    result = runner.invoke(clean_map_app, [str(noisy_map(tmp_path)), "-o", str(out), "--trajectory", str(traj),
                                           "--polygons", str(tmp_path / "zones.yaml"), "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["passes"]["zones"] >= 100
    assert load_map(out).data[tuple(load_map(out).world_to_grid(np.array([3.25, 3.25])))] == 100


def test_a_missing_map_is_one_line_and_exit_status_1(tmp_path):
    result = runner.invoke(clean_map_app, [str(tmp_path / "none.yaml"), "-o", str(tmp_path / "out.yaml")])
    assert result.exit_code == 1
    assert result.output.strip() == f"orchard-clean-map: error: map file not found: {tmp_path / 'none.yaml'}"


def test_an_output_that_is_not_yaml_is_refused(tmp_path):
    result = runner.invoke(clean_map_app, [str(noisy_map(tmp_path)), "-o", str(tmp_path / "out.pgm")])
    assert result.exit_code == 1
    assert result.output.strip() == f"orchard-clean-map: error: output must be a .yaml file name, got {tmp_path / 'out.pgm'}"


def test_dump_config_prints_the_cleanup_settings(tmp_path):
    (tmp_path / "cfg.yaml").write_text("speckle_max_cells: 5\noutside: occupied\n")
    result = runner.invoke(clean_map_app, [str(tmp_path / "m.yaml"), "-o", str(tmp_path / "o.yaml"),
                                           "--config", str(tmp_path / "cfg.yaml"), "--dump-config"])
    assert result.exit_code == 0
    dumped = yaml.safe_load(result.stdout)
    assert dumped["speckle_max_cells"] == 5 and dumped["outside"] == "occupied" and dumped["boundary"] == "reachable"


def test_a_bad_config_value_is_named(tmp_path):
    (tmp_path / "cfg.yaml").write_text("outside: purple\n")
    result = runner.invoke(clean_map_app, [str(noisy_map(tmp_path)), "-o", str(tmp_path / "o.yaml"),
                                           "--config", str(tmp_path / "cfg.yaml")])
    assert result.exit_code == 1
    assert result.output.strip() == "orchard-clean-map: error: CleanupConfig: cleanup outside must be one of unknown, occupied"


def test_version_is_printed():
    result = runner.invoke(clean_map_app, ["--version"])
    assert result.exit_code == 0 and result.stdout.startswith("orchard-slam ")


def test_a_map_cleaned_into_another_folder_keeps_the_frame_of_the_orchard_map_run(tmp_path):
    """orchard-map's map is in its odometry frame; cleaned elsewhere it was taken for "map", and
    orchard-localize then scored it against map-frame ground truth (3.6 m off on a 25 s orchard run)."""
    from slam.localize_pipeline import map_frame_of

    run = tmp_path / "run"
    run.mkdir()
    map_yaml = noisy_map(run)
    (run / "summary.json").write_text(json.dumps({"frame": "odom", "site": "generic"}))
    result = runner.invoke(clean_map_app, [str(map_yaml), "-o", str(tmp_path / "site" / "clean.yaml")])
    assert result.exit_code == 0, result.output
    assert yaml.safe_load((tmp_path / "site" / "clean.yaml").read_text())["frame"] == "odom"
    assert map_frame_of(tmp_path / "site" / "clean.yaml") == "odom"
    assert load_map(tmp_path / "site" / "clean.yaml").frame == "odom"
