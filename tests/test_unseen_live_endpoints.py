"""Starting the live localiser where nothing can reach it. Before: a --connect host name that does not
resolve opened the session (Zenoh retries it in the background for ever) and the localiser waited for
scans from nowhere."""

import pytest

from datasets.live import LiveConfig, LiveSession
from datasets.live_config import TransportError
from test_replay import free_port


def test_a_connect_host_name_that_does_not_resolve_is_refused_in_one_line():
    endpoint = f"tcp/no-such-robot.invalid:{free_port()}"
    with pytest.raises(TransportError) as refused:
        LiveSession(LiveConfig(connect=(endpoint,)))
    assert str(refused.value) == (f"cannot connect to {endpoint}: no address is known for the host name "
                                  "no-such-robot.invalid (Name or service not known)")
