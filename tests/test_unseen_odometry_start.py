"""orchard-odometry --start past the bag's last LiDAR message: before, 'no LiDAR messages on /points
in the chosen time range of BAG', which reads as a topic without messages; now the start is named
as past the end, with where the topic ends."""

from typer.testing import CliRunner

from datasets.bag_writer import BagWriter
from slam.cli import odometry_app
from test_bags import make_records

runner = CliRunner()


def one_second_bag(tmp_path):
    with BagWriter(tmp_path / "run", fmt="ros2") as writer:
        for topic, record in make_records():
            writer.write(topic, record)
    return tmp_path / "run"


def test_a_start_past_the_last_scan_is_named_with_where_the_scans_end(tmp_path):
    bag = one_second_bag(tmp_path)
    result = runner.invoke(odometry_app, [str(bag), "--start", "25", "-o", str(tmp_path / "odo")])
    assert result.exit_code == 1
    assert result.output.strip() == (f"orchard-odometry: error: time range start 25.0 s is past the last message "
                                     f"on /points of {bag} (0.900 s after the bag's first)")
    assert not (tmp_path / "odo").exists()


def test_a_range_inside_the_bag_without_scans_keeps_its_own_line(tmp_path):
    bag = one_second_bag(tmp_path)
    result = runner.invoke(odometry_app, [str(bag), "--start", "0.31", "--end", "0.35", "-o", str(tmp_path / "odo")])
    assert result.exit_code == 1
    assert result.output.strip() == f"orchard-odometry: error: no LiDAR messages on /points in the chosen time range of {bag}"
