"""orchard-localize --initial-pose with its yaw written in degrees (-3,1.75,90 for a robot facing
+y): taken as 90 rad (116.6 deg), the filter started turned, was lost on 178 scans and converged
only after 8.9 s (a 40 s simulated ROS 1 bag of the waypoints scenario; RMSE over the run 1.34 m,
yaw 29.9 deg), without a word. orchard-navigate refuses such a yaw; orchard-localize now does too,
offline and live, before any work."""

import re
import threading

import numpy as np
import pytest
from typer.testing import CliRunner

from slam.cli import localize_app
from slam.errors import SlamError
from slam.localize_pipeline import parse_initial_pose
from tests.test_localize_cli import room_run

runner = CliRunner()
LINE = "--initial-pose yaw 90 is beyond a full turn (2 pi): yaws are radians (90 deg is 1.5708)"


def test_a_yaw_in_degrees_is_refused_offline_before_any_work(tmp_path):
    bag, map_yaml, _ = room_run(tmp_path / "room", duration_s=2.0)
    result = runner.invoke(localize_app, [str(bag), "--map", str(map_yaml), "--initial-pose", "1,2,90",
                                          "-o", str(tmp_path / "out")])
    assert result.exit_code == 1, result.output
    assert result.output.strip() == f"orchard-localize: error: {LINE}"
    assert not (tmp_path / "out").exists()


def test_a_yaw_in_degrees_is_refused_live_before_listening(tmp_path):
    from datasets.live_config import LiveConfig
    from slam.live_localize import run_live_localization

    _, map_yaml, _ = room_run(tmp_path / "room", duration_s=2.0)
    stop = threading.Event()
    stop.set()   # were the start taken, the node would stop at once and write its results
    with pytest.raises(SlamError, match=f"^{re.escape(LINE)}$"):
        run_live_localization(map_yaml, tmp_path / "out", LiveConfig(listen=("tcp/127.0.0.1:7659",)),
                              initial_pose="1,2,90", stop=stop)
    assert not (tmp_path / "out" / "summary.json").exists()


@pytest.mark.parametrize("text, yaw", [("1,2,6.28", 6.28), ("1,2,-6.28", -6.28), ("1,2,3.1416", 3.1416)])
def test_a_yaw_within_a_full_turn_is_taken_as_it_is(text, yaw):
    assert parse_initial_pose(text) == pytest.approx(np.array([1.0, 2.0, yaw]))


def test_a_yaw_just_beyond_a_full_turn_is_refused():
    with pytest.raises(SlamError, match=r"^--initial-pose yaw -6.3 is beyond a full turn \(2 pi\)"):
        parse_initial_pose("1,2,-6.3")
