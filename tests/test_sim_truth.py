"""The data of a whole simulated run, read back from its bag, against the world's geometry and the
ground-truth files: LiDAR ranges against analytic cylinder (trunk) and plane (building) distances
within the range-noise model, and the IMU integrated from rest back onto the ground truth."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from datasets.bags import BagReader
from datasets.sim import World, scenario_config, simulate
from datasets.sim.run import EPOCH_NS
from datasets.trajectory_io import read_tum

DURATION_S = 8.0  # 2 s at rest, then driving off along the first alley


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A noisy-LiDAR, noise-free-IMU orchard run: (config, world, scans, imu samples, GT lidar, GT imu)."""
    out = tmp_path_factory.mktemp("sim-truth") / "run"
    cfg = scenario_config("orchard-rows", duration_s=DURATION_S, seed=5)
    cfg.imu.noise = False
    cfg.gnss.enabled = cfg.scan2d.enabled = False
    simulate(cfg, out)
    with BagReader(out / "bag") as bag:
        scans = [rec for _, rec in bag.records(["/points"])]
        imu = [rec for _, rec in bag.records(["/imu"])]
    return (cfg, World(cfg.world, cfg.seed), scans, imu, read_tum(out / "ground_truth_lidar_link.tum"),
            read_tum(out / "ground_truth_imu_link.tum"))


def points_in_map(scans, truth):
    """Every return in the map frame with its ray origin: points (N, 3), origins (N, 3), ranges (N,)."""
    t_gt = (truth.stamps_ns - EPOCH_NS) / 1e9
    slerp = Slerp(t_gt, Rotation.from_matrix(truth.poses[:, :3, :3]))
    points, origins, ranges = [], [], []
    for scan in scans:
        t = (scan.point_stamps_ns - EPOCH_NS) / 1e9
        R = slerp(t).as_matrix()
        o = np.column_stack([np.interp(t, t_gt, truth.poses[:, k, 3]) for k in range(3)])
        points.append(np.einsum("nij,nj->ni", R, scan.points) + o)
        origins.append(o)
        ranges.append(np.linalg.norm(scan.points, axis=1))
    return np.vstack(points), np.vstack(origins), np.concatenate(ranges)


def test_trunk_returns_lie_at_the_analytic_cylinder_distance_within_the_range_noise(run):
    cfg, world, scans, _, lidar_truth, _ = run
    p, o, r = points_in_map(scans, lidar_truth)
    residuals = []
    for tree in world.trees:
        top = tree["ground_z_m"] + min(tree["trunk_height_m"], tree["low_branch_bottom_m"] or np.inf) - 0.2
        c, radius = np.asarray(tree["xy"]), tree["trunk_radius_m"]
        on = (np.linalg.norm(p[:, :2] - c, axis=1) < radius + 0.08) & (p[:, 2] > tree["ground_z_m"] + 0.3) & (p[:, 2] < top)
        d = (p[on] - o[on]) / r[on, None]
        # Ray o + s d meets the vertical circle |xy - c| = radius at the smaller root of a s^2 + 2 b s + k = 0.
        q = o[on, :2] - c
        a = np.sum(d[:, :2] ** 2, axis=1)
        b = np.sum(q * d[:, :2], axis=1)
        k = np.sum(q ** 2, axis=1) - radius ** 2
        disc = b ** 2 - a * k
        hit = disc > 0
        s = (-b[hit] - np.sqrt(disc[hit])) / a[hit]
        residuals.append(r[on][hit] - s)
    residual = np.concatenate(residuals)
    sigma = cfg.lidar.range_noise_m
    assert residual.size > 50000
    # The trunk is a 16-sided prism inside its circle: up to 2 % of the radius (<= 3 mm) farther.
    assert np.mean(residual) == pytest.approx(0.0, abs=0.004)
    assert np.std(residual) == pytest.approx(sigma, rel=0.15)
    assert np.mean(np.abs(residual) > 4 * sigma) < 0.002


def test_building_returns_lie_on_its_walls_within_the_range_noise(run):
    cfg, world, scans, _, lidar_truth, _ = run
    p, o, r = points_in_map(scans, lidar_truth)
    building = next(s for s in world.solids if s.material == "building")
    lo, hi = building.vertices.min(axis=0), building.vertices.max(axis=0)
    assert np.ptp(building.vertices[:, 0]) == pytest.approx(6.0) and np.ptp(building.vertices[:, 1]) == pytest.approx(8.0)
    near = np.all((p > lo - 0.1) & (p < hi + 0.1), axis=1) & (p[:, 2] > lo[2] + 0.5) & (p[:, 2] < hi[2] - 0.1)
    d = (p[near] - o[near]) / r[near, None]
    residuals = []
    for axis in (0, 1):  # the walls facing -x/+x and -y/+y: planes x = lo/hi, y = lo/hi
        other = 1 - axis
        inside = (p[near, other] > lo[other] + 0.2) & (p[near, other] < hi[other] - 0.2)  # away from the corners
        for wall in (lo[axis], hi[axis]):
            face = inside & (np.abs(p[near, axis] - wall) < 0.1) & (np.abs(d[:, axis]) > 0.2)
            # Along the ray the point lies (plane offset) / (direction . normal) beyond the wall.
            residuals.append((p[near][face, axis] - wall) / d[face, axis])
    residual = np.concatenate(residuals)
    sigma = cfg.lidar.range_noise_m
    assert residual.size > 1000
    assert np.mean(residual) == pytest.approx(0.0, abs=0.003)
    assert np.std(residual) == pytest.approx(sigma, rel=0.15)


def test_the_imu_of_the_bag_integrates_from_rest_onto_the_ground_truth(run):
    cfg, _, _, imu, _, imu_truth = run
    t = (np.array([s.stamp_ns for s in imu]) - EPOCH_NS) / 1e9 - cfg.imu.time_offset_s
    gyro, accel = np.array([s.gyro for s in imu]), np.array([s.accel for s in imu])
    dt = 1.0 / cfg.imu.rate_hz
    np.testing.assert_allclose(np.diff(t), dt, atol=1e-9)
    start = imu_truth.poses[0]
    R, p, v = start[:3, :3], start[:3, 3].copy(), np.zeros(3)  # every scenario starts at rest
    g = np.array([0.0, 0.0, -cfg.imu.gravity_mps2])
    for k in range(len(t) - 1):  # second-order strapdown integration
        w = 0.5 * (gyro[k] + gyro[k + 1]) * dt + np.cross(gyro[k], gyro[k + 1]) * dt * dt / 12
        R_next = R @ Rotation.from_rotvec(w).as_matrix()
        a0, a1 = R @ accel[k] + g, R_next @ accel[k + 1] + g
        p = p + v * dt + (a0 / 3 + a1 / 6) * dt * dt
        v = v + 0.5 * (a0 + a1) * dt
        R = R_next
    t_gt = (imu_truth.stamps_ns - EPOCH_NS) / 1e9
    end = imu_truth.poses[np.argmin(np.abs(t_gt - t[-1]))]
    assert np.linalg.norm(end[:3, 3] - start[:3, 3]) > 2.0  # it really drove
    assert np.linalg.norm(p - end[:3, 3]) < 0.01
    assert np.degrees(np.linalg.norm(Rotation.from_matrix(R.T @ end[:3, :3]).as_rotvec())) < 0.1
