"""The install-time step (`python -m slam.precompile`, run by `make setup`) reaches the odometry's and
the localiser's kernels, so the first command after installation loads them instead of compiling."""

import json
import subprocess
import sys

from slam.precompile import kernels

# The kernels the odometry (registration, map index, deskew) and AMCL (sensor update, resampling,
# clustering) call from Python. The others are called from inside these (compiled with them, never
# dispatched once their callers load from the cache) or lie off the default paths (the beam sensor
# model, the 2D SLAM scan matcher).
DISPATCHED = {"deskew.transform_each", "deskew._intervals", "deskew._fractions",
              "deskew._rotations", "deskew._products", "map_index._add", "map_index._column_floor", "map_index._fill_holes", "map_index._first_per_voxel",
              "map_index._inside", "map_index._key_table", "map_index._nearest", "map_index._normals",
              "map_index._occupancy", "map_index._plane_system", "map_index._publish", "map_index._voxel_points_near",
              "pose_clusters._heaviest_cluster", "pose_clusters._pose_stats", "resampling._first_enough", "scan_refinement._normal_equations",
              "scan_refinement._normal_equations_each",
              "sensor_model._beam_sums",
              "odometry_history._intervals", "odometry_history._rotation_vectors", "odometry_history._scaled",
              "odometry_history._rodrigues"}


def test_the_warm_up_dispatches_every_kernel_the_odometry_and_the_localiser_call():
    # In a fresh interpreter: in this one earlier tests may already hold the kernels in memory, and
    # a kernel that is neither loaded nor compiled again reads "not run".
    done = subprocess.run([sys.executable, "-m", "slam.precompile"], capture_output=True, text=True, check=True)
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert set(report) == set(kernels()) and DISPATCHED <= set(report)
    assert {name: report[name] for name in DISPATCHED if report[name] not in ("loaded", "compiled")} == {}
