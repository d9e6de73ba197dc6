"""datasets.transforms: quaternion -> matrix with scipy's arithmetic, to the bit, on one pose and on stacks."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from datasets.transforms import from_xyz_quat_xyzw


def _scipy(xyz, quat) -> np.ndarray:
    T = np.zeros(np.shape(xyz)[:-1] + (4, 4))
    T[..., :3, :3] = Rotation.from_quat(quat).as_matrix()
    T[..., :3, 3] = xyz
    T[..., 3, 3] = 1.0
    return T


def _quaternions(n: int) -> np.ndarray:
    rng = np.random.default_rng(7)
    quat = rng.normal(size=(n, 4)) * rng.uniform(0.5, 2.0, (n, 1))
    quat[: n // 3] /= np.linalg.norm(quat[: n // 3], axis=1, keepdims=True)  # unit, as messages carry
    quat[n // 3: n // 2, :3] *= 1e-9  # near the identity
    quat[n // 2: 2 * n // 3, 3] *= 1e-12  # near half turns
    return quat


def test_a_stack_of_poses_equals_scipys_matrices_to_the_bit():
    quat = _quaternions(30_000)
    xyz = np.random.default_rng(8).normal(size=(len(quat), 3))
    assert from_xyz_quat_xyzw(xyz, quat).tobytes() == _scipy(xyz, quat).tobytes()
    assert from_xyz_quat_xyzw(xyz.reshape(100, 300, 3), quat.reshape(100, 300, 4)).shape == (100, 300, 4, 4)


def test_one_pose_at_a_time_equals_scipys_matrix_to_the_bit():
    quat = _quaternions(3000)
    xyz = np.random.default_rng(9).normal(size=(len(quat), 3))
    for t, q in zip(xyz, quat):
        assert from_xyz_quat_xyzw(t, q).tobytes() == _scipy(t, q).tobytes()


@pytest.mark.parametrize("quat", [[0.0, 0.0, 0.0, 0.0], [np.nan, 0.0, 0.0, 1.0], [[0.0, 0.0, 0.0, 1.0], [0.0] * 4]])
def test_quaternions_without_a_norm_are_refused_as_scipy_refuses_them(quat):
    with pytest.raises(ValueError, match="zero norm"):
        from_xyz_quat_xyzw(np.zeros(np.shape(quat)[:-1] + (3,)), quat)


def _rotations_of_every_size() -> np.ndarray:
    """Random rotations, small ones down to 1e-9 rad (scipy's series below 1e-3), ones near pi and
    products of nearby rotations (the deskewing's knot intervals): (N, 3, 3)."""
    rng = np.random.default_rng(11)
    axes = rng.normal(size=(20000, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    parts = [Rotation.random(20000, random_state=3).as_matrix()]
    parts += [Rotation.from_rotvec(rng.normal(size=(20000, 3)) * s).as_matrix() for s in (1e-2, 1e-3, 1e-5, 1e-9)]
    parts.append(Rotation.from_rotvec(axes * (np.pi - 10 ** rng.uniform(-9, -1, (20000, 1)))).as_matrix())
    A = Rotation.random(20000, random_state=4).as_matrix()
    B = A @ Rotation.from_rotvec(rng.normal(size=(20000, 3)) * 1e-3).as_matrix()
    parts += [np.einsum("kji,kjl->kil", A, B), np.eye(3)[None]]
    return np.concatenate(parts)


def test_rotation_vectors_and_quaternions_of_matrices_equal_scipys_to_the_bit():
    from datasets.transforms import quat_xyzw_of, rotvec_of, to_xyz_quat_xyzw

    R = _rotations_of_every_size()
    np.testing.assert_array_equal(rotvec_of(R), Rotation.from_matrix(R).as_rotvec())
    np.testing.assert_array_equal(quat_xyzw_of(R), Rotation.from_matrix(R).as_quat())
    np.testing.assert_array_equal(rotvec_of(R[7]), Rotation.from_matrix(R[7]).as_rotvec())  # one matrix
    for size, stride in ((3, 97), (20, 997), (48, 1999), (49, 1999)):  # up to 48 at a time: on plain floats
        for k in range(0, len(R) - size, stride):
            few = R[k:k + size]
            np.testing.assert_array_equal(rotvec_of(few), Rotation.from_matrix(few).as_rotvec())
            np.testing.assert_array_equal(quat_xyzw_of(few), Rotation.from_matrix(few).as_quat())
    T = np.tile(np.eye(4), (len(R), 1, 1))
    T[:, :3, :3] = R
    quat = Rotation.from_matrix(R).as_quat()
    np.testing.assert_array_equal(to_xyz_quat_xyzw(T)[1], np.where(quat[:, 3:] < 0, -quat, quat))


def test_rotation_matrices_of_rotation_vectors_equal_scipys_to_the_bit():
    from datasets.transforms import rotvec_matrix

    rng = np.random.default_rng(12)
    v = np.concatenate([rng.normal(size=(4000, 3)) * s for s in (1e-9, 1e-5, 1e-3, 1.2e-3, 1e-2, 1.0, 3.0)])
    v[:7] = [[0.0, 0.0, 0.0], [5e-4, 0.0, 0.0], [1e-3, 0.0, 0.0], [0.0, -1e-3, 0.0], [np.pi, 0, 0], [0, 0, -np.pi],
             [1.0, 2.0, 2.0]]  # zero, the series' bound, half turns
    for size, stride in ((1, 1), (20, 97), (48, 193), (49, 193)):  # up to 48 at a time: on plain floats
        for k in range(0, len(v) - size, stride):
            few = v[k:k + size]
            np.testing.assert_array_equal(rotvec_matrix(few), Rotation.from_rotvec(few).as_matrix())
    np.testing.assert_array_equal(rotvec_matrix(v[9]), Rotation.from_rotvec(v[9]).as_matrix())  # one vector
    np.testing.assert_array_equal(rotvec_matrix(v), Rotation.from_rotvec(v).as_matrix())
    odd = np.array([[np.nan, 0.0, 0.0], [np.inf, 0.0, 0.0], [0.1, 0.2, 0.3]])
    np.testing.assert_array_equal(rotvec_matrix(odd), Rotation.from_rotvec(odd).as_matrix())


def test_matrices_that_are_not_clearly_rotations_take_scipys_projection_or_its_refusal():
    from datasets.transforms import quat_xyzw_of, rotvec_of

    R = Rotation.from_rotvec([[0.3, -0.2, 0.1], [1.0, 2.0, -0.5]]).as_matrix()
    skewed = R * [[1.0], [1.0 + 1e-4], [1.0]]  # scipy projects it onto SO(3) first
    np.testing.assert_array_equal(rotvec_of(skewed), Rotation.from_matrix(skewed).as_rotvec())
    np.testing.assert_array_equal(quat_xyzw_of(skewed), Rotation.from_matrix(skewed).as_quat())
    batch = np.concatenate([Rotation.random(19, random_state=5).as_matrix(), skewed[:1]])  # one skewed among 20
    np.testing.assert_array_equal(rotvec_of(batch), Rotation.from_matrix(batch).as_rotvec())
    np.testing.assert_array_equal(quat_xyzw_of(batch), Rotation.from_matrix(batch).as_quat())
    with pytest.raises(ValueError, match="Non-positive determinant"):
        rotvec_of(-R)


def test_the_odometry_command_runs_without_importing_scipys_rotations_or_linear_algebra(tmp_path):
    # scipy.spatial costs a third of a second of CPU to import, a fifth of a short run's fixed cost;
    # scipy.linalg, which numba's BLAS probe would import (datasets.numba_cache), 0.18 s
    import subprocess
    import sys

    from datasets.sim import cached_run

    bag = cached_run("orchard-rows", 20.0, 0) / "bag"  # the bag tests/test_odometry_pipeline.py uses
    # the command leaves by os._exit (no interpreter teardown): the modules are listed there
    script = ("import os, sys; from slam.cli import odometry_main\n"
              "leave = os._exit\n"
              "def listed(code):\n"
              "    print(sorted(m for m in sys.modules if m.startswith(('scipy.spatial', 'scipy.linalg'))), flush=True)\n"
              "    leave(code)\n"
              "os._exit = listed\n"
              f"sys.argv = ['orchard-odometry', {str(bag)!r}, '-o', {str(tmp_path / 'out')!r}, '--end', '2']\n"
              "odometry_main()\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert done.returncode == 0 and (tmp_path / "out" / "trajectory.tum").is_file()
    assert done.stdout.strip().splitlines()[-1] == "[]"
