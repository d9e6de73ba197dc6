"""orchard-localize and orchard-calibrate on an Ouster stream stamped at the sweep's end (header =
last point's time, `t` counted from the sweep's start), as orchard-sim writes it with
lidar.stamp_at end: its log times are its header stamps, so nothing in the bag tells.

Before, neither command had --lidar-header-stamp nor said a word: localisation on the 4 s
orchard-rows bag (seed 3) 0.062 m RMSE against 0.027 m start-stamped, and calibration on the 15 s
calibration bag (seed 0, true offset 0) a time offset of +0.0995 s, one sweep off. Now both say
what orchard-odometry says, and with --lidar-header-stamp end follow the start-stamped runs exactly.
"""

import json

import pytest
import yaml
from typer.testing import CliRunner

runner = CliRunner()
UNTOLD = ("/points: Ouster point times 't' read from a header stamp at the sweep's start; the log times cannot tell "
          "(they are the header stamps): a driver that stamps the sweep's end needs --lidar-header-stamp end")


def warnings_of(output: str, command: str) -> list[str]:
    return [line.removeprefix(f"{command}: warning: ") for line in output.splitlines()
            if line.startswith(f"{command}: warning: ")]


def ouster(scenario: str, duration_s: float, seed: int, at: str):
    from datasets.sim import cached_run

    return cached_run(scenario, duration_s, seed, lidar={"layout": "ouster", "stamp_at": at})


def localize(run, out, *options):
    from datasets.trajectory_io import read_tum
    from datasets.transforms import yaw_of
    from slam.cli import localize_app

    T = read_tum(run / "ground_truth.tum").poses[0]
    result = runner.invoke(localize_app, [str(run / "bag"), "--map", str(run / "ground_truth_map.yaml"),
                                          "--initial-pose", f"{T[0, 3]},{T[1, 3]},{yaw_of(T)}",
                                          "--ground-truth", str(run / "ground_truth.tum"), "-o", str(out), *options])
    assert result.exit_code == 0, result.output
    return json.loads((out / "summary.json").read_text()), warnings_of(result.output, "orchard-localize")


def calibrate(bag, out, *options):
    from calibration.cli import calibrate_app

    result = runner.invoke(calibrate_app, [str(bag), "-o", str(out), *options])
    assert result.exit_code == 0, result.output
    return json.loads((out / "summary.json").read_text()), warnings_of(result.output, "orchard-calibrate")


def test_localize_on_an_end_stamped_ouster_bag_warns_and_follows_the_start_stamped_run_with_the_option(tmp_path):
    start, _ = localize(ouster("orchard-rows", 4.0, 3, "start"), tmp_path / "start")
    end_run = ouster("orchard-rows", 4.0, 3, "end")
    untold, said = localize(end_run, tmp_path / "end")
    assert said == [UNTOLD]  # before: no word
    assert untold["position_rmse_m"] > 2 * start["position_rmse_m"]  # 0.062 against 0.027 m: one sweep late
    told, said = localize(end_run, tmp_path / "told", "--lidar-header-stamp", "end")
    assert said == []
    assert told["position_rmse_m"] == pytest.approx(start["position_rmse_m"], abs=1e-9)
    config = yaml.safe_load((tmp_path / "told" / "config.yaml").read_text())
    assert config["lio"]["lidar_header_stamp"] == "end"


@pytest.fixture(scope="module")
def calibration_bags():
    return ouster("calibration", 15.0, 0, "start") / "bag", ouster("calibration", 15.0, 0, "end") / "bag"


def test_calibrate_on_an_end_stamped_ouster_bag_warns_and_its_offset_is_right_with_the_option(calibration_bags,
                                                                                             tmp_path):
    start_bag, end_bag = calibration_bags
    start, _ = calibrate(start_bag, tmp_path / "start")
    untold, said = calibrate(end_bag, tmp_path / "end")
    assert said == [UNTOLD]  # before: no word
    assert untold["time_offset_s"] == pytest.approx(0.1, abs=0.005)  # +0.0995 s: one sweep off the true 0
    told, said = calibrate(end_bag, tmp_path / "told", "--lidar-header-stamp", "end")
    assert said == []
    assert abs(told["time_offset_s"]) < 0.002  # -0.0004 s
    assert told["time_offset_s"] == pytest.approx(start["time_offset_s"], abs=1e-9)
    config = yaml.safe_load((tmp_path / "told" / "config.yaml").read_text())
    assert config["odometry"]["lidar_header_stamp"] == "end"


def test_calibrates_later_odometry_segments_read_the_sweeps_as_set(calibration_bags, tmp_path):
    # a spawned segment starts from the default: before, its sweeps were read from the start and
    # 'the LiDAR odometry's segments share no sweep after 3 s of warm-up'
    start_bag, end_bag = calibration_bags
    (tmp_path / "two.yaml").write_text("min_segment_s: 5.0\nsegment_warmup_s: 3.0\n")
    two = ("--config", str(tmp_path / "two.yaml"))
    start, _ = calibrate(start_bag, tmp_path / "start", *two)
    told, _ = calibrate(end_bag, tmp_path / "told", *two, "--lidar-header-stamp", "end")
    assert told["lidar_odometry"]["processes"] == 2
    assert told["time_offset_s"] == pytest.approx(start["time_offset_s"], abs=1e-9)


def test_a_bad_or_ignored_lidar_header_stamp_is_one_line(calibration_bags, tmp_path):
    from calibration.cli import calibrate_app
    from slam.cli import localize_app

    _, end_bag = calibration_bags
    for app, extra, command in ((localize_app, ["--map", str(tmp_path / "m.yaml")], "orchard-localize"),
                                (calibrate_app, [], "orchard-calibrate")):
        result = runner.invoke(app, [str(end_bag), *extra, "-o", str(tmp_path / "x"), "--lidar-header-stamp", "middle"])
        assert result.exit_code == 1
        assert result.output.strip().endswith(f"{command}: error: --lidar-header-stamp must be start or end, got 'middle'")
    (tmp_path / "poses.tum").write_text("0 0 0 0 0 0 0 1\n")
    result = runner.invoke(calibrate_app, [str(end_bag), "--trajectory", str(tmp_path / "poses.tum"), "-o",
                                           str(tmp_path / "y"), "--lidar-header-stamp", "end"])
    assert result.exit_code == 1
    assert result.output.strip().endswith("orchard-calibrate: error: --trajectory gives the poses, so no LiDAR "
                                          "odometry runs: it takes no --lidar-header-stamp (end)")
