"""`orchard-localize --live` driven by a replayed bag at 2x, its IMU levelling the sweeps as offline:
as accurate as offline, clean shutdown, and only the sockets it was told to open. 20 s simulated
run, 200 sweeps."""

import json
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

START = "-3.0,2.0,0.0"  # the scenario's start pose (world.yaml)
TOPICS = ("/points", "/imu", "/odom", "/tf_static")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def run20():
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 20.0, 0)


@pytest.fixture(scope="module")
def offline_rmse(run20, tmp_path_factory):
    from slam.localize_pipeline import run_localization

    # Both level the sweeps on the base's tilt from the IMU (unlevelled: offline 0.0401 m, live 0.0398).
    summary = run_localization(run20 / "ground_truth_map.yaml", run20 / "bag", tmp_path_factory.mktemp("offline"),
                               initial_pose=START, ground_truth=run20 / "ground_truth.tum")
    assert summary["levelling"] == "IMU /imu (/tf_static), 0.5 s windows"
    return summary["position_rmse_m"]


def start_localizer(run20, out, port):
    code = "from slam.cli import localize_main; localize_main()"
    return subprocess.Popen([sys.executable, "-c", code, "--map", str(run20 / "ground_truth_map.yaml"), "--live",
                             "--listen", f"tcp/127.0.0.1:{port}", "-o", str(out), "--initial-pose", START,
                             "--ground-truth", str(run20 / "ground_truth.tum"), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stop_localizer(proc) -> dict:
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 0, stderr
    return json.loads(stdout)


def sockets_of(pid, timeout_s: float = 60.0):
    """The process's sockets once the replay is connected to it (a loaded machine takes several
    seconds to start both): listening (ip, port), UDP sockets, every address involved."""
    import psutil

    deadline = time.monotonic() + timeout_s
    while True:
        connections = psutil.Process(pid).net_connections(kind="inet")
        connected = any(c.status == psutil.CONN_ESTABLISHED for c in connections)
        if connected or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    listening = [(c.laddr.ip, c.laddr.port) for c in connections if c.status == psutil.CONN_LISTEN]
    udp = [c for c in connections if c.type == socket.SOCK_DGRAM]
    return listening, udp, {c.laddr.ip for c in connections} | {c.raddr.ip for c in connections if c.raddr}


def test_live_at_twice_real_time_matches_offline_and_opens_only_its_loopback_listener(run20, offline_rmse, tmp_path):
    port = free_port()
    proc = start_localizer(run20, tmp_path / "live", port)
    try:
        replay = subprocess.Popen([sys.executable, "-c", "from datasets.cli import replay_main; replay_main()",
                                   str(run20 / "bag"), "--rate", "2", "--connect", f"tcp/127.0.0.1:{port}", "--wait", "60",
                                   *[a for t in TOPICS for a in ("--topics", t)], "--json"],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        listening, udp, addresses = sockets_of(proc.pid)   # mid-replay (it starts once the localiser subscribes)
        stdout, stderr = replay.communicate(timeout=120)
        assert replay.returncode == 0, stderr
        assert json.loads(stdout)["topics"]["/points"] == 200
        time.sleep(0.5)
    finally:
        if proc.poll() is None:
            summary = stop_localizer(proc)
    assert listening == [("127.0.0.1", port)]
    assert udp == [] and addresses == {"127.0.0.1"}
    points = summary["messages"]["points"]
    assert points["received"] == 200 and points["malformed"] == 0
    assert summary["levelling"] == "IMU imu (/tf_static), 0.5 s windows" and summary["unlevelled_sweeps"] == {}
    assert points["processed"] + points["dropped_total"] == 200
    assert abs(summary["position_rmse_m"] - offline_rmse) <= 0.005  # measured 0.0016 (0.0210 vs 0.0194 m, both levelled)
    written = json.loads((tmp_path / "live" / "summary.json").read_text())
    assert written["position_rmse_m"] == summary["position_rmse_m"]
    lines = (tmp_path / "live" / "trajectory.tum").read_text().splitlines()
    assert lines[:2] == ["# frame: base_link", "# parent: map"]
    assert len([line for line in lines if not line.startswith("#")]) == points["processed"]


def test_with_dropped_scans_and_malformed_messages_it_stays_within_five_millimetres_of_offline(run20, offline_rmse, tmp_path):
    from datasets.live import LiveConfig, LiveSession
    from datasets.replay import ReplayConfig, replay_bag

    rng = np.random.default_rng(5)
    counts = {"points": 0, "odom": 0, "imu": 0}
    plan = {"/points": 20, "/odom": 29, "/imu": 10, "/tf_static": 1}  # 60 malformed payloads in all
    injected = {t: 0 for t in plan}

    def inject(topic, log_ns, payload):
        out = [payload]
        if topic == "/points":
            counts["points"] += 1
            if counts["points"] % 20 == 0:
                out = []                                            # 5 % of the sweeps never arrive
            elif counts["points"] % 9 == 0 and injected[topic] < plan[topic]:
                out = [payload[: len(payload) // 3]] + out          # truncated CDR
                injected[topic] += 1
        elif topic == "/odom":
            counts["odom"] += 1
            if counts["odom"] % 30 == 0 and injected[topic] < plan[topic]:
                out = [b"\x00\x01\x00\x00" + rng.bytes(200)] + out  # random bytes
                injected[topic] += 1
        elif topic == "/imu":
            counts["imu"] += 1
            if counts["imu"] % 100 == 0 and injected[topic] < plan[topic]:
                out = [payload[: len(payload) // 2]] + out          # truncated CDR
                injected[topic] += 1
        elif injected[topic] < plan[topic]:
            out = [payload[8:]] + out                               # a header-less payload
            injected[topic] += 1
        return out

    port = free_port()
    proc = start_localizer(run20, tmp_path / "live", port)
    try:
        with LiveSession(LiveConfig(connect=(f"tcp/127.0.0.1:{port}",))) as session:
            replay_bag(run20 / "bag", session, ReplayConfig(rate=2.0, topics=TOPICS, wait_for_subscribers_s=60.0,
                                                            latched_every_s=0.5), inject=inject)
            time.sleep(0.5)
    finally:
        summary = stop_localizer(proc)
    assert injected == plan
    messages = summary["messages"]
    assert sum(m["malformed"] for m in messages.values()) == 60
    assert messages["imu"]["malformed"] == 10 and messages["imu"]["processed"] == 4000
    assert summary["levelling"] == "IMU imu (/tf_static), 0.5 s windows"
    assert messages["points"]["received"] == 190 + 20
    assert abs(summary["position_rmse_m"] - offline_rmse) <= 0.005  # measured 0.0019 (0.0213 vs 0.0194 m)
