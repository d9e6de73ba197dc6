"""A CARMEN log of a robot with two lasers, the rear one logged as RAWLASER2 (readings without poses):
the rear laser faces backwards from `robot_rearlaser_offset` m behind the base (CARMEN's robot module
poses it so), and `carmen_to_bag` writes its scans on their own LaserScan topic in their own frame.

The log is made here: a robot driving along x through a 10 x 6 m room, both lasers' readings cast
against its walls, so every reading of either laser must land on a wall.
"""

import numpy as np
import pytest

from datasets.transforms import se2

HALF_X_M, HALF_Y_M = 5.0, 3.0
REAR_OFFSET_M = 0.2
SCANS, BEAMS = 12, 181
ANGLES = np.linspace(-np.pi / 2, np.pi / 2, BEAMS)


def ranges_to_walls(x, y, heading):
    """(BEAMS,) ranges from (x, y) along heading + ANGLES to the room's walls."""
    d = np.column_stack([np.cos(heading + ANGLES), np.sin(heading + ANGLES)])
    with np.errstate(divide="ignore"):
        tx = np.where(d[:, 0] > 0, HALF_X_M - x, -HALF_X_M - x) / d[:, 0]
        ty = np.where(d[:, 1] > 0, HALF_Y_M - y, -HALF_Y_M - y) / d[:, 1]
    return np.minimum(np.abs(tx), np.abs(ty))


def rawlaser(kind, ranges, t):
    fov, res = np.pi, np.pi / (BEAMS - 1)
    return (f"{kind} 0 {-np.pi / 2:.6f} {fov:.6f} {res:.6f} 81.9 0.01 0 {BEAMS} "
            f"{' '.join(f'{r:.4f}' for r in ranges)} 0 {t:.6f} host {t:.6f}\n")


def two_laser_log(path, front="RAWLASER1", rear="RAWLASER2"):
    """ODOM, then the front and the rear laser's lines 0.05 s later, every 0.2 s; the robot at
    (-2 + 0.2 k, 0.5) heading 0.05 rad."""
    lines = ["# two lasers\n", f"PARAM robot_rearlaser_offset {REAR_OFFSET_M} nohost 0\n"]
    heading = 0.05
    for k in range(SCANS):
        t, x, y = 0.2 * k, -2.0 + 0.2 * k, 0.5
        lines.append(f"ODOM {x:.6f} {y:.6f} {heading:.6f} 1.0 0.0 0.0 {t:.6f} host {t:.6f}\n")
        lines.append(f"ODOM {x + 0.05:.6f} {y:.6f} {heading:.6f} 1.0 0.0 0.0 {t + 0.1:.6f} host {t + 0.1:.6f}\n")
        xs, ys = x + 0.025, y  # the pose at t + 0.05, half-way between the ODOM lines
        lines.append(rawlaser(front, ranges_to_walls(xs, ys, heading), t + 0.05))
        rx, ry = xs - REAR_OFFSET_M * np.cos(heading), ys - REAR_OFFSET_M * np.sin(heading)
        lines.append(rawlaser(rear, ranges_to_walls(rx, ry, heading + np.pi), t + 0.05))
    path.write_text("".join(lines))
    return path


def off_the_walls_m(scans, T_odom_base, T_base_laser) -> float:
    """The largest distance (m) of any reading's point, placed with the base poses and the mount,
    from the nearest wall."""
    worst = 0.0
    for scan, T in zip(scans, T_odom_base):
        r = scan.ranges_m
        angles = scan.angle_min_rad + scan.angle_increment_rad * np.arange(len(r))
        p = np.column_stack([r * np.cos(angles), r * np.sin(angles), np.zeros(len(r)), np.ones(len(r))])
        xy = (T @ T_base_laser @ p.T)[:2].T
        worst = max(worst, float(np.min(np.abs([np.abs(xy[:, 0]) - HALF_X_M, np.abs(xy[:, 1]) - HALF_Y_M]),
                                        axis=0).max()))
    return worst


def test_a_rawlaser2_rear_laser_faces_backwards_from_its_offset_behind_the_base(tmp_path):
    # Before: mounted at the base facing forwards (identity): readings up to 2.99 m off the walls.
    from datasets.carmen import read_carmen

    log = read_carmen(two_laser_log(tmp_path / "two.clf"))
    assert len(log.rear_scans) == SCANS and log.rear_scans[0].frame == "rear_laser"
    np.testing.assert_allclose(log.T_base_rear_laser, se2(-REAR_OFFSET_M, 0.0, np.pi), atol=1e-9)
    assert off_the_walls_m(log.rear_scans, log.rear_scan_odometry.poses, log.T_base_rear_laser) < 0.005
    assert off_the_walls_m(log.scans, log.scan_odometry.poses, log.T_base_laser) < 0.005


@pytest.mark.parametrize("front, rear", [("RAWLASER1", "RAWLASER2"), ("RAWLASER1", None), (None, "RAWLASER2")])
def test_carmen_to_bag_writes_the_rear_laser_on_its_own_topic_in_its_own_frame(tmp_path, front, rear):
    # Before: /scan alone; the rear laser's scans were not written (a rear-only log: odometry alone).
    from datasets.bags import BagReader
    from datasets.carmen import read_carmen
    from datasets.carmen_bag import carmen_to_bag

    path = two_laser_log(tmp_path / "two.clf", front or "SKIP1", rear or "SKIP2")
    log = read_carmen(path)
    summary = carmen_to_bag(path, tmp_path / "bag")
    assert (summary["scans"], summary["rear_scans"], summary["odometry"]) == (
        SCANS * bool(front), SCANS * bool(rear), 2 * SCANS)
    with BagReader(tmp_path / "bag") as bag:
        counts = {name: info.count for name, info in bag.topics.items()}
        tf = bag.static_transforms()
        scans = {topic: [r for _, r in bag.records([topic])] for topic in ("/scan", "/rear_scan") if topic in counts}
        odom = {r.stamp_ns: r.T_odom_base for _, r in bag.records(["/odom"])}
    assert counts == {**({"/scan": SCANS} if front else {}), **({"/rear_scan": SCANS} if rear else {}),
                      "/odom": 2 * SCANS, "/tf": 2 * SCANS, "/tf_static": 1}
    for topic, frame, mine in (("/scan", "laser", log.scans), ("/rear_scan", "rear_laser", log.rear_scans)):
        if not mine:
            continue
        assert [s.frame for s in scans[topic]] == [frame] * SCANS
        assert [s.stamp_ns for s in scans[topic]] == [s.stamp_ns for s in mine]
        np.testing.assert_allclose(scans[topic][3].ranges_m, mine[3].ranges_m, atol=1e-4)
        # Placed with the bag's own odometry (half-way between its messages) and mount: on the walls.
        stamps = np.array(sorted(odom))
        poses = []
        for s in scans[topic]:
            j = np.searchsorted(stamps, s.stamp_ns)
            a, b = odom[stamps[j - 1]], odom[stamps[j]]
            T = a.copy()
            T[:3, 3] = (a[:3, 3] + b[:3, 3]) / 2
            poses.append(T)
        assert off_the_walls_m(scans[topic], poses, tf.lookup("base_link", frame)) < 0.005
