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


# SIGTERM (a supervisor stopping the node) at a set point of the start-up: as the given import
# begins, or as the navigator's warm-up does. Before: killed without a word (status -15, the
# simulator's empty results folder left behind) while importing, and a navigator in its warm-up
# warmed up, then wrote the results of a mission that never ran and exited 0.
SIGTERM_AT = """
import builtins, os, signal, sys
sys.argv[0] = "/usr/local/bin/{command}"
real_import, fired = builtins.__import__, []

def terminate_once():
    if not fired:
        fired.append(True)
        os.kill(os.getpid(), signal.SIGTERM)

def importing(name, *args, **kwargs):
    if name == {at!r}:
        terminate_once()
    return real_import(name, *args, **kwargs)

builtins.__import__ = importing
if {at!r} == "warm-up":
    import navigation.live_navigate as node
    warm_up = node.LiveNavigator.__init__
    node.LiveNavigator.__init__ = lambda self, *a, **k: (terminate_once(), warm_up(self, *a, **k))[1]
from {module} import {main}
{main}()
"""


def terminated_at(at: str, command: str, module: str, main: str, args: list[str]) -> tuple[int, str]:
    script = SIGTERM_AT.format(at=at, command=command, module=module, main=main)
    done = subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True, timeout=120)
    return done.returncode, done.stderr


@pytest.mark.parametrize("at", ["typer", "datasets.sim.live_node", "zenoh"])
def test_sigterm_while_the_live_simulator_imports_is_one_line_and_status_130_without_results(tmp_path, at):
    out = tmp_path / "sim"
    status, err = terminated_at(at, "orchard-sim", "datasets.cli", "sim_main",
                                ["--live", "--listen", f"tcp/127.0.0.1:{free_port()}", "-o", str(out)])
    assert (status, err) == (130, "orchard-sim: interrupted\n")
    assert not out.exists()


@pytest.mark.parametrize("at", ["typer", "navigation.live_navigate", "zenoh", "warm-up"])
def test_sigterm_while_the_live_navigator_starts_is_one_line_and_status_130_without_results(tmp_path, at):
    from datasets.map_io import save_map
    from datasets.records import OccupancyGrid

    walls = np.zeros((100, 100), np.int8)
    walls[[0, -1], :] = walls[:, [0, -1]] = 100
    save_map(OccupancyGrid(walls, 0.1, (-5.0, -5.0)), tmp_path / "map.yaml")
    (tmp_path / "mission.yaml").write_text("start: {x: 0.0, y: 0.0, yaw: 0.0}\nwaypoints:\n  - {x: 2.0, y: 0.0}\n")
    out = tmp_path / "nav"
    status, err = terminated_at(at, "orchard-navigate", "navigation.cli", "navigate_main",
                                ["--map", str(tmp_path / "map.yaml"), "--waypoints", str(tmp_path / "mission.yaml"),
                                 "--live", "--listen", f"tcp/127.0.0.1:{free_port()}", "-o", str(out)])
    assert (status, err) == (130, "orchard-navigate: interrupted\n")
    assert not out.exists()


class SignalInFinaliser:
    """A start-up's object whose finaliser runs as the signal comes (Python prints an interrupt
    raised there as ignored, and goes on)."""

    def __del__(self):
        os.kill(os.getpid(), signal.SIGTERM)


def test_an_interrupt_landing_in_a_finaliser_or_caught_by_the_start_up_still_interrupts_it(capsys):
    from datasets.live_signals import interrupt_while_starting, stop_on_signals

    with stop_on_signals() as stop:
        with pytest.raises(KeyboardInterrupt), interrupt_while_starting(stop):
            SignalInFinaliser()  # freed at once: the interrupt is raised in its __del__
            time.sleep(5)
    assert "Exception ignored" not in capsys.readouterr().err
    with stop_on_signals() as stop:
        with pytest.raises(KeyboardInterrupt), interrupt_while_starting(stop):
            try:
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(5)
            except BaseException:  # a library that swallows it
                pass


def test_a_start_up_that_the_interrupt_breaks_on_its_way_is_interrupted_not_an_internal_error():
    from datasets.live_signals import interrupt_while_starting, stop_on_signals

    with stop_on_signals() as stop:
        with pytest.raises(KeyboardInterrupt), interrupt_while_starting(stop):
            try:
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(5)
            except KeyboardInterrupt:  # as in numba's compiler callback: swallowed, the compile then fails
                raise RuntimeError("no compiled object yet") from None
    with stop_on_signals() as stop:
        with pytest.raises(RuntimeError, match="a start-up's own error"), interrupt_while_starting(stop):
            raise RuntimeError("a start-up's own error")  # no signal came: raised as it is
