"""Run the PyPI `amcl` package (a port of Nav2's AMCL, GPL) on prepared inputs; numpy only.

It lives in its own environment, never the project's:

    python3 -m venv .benchmarks-venv-amcl && .benchmarks-venv-amcl/bin/pip install amcl numpy
    .benchmarks-venv-amcl/bin/python benchmarks/amcl_peer.py inputs.npz outputs.npz

inputs.npz: grid (H, W) int8 with row 0 the lowest y (the layout the package takes: rows of y from
the bottom, origin at the lower-left corner), resolution_m, origin_xy (2,), laser_pose (3,) in
base_link, stamps_ns (N,), odom (N, 3), ranges (N, B) (inf/nan: no return), angles (N, B),
range_max_m, initial (3,) or empty for none, initial_cov (3,), params (min_particles,
max_particles, alpha1..alpha5, z_hit, z_rand, sigma_hit, max_beams, update_min_d, update_min_a).
outputs.npz: poses (N, 3), update_ms (N,) (NaN where no update ran), updated (N,) bool.

As Nav2's node does, the filter is updated only once odometry moved update_min_d / update_min_a
since its last update (and on the first scan); in between the pose is its last estimate composed
with the odometry since then.
"""

import sys
import time

import numpy as np


def main(inputs: str, outputs: str) -> None:
    import amcl

    d = np.load(inputs)
    p = dict(zip(["min_particles", "max_particles", "alpha1", "alpha2", "alpha3", "alpha4", "alpha5",
                  "z_hit", "z_rand", "sigma_hit", "max_beams", "update_min_d", "update_min_a"], d["params"].tolist()))
    grid = amcl.create_occupancy_grid_from_list(d["grid"].astype(int).tolist(), float(d["resolution_m"]),
                                                float(d["origin_xy"][0]), float(d["origin_xy"][1]))
    motion = amcl.MotionParameters(p["alpha1"], p["alpha2"], p["alpha3"], p["alpha4"], p["alpha5"])
    laser = amcl.LaserParameters(p["z_hit"], 0.0, 0.0, p["z_rand"], p["sigma_hit"], 0.1, 0.0, int(p["max_beams"]))
    # Nav2's recovery defaults (alpha_slow = alpha_fast = 0: off).
    filt = amcl.AMCL(int(p["min_particles"]), int(p["max_particles"]), 0.0, 0.0, motion, laser, "differential")
    filt.set_map(grid)
    filt.set_laser_pose(amcl.Vector3D(*d["laser_pose"].tolist()))
    if d["initial"].size:
        cov = d["initial_cov"].tolist()
        filt.set_initial_pose(amcl.Vector3D(*d["initial"].tolist()), amcl.create_diagonal_covariance(*cov))
    n = len(d["stamps_ns"])
    poses = np.zeros((n, 3))
    update_ms = np.full(n, np.nan)
    updated = np.zeros(n, bool)
    range_max = float(d["range_max_m"])
    odom = d["odom"]
    last_odom, last_pose = None, None
    for k in range(n):  # one call per due scan: the peer's own interface
        due = last_odom is None
        if not due:
            step = _relative(last_odom, odom[k])
            due = np.hypot(step[0], step[1]) >= p["update_min_d"] or abs(step[2]) >= p["update_min_a"]
        if due:
            r, a = d["ranges"][k], d["angles"][k]
            r = np.where(np.isfinite(r), r, range_max)
            scan = amcl.create_laser_scan_from_list(np.column_stack([r, a]).tolist(), range_max)
            t0 = time.perf_counter()
            filt.update(scan, amcl.Vector3D(*odom[k].tolist()))
            update_ms[k] = (time.perf_counter() - t0) * 1e3
            pose = filt.get_pose_mean()
            last_odom, last_pose, updated[k] = odom[k], np.array([pose.x, pose.y, pose.theta]), True
            poses[k] = last_pose
        else:
            poses[k] = _compose(last_pose, _relative(last_odom, odom[k]))
    np.savez(outputs, poses=poses, update_ms=update_ms, updated=updated)


def _relative(a, b):
    """b in the frame of a, both (3,) x, y, yaw."""
    c, s = np.cos(a[2]), np.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, np.arctan2(np.sin(b[2] - a[2]), np.cos(b[2] - a[2]))])


def _compose(a, b):
    c, s = np.cos(a[2]), np.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2]])


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
