"""Starting the live localiser where nothing can reach it. Before: a --connect host name that does not
resolve opened the session (Zenoh retries it in the background for ever) and the localiser waited for
scans from nowhere; after 10 s it asked 'is the topic name, --namespace or endpoint right?' whether or
not any process had connected; and a start refused on a taken port had already emptied the -o
folder's trajectory.tum, covariance.csv and map_to_odom.tum of a previous run down to their headers."""

import subprocess
import sys
import time

import pytest

from datasets.live import LiveConfig, LiveSession
from datasets.live_config import TransportError
from test_replay import free_port
from test_unseen_live_start import FakeSession, make_node


def test_a_connect_host_name_that_does_not_resolve_is_refused_in_one_line():
    endpoint = f"tcp/no-such-robot.invalid:{free_port()}"
    with pytest.raises(TransportError) as refused:
        LiveSession(LiveConfig(connect=(endpoint,)))
    assert str(refused.value) == (f"cannot connect to {endpoint}: no address is known for the host name "
                                  "no-such-robot.invalid (Name or service not known)")


def test_a_session_counts_the_processes_connected_to_it():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with LiveSession(LiveConfig(listen=(endpoint,))) as listener:
        assert listener.peer_count() == 0
        with LiveSession(LiveConfig(connect=(endpoint,))) as other:
            deadline = time.monotonic() + 5.0
            while listener.peer_count() == 0 and time.monotonic() < deadline:
                time.sleep(0.05)
            assert (listener.peer_count(), other.peer_count()) == (1, 1)


class PeerlessSession(FakeSession):
    def __init__(self, cfg=None, peers=0):
        super().__init__(cfg)
        self.peers = peers

    def peer_count(self):
        return self.peers


def test_no_scan_and_no_peer_names_the_endpoints_nobody_reached():
    node = make_node(PeerlessSession(LiveConfig(connect=("tcp/127.0.0.1:7450",), listen=("tcp/127.0.0.1:7451",))),
                     scan_source="scan")
    assert node.starved_message() == (
        "no scan on scan yet: still waiting, and no process is connected (nothing answers at tcp/127.0.0.1:7450; "
        "nothing has connected to tcp/127.0.0.1:7451): is the robot or orchard-replay running there?")
    node = make_node(PeerlessSession(LiveConfig()), scan_source="scan")
    assert node.starved_message() == (
        "no scan on scan yet: still waiting, and no process is connected (nothing has connected to "
        "tcp/127.0.0.1:7447): is the robot or orchard-replay running there?")
    node = make_node(PeerlessSession(LiveConfig(), peers=1), scan_source="scan")  # someone there: the names
    assert node.starved_message() == ("no scan on scan yet: still waiting (is the topic name, --namespace or "
                                      "endpoint right?)")


def test_a_start_refused_on_a_taken_port_leaves_the_previous_results_as_they_were(tmp_path):
    from datasets.map_io import save_map
    from test_unseen_live_start import open_grid

    save_map(open_grid(), tmp_path / "map.yaml")
    out = tmp_path / "live"
    out.mkdir()
    previous = "# frame: base_link\n# parent: map\n# timestamp tx ty tz qx qy qz qw\n1.0 0 0 0 0 0 0 1\n"
    for name in ("trajectory.tum", "map_to_odom.tum", "covariance.csv"):
        (out / name).write_text(previous)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with LiveSession(LiveConfig(listen=(endpoint,))):
        done = subprocess.run([sys.executable, "-c", "from slam.cli import localize_main; localize_main()",
                               "--map", str(tmp_path / "map.yaml"), "--live", "--listen", endpoint,
                               "--initial-pose", "0,0,0", "-o", str(out)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        f"orchard-localize: error: cannot listen on {endpoint}: another process listens there (stop it, or give "
        "this one another port with --listen)"]
    assert {p.name: p.read_text() for p in out.iterdir()} == dict.fromkeys(
        ("trajectory.tum", "map_to_odom.tum", "covariance.csv"), previous)
