"""orchard-map of a bag whose /tf_static is logged at time 0 while its sweeps are logged at their
stamps (a bag written again by a script, as tests/test_large_motion.py writes one): the bag's log
span is then 53 years. The grid pass cut that span into 2 s chunks, a list of 850 million edges: the
process took 23 GB and the kernel killed it (orchard-odometry on the same bag ran). The chunks now
cover the LiDAR topic's own log times, and a sweep on a chunk's edge, which seconds that far from the
bag's start cannot split, is mapped once."""

import numpy as np
import pytest

SCANS = 60  # 6 s: three chunks, sweeps logged on their edges (2.0 and 4.0 s)


def first_sweeps(folder, bag, static_log_ns):
    """The first SCANS sweeps of the sim's bag with its /tf_static logged at `static_log_ns`."""
    from datasets.bag_writer import BagWriter
    from datasets.bags import BagReader

    with BagReader(folder / "bag") as reader, BagWriter(bag, fmt="ros2") as writer:
        n = 0
        for topic, record in reader.records(["/points", "/tf_static"]):
            if topic == "/tf_static":
                writer.write_static_transforms(record, static_log_ns)
            elif n < SCANS:
                writer.write(topic, record)
                n += 1
    return bag


@pytest.fixture(scope="module")
def static_at_zero(tmp_path_factory):
    from datasets.sim import cached_run

    folder = cached_run("orchard-rows", 20.0, 0)
    return first_sweeps(folder, tmp_path_factory.mktemp("static_at_zero") / "bag", 0), folder


def test_the_grid_pass_chunks_the_lidar_s_log_times_not_the_bag_s_span(static_at_zero):
    from datasets.bags import BagReader
    from slam.lidar_grid import CHUNK_S, _chunks

    bag, _ = static_at_zero
    with BagReader(bag) as reader:
        first_ns, last_ns = reader.time_spans_ns()["/points"]
        assert reader.start_ns == 0 and first_ns > 1.6e18
        chunks = _chunks(reader, "/points", None)
    # 60 sweeps at 10 Hz: 5.9 s of log time from the first, three chunks
    assert len(chunks) == int((last_ns - first_ns) / 1e9 // CHUNK_S) + 1 == 3
    assert chunks[0][0] == pytest.approx(first_ns * 1e-9, abs=1e-9) and chunks[-1][1] == pytest.approx(last_ns * 1e-9, abs=1e-9)


def test_such_a_bag_is_mapped_as_the_same_sweeps_with_the_transform_logged_among_them(static_at_zero, tmp_path):
    from datasets.bags import BagReader
    from slam.map_pipeline import build_map

    bag, folder = static_at_zero
    with BagReader(folder / "bag") as reader:
        start_ns = reader.start_ns
    usual = first_sweeps(folder, tmp_path / "usual", start_ns)
    summary = build_map(bag, tmp_path / "map", poses=folder / "ground_truth.tum")
    expected = build_map(usual, tmp_path / "usual_map", poses=folder / "ground_truth.tum")
    assert summary["scans_mapped"] == expected["scans_mapped"] == SCANS
    assert summary["occupied_cells"] == expected["occupied_cells"] > 100
    assert (tmp_path / "map" / "map.pgm").read_bytes() == (tmp_path / "usual_map" / "map.pgm").read_bytes()
