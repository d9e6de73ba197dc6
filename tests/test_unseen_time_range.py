"""--start/--end that are no numbers of seconds (nan, inf) or lie before the bag: one line naming the
value. Before: orchard-odometry --start nan ended 'internal error (ValueError: cannot convert float
NaN to integer)', and --end -1 'no LiDAR messages ... in the chosen time range'."""

import pytest

from datasets.bag_writer import BagWriter
from datasets.bags import BagReader
from datasets.errors import DatasetError
from datasets.replay import ReplayConfig
from test_bags import make_records


@pytest.mark.parametrize("start_s, end_s, message", [
    (float("nan"), None, "time range start nan s is not a number of seconds"),
    (None, float("inf"), "time range end inf s is not a number of seconds"),
    (None, -1.0, "time range end -1.0 s is before the bag's start"),
])
def test_a_time_range_that_is_no_number_or_before_the_bag_is_refused_in_one_line(tmp_path, start_s, end_s, message):
    with BagWriter(tmp_path / "run", fmt="ros2") as writer:
        for topic, record in make_records():
            writer.write(topic, record)
    with BagReader(tmp_path / "run") as bag, pytest.raises(DatasetError) as error:
        list(bag.records(["/imu"], start_s=start_s, end_s=end_s))
    assert str(error.value) == message


def test_the_replay_refuses_a_range_or_wait_that_is_no_number():
    for kwargs in ({"start_s": float("nan")}, {"end_s": float("inf")}, {"wait_for_subscribers_s": float("nan")}):
        with pytest.raises(DatasetError, match="^replay --start, --end and --wait must be numbers of seconds$"):
            ReplayConfig(**kwargs)
