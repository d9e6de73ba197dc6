"""`orchard-localize --imu-topic` names the IMU that levels the sweeps, offline (a bag with several
IMU topics; before, such a bag was sliced unlevelled, 'none (2 IMU topics)') and live (before, the
key was always `imu`), under the live keys' namespace; a name that is not a ROS name, or a topic
the bag lacks, is refused in one line."""

import subprocess
import sys
import time

import numpy as np
import pytest

from datasets.bag_writer import BagWriter
from datasets.map_io import save_map
from datasets.records import ImuSample
from test_unseen_live_first_sweep import MOUNT, T0, box_grid, free_port, odometry, sweep
from tests.conftest import FakeSession

UP = np.array([0.0, 0.0, 9.81])


@pytest.fixture(scope="module")
def two_imus(tmp_path_factory):
    """2 s in a box room: sweeps at 10 Hz, odometry at 50 Hz, and two IMUs at 100 Hz in base_link:
    /imu level, /imu_tipped with gravity along x (an IMU lying on its side, its mount not given)."""
    folder = tmp_path_factory.mktemp("two_imus")
    save_map(box_grid(), folder / "map.yaml")
    with BagWriter(folder / "bag") as writer:
        writer.write_static_transforms([MOUNT], T0)
        for k in range(100):
            writer.write("/odom", odometry(k))
            for j in range(2):
                stamp = T0 + k * 20_000_000 + j * 10_000_000
                writer.write("/imu", ImuSample(stamp, np.zeros(3), UP, "base_link"))
                writer.write("/imu_tipped", ImuSample(stamp, np.zeros(3), UP[[2, 1, 0]], "base_link"))
            if k % 5 == 0 and k < 95:
                writer.write("/points", sweep(k // 5))
    return folder


def localize(folder, tmp_path, imu_topic=None) -> dict:
    from slam.localize_pipeline import run_localization

    return run_localization(folder / "map.yaml", folder / "bag", tmp_path / "out", initial_pose="0,0,0",
                            imu_topic=imu_topic)


def test_offline_a_bag_with_two_imus_is_levelled_on_the_one_named(two_imus, tmp_path):
    assert localize(two_imus, tmp_path)["levelling"] == "none (2 IMU topics: --imu-topic chooses)"
    summary = localize(two_imus, tmp_path, "/imu")
    assert summary["levelling"] == "IMU /imu (identity (sensor is the base)), 0.5 s windows"
    assert summary["scans"] == 19


def test_offline_the_named_imu_is_the_one_used(two_imus, tmp_path):
    from slam.errors import SlamError

    with pytest.raises(SlamError, match=r"^IMU /imu_tipped \(identity \(sensor is the base\)\), 0\.5 s windows: gravity lies 90\.0 deg "
                                        r"from base_link's z"):
        localize(two_imus, tmp_path, "/imu_tipped")


@pytest.mark.parametrize("topic, message", [
    ("/nope", "topic /nope not in bag (topics: "),
    ("/odom", "topic /odom carries nav_msgs/msg/Odometry, not imu data"),
])
def test_offline_an_imu_topic_the_bag_lacks_is_refused(two_imus, tmp_path, topic, message):
    from datasets.errors import DatasetError

    with pytest.raises(DatasetError) as caught:
        localize(two_imus, tmp_path, topic)
    assert str(caught.value).startswith(message)


def test_live_the_named_imu_topic_is_subscribed_under_the_namespace_and_levels_the_sweeps():
    from datasets.live_config import LiveConfig
    from slam.live_localize import LiveLocalizeConfig, LiveLocalizer, live_topics

    live_cfg = LiveConfig(namespace="robot1")
    topics = live_topics(live_cfg, imu_topic="ouster/imu")
    assert (topics.imu, topics.points, topics.odom) == ("ouster/imu", "points", "odom")
    session = FakeSession(live_cfg, clock=time.monotonic_ns)
    node = LiveLocalizer(box_grid(), session, LiveLocalizeConfig(topics=topics, particle_cloud_hz=0), np.zeros(3))
    assert "ouster/imu" in session.sinks and "imu" not in session.sinks
    levelling = lambda: node.inputs.levelling.figures(True, node.inputs.imu_waits())
    assert levelling()["levelling"] == "none (no IMU on robot1/ouster/imu)"
    session.deliver("tf_static", [MOUNT])
    for k in range(11):
        session.deliver("odom", odometry(k))
    for k in range(12):
        session.deliver("ouster/imu", ImuSample(T0 + k * 10_000_000, np.zeros(3), UP, "base_link"))
    session.deliver("points", sweep(0))
    node.spin_once(0.0)
    assert levelling()["levelling"] == "IMU robot1/ouster/imu (identity (sensor is the base)), 0.5 s windows"
    assert levelling()["levelled_sweeps"] == 1 and session.stats["ouster/imu"].processed == 12


@pytest.mark.parametrize("option", ["--imu-topic", "--odom-topic", "--lidar-topic"])
def test_live_a_topic_that_is_not_a_ros_name_is_refused_in_one_line(tmp_path, option):
    save_map(box_grid(), tmp_path / "map.yaml")
    result = subprocess.run([sys.executable, "-c", "from slam.cli import localize_main; localize_main()",
                             "--map", str(tmp_path / "map.yaml"), "--live", "--listen", f"tcp/127.0.0.1:{free_port()}",
                             "-o", str(tmp_path / "out"), option, "imu data"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 1
    assert result.stderr.strip() == (f"orchard-localize: error: {option}: topic 'imu data' is not a ROS name "
                                     "(letters, digits, '_', '/')")
    assert not (tmp_path / "out").exists()


def test_offline_a_carmen_log_has_no_imu_to_name(tmp_path):
    from slam.errors import SlamError
    from slam.localize_inputs import open_recording
    from test_carmen import small_log

    log = tmp_path / "small.log"
    log.write_text(small_log())
    with pytest.raises(SlamError, match=rf"^--imu-topic /imu: {log} is a CARMEN log, which has no IMU$"):
        open_recording(log, imu_topic="/imu")
