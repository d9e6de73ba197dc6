"""Counts in messages take the singular for exactly one: before, "1 scans over 0.0 s" (orchard-calibrate on a
one-scan capture), "estimate (1 poses)", "1 messages published"."""

import numpy as np
import pytest

from datasets.errors import DatasetError
from datasets.metrics import matched_poses
from datasets.records import Trajectory
from datasets.wording import counted


def test_one_is_singular_and_every_other_count_plural():
    assert [counted(n, "scan") for n in (0, 1, 2, 11)] == ["0 scans", "1 scan", "2 scans", "11 scans"]
    assert counted(1, "vertex", "vertices") == "1 vertex" and counted(3, "vertex", "vertices") == "3 vertices"


def test_a_one_pose_estimate_is_said_as_one_pose():
    one = Trajectory(np.array([0], dtype=np.int64), np.eye(4)[None])
    three = Trajectory(np.array([5, 6, 7], dtype=np.int64) * 10**9, np.repeat(np.eye(4)[None], 3, axis=0))
    with pytest.raises(DatasetError, match=r"^no matching stamps between estimate \(1 pose\) and reference \(3 poses\) "):
        matched_poses(one, three)
