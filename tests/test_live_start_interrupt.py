"""Ctrl-C while a live node starts (the localiser's warm-up, the simulator's scene build) stops it
at once, as a ROS node: exit 130, one 'interrupted' line, and no results files of a run that never
ran (before: the start-up ran on for seconds, then the node wrote empty results and exited 0)."""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

BIN = Path(sys.executable).parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def interrupt_when(args: list[str], started) -> tuple[int, str, float]:
    """Run `args`, send SIGINT once `started()` (the start-up has begun: a fixed delay would land in
    the imports on a loaded machine, after the start-up on an idle one); return (exit status,
    stderr, seconds from the signal to the exit)."""
    node = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not started() and node.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        sent = time.monotonic()
        node.send_signal(signal.SIGINT)
        _, err = node.communicate(timeout=30)
        return node.returncode, err, time.monotonic() - sent
    finally:
        if node.poll() is None:
            node.kill()


def test_ctrl_c_during_the_live_localisers_warm_up_exits_130_at_once_without_results(tmp_path):
    from datasets.map_io import save_map
    from datasets.records import OccupancyGrid

    walls = np.zeros((100, 100), np.int8)
    walls[[0, -1], :] = walls[:, [0, -1]] = 100
    save_map(OccupancyGrid(walls, 0.1, (-5.0, -5.0)), tmp_path / "map.yaml")
    out, port = tmp_path / "loc", free_port()
    # The session listens, then the warm-up runs (measured: 1-3 s on 2 loaded cores).
    status, err, took_s = interrupt_when(
        [str(BIN / "orchard-localize"), "--map", str(tmp_path / "map.yaml"), "--live",
         "--listen", f"tcp/127.0.0.1:{port}", "-o", str(out)], lambda: listening(port))
    assert (status, err.splitlines()[-1:]) == (130, ["orchard-localize: interrupted"]), err
    assert took_s < 2.0                     # before: 3.0 s, then exit 0 with empty trajectory.tum
    assert not out.exists()                 # the folder it made is left out, as after any refusal


def test_ctrl_c_during_the_live_simulators_scene_build_exits_130_at_once_without_results(tmp_path):
    out = tmp_path / "sim"
    # The map is written just before the ray-casting scene is built (measured: 2.5 s on 2 loaded cores).
    status, err, took_s = interrupt_when(
        [str(BIN / "orchard-sim"), "--live", "--listen", f"tcp/127.0.0.1:{free_port()}", "-o", str(out)],
        (out / "ground_truth_map.yaml").exists)
    assert (status, err.splitlines()[-1:]) == (130, ["orchard-sim: interrupted"]), err
    assert took_s < 2.0
    # What is there is whole (the map); nothing of the run that never ran.
    assert sorted(p.name for p in out.iterdir()) == ["ground_truth_map.pgm", "ground_truth_map.yaml"]


def test_a_signal_during_a_start_up_interrupts_it_and_one_before_it_interrupts_as_it_begins():
    from datasets.live_signals import interrupt_while_starting, stop_on_signals

    with stop_on_signals() as stop:
        with pytest.raises(KeyboardInterrupt), interrupt_while_starting(stop):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)  # a start-up that never looks at `stop`
        assert stop.is_set() and stop.starting == 0
    with stop_on_signals() as stop:
        os.kill(os.getpid(), signal.SIGINT)  # during the map's load: only a stop, nothing to interrupt yet
        assert stop.is_set()
        with pytest.raises(KeyboardInterrupt), interrupt_while_starting(stop):
            pass
    with stop_on_signals() as stop:
        stop.set()  # set by code (a test, a caller's thread): the loop that follows sees it
        with interrupt_while_starting(stop):
            pass
