"""A bag without /tf_static (another robot's recording): `orchard-map` and `orchard-localize` take the
mounts from `--T-base-lidar` / `--T-base-imu`, the options their error message asks for.

The bag: 6 s of the simulator's orchard with `tf_static: omit`; its true mounts are the
simulator's defaults (LiDAR 0.25, 0, 1.15 m level; IMU 0.13, 0.05, 0.80 m turned 90 deg about z).
"""

import json

import pytest
from typer.testing import CliRunner

from datasets.config import from_dict
from slam.cli import localize_app, map_app

runner = CliRunner()
T_BASE_LIDAR = "0.25,0,1.15,0,0,0,1"
T_BASE_IMU = "0.13,0.05,0.8,0,0,0.7071068,0.7071068"


@pytest.fixture(scope="module")
def untransformed_run(tmp_path_factory):
    from datasets.sim.config import SimConfig
    from datasets.sim.run import simulate

    out = tmp_path_factory.mktemp("no-tf-static")
    simulate(from_dict(SimConfig, {"duration_s": 6.0, "seed": 2, "tf_static": {"mode": "omit"}}), out)
    return out


def test_orchard_map_without_tf_static_names_the_missing_mount_and_its_option(untransformed_run, tmp_path):
    result = runner.invoke(map_app, [str(untransformed_run / "bag"), "-o", str(tmp_path)])
    assert result.exit_code == 1, result.output
    assert result.output.strip() == (
        "orchard-map: error: no extrinsic for the imu frame 'imu_link' relative to 'lidar_link': give --T-base-imu, "
        "set it in the config, or provide /tf_static or a URDF (static frames: none)")


def test_orchard_map_takes_the_mounts_from_the_options(untransformed_run, tmp_path):
    result = runner.invoke(map_app, [str(untransformed_run / "bag"), "-o", str(tmp_path), "--T-base-lidar", T_BASE_LIDAR,
                                     "--T-base-imu", T_BASE_IMU, "--ground-truth",
                                     str(untransformed_run / "ground_truth.tum"), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["odometry"]["extrinsics_lidar"] == "config" and summary["odometry"]["extrinsics_imu"] == "config"
    assert summary["odometry"]["ate_rmse_m"] < 0.02, summary["odometry"]  # 0.0100 m


def test_orchard_localize_takes_the_lidar_mount_from_its_option(untransformed_run, tmp_path):
    args = [str(untransformed_run / "bag"), "--map", str(untransformed_run / "ground_truth_map.yaml"),
            "--initial-pose", "-3,2,0", "--ground-truth", str(untransformed_run / "ground_truth.tum"),
            "-o", str(tmp_path), "--json"]
    refused = runner.invoke(localize_app, args)
    assert refused.exit_code == 1, refused.output
    assert refused.output.strip().splitlines()[-1] == (
        "orchard-localize: error: no extrinsic for the lidar frame 'lidar_link' relative to 'base_link': give "
        "--T-base-lidar, set it in the config, or provide /tf_static or a URDF (static frames: none)")
    result = runner.invoke(localize_app, args + ["--T-base-lidar", T_BASE_LIDAR])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["extrinsics_scan"] == "config"
    assert summary["position_rmse_m"] < 0.06, summary  # 0.031 m


@pytest.mark.parametrize("app, name", [(map_app, "orchard-map"), (localize_app, "orchard-localize")])
def test_a_malformed_mount_option_fails_before_any_work(untransformed_run, tmp_path, app, name):
    args = [str(untransformed_run / "bag"), "-o", str(tmp_path / "out"), "--T-base-imu", "0,0,1"]
    if app is localize_app:
        args += ["--map", str(untransformed_run / "ground_truth_map.yaml")]
    result = runner.invoke(app, args)
    assert result.exit_code == 1, result.output
    assert result.output.strip() == f"{name}: error: T_base_imu must be 'x,y,z,qx,qy,qz,qw', got '0,0,1'"
