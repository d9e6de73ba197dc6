"""orchard-localize --start past the last scan of the bag: before, the filter read the odometry,
passed over the whole bag and then said 'no scan of BAG lies within the odometry's time span', as if
the odometry were on another clock. Now the command says at once that the start is past the scans.
A range that holds no scan although the odometry covers them all (`--end -1`, or `--start 1.01 --end
1.05` between two 5 Hz scans) said the same after the whole bag; now it names the range."""

import pytest
from typer.testing import CliRunner

from slam.cli import localize_app
from tests.test_localize_cli import T0_NS, room_run

runner = CliRunner()


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    return room_run(tmp_path_factory.mktemp("room"), duration_s=4.0)


def run(room, tmp_path, *window):
    bag, map_yaml, _ = room
    return runner.invoke(localize_app, [str(bag), "--map", str(map_yaml), "--initial-pose", "1,2,0",
                                        "-o", str(tmp_path / "run"), *window])


def test_a_start_past_the_last_scan_is_one_line_with_the_scans_span(room, tmp_path):
    result = run(room, tmp_path, "--start", "25")
    assert result.exit_code == 1
    assert result.output.strip() == (
        f"orchard-localize: error: time range start 25.0 s is past the last scan of {room[0]} (3.800 s after the first)")
    assert not (tmp_path / "run").exists()


def posed_seconds(run_dir) -> list[float]:
    """The stamps (s after the bag's first scan) of the poses in trajectory.tum."""
    rows = [line for line in (run_dir / "trajectory.tum").read_text().splitlines() if not line.startswith("#")]
    return [round(float(row.split()[0]) - T0_NS * 1e-9, 6) for row in rows]


def test_a_start_before_the_last_scan_still_runs(room, tmp_path):
    result = run(room, tmp_path, "--start", "3.5")
    assert result.exit_code == 0, result.output
    assert posed_seconds(tmp_path / "run") == [3.6, 3.8]  # the 5 Hz scans from 3.5 s to the bag's end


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
    assert posed_seconds(tmp_path / "run") == [1.0]
