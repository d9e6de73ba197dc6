"""orchard-replay --rate inf. The README's replay section defines one mode, the bag's log timing
divided by R; it has no "as fast as possible". Before, inf was accepted: the 1 s test bag's 61
messages went out in 1.2 ms, exit 0, and the summary said "rate": null. Now it is refused by name,
as --rate 0 is, before any connection is opened."""

import math
import subprocess
import sys

import pytest

from datasets.errors import DatasetError
from datasets.replay import ReplayConfig
from test_replay import free_port, write_bag


@pytest.mark.parametrize("rate", [math.inf, -math.inf])
def test_an_infinite_rate_is_refused(rate):
    with pytest.raises(DatasetError) as refused:
        ReplayConfig(rate=rate)
    assert str(refused.value) == f"replay --rate must be a finite positive number, got {rate:g}"


def test_orchard_replay_refuses_rate_inf_in_one_line(tmp_path):
    bag = write_bag(tmp_path / "bag")
    done = subprocess.run([sys.executable, "-c", "from datasets.cli import replay_main; replay_main()", str(bag),
                           "--rate", "inf", "--wait", "0", "--connect", f"tcp/127.0.0.1:{free_port()}", "--json"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 1 and done.stdout == ""
    assert done.stderr.strip().splitlines() == ["orchard-replay: error: replay --rate must be a finite positive number, got inf"]


def test_a_finite_rate_is_still_taken():
    assert ReplayConfig(rate=1e6).rate == 1e6
