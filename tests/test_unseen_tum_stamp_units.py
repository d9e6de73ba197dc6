"""A TUM file stamped in nanoseconds (EuRoC's and many loggers' unit, cut down to 8 columns) or
milliseconds instead of seconds: the stamps overflowed int64 nanoseconds without a word, so
orchard-calibrate --trajectory said 'too little motion for anything: 0 poses over 0.0 s' (advice on
how to drive) and orchard-localize --ground-truth named a span of -6248504784.543--4695248858.252 s.
Now the file's line is named, with the likely unit."""

import numpy as np
import pytest
from typer.testing import CliRunner

from calibration.cli import calibrate_app
from datasets.bag_writer import BagWriter
from datasets.errors import DatasetError
from datasets.records import ImuSample
from datasets.trajectory_io import read_tum

runner = CliRunner()
T0_NS = 1_700_000_000_000_000_000
HEADER = "# frame: lidar_link\n# parent: world\n# timestamp tx ty tz qx qy qz qw\n"


def _tum(path, stamp_texts):
    path.write_text(HEADER + "".join(f"{s} 0 0 0 0 0 0 1\n" for s in stamp_texts))
    return path


def test_stamps_in_nanoseconds_are_named_with_their_line_and_unit(tmp_path):
    tum = _tum(tmp_path / "ns.tum", [T0_NS, T0_NS + 10_000_000])
    with pytest.raises(DatasetError) as caught:
        read_tum(tum)
    assert str(caught.value) == (
        f"{tum}:4: timestamp 1700000000000000000 is not in seconds (past the year 2262): "
        "nanoseconds? TUM stamps are seconds")


def test_stamps_in_milliseconds_are_named_so(tmp_path):
    tum = _tum(tmp_path / "ms.tum", ["1700000000000.5", "1700000000010.5"])
    with pytest.raises(DatasetError, match=r"ms\.tum:4: timestamp 1700000000000\.5 is not in seconds .*: milliseconds\?"):
        read_tum(tum)


def test_stamps_in_seconds_of_the_same_instant_are_read_exactly(tmp_path):
    tum = _tum(tmp_path / "s.tum", ["1700000000.000000000", "1700000000.010000000"])
    np.testing.assert_array_equal(read_tum(tum).stamps_ns, [T0_NS, T0_NS + 10_000_000])


def test_calibrate_with_nanosecond_poses_ends_in_that_line(tmp_path):
    bag = tmp_path / "bag"
    with BagWriter(bag, fmt="ros2") as writer:
        for k in range(300):
            writer.write("/imu", ImuSample(T0_NS + k * 10_000_000, np.zeros(3), np.array([0.0, 0.0, 9.81]), "imu_link"))
    tum = _tum(tmp_path / "poses.tum", T0_NS + np.arange(0, 3_000_000_000, 100_000_000))
    result = runner.invoke(calibrate_app, [str(bag), "--trajectory", str(tum), "-o", str(tmp_path / "out")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"orchard-calibrate: error: {tum}:4: timestamp 1700000000000000000 is not in seconds (past the year 2262): "
        "nanoseconds? TUM stamps are seconds")
