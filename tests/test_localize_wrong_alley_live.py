"""`orchard-localize --live`, given an initial pose one alley over, driven by a replayed bag at 2x:
the alternative check relocalises it in the right alley and the node says so in one line, with
the time it noticed. 20 s simulated orchard-rows run (seed 0), 200 sweeps; the row spacing is the
world's."""

import json
import signal
import socket
import subprocess
import sys

import numpy as np
import yaml

TOPICS = ("/points", "/odom", "/tf_static")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_live_start_one_alley_over_is_relocalised_and_reported_in_one_line(tmp_path):
    from datasets.sim import cached_run
    from datasets.trajectory_io import read_tum
    from slam.localize_outputs import planar

    run = cached_run("orchard-rows", 20.0, 0)
    world = yaml.safe_load((run / "world.yaml").read_text())
    spacing = float(np.diff(world["world"]["rows_y_m"]).mean())
    (x, y), yaw = world["start"]["xy_m"], world["start"]["yaw_rad"]
    port = free_port()
    code = "from slam.cli import localize_main; localize_main()"
    proc = subprocess.Popen([sys.executable, "-c", code, "--map", str(run / "ground_truth_map.yaml"), "--live",
                             "--listen", f"tcp/127.0.0.1:{port}", "-o", str(tmp_path / "live"),
                             "--initial-pose", f"{x},{y + spacing},{yaw}", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        replay = subprocess.run([sys.executable, "-c", "from datasets.cli import replay_main; replay_main()",
                                 str(run / "bag"), "--rate", "2", "--connect", f"tcp/127.0.0.1:{port}", "--wait", "60",
                                 *[a for t in TOPICS for a in ("--topics", t)], "--json"],
                                capture_output=True, text=True, timeout=180)
        assert replay.returncode == 0, replay.stderr
    finally:
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr
    summary = json.loads(stdout)
    lines = [line for line in stderr.splitlines() if "relocalised to" in line]
    assert len(lines) == 1 and len(summary["relocalised"]) == 1
    found = summary["relocalised"][0]
    assert lines[0].startswith(f"orchard-localize: warning: at {found['at_s']:.1f} s the scans fit a place ")
    # offline on the same bag: at 6.0 s, 3.95 m
    assert found["at_s"] <= 12.0 and abs(found["moved_m"] - spacing) <= 0.3
    est, truth = read_tum(tmp_path / "live" / "trajectory.tum"), read_tum(run / "ground_truth.tum")
    late = est.stamps_ns >= est.stamps_ns[0] + int(14e9)
    xy = planar(est.poses[late])[:, :2]
    true_xy = np.column_stack([np.interp(est.stamps_ns[late], truth.stamps_ns, truth.poses[:, i, 3]) for i in (0, 1)])
    assert late.sum() >= 20 and np.hypot(*(xy - true_xy).T).max() <= 0.2
