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
