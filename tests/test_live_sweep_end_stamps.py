"""`orchard-localize --live` on Ouster sweeps stamped at their end (header = last point's time, `t`
counted from the sweep's start), as offline: `--lidar-header-stamp end` (config
lio.lidar_header_stamp), or the first sweeps' arrival telling where the header lies.

Before, --live refused the option and posed every sweep at its header stamp: an end-stamped
stream was localised one sweep late."""

import json
import logging
import re
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from datasets.live_codec import POINTCLOUD2, MessageBuilder
from datasets.records import LidarScan
from slam.live_sweep_stamps import LiveSweepStamps

UNTOLD = ("warning: points: Ouster point times 't' read from a header stamp at the sweep's start; their arrival "
          "cannot tell (the stamps are of another clock than this machine's): a driver that stamps the sweep's end "
          "needs --lidar-header-stamp end")
SPAN_NS = 99_000_000  # a 10 Hz sweep's first to last point


def sweep_message(header_ns: int, at: str):
    """An Ouster PointCloud2 of a sweep whose header stamp lies at its start or its end."""
    first_ns = header_ns if at == "start" else header_ns - SPAN_NS
    stamps = first_ns + np.linspace(0, SPAN_NS, 64).astype(np.int64)
    points = np.column_stack([np.linspace(1, 5, 64), np.zeros(64), np.zeros(64)])
    scan = LidarScan(header_ns, points, stamps, "lidar_link")
    return MessageBuilder("humble", "ouster").record(scan)[1], stamps


@pytest.fixture(autouse=True, scope="module")
def decoders_ready():
    """The first PointCloud2 builds rosbags' (de)serialisers (a second or more): not on a sweep's way."""
    from datasets.live_codec import warm_up

    warm_up([POINTCLOUD2])
    sweep_message(0, "start")


def receive(stamps: LiveSweepStamps, at: str, lag_ns: int, sweeps: int = 10):
    """Sweeps as a driver on this machine's clock publishes them, each arriving `lag_ns` after its
    header stamp; the records and the point times each was measured at."""
    out = []
    for _ in range(sweeps):
        message, measured = sweep_message(time.time_ns() - lag_ns, at)
        out.append((stamps.convert(POINTCLOUD2, message), measured))
    return out


def test_sweeps_arriving_just_after_a_header_stamp_at_their_end_are_read_back_from_it(caplog):
    stamps = LiveSweepStamps("points")
    with caplog.at_level(logging.WARNING, logger="orchard.localize"):
        received = receive(stamps, "end", lag_ns=2_000_000)  # 2 ms on the wire, 99 ms before the last point
    assert (stamps.position, stamps.decided) == ("end", True)
    for record, measured in received:
        assert np.array_equal(record.point_stamps_ns, measured)
        assert record.stamp_ns == measured[-1]
    assert len(caplog.messages) == 1
    assert caplog.messages[0].startswith("warning: points: header stamps lie at the sweep's end (sweeps arrive ")
    assert caplog.messages[0].endswith(": point times counted back from it (--lidar-header-stamp start reads them "
                                       "from the start)")


def test_sweeps_stamped_at_their_start_arrive_after_their_span_and_are_read_as_they_are(caplog):
    stamps = LiveSweepStamps("points")
    with caplog.at_level(logging.WARNING, logger="orchard.localize"):
        received = receive(stamps, "start", lag_ns=SPAN_NS + 2_000_000)
    assert (stamps.position, stamps.decided) == ("start", True)
    for record, measured in received:
        assert np.array_equal(record.point_stamps_ns, measured)
    assert caplog.messages == []


def test_stamps_of_another_clock_tell_nothing_the_option_decides(caplog):
    hour_ns = 3600 * 10**9
    untold = LiveSweepStamps("points")
    with caplog.at_level(logging.WARNING, logger="orchard.localize"):
        received = receive(untold, "end", lag_ns=hour_ns)  # a replayed bag: stamps an hour old
    assert untold.position == "start" and caplog.messages == [UNTOLD]
    assert received[0][0].point_stamps_ns[0] == received[0][1][-1]  # one sweep late, as offline without the option
    caplog.clear()
    told = LiveSweepStamps("points", "end")
    with caplog.at_level(logging.WARNING, logger="orchard.localize"):
        received = receive(told, "end", lag_ns=hour_ns)
    assert told.position == "end" and caplog.messages == []
    assert all(np.array_equal(record.point_stamps_ns, measured) for record, measured in received)


# --- the command, on a replayed bag (its stamps on the simulator's clock, read by the odometry's) -----
# The simulator logs a sweep at its header stamp: stamped at the start, that is before its points
# were measured, and the odometry over it has not come yet. Each start-stamped sweep is held back
# until the next comes (published once measured, as a driver does, and as the end-stamped bag is
# logged): it arrives after its last point and tells; an end-stamped one arrives before it, as a
# start-stamped sweep logged at its header stamp would, and cannot tell. Both streams send the same
# sweeps: not the first SKIPPED (the odometry comes first, as on a robot whose localiser starts while
# it runs), nor the last (the start-stamped one's has no next).
SWEEPS = 40   # in the 4 s bags
SKIPPED = 3


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ouster(at: str):
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 4.0, 3, lidar={"layout": "ouster", "stamp_at": at})


def published_once_measured(at: str):
    """The replay's inject: sweeps SKIPPED..SWEEPS-2 of either bag, each of a start-stamped bag sent
    as the next one comes."""
    seen, previous = [0], [None]

    def inject(topic, _log_ns, payload):
        if topic != "/points":
            return [payload]
        k, seen[0] = seen[0], seen[0] + 1
        if at == "end":
            return [payload] if SKIPPED <= k < SWEEPS - 1 else []
        out = [previous[0]] if k - 1 >= SKIPPED else []
        previous[0] = payload
        return out

    return inject


def localize_live(run, out, *options) -> tuple[dict, list[str]]:
    """orchard-localize --live fed the run's bag, replayed at real time; (summary, its warning lines)."""
    from datasets.live import LiveConfig, LiveSession
    from datasets.replay import ReplayConfig, replay_bag
    from datasets.trajectory_io import read_tum
    from datasets.transforms import yaw_of

    at = yaml.safe_load((run / "config.yaml").read_text())["lidar"]["stamp_at"]
    T = read_tum(run / "ground_truth.tum").poses[0]
    port = free_port()
    code = "from slam.cli import localize_main; localize_main()"
    node = subprocess.Popen([sys.executable, "-c", code, "--map", str(run / "ground_truth_map.yaml"), "--live",
                             "--listen", f"tcp/127.0.0.1:{port}", "-o", str(out),
                             "--initial-pose", f"{T[0, 3]},{T[1, 3]},{yaw_of(T)}",
                             "--ground-truth", str(run / "ground_truth.tum"), "--json", *options],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        with LiveSession(LiveConfig(connect=(f"tcp/127.0.0.1:{port}",))) as session:
            replay_bag(run / "bag", session, ReplayConfig(topics=("/points", "/odom", "/tf_static"),
                                                          wait_for_subscribers_s=120.0, latched_every_s=0.5),
                       inject=published_once_measured(at))
            time.sleep(0.5)
    finally:
        node.send_signal(signal.SIGTERM)
        stdout, stderr = node.communicate(timeout=60)
    assert node.returncode == 0, stderr
    return json.loads(stdout), [line for line in stderr.splitlines() if line.startswith("orchard-localize: warning: ")]



@pytest.fixture(scope="module")
def start_stamped(tmp_path_factory):
    return localize_live(ouster("start"), tmp_path_factory.mktemp("start") / "live")


def test_live_with_the_option_localises_an_end_stamped_stream_as_the_start_stamped_one(start_stamped, tmp_path):
    start, said = start_stamped
    assert said == []   # arriving after their last point on the odometry's clock: stamped at the start
    assert start["lidar_header_stamp"] == "start"
    assert start["messages"]["points"]["received"] == SWEEPS - 1 - SKIPPED
    told, said = localize_live(ouster("end"), tmp_path / "told", "--lidar-header-stamp", "end")
    assert said == []
    assert told["lidar_header_stamp"] == "end"
    assert told["messages"]["points"]["received"] == SWEEPS - 1 - SKIPPED
    assert told["position_rmse_m"] == pytest.approx(start["position_rmse_m"], abs=0.002)
    config = yaml.safe_load((tmp_path / "told" / "config.yaml").read_text())
    assert config["localize"]["lio"]["lidar_header_stamp"] == "end"


def test_live_without_the_option_says_it_cannot_tell_and_is_one_sweep_late(start_stamped, tmp_path):
    start, _ = start_stamped
    untold, said = localize_live(ouster("end"), tmp_path / "untold")
    assert len(said) == 1
    assert re.fullmatch(r"orchard-localize: warning: points: Ouster point times 't' read from a header stamp at the "
                        r"sweep's start; their arrival cannot tell \(on the odometry's clock, which runs -\d+\.\d{3} s "
                        r"from this machine's, they arrive [+-]\d+\.\d to [+-]\d+\.\d ms after their stamp, their "
                        r"last point at \+\d+\.\d ms: a replayed bag, whose sweeps may have been logged at their "
                        r"header stamps\): a driver that stamps the sweep's end needs --lidar-header-stamp end", said[0])
    assert untold["lidar_header_stamp"] == "start"
    assert untold["position_rmse_m"] > 2 * start["position_rmse_m"]
