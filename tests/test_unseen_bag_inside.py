"""A folder that holds a bag instead of being one: orchard-sim's results folder (bag/ or
orchard.bag inside) given to orchard-info, orchard-odometry or orchard-map. Before: 'not a ROS 2
bag folder (no metadata.yaml, .db3 or .mcap inside)', leaving the user to look for the bag. Now the
line names the bag (or the first three of several) inside."""

import pytest

from datasets.bag_writer import BagWriter
from datasets.bags import BagReader
from datasets.errors import DatasetError
from datasets.records import ImuSample

T0_NS = 1_700_000_000_000_000_000


def bag(path, fmt):
    with BagWriter(path, fmt=fmt) as writer:
        writer.write("/imu", ImuSample(T0_NS, (0.0, 0.0, 0.0), (0.0, 0.0, 9.81)))
    return path


@pytest.mark.parametrize("fmt, name", [("ros2", "bag"), ("ros1", "orchard.bag")])
def test_a_results_folder_names_the_bag_inside(tmp_path, fmt, name):
    inner = bag(tmp_path / name, fmt)
    (tmp_path / "summary.json").write_text("{}")
    with pytest.raises(DatasetError) as refused:
        BagReader(tmp_path)
    assert str(refused.value) == f"{tmp_path}: a folder holding a bag, not a bag itself: {inner}"


def test_a_folder_of_recordings_names_the_first_three(tmp_path):
    inner = [bag(tmp_path / f"run{i}.bag", "ros1") for i in range(4)]
    with pytest.raises(DatasetError) as refused:
        BagReader(tmp_path)
    assert str(refused.value) == (
        f"{tmp_path}: a folder holding 4 bags, not a bag itself: {inner[0]}, {inner[1]}, {inner[2]}, ...")


def test_a_folder_without_a_bag_is_refused_as_before(tmp_path):
    (tmp_path / "notes.txt").write_text("hi")
    with pytest.raises(DatasetError) as refused:
        BagReader(tmp_path)
    assert str(refused.value) == f"{tmp_path}: not a ROS 2 bag folder (no metadata.yaml, .db3 or .mcap inside)"
