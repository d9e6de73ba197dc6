"""An Ouster stream stamped at the sweep's end: the header stamp is the last point's time while
each point's `t` still counts from the sweep's start (ouster-ros' own default stamps the start).

Read as if stamped at the start, every point lands one sweep late: on a 12 s orchard-rows bag
(Ouster layout, seed 3) the odometry's ATE goes from 0.0167 m (the start-stamped bag) to 0.0425 m
without a word. A bag recorded live tells the two apart by its log times (no sweep is logged
before its last point was measured); a rewritten bag, whose log times are its header stamps, does
not, and the run says so with the option that settles it.
"""

import json
from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

from datasets.pointcloud import TimeField
from datasets.records import LidarScan, StaticTransform
from datasets.sweep_stamps import SweepTimes, header_position, header_stamps_at

runner = CliRunner()
LATENCY_NS = 4_000_000  # a live recorder logs a sweep this long after its last point
OUSTER_T = TimeField("t", "uint32", 1e-9, True)


def rewrite(src, dst, at_end: bool, live_log_times: bool):
    """The simulated Ouster bag `src` with its sweeps' headers at their end (`at_end`, `t` kept from
    the start) and, with `live_log_times`, each sweep logged LATENCY_NS after its last point."""
    from datasets.bag_writer import BagWriter
    from datasets.bags import BagReader

    with BagReader(src) as source, BagWriter(dst, lidar_layout="ouster") as out:
        tf = source.static_transforms()
        out.write_static_transforms([StaticTransform("base_link", c, tf.lookup("base_link", c))
                                     for c in ("lidar_link", "imu_link")], source.start_ns)
        for topic, record in source.records(["/points", "/imu", "/odom"]):
            log_ns = None
            if topic == "/points":
                last_ns = int(record.point_stamps_ns.max())
                if at_end:  # the writer stores t = point - header: shifting both keeps t
                    shift = last_ns - record.stamp_ns
                    record = replace(record, stamp_ns=last_ns, point_stamps_ns=record.point_stamps_ns + shift)
                log_ns = last_ns + LATENCY_NS if live_log_times else None
            out.write(topic, record, log_ns)
    return dst


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    from datasets.sim import cached_run

    run = cached_run("orchard-rows", 12.0, 3, lidar={"layout": "ouster"})
    out = tmp_path_factory.mktemp("sweep_end")
    return run, {name: rewrite(run / "bag", out / name, at_end, live)
                 for name, at_end, live in (("start", False, False), ("end", True, False), ("end_live", True, True))}


def odometry(bag, out, run, *options):
    from slam.cli import odometry_app

    result = runner.invoke(odometry_app, [str(bag), "-o", str(out), "--ground-truth", str(run / "ground_truth.tum"),
                                          *options])
    assert result.exit_code == 0, result.output
    return json.loads((out / "summary.json").read_text()), (out / "trajectory.tum").read_text()


@pytest.fixture(scope="module")
def start_run(bags, tmp_path_factory):
    run, bag = bags
    return odometry(bag["start"], tmp_path_factory.mktemp("start") / "odo", run)


def test_a_rewritten_bag_stamped_at_the_end_says_the_log_times_cannot_tell_and_names_the_option(bags, start_run,
                                                                                                tmp_path):
    run, bag = bags
    summary, _ = odometry(bag["end"], tmp_path / "odo", run)
    assert summary["warnings"] == [
        "/points: Ouster point times 't' read from a header stamp at the sweep's start; the log times cannot tell "
        "(they are the header stamps): a driver that stamps the sweep's end needs --lidar-header-stamp end"]
    assert summary["ate_rmse_m"] > 2 * start_run[0]["ate_rmse_m"]  # 0.0425 against 0.0167 m: read one sweep late


def test_with_lidar_header_stamp_end_it_follows_the_start_stamped_run_to_the_bit(bags, start_run, tmp_path):
    run, bag = bags
    summary, trajectory = odometry(bag["end"], tmp_path / "odo", run, "--lidar-header-stamp", "end")
    assert summary["warnings"] == []
    assert trajectory == start_run[1]
    assert summary["ate_rmse_m"] == pytest.approx(start_run[0]["ate_rmse_m"], abs=1e-9)  # 0.0167 m
    config = (tmp_path / "odo" / "config.yaml").read_text()
    assert "lidar_header_stamp: end" in config


def test_log_times_of_a_live_recording_tell_the_end_and_the_run_follows_the_start_stamped_one(bags, start_run,
                                                                                             tmp_path):
    run, bag = bags
    summary, trajectory = odometry(bag["end_live"], tmp_path / "odo", run)
    assert summary["warnings"] == [
        "/points: header stamps lie at the sweep's end (sweeps logged 4.0 ms after their stamp, before their last "
        "point at +99.9 ms): point times counted back from it (--lidar-header-stamp start reads them from the start)"]
    assert trajectory == start_run[1]


def test_orchard_info_says_where_the_header_lies_when_the_log_times_tell(bags):
    from datasets.info import describe_bag

    _, bag = bags
    assert describe_bag(bag["end_live"])["topics"]["/points"]["time_convention"] == (
        "uint32 ns relative to the header stamp (counted from the sweep's start: the header stamp lies at its end, "
        "as the log times tell)")
    untold = describe_bag(bag["end"])
    assert untold["topics"]["/points"]["time_convention"] == "uint32 ns relative to the header stamp"
    assert untold["notes"] == [  # before: no note
        "/points: Ouster point times 't' read from a header stamp at the sweep's start; the log times cannot tell "
        "(they are the header stamps): a driver that stamps the sweep's end needs --lidar-header-stamp end"]


def test_a_bad_lidar_header_stamp_is_one_line(bags, tmp_path):
    from slam.cli import map_app, odometry_app

    _, bag = bags
    for app in (odometry_app, map_app):
        result = runner.invoke(app, [str(bag["end"]), "-o", str(tmp_path / "x"), "--lidar-header-stamp", "middle"])
        assert result.exit_code == 1
        assert result.output.strip().endswith("error: --lidar-header-stamp must be start or end, got 'middle'")


def sweep(log_ns: int, header_ns: int, offsets_ns, field: TimeField) -> SweepTimes:
    offsets_ns = np.asarray(offsets_ns, np.int64)
    return SweepTimes.of(log_ns, LidarScan(header_ns, np.ones((len(offsets_ns), 3)), header_ns + offsets_ns), field)


def test_start_stamped_live_log_times_and_offsets_up_to_the_header_need_no_change_and_no_word():
    ramp = np.linspace(0, 99_900_000, 50).astype(np.int64)
    starts = [k * 100_000_000 + 10**18 for k in range(10)]
    live_start = [sweep(h + 99_900_000 + LATENCY_NS, h, ramp, OUSTER_T) for h in starts]
    assert header_position("/os", live_start) == ("start", None)
    velodyne = TimeField("time", "float32", 1.0, True)  # stamped at the end, offsets up to 0
    assert header_position("/v", [sweep(h, h, ramp - 99_900_000, velodyne) for h in starts]) == ("start", None)
    another_clock = [sweep(h + 3600 * 10**9, h, ramp, OUSTER_T) for h in starts]
    assert header_position("/os", another_clock)[0] == "start"
    livox = TimeField("offset_time", "uint32", 1e-9, True)  # Livox stamps the start: nothing to say
    assert header_position("/l", [sweep(h, h, ramp, livox) for h in starts]) == ("start", None)
    with header_stamps_at("end"):
        assert header_position("/os", live_start) == ("end", None)


def test_the_simulator_writes_an_ouster_bag_stamped_at_the_end_that_reads_back_with_the_setting(tmp_path):
    # Before: 'orchard-sim: error: ouster layout stores point times as uint32 ns after the header stamp;
    # this scan spans -99944444..0 ns', with the bag half written.
    from datasets.bags import BagReader
    from datasets.sim import cached_run

    sweeps = {}
    for layout in ("robosense", "ouster"):  # RoboSense's absolute stamps read right whatever the header
        run = cached_run("obstacles", 0.3, 5, root=tmp_path, lidar={"layout": layout, "stamp_at": "end"},
                         imu={"enabled": False}, odometry={"enabled": False}, gnss={"enabled": False})
        with header_stamps_at("end"), BagReader(run / "bag") as bag:
            sweeps[layout] = [scan for _, scan in bag.records(["/points"])]
    assert len(sweeps["ouster"]) == len(sweeps["robosense"]) == 3
    for a, b in zip(sweeps["robosense"], sweeps["ouster"]):
        assert a.stamp_ns == b.stamp_ns == int(b.point_stamps_ns.max())
        np.testing.assert_allclose(b.point_stamps_ns, a.point_stamps_ns, atol=1000)  # 1 us
