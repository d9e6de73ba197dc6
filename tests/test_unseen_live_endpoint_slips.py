"""Endpoints written as other tools write them. Before: '127.0.0.1:7447' (no protocol), 'tcp://...'
(a URL) and ' tcp/...' (a space pasted along) were refused with the format alone, '... is not
<protocol>/<address>:<port> (e.g. tcp/127.0.0.1:7447)'; 'tcp/127.0.0.1:0' opened a listener on a port
the system picked, announced as 'listening on tcp/127.0.0.1:0', which no other process could find."""

import subprocess
import sys

import pytest

from datasets.live_config import LiveConfig, TransportError


@pytest.mark.parametrize("given, meant", [
    ("127.0.0.1:7447", "tcp/127.0.0.1:7447"),
    ("robot.local:7447", "tcp/robot.local:7447"),
    ("[::1]:7447", "tcp/[::1]:7447"),
    ("tcp://127.0.0.1:7447", "tcp/127.0.0.1:7447"),
    ("tls://robot.local:7447", "tls/robot.local:7447"),
    (" tcp/127.0.0.1:7447", "tcp/127.0.0.1:7447"),
])
def test_a_common_slip_is_refused_with_the_endpoint_it_stands_for(given, meant):
    with pytest.raises(TransportError) as refused:
        LiveConfig(connect=(given,))
    assert str(refused.value) == f"endpoint '{given}' is not <protocol>/<address>:<port>: did you mean {meant}?"


def test_an_endpoint_without_a_likely_meaning_keeps_the_example():
    with pytest.raises(TransportError) as refused:
        LiveConfig(listen=("http://robot:80",))
    assert str(refused.value) == "endpoint 'http://robot:80' is not <protocol>/<address>:<port> (e.g. tcp/127.0.0.1:7447)"


def test_port_zero_is_refused():
    with pytest.raises(TransportError) as refused:
        LiveConfig(listen=("tcp/127.0.0.1:0",))
    assert str(refused.value) == ("endpoint 'tcp/127.0.0.1:0': port 0 is not a port another process can reach; "
                                  "give its number (e.g. 7447)")


def test_the_commands_end_with_the_line(tmp_path):
    run = lambda code, *args: subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=120)
    done = run("from slam.cli import localize_main; localize_main()", "--map", str(tmp_path / "map.yaml"), "--live",
               "--connect", "127.0.0.1:7450")
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        "orchard-localize: error: endpoint '127.0.0.1:7450' is not <protocol>/<address>:<port>: did you mean "
        "tcp/127.0.0.1:7450?"]
    done = run("from datasets.cli import replay_main; replay_main()", str(tmp_path), "--listen", "tcp://127.0.0.1:7450")
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        "orchard-replay: error: endpoint 'tcp://127.0.0.1:7450' is not <protocol>/<address>:<port>: did you mean "
        "tcp/127.0.0.1:7450?"]
