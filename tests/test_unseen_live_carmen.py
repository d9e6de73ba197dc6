"""The real 2D logs over the live stack: `orchard-replay intel.clf.bz2` said "not a bag"
(CARMEN logs are what the offline command localises on, with their corrected logs as ground
truth), and `orchard-localize --live --ground-truth <corrected log>` was refused at start ("it
matches only a CARMEN SOURCE"). Now the replay publishes the log as `carmen_to_bag` writes it, and
the live run is scored on the corrected poses within the corrected log's stamp rounding (FR079,
first 120 s at --rate 2: position RMSE after convergence 0.051 m live over 542 scored scans,
0.042 m offline; live reads the log's ODOM lines, offline the odometry each laser line carries)."""

import socket
import time

import numpy as np
import pytest

from datasets import live_codec as lc
from datasets.carmen import read_carmen
from datasets.live import LiveConfig, LiveSession
from datasets.records import OccupancyGrid
from datasets.replay import ReplayConfig, replay_bag
from slam.localize_pipeline import load_reference, reference_gap_ns
from test_carmen import small_log


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_carmen_log_is_replayed_as_scan_odom_and_tf_static(tmp_path):
    path = tmp_path / "small.clf"
    path.write_text(small_log(scans=15))
    port = free_port()
    got = {"/scan": [], "/odom": [], "/tf_static": []}
    with LiveSession(LiveConfig(listen=(f"tcp/127.0.0.1:{port}",))) as rx, \
            LiveSession(LiveConfig(connect=(f"tcp/127.0.0.1:{port}",))) as tx:
        for topic, msgtype in (("/scan", lc.LASERSCAN), ("/odom", lc.ODOMETRY), ("/tf_static", lc.TFMESSAGE)):
            rx.subscribe(topic, msgtype, (lambda t: lambda record, _: got[t].append(record))(topic))
        summary = replay_bag(path, tx, ReplayConfig(rate=20.0, wait_for_subscribers_s=5.0))
        time.sleep(0.3)
    assert summary["bag"] == str(path)
    assert summary["topics"] == {"/odom": 30, "/scan": 15, "/tf": 30, "/tf_static": 1}
    log = read_carmen(path)
    assert [s.stamp_ns for s in got["/scan"]] == log.scan_stamps_ns.tolist()
    np.testing.assert_allclose(got["/scan"][7].ranges_m, log.scans[7].ranges_m, atol=1e-6)
    np.testing.assert_allclose(got["/odom"][5].T_odom_base, log.odometry[5].T_odom_base, atol=1e-9)
    (laser,) = got["/tf_static"][0]
    np.testing.assert_allclose(laser.T_parent_child, log.T_base_laser, atol=1e-9)


def test_a_corrected_log_is_the_live_ground_truth_within_its_stamp_rounding(tmp_path):
    path = tmp_path / "small-corrected.log"
    path.write_text(small_log(scans=15))
    grid = OccupancyGrid(np.zeros((10, 10), np.int8), 0.1, np.array([0.0, 0.0]), "map")
    reference = load_reference(path, grid, None)
    log = read_carmen(path)
    assert (reference.frame, reference.body) == ("map", "base_link")
    assert reference.stamps_ns.tolist() == log.scan_stamps_ns.tolist()
    np.testing.assert_allclose(reference.poses[3][:2, 3], [0.3, 0.0], atol=1e-5)  # the base, not the laser (0.1 m ahead)
    assert reference_gap_ns(path, scan_matched=False) == 20_000_000
    assert reference_gap_ns(path) == 0
