"""orchard-localize with a time range that holds no scan although the odometry covers them all: an
end before the first scan (`--end -1`), or a range between two scans (`--start 1.01 --end 1.05`
of 5 Hz scans). Before, the whole bag was read and the command said 'no scan of BAG lies within
the odometry's time span', which sends a user to the odometry's clock. Now it names the range."""

import pytest
from typer.testing import CliRunner

from slam.cli import localize_app
from tests.test_localize_cli import room_run

runner = CliRunner()


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    return room_run(tmp_path_factory.mktemp("room"), duration_s=4.0)


def run(room, tmp_path, *window):
    bag, map_yaml, _ = room
    return runner.invoke(localize_app, [str(bag), "--map", str(map_yaml), "--initial-pose", "1,2,0",
                                        "-o", str(tmp_path / "run"), *window])


@pytest.mark.parametrize("window, said", [
    (("--end", "-1"), "to -1.0 s"),
    (("--start", "1.01", "--end", "1.05"), "from 1.01 s to 1.05 s"),
])
def test_a_range_without_scans_is_named_as_the_range(room, tmp_path, window, said):
    result = run(room, tmp_path, *window)
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"orchard-localize: error: no scan of {room[0]} lies within the time range {said} "
        "(seconds after its first scan)")


def test_a_range_holding_one_scan_localises_it(room, tmp_path):
    result = run(room, tmp_path, "--start", "1.0", "--end", "1.05")
    assert result.exit_code == 0, result.output
    rows = [line for line in (tmp_path / "run" / "trajectory.tum").read_text().splitlines() if not line.startswith("#")]
    assert len(rows) == 1
