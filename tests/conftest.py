"""Shared fixtures: the real data folder and the cache for generated inputs; shared reference formulas;
edited copies of simulated bags (inputs a user might record)."""

import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def shared_data_dir() -> Path:
    return Path(os.environ.get("ORCHARD_DATA", ROOT.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The real data of ../shared/data (or $ORCHARD_DATA); skips when absent."""
    path = shared_data_dir()
    if not path.is_dir():
        pytest.skip(f"real data not found at {path} (set ORCHARD_DATA)")
    return path


def require_file(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"real data file missing: {path}")
    return path


@pytest.fixture(scope="session")
def cache_dir() -> Path:
    """Generated inputs (simulated bags) live outside the repository."""
    path = Path(os.environ.get("ORCHARD_CACHE", Path.home() / ".cache" / "orchard-slam")) / "tests"
    path.mkdir(parents=True, exist_ok=True)
    return path


def copy_sim_bag(src: Path, dst: Path, edit) -> Path:
    """The simulated bag `src` (/points, /imu, /odom and its two mounts) written to `dst`, each record
    replaced by `edit(topic, record)`: the (topic, record) pairs to write in its place (none: dropped)."""
    from datasets.bag_writer import BagWriter
    from datasets.bags import BagReader
    from datasets.records import StaticTransform

    with BagReader(src) as source, BagWriter(dst) as out:
        tf = source.static_transforms()
        out.write_static_transforms([StaticTransform("base_link", c, tf.lookup("base_link", c))
                                     for c in ("lidar_link", "imu_link")], source.start_ns)
        for topic, record in source.records(["/points", "/imu", "/odom"]):
            for pair in edit(topic, record):
                out.write(*pair)
    return dst


def slerp_formula(knots_s, poses, times_s):
    """Pose interpolation by numpy and scipy (scipy's own rotation check): slerp on each knot
    interval, np.interp over all knots for the translation; what slam.deskew.interpolate_poses
    must give to the bit."""
    from scipy.spatial.transform import Rotation

    from datasets.transforms import exp_so3

    t = np.clip(times_s, knots_s[0], knots_s[-1])
    out = np.tile(np.eye(4), (len(t), 1, 1))
    R = poses[:, :3, :3]
    steps = Rotation.from_matrix(np.einsum("kji,kjl->kil", R[:-1], R[1:])).as_rotvec()
    j = np.clip(np.searchsorted(knots_s, t, side="right") - 1, 0, len(knots_s) - 2)
    f = (t - knots_s[j]) / np.maximum(knots_s[j + 1] - knots_s[j], 1e-15)
    out[:, :3, :3] = R[j] @ exp_so3(steps[j] * f[:, None])
    for axis in range(3):
        out[:, axis, 3] = np.interp(t, knots_s, poses[:, axis, 3])
    return out


class FakeSession:
    """The subset of datasets.live.LiveSession the live localiser uses, without a network: messages
    are handed to its subscribers by `deliver`, arriving at `clock()` ns (0 unless given)."""

    def __init__(self, cfg=None, clock=None):
        from datasets.live_buffer import RateLimitedLog
        from datasets.live_config import LiveConfig

        self.cfg = cfg or LiveConfig()
        self.clock = clock or (lambda: 0)
        self.stats, self.sinks = {}, {}
        self.problems = RateLimitedLog()

    def subscribe(self, topic, msgtype, sink, convert=None):
        from datasets.live_buffer import TopicStats

        self.sinks[topic] = sink
        return self.stats.setdefault(topic, TopicStats(topic))

    def publisher(self, topic, msgtype, drop_when_congested=True):
        return type("Pub", (), {"put_bytes": lambda self, payload: None, "put": lambda self, m: None})()

    def deliver(self, topic, record):
        self.stats[topic].count("received")
        self.sinks[topic](record, self.clock())
