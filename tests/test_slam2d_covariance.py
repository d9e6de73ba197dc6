"""The 2D scan match's information against the truth of a simulated orchard lane (orchard-rows
25 s, seed 3: the planar scan and wheel odometry that orchard-map feeds the SLAM). The front end
alone, with the edges' floor sigmas made negligible, so that each keyframe edge carries the
match's own information; its error is truth^-1 * edge, in the new keyframe's frame (where a
between factor's error lives). Counted as independent, the beams gave a covariance of 2.5 mm
against an error of 1.5 cm (median NEES 48)."""

import numpy as np
import pytest

from datasets.trajectory_io import read_tum
from slam.pose2d import between, from_matrix

CHI2_3DOF_MEDIAN = 2.37


@pytest.fixture(scope="module")
def lane_edges():
    """(errors (E, 3), informations (E, 3, 3)) of the front end's keyframe edges on the lane."""
    from datasets.bags import BagReader
    from datasets.sim import cached_run
    from slam.map_pipeline import MapPipelineConfig, _bag_scan_observations
    from slam.slam2d import Slam2d, scan_points
    from slam.slam2d_config import Slam2dConfig

    folder = cached_run("orchard-rows", 25.0, 3)
    with BagReader(folder / "bag") as reader:   # the scans and odometry laser poses, as orchard-map reads them
        scans, T_odom_laser, _, _ = _bag_scan_observations(reader, "/scan", None, MapPipelineConfig(laser_slam=False),
                                                           {}, None)
    truth = read_tum(folder / "ground_truth_lidar_link.tum")
    stamps = np.array([s.stamp_ns for s in scans])
    k = np.searchsorted(truth.stamps_ns, stamps)
    assert np.array_equal(truth.stamps_ns[k], stamps)   # the truth has a pose at each scan's stamp
    truth_xyt, odom_xyt = from_matrix(truth.poses[k]), from_matrix(T_odom_laser)
    cfg = Slam2dConfig(loop_closure=False, edge_sigma_m=1e-5, edge_sigma_rad=1e-6)
    slam = Slam2d(cfg)
    for scan, odom in zip(scans, odom_xyt):  # one scan at a time, as run_slam2d does
        slam.add_scan(scan_points(scan.ranges_m, scan.angles_rad, scan.valid_mask(), cfg), odom)
    kf = np.asarray(slam.kf_scans)
    errors = np.array([between(between(truth_xyt[kf[i]], truth_xyt[kf[j]]), m) for i, j, m, _ in slam.edges])
    return errors, np.array([info for _, _, _, info in slam.edges])


def test_the_scan_match_covariance_is_consistent_with_its_error_in_an_orchard_lane(lane_edges):
    """Measured median NEES 6.0 over 57 edges (chi-square, 3 dof: 2.37); error 1.6 / 1.3 cm, sigma 0.7 cm."""
    errors, information = lane_edges
    nees = np.einsum("ki,kij,kj->k", errors, information, errors)
    assert len(nees) >= 50
    assert CHI2_3DOF_MEDIAN / 4 <= np.median(nees) <= 4 * CHI2_3DOF_MEDIAN


def test_the_scan_match_covariance_is_per_axis_consistent_in_an_orchard_lane(lane_edges):
    """Per axis of the new keyframe's frame, the mean squared error over the variance stays within
    a factor of 8 of 1 (measured 4.6 / 3.3 / 2.2 for x / y / heading; 37 / 26 / 17 before)."""
    errors, information = lane_edges
    sigma = np.sqrt(np.einsum("kii->ki", np.linalg.inv(information)))
    z2 = ((errors / sigma) ** 2).mean(axis=0)
    assert np.all(z2 <= 8.0) and np.all(z2 >= 1 / 8)


def test_the_match_information_is_in_the_scans_own_frame():
    """A corridor along world y, the laser heading along it (+90 deg): the walls fix the pose
    across the corridor (the scan's y) and say nothing along it (the scan's x)."""
    from slam.scan_refine2d import refine_pose, with_normals

    along = np.arange(-10.0, 10.0, 0.05)
    walls = np.vstack([np.column_stack([np.full_like(along, x), along]) for x in (-1.0, 1.0)])   # world
    pose = np.array([0.0, 0.0, np.pi / 2])
    c, s = np.cos(pose[2]), np.sin(pose[2])
    scan = (walls - pose[:2]) @ np.array([[c, -s], [s, c]])                                      # laser frame
    fit = refine_pose(with_normals(walls), scan, pose, pose, np.array([10.0, 10.0, 3.0]), max_distance_m=0.1)
    info = fit.information
    assert info[0, 0] < 1e-6 * info[1, 1]
    assert info[1, 1] > 1e4                       # across: sub-centimetre
