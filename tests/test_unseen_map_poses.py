"""orchard-map --poses with poses on another clock (seconds from 0 while the bag's stamps are Unix
time): the one line gives both time spans. Before: only 'no LiDAR scan of BAG lies within the poses'
time span'."""

from typer.testing import CliRunner

runner = CliRunner()


def test_poses_on_another_clock_are_refused_with_both_time_spans(tmp_path):
    from datasets.config import from_dict
    from datasets.records import Trajectory
    from datasets.sim.config import SimConfig
    from datasets.sim.run import simulate
    from datasets.trajectory_io import read_tum, write_tum
    from slam.cli import map_app

    simulate(from_dict(SimConfig, {"duration_s": 2.0, "seed": 2}), tmp_path / "sim")
    truth = read_tum(tmp_path / "sim" / "ground_truth.tum")
    write_tum(tmp_path / "relative.tum", Trajectory(truth.stamps_ns - truth.stamps_ns[0], truth.poses, truth.frame,
                                                   truth.body))
    result = runner.invoke(map_app, [str(tmp_path / "sim" / "bag"), "--poses", str(tmp_path / "relative.tum"),
                                     "-o", str(tmp_path / "map")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"orchard-map: error: no LiDAR scan of {tmp_path / 'sim' / 'bag'} lies within the poses' time span "
        "(poses 0.000-2.000 s, scans 1700000000.000-1700000001.900 s: another clock?)")
