"""orchard-calibrate options that a run would ignore: --lidar-topic with --trajectory (the given poses
replace the LiDAR odometry), and --imu-topic or --base-frame with a EuRoC folder (one IMU, no
/tf_static). Before, each ran to the end without a word about the option: a user who named the LiDAR
to calibrate against got the trajectory's frame instead. Now each is one line naming the option."""

import pytest
from typer.testing import CliRunner

from calibration.cli import calibrate_app
from tests.conftest import require_file
from tests.test_unseen_tum_stamp_units import _tum

runner = CliRunner()


def test_a_lidar_topic_with_given_poses_is_refused(tmp_path):
    tum = _tum(tmp_path / "poses.tum", ["1.0", "2.0"])
    result = runner.invoke(calibrate_app, [str(tmp_path / "bag"), "--trajectory", str(tum), "--lidar-topic", "/points",
                                           "-o", str(tmp_path / "out")])
    assert result.exit_code == 1
    assert result.output.strip() == ("orchard-calibrate: error: --trajectory gives the poses, so no LiDAR odometry runs: "
                                     "it takes no --lidar-topic (/points)")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("option", [("--imu-topic", "/imu0"), ("--base-frame", "base_link")])
def test_an_option_a_euroc_folder_has_no_use_for_is_refused(tmp_path, shared_data, option):
    euroc = require_file(shared_data / "euroc_v102")
    tum = _tum(tmp_path / "poses.tum", ["1403715524.0", "1403715525.0"])
    result = runner.invoke(calibrate_app, [str(euroc), "--trajectory", str(tum), *option, "-o", str(tmp_path / "out")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"orchard-calibrate: error: {euroc}: a EuRoC folder has one IMU (imu0) and no /tf_static: it takes no {option[0]}")
