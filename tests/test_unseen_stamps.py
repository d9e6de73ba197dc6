"""Bags whose header stamps repeat or go back, as recordings have them: a message recorded twice, an
IMU sample out of order, a sensor clock that jumps back. `BagReader.records` drops a record not
stamped after its topic's previous one and counts it (orchard-odometry warns with the count); a
step back of over a second is refused in one line.

Before, on the 25 s orchard-rows bag (seed 0) with every message twice: 500 scans, ATE 0.0354 m
against 0.0122 m, no word; with every 25th IMU sample swapped with the next: ATE 0.0140, no word;
with the sensors' stamps 5 s back from the middle on: exit 0, ATE 0.0157 and '126 scans without IMU
samples over their interval'."""

import dataclasses
import json

import pytest
from typer.testing import CliRunner

from datasets.bag_writer import BagWriter
from datasets.bags import BagReader
from datasets.errors import DatasetError
from tests.conftest import copy_sim_bag
from test_bags import FORMAT_IDS, FORMATS, T0_NS, make_records

runner = CliRunner()
TOPICS = ["/imu", "/points", "/scan", "/odom", "/pose", "/fix"]


def written(tmp_path, fmt, storage, name, records):
    with BagWriter(tmp_path / name, fmt=fmt, storage=storage) as writer:
        for topic, record, log_ns in records:
            writer.write(topic, record, log_ns)
    return tmp_path / name


@pytest.mark.parametrize("fmt, storage, name", FORMATS, ids=FORMAT_IDS)
def test_repeated_and_earlier_stamps_are_dropped_and_counted(tmp_path, fmt, storage, name):
    records = make_records()
    imu = [r for t, r in records if t == "/imu"]
    edited = []
    for topic, record in records:
        edited.append((topic, record, record.stamp_ns))
        if topic == "/points":  # recorded twice
            edited.append((topic, record, record.stamp_ns))
    # the IMU sample 50 arrives after the sample 51
    k = next(i for i, (t, r, _) in enumerate(edited) if r is imu[50])
    j = next(i for i, (t, r, _) in enumerate(edited) if r is imu[51])
    edited[k], edited[j] = ("/imu", imu[51], imu[50].stamp_ns), ("/imu", imu[50], imu[51].stamp_ns)
    with BagReader(written(tmp_path, fmt, storage, name, edited)) as bag:
        got = list(bag.records(TOPICS))
        notes = bag.dropped_notes()
    for name in TOPICS:  # each topic's records in order, but the IMU sample that came late
        assert [r.stamp_ns for t, r in got if t == name] == [r.stamp_ns for t, r in records
                                                             if t == name and r is not imu[50]]
    assert notes == ["1 message on /imu dropped: 0 with the previous one's header stamp, 1 stamped before it",
                     "10 messages on /points dropped: 10 with the previous one's header stamp, 0 stamped before it"]


def test_header_stamps_that_jump_back_over_a_second_are_refused_in_one_line(tmp_path):
    records = [(t, r, r.stamp_ns) for t, r in make_records()]
    back = [(t, dataclasses.replace(r, stamp_ns=r.stamp_ns - 2_000_000_000), log_ns + 1_000_000_000)
            for t, r, log_ns in records if t == "/odom"]
    with BagReader(written(tmp_path, "ros2", "sqlite3", "run", records + back)) as bag:
        with pytest.raises(DatasetError) as error:
            list(bag.records(["/odom"]))
    assert str(error.value) == (f"{tmp_path / 'run'}: the header stamps of /odom go back 2.900 s at 1.000 s into the "
                                "bag (a clock jump?): split the recording there")


@pytest.mark.parametrize("fmt, storage, name", FORMATS, ids=FORMAT_IDS)
def test_header_stamps_never_set_are_replaced_by_the_log_time_and_counted(tmp_path, fmt, storage, name):
    records = make_records()
    unset = [(t, dataclasses.replace(r, stamp_ns=0, point_stamps_ns=r.point_stamps_ns - r.stamp_ns)
              if t == "/points" else r, r.stamp_ns) for t, r in records]
    with BagReader(written(tmp_path, fmt, storage, name, unset)) as bag:
        got = [r for t, r in bag.records(["/points"])]
        notes = bag.dropped_notes()
    want = [r for t, r in records if t == "/points"]
    assert [r.stamp_ns for r in got] == [r.stamp_ns for r in want]
    for a, b in zip(got, want):
        assert (a.point_stamps_ns == b.point_stamps_ns).all()
    assert notes == [f"{len(want)} messages on /points with header stamp 0 (never set by the driver): stamped with "
                     "the bag's log time, transport delay included"]


def test_a_first_stamp_of_0_on_a_clock_that_starts_at_0_is_kept_without_a_word(tmp_path):
    # frames converted from KITTI's times.txt (0.000, 0.104, ...): the first one is stamped 0 on purpose
    records = [(t, dataclasses.replace(r, stamp_ns=r.stamp_ns - T0_NS,
                                       point_stamps_ns=r.point_stamps_ns - T0_NS) if t == "/points"
                else dataclasses.replace(r, stamp_ns=r.stamp_ns - T0_NS)) for t, r in make_records() if t == "/points"]
    assert records[0][1].stamp_ns == 0
    with BagReader(written(tmp_path, "ros2", "sqlite3", "run", [(t, r, r.stamp_ns) for t, r in records])) as bag:
        got = [r for t, r in bag.records(["/points"])]
        notes = bag.dropped_notes()
    assert [r.stamp_ns for r in got] == [r.stamp_ns for t, r in records] and notes == []


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    from datasets.config import from_dict
    from datasets.sim.config import SimConfig
    from datasets.sim.run import simulate

    out = tmp_path_factory.mktemp("stamps")
    simulate(from_dict(SimConfig, {"duration_s": 6.0, "seed": 2}), out)
    return out


def test_orchard_odometry_on_a_bag_with_every_message_twice_follows_the_plain_bag_and_says_so(sim_run, tmp_path):
    from slam.cli import odometry_app

    plain = copy_sim_bag(sim_run / "bag", tmp_path / "plain", lambda topic, record: [(topic, record)])
    twice = copy_sim_bag(sim_run / "bag", tmp_path / "twice", lambda topic, record: [(topic, record)] * 2)
    runs = {}
    for name, bag in (("plain", plain), ("twice", twice)):
        result = runner.invoke(odometry_app, [str(bag), "-o", str(tmp_path / name / "odo")])
        assert result.exit_code == 0, result.output
        runs[name] = (tmp_path / name / "odo" / "trajectory.tum").read_text()
    assert runs["twice"] == runs["plain"]
    warnings = json.loads((tmp_path / "twice" / "odo" / "summary.json").read_text())["warnings"]
    assert [w.split(":")[0] for w in warnings] == ["1200 messages on /imu dropped", "300 messages on /odom dropped",
                                                   "60 messages on /points dropped"]


def test_orchard_localize_counts_the_scans_recorded_twice(sim_run, tmp_path):
    from slam.cli import localize_app

    twice = copy_sim_bag(sim_run / "bag", tmp_path / "twice",
                         lambda topic, record: [(topic, record)] * (2 if topic == "/points" else 1))
    result = runner.invoke(localize_app, [str(twice), "--map", str(sim_run / "ground_truth_map.yaml"), "-o",
                                          str(tmp_path / "loc")])
    assert result.exit_code == 0, result.output
    skipped = json.loads((tmp_path / "loc" / "summary.json").read_text())["skipped"]
    assert skipped["repeated_or_late_stamp"] == 60


def test_orchard_odometry_on_sweeps_without_header_stamps_follows_the_plain_bag_and_says_so(sim_run, tmp_path):
    # Before: every sweep but the first dropped as a repeated stamp, then 'no IMU messages on /imu
    # within the LiDAR scans (0.009-0.090 s)'.
    from datasets.trajectory_io import read_tum
    from slam.cli import odometry_app

    def unset(topic, record):
        if topic != "/points":
            return [(topic, record)]
        relative = dataclasses.replace(record, stamp_ns=0, point_stamps_ns=record.point_stamps_ns - record.stamp_ns)
        return [(topic, relative, record.stamp_ns)]

    runs = {}
    for name, edit in (("plain", lambda topic, record: [(topic, record)]), ("unset", unset)):
        bag = copy_sim_bag(sim_run / "bag", tmp_path / name, edit)
        result = runner.invoke(odometry_app, [str(bag), "-o", str(tmp_path / name / "odo")])
        assert result.exit_code == 0, result.output
        runs[name] = read_tum(tmp_path / name / "odo" / "trajectory.tum")
    assert (runs["unset"].stamps_ns == runs["plain"].stamps_ns).all()
    assert abs(runs["unset"].positions_xyz - runs["plain"].positions_xyz).max() < 1e-4
    warnings = json.loads((tmp_path / "unset" / "odo" / "summary.json").read_text())["warnings"]
    assert "60 messages on /points with header stamp 0 (never set by the driver): stamped with the bag's log time, " \
           "transport delay included" in warnings, warnings
