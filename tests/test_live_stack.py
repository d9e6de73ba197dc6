"""The live stack as separate processes on loopback: `orchard-sim --live` (the robot) and
`orchard-localize --live`, with this test as the driver that sends cmd_vel and listens to
amcl_pose, as a navigation node would (it connects to both: peers do not forward for each other)."""

import json
import signal
import socket
import subprocess
import sys
import time

import numpy as np

from datasets import live_codec as lc
from datasets.live import LiveConfig, LiveSession


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_simulated_robot_is_localised_live_while_it_drives_from_cmd_vel(tmp_path):
    from datasets.trajectory_io import read_tum

    robot, localiser = free_port(), free_port()
    sim = subprocess.Popen([sys.executable, "-c", "from datasets.cli import sim_main; sim_main()", "--live",
                            "--listen", f"tcp/127.0.0.1:{robot}", "-o", str(tmp_path / "sim"),
                            "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    loc = None
    try:
        deadline = time.monotonic() + 60
        while not (tmp_path / "sim" / "ground_truth_map.yaml").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        loc = subprocess.Popen([sys.executable, "-c", "from slam.cli import localize_main; localize_main()",
                                "--map", str(tmp_path / "sim" / "ground_truth_map.yaml"), "--live",
                                "--listen", f"tcp/127.0.0.1:{localiser}", "--connect", f"tcp/127.0.0.1:{robot}",
                                "--initial-pose", "-3.0,2.0,0.0", "-o", str(tmp_path / "loc"), "--json"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        poses, robot_time_ns = [], []
        with LiveSession(LiveConfig(connect=(f"tcp/127.0.0.1:{robot}", f"tcp/127.0.0.1:{localiser}"))) as driver:
            driver.subscribe("amcl_pose", lc.POSE_COV_STAMPED, lambda pose, arrival_ns: poses.append(pose))
            driver.subscribe("ground_truth", lc.ODOMETRY, lambda truth, arrival_ns: robot_time_ns.append(truth.stamp_ns))
            cmd = driver.publisher("cmd_vel", lc.TWIST)
            builder = lc.MessageBuilder()
            deadline = time.monotonic() + 90
            while not (poses and robot_time_ns) and time.monotonic() < deadline:  # it stands until localised
                time.sleep(0.05)
            first = len(poses)
            # 6 s of the robot's own time (its stamps): a loaded machine runs the simulator slower
            # than the wall clock (it slips rather than step blind), and 6 s of wall time drove less.
            # Commands at 20 Hz of wall time, on a schedule that a late wake-up does not shift.
            drive_until_ns, next_command = robot_time_ns[-1] + 6_000_000_000, time.monotonic()
            while robot_time_ns[-1] < drive_until_ns and sim.poll() is None and time.monotonic() < deadline + 60:
                cmd.put(builder.twist(0.6, 0.08))
                next_command += 0.05
                time.sleep(max(0.0, next_command - time.monotonic()))
            sim.send_signal(signal.SIGTERM)
            sim_out, sim_err = sim.communicate(timeout=30)
    finally:
        if sim.poll() is None:
            sim.kill()
        if loc is not None:
            loc.send_signal(signal.SIGTERM)
            loc_out, loc_err = loc.communicate(timeout=30)
    assert sim.returncode == 0, sim_err
    assert loc.returncode == 0, loc_err
    sim_summary, loc_summary = json.loads(sim_out), json.loads(loc_out)
    # Measured twice at load 13 on 2 cores: 119 commands (at most 120: 20 Hz for 6 s), 3.34 / 3.29 m
    # driven (0.6 m/s for 6 s, less the ramp), 60 / 58 poses after the first (10 Hz scans), poses
    # stamped at the truth's stamps, the last 10 within 0.023 / 0.017 m (all within 0.049 m).
    # Before, it drove 6 s of wall time with sleep(0.05) between commands: 93 / 102 / 107 commands
    # at load 18-31, and as little of the robot's time as the simulator managed meanwhile.
    assert sim_summary["commands_received"] >= 100
    truth = read_tum(tmp_path / "sim" / "ground_truth.tum")
    assert truth.length_m > 3.0                                   # it drove
    assert first >= 1 and len(poses) - first >= 50 and loc_summary["published_poses"] >= len(poses)
    stamps = np.array([p.stamp_ns for p in poses])
    k = np.searchsorted(truth.stamps_ns, stamps).clip(0, len(truth) - 1)
    error = np.hypot(*(np.array([p.pose[:2] for p in poses]) - truth.positions_xyz[k, :2]).T)
    assert np.abs(truth.stamps_ns[k] - stamps).max() <= 20_000_000  # poses stamped with the scans' sim time
    assert error[-10:].max() < 0.08
    # The robot's IMU (one sample per 50 Hz tick) levels the localiser's sweeps.
    assert sim_summary["imu_messages"] >= 0.9 * sim_summary["odometry_messages"]
    assert loc_summary["levelling"] == "IMU imu (/tf_static), 0.5 s windows"
    assert loc_summary["levelled_sweeps"] >= 20 and loc_summary["unlevelled_sweeps"] == {}   # measured 29 (3.3 m, every 0.1 m)
