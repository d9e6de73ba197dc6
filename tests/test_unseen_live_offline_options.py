"""orchard-localize --live with options only the offline command uses: `--odometry lio` (or a TUM
file), `--start`, `--end`. Before, the live node took its odometry from the odom topic and every
scan as it came, and said nothing: a user who asked for LiDAR-inertial odometry got the wheels'.
Now each is refused in one line, before the map is read or a port is taken. (--lidar-header-stamp
is taken live as offline: tests/test_live_sweep_end_stamps.py.)"""

import socket
import subprocess
import sys

import pytest

CODE = "from slam.cli import localize_main; localize_main()"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def live(tmp_path, *options):
    args = ["--map", str(tmp_path / "map.yaml"), "--live", "--listen", f"tcp/127.0.0.1:{free_port()}",
            "-o", str(tmp_path / "out"), *options]
    return subprocess.run([sys.executable, "-c", CODE, *args], capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("options, line", [
    (("--odometry", "lio"), "--live takes no --odometry (lio): the odometry comes on the odom topic "
                            "(--odom-topic names another)"),
    (("--odometry", "poses.tum"), "--live takes no --odometry (poses.tum): the odometry comes on the odom topic "
                                  "(--odom-topic names another)"),
    (("--start", "5"), "--live takes no --start (5.0): scans are localised as they come "
                       "(orchard-replay --start / --end replays a part of a bag)"),
    (("--end", "20"), "--live takes no --end (20.0): scans are localised as they come "
                      "(orchard-replay --start / --end replays a part of a bag)"),
])
def test_an_offline_only_option_is_refused_in_one_line(tmp_path, options, line):
    result = live(tmp_path, *options)
    assert result.returncode == 1
    assert result.stderr.strip() == f"orchard-localize: error: {line}"
    assert not (tmp_path / "out").exists()


def test_odometry_wheel_is_the_odom_topic_and_passes_to_the_map_check(tmp_path):
    result = live(tmp_path, "--odometry", "wheel")
    assert result.returncode == 1
    assert result.stderr.strip().startswith("orchard-localize: error: map file not found:")
