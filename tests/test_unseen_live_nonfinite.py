"""Live messages with a NaN or inf value are skipped and counted as the bag readers drop them
offline (datasets.bag_stamps.finite_values). Before, one /odom message whose x and linear twist were
NaN, replayed into orchard-localize --live, reached the filter: 'filter: update failed: odometry pose
must be three finite numbers x, y, yaw, got [nan nan 0.]' and the scan it covered was dropped
(filter_error). An IMU sample, which the live localiser does not subscribe to, is decoded by the same
rule wherever it is."""

import numpy as np
import pytest

from datasets.bag_writer import BagWriter
from datasets.live_codec import MalformedMessageError, MessageBuilder, message_to_record
from datasets.map_io import save_map
from datasets.records import ImuSample, LaserScan2D, StaticTransform, WheelOdometry
from datasets.transforms import se2
from test_replay import T0, localize_replayed
from test_unseen_live_start import open_grid

NOT_FINITE = "a value not finite (NaN or inf)"


def _nan_pose(x):
    T = se2(x, 0.0, 0.0)
    T[0, 3] = np.nan
    return T


@pytest.mark.parametrize("record", [
    WheelOdometry(T0, _nan_pose(0.1), [0.5, 0, 0], [0, 0, 0]),
    WheelOdometry(T0, se2(0.1, 0, 0), [0.5, 0, 0], [0, 0, np.inf]),
    ImuSample(T0, np.array([np.nan, 0.0, 0.0]), np.array([0.0, 0.0, 9.81]), "imu_link"),
    ImuSample(T0, np.zeros(3), np.array([0.0, 0.0, np.inf]), "imu_link"),
], ids=["odom-pose-nan", "odom-twist-inf", "imu-gyro-nan", "imu-accel-inf"])
def test_a_decoded_message_with_a_value_not_finite_is_malformed(record):
    msgtype, message = MessageBuilder().record(record)
    with pytest.raises(MalformedMessageError, match=r"\(NaN or inf\)$") as caught:
        message_to_record(msgtype, message)
    assert str(caught.value) == f"{msgtype}: {NOT_FINITE}"


def test_finite_messages_decode_as_before():
    odom = WheelOdometry(T0, se2(0.1, 0.2, 0.3), [0.5, 0, 0], [0, 0, 0.1])
    got = message_to_record(*MessageBuilder().record(odom))
    np.testing.assert_allclose(got.T_odom_base, odom.T_odom_base, atol=1e-12)
    imu = ImuSample(T0, np.array([0.01, 0.0, 0.0]), np.array([0.0, 0.0, 9.81]), "imu_link")
    np.testing.assert_allclose(message_to_record(*MessageBuilder().record(imu)).gyro, imu.gyro)


def _spoiled_bag(path, seconds=2.0):
    """odom at 50 Hz (message 40 with x and linear twist NaN), IMU at 200 Hz (one gyro NaN), scan at
    10 Hz, one tf_static."""
    with BagWriter(path) as writer:
        writer.write_static_transforms([StaticTransform("base_link", "laser", se2(0.3, 0.0, 0.0))], T0)
        for k in range(int(50 * seconds)):
            stamp = T0 + k * 20_000_000
            pose, v = (_nan_pose(0.01 * k), np.nan) if k == 40 else (se2(0.01 * k, 0.0, 0.0), 0.5)
            writer.write("/odom", WheelOdometry(stamp, pose, [v, 0, 0], [0, 0, 0]))
            for j in range(4):
                gyro = np.array([np.nan if (k, j) == (50, 0) else 0.0, 0.0, 0.0])
                writer.write("/imu", ImuSample(stamp + j * 5_000_000, gyro, np.array([0.0, 0.0, 9.81]), "base_link"))
            if k % 5 == 0:
                writer.write("/scan", LaserScan2D(stamp, -np.pi, np.pi / 18, np.full(36, 2.0), 0.1, 30.0, "laser"))
    return path


def test_the_live_localiser_skips_a_nan_odometry_message_and_counts_it(tmp_path):
    bag = _spoiled_bag(tmp_path / "bag")
    save_map(open_grid(), tmp_path / "map.yaml")
    summary, lines = localize_replayed(bag, tmp_path / "map.yaml", tmp_path / "out", "--initial-pose", "0,0,0")
    messages = summary["messages"]
    assert messages["odom"]["malformed"] == 1 and messages["odom"]["processed"] == messages["odom"]["received"] - 1
    assert "filter_error" not in messages["/scan"]["dropped"], lines
    assert f"orchard-localize: odom: malformed message skipped: nav_msgs/msg/Odometry: {NOT_FINITE}" in lines
    assert not [line for line in lines if "update failed" in line], lines
