"""orchard-sim of a robot with a planar laser alone (`lidar.enabled: false`, `scan2d.enabled: true`,
the default): the LaserScan is sliced from the LiDAR's sweeps, which are still cast, and only the
PointCloud2 is left out. Before, switching the LiDAR off took the /scan with it without a word
(scan2d_messages 0, exit 0), and orchard-map then found no laser at all."""

import pytest
import yaml
from typer.testing import CliRunner

from datasets.cli import sim_app


@pytest.fixture(scope="module")
def planar_only(tmp_path_factory):
    out = tmp_path_factory.mktemp("planar")
    (out / "sim.yaml").write_text(yaml.safe_dump({"seed": 12, "lidar": {"enabled": False}}))
    result = CliRunner().invoke(sim_app, ["--config", str(out / "sim.yaml"), "--duration", "1.0",
                                          "-o", str(out / "run"), "--json"])
    assert result.exit_code == 0, result.output
    return out / "run", yaml.safe_load(result.stdout)


def test_the_laser_scans_are_written_without_the_point_clouds(planar_only):
    from datasets.bags import BagReader

    run, summary = planar_only
    assert (summary["scan2d_messages"], summary["lidar_scans"], summary["lidar_points"]) == (10, 0, 0)
    with BagReader(run / "bag") as reader:
        assert "/points" not in reader.topics
        assert reader.topics["/scan"].count == 10


def test_the_scans_are_those_of_the_bag_with_the_lidar_on(planar_only, tmp_path):
    """The same seed with the LiDAR on gives the same LaserScans, range for range."""
    from datasets.bags import BagReader

    run, _ = planar_only
    (tmp_path / "sim.yaml").write_text(yaml.safe_dump({"seed": 12}))
    result = CliRunner().invoke(sim_app, ["--config", str(tmp_path / "sim.yaml"), "--duration", "1.0",
                                          "-o", str(tmp_path / "run")])
    assert result.exit_code == 0, result.output

    def ranges(bag):
        with BagReader(bag) as reader:
            return [(s.stamp_ns, s.ranges_m.tobytes()) for _, s in reader.records("/scan")]

    assert ranges(run / "bag") == ranges(tmp_path / "run" / "bag")
