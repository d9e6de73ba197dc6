"""An IMU too slow for the initialisation is named by its rate, with the window that would take it.

The initialisation takes 10 samples within init_window_s (0.5 s): a 10 Hz IMU never gives them. On
the first 8 s of the orchard-rows bag with every 20th IMU sample kept, the run went LiDAR-only with
'IMU coverage on /imu too short to initialise (80 samples over the scans)', which sends the user
looking for a short recording; the IMU covers every scan.
"""

import json

from typer.testing import CliRunner

from tests.conftest import copy_sim_bag


def every_20th_imu_sample():
    count = [-1]

    def edit(topic, record):
        if topic == "/imu":
            count[0] += 1
            return [(topic, record)] if count[0] % 20 == 0 else []
        return [(topic, record)]
    return edit


def _run(run, bag, out, *options):
    from slam.cli import odometry_app

    result = CliRunner().invoke(odometry_app, [str(bag), "--end", "8", "--ground-truth", str(run / "ground_truth.tum"),
                                               "-o", str(out), *options])
    assert result.exit_code == 0, result.output
    return result, json.loads((out / "summary.json").read_text())


def test_a_10_hz_imu_is_named_by_its_rate_and_the_window_it_needs_is_given(tmp_path):
    from datasets.sim import cached_run

    run = cached_run("orchard-rows", 20.0, 0)
    bag = copy_sim_bag(run / "bag", tmp_path / "bag", every_20th_imu_sample())
    result, lidar_only = _run(run, bag, tmp_path / "run")
    line = ("the IMU on /imu runs at 10 Hz, too slow to initialise (10 samples within init_window_s 0.5 s take 20 Hz "
            "or more; imu.init_window_s: 1.5 would give them): ran LiDAR-only")
    assert f"orchard-odometry: warning: {line}" in result.output.splitlines()
    assert lidar_only["mode"] == "lidar" and line in lidar_only["warnings"]

    config = tmp_path / "window.yaml"
    config.write_text("imu:\n  init_window_s: 1.5\n")
    _, fused = _run(run, bag, tmp_path / "fused", "--config", str(config))
    assert fused["mode"] == "lio" and fused["resets"] == 0 and not fused["warnings"]
    assert fused["ate_rmse_m"] < lidar_only["ate_rmse_m"]
