"""orchard-replay started together with a consumer that takes longer than 5 s to subscribe (the live
localiser's start-up took 4-26 s on 2 cores at load 15-20): by default the replay waits for it
(up to 60 s) and says that it waits. Before, with --wait 5 by default, it published to nobody and
the consumer lost the start of the bag (the first 6.9 s of a 25 s bag, position RMSE 2.47 m)."""

import subprocess
import sys
import time

from datasets import live_codec as lc
from datasets.live import LiveConfig, LiveSession
from test_replay import free_port, write_bag


def test_the_replay_waits_by_default_for_a_consumer_that_subscribes_after_seven_seconds(tmp_path):
    bag = write_bag(tmp_path / "bag")
    port = free_port()
    code = "from datasets.cli import replay_main; replay_main()"
    replay = subprocess.Popen([sys.executable, "-c", code, str(bag), "--rate", "5", "--listen",
                               f"tcp/127.0.0.1:{port}"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(7.0)  # a consumer still starting up
        assert replay.poll() is None, replay.communicate()
        got = []
        with LiveSession(LiveConfig(connect=(f"tcp/127.0.0.1:{port}",))) as rx:
            rx.subscribe("/odom", lc.ODOMETRY, lambda item, arrival_ns: got.append(item))
            _, stderr = replay.communicate(timeout=60)
            time.sleep(0.3)
    finally:
        replay.kill()
    assert replay.returncode == 0, stderr
    assert "orchard-replay: waiting up to 60 s for a subscriber of /odom, /scan (--wait 0 starts at once)" in stderr
    assert len(got) == 50
