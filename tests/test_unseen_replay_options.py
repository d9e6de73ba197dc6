"""orchard-replay's --wait, --start and --end below zero. Before: --wait -1 was refused in the words of
the settings behind it, 'wait_for_subscribers_s must be >= 0 and latched_every_s positive'; --start -5
replayed the whole bag without a word (the offline commands refuse a time before the bag's start);
--end -1 was called an empty range '0 s to -1 s'."""

import subprocess
import sys

import pytest

from datasets.errors import DatasetError
from datasets.replay import ReplayConfig
from test_replay import free_port, write_bag

BEFORE = "(--start and --end count from its first message)"


@pytest.mark.parametrize("settings, line", [
    ({"wait_for_subscribers_s": -1.0}, "replay --wait must be 0 or more seconds, got -1"),
    ({"start_s": -5.0}, f"replay --start -5 s is before the bag's start {BEFORE}"),
    ({"end_s": -1.0}, f"replay --end -1 s is before the bag's start {BEFORE}"),
    ({"start_s": -0.5, "end_s": 2.0}, f"replay --start -0.5 s is before the bag's start {BEFORE}"),
])
def test_a_negative_wait_or_time_is_refused_by_its_option(settings, line):
    with pytest.raises(DatasetError) as refused:
        ReplayConfig(**settings)
    assert str(refused.value) == line


def test_zero_start_and_wait_are_taken():
    assert ReplayConfig(start_s=0.0, wait_for_subscribers_s=0.0).start_s == 0.0


def test_the_command_ends_with_the_line(tmp_path):
    bag = write_bag(tmp_path / "bag")
    done = subprocess.run([sys.executable, "-c", "from datasets.cli import replay_main; replay_main()", str(bag),
                           "--start", "-5", "--wait", "0", "--listen", f"tcp/127.0.0.1:{free_port()}"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [f"orchard-replay: error: replay --start -5 s is before the bag's start {BEFORE}"]
