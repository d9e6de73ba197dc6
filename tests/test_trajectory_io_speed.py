"""The block-wise TUM reader and writer give exactly what the whole-file ones gave; the bag writer's
closed-form quaternions equal scipy's."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import datasets.trajectory_io as tio
from datasets.record_messages import translation_quat_xyzw
from datasets.errors import DatasetError
from datasets.records import Trajectory
from datasets.transforms import from_xyz_quat_xyzw, to_xyz_quat_xyzw


def whole_file_tum(path):
    """(N,) ns stamps and (N, 4, 4) poses the way the whole-file reader computed them."""
    rows = [line.replace(",", " ").split() for line in path.read_text().splitlines()
            if line.strip() and not line.lstrip().startswith("#")]
    fields = np.asarray(rows, dtype=str)
    values = fields[:, 1:].astype(np.float64)
    quat = values[:, 3:] / np.linalg.norm(values[:, 3:], axis=1)[:, None]
    return tio.seconds_text_to_ns(fields[:, 0]), from_xyz_quat_xyzw(values[:, :3], quat)


def whole_file_tum_text(traj: Trajectory) -> str:
    """The text the row-by-row np.char writer produced."""
    xyz, quat_xyzw = to_xyz_quat_xyzw(traj.poses)
    numbers = np.char.mod("%.9f", np.column_stack([xyz, quat_xyzw]))
    rows = np.column_stack([tio.ns_to_seconds_text(traj.stamps_ns), numbers])
    header = [f"# frame: {traj.body}", f"# parent: {traj.frame}", "# timestamp tx ty tz qx qy qz qw"]
    return "\n".join(header + [" ".join(row) for row in rows.tolist()]) + "\n"


def random_trajectory(n, seed, t0_ns):
    rng = np.random.default_rng(seed)
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    poses[:, :3, 3] = rng.normal(scale=30.0, size=(n, 3)) * rng.choice([1e-6, 1.0, 1e3], size=(n, 1))
    poses[: n // 10, :3, 3] = -0.0
    return Trajectory(t0_ns + np.cumsum(rng.integers(1, 3_000_000_000, n)), poses, "map", "base_link")


@pytest.fixture(scope="module")
def sim_truth_files():
    from datasets.sim import cached_run

    folder = cached_run("orchard-rows", 20.0, 0)
    return sorted(folder.glob("ground_truth*.tum"))


@pytest.mark.parametrize("block_bytes", [1 << 20, 4096])
def test_simulated_ground_truth_reads_bit_identically(sim_truth_files, monkeypatch, block_bytes):
    monkeypatch.setattr(tio, "_TUM_BLOCK_BYTES", block_bytes)
    monkeypatch.setattr(tio, "_POSE_BLOCK_ROWS", 1000)
    assert len(sim_truth_files) == 3
    for path in sim_truth_files:
        stamps_ns, poses = whole_file_tum(path)
        traj = tio.read_tum(path)
        assert stamps_ns.shape[0] == 4001
        assert np.array_equal(traj.stamps_ns, stamps_ns)
        assert np.array_equal(traj.poses, poses)
        assert traj.frame == "map" and traj.body == path.stem.removeprefix("ground_truth_").replace("ground_truth", "base_link")


def test_blocks_keep_line_numbers_crlf_and_header(tmp_path, monkeypatch):
    monkeypatch.setattr(tio, "_TUM_BLOCK_BYTES", 37)
    lines = ["# frame: imu_link", "# parent: odom", ""] + [f"{10 + k}.25 {k} 0 0 0 0 0 1" for k in range(200)]
    path = tmp_path / "crlf.tum"
    path.write_bytes("\r\n".join(lines).encode())
    traj = tio.read_tum(path)
    assert (traj.frame, traj.body) == ("odom", "imu_link")
    assert traj.stamps_ns[[0, -1]].tolist() == [10_250_000_000, 209_250_000_000]
    np.testing.assert_array_equal(traj.poses[:, 0, 3], np.arange(200.0))
    lines[150] = "1 2 3"
    path.write_bytes("\r\n".join(lines).encode())
    with pytest.raises(DatasetError, match=r"crlf.tum:151: expected 8 numbers 'timestamp tx ty tz qx qy qz qw', got 3$"):
        tio.read_tum(path)


def test_errors_rank_as_a_whole_file_parse_ranks_them(tmp_path, monkeypatch):
    monkeypatch.setattr(tio, "_TUM_BLOCK_BYTES", 64)
    good = [f"{k}.5 0 0 0 0 0 0 1" for k in range(100)]

    def read(replacements, name="e.tum"):
        lines = list(good)
        for index, text in replacements.items():
            lines[index] = text
        (tmp_path / name).write_text("\n".join(lines) + "\n")
        return tio.read_tum(tmp_path / name)

    with pytest.raises(DatasetError, match=r"e.tum:91: expected 8 numbers .*, got 2$"):
        read({5: "6.5 x 0 0 0 0 0 1", 90: "1 2", 95: "1 2 3"})  # field count outranks an earlier bad number
    with pytest.raises(DatasetError, match=r"e.tum:6: not a number in '6.5 x 0 0 0 0 0 1'$"):
        read({5: "6.5 x 0 0 0 0 0 1", 80: "80.5 y 0 0 0 0 0 1"})
    with pytest.raises(DatasetError, match=r"e.tum:71: non-finite value$"):
        read({30: "29.0 0 0 0 0 0 0 1", 70: "nan 0 0 0 0 0 0 1", 80: "80.5 0 0 0 0 0 0 0"})
    with pytest.raises(DatasetError, match=r"e.tum:31: timestamp not after the previous line's"):
        read({30: "29.5 0 0 0 0 0 0 1", 80: "80.5 0 0 0 0 0 0 0"})
    with pytest.raises(DatasetError, match=r"e.tum:81: zero quaternion$"):
        read({80: "80.5 0 0 0 0 0 0 0"})
    (tmp_path / "bin.tum").write_bytes(("\n".join(good[:50]) + "\n1 2\n").encode() + b"\xff\xfe\n")
    size = len("\n".join(good[:50]) + "\n1 2\n")
    with pytest.raises(DatasetError, match=rf"bin.tum: not a text TUM file \(invalid start byte at byte {size}\)$"):
        tio.read_tum(tmp_path / "bin.tum")
    (tmp_path / "empty.tum").write_text("# frame: x\n\n# nothing\n")
    with pytest.raises(DatasetError, match=r"empty.tum: no poses in TUM file$"):
        tio.read_tum(tmp_path / "empty.tum")


def test_the_reader_fills_one_table_and_holds_little_else(tmp_path, monkeypatch):
    """Traced peak of reading 40k rows: the (N,) stamps and (N, 7) values (2.56 MB) plus one block's
    parse; per-block arrays joined at the end held about twice the table."""
    import tracemalloc

    monkeypatch.setattr(tio, "_TUM_BLOCK_BYTES", 1 << 14)
    traj = random_trajectory(40_000, 6, 1_700_000_000_000_000_000)
    tio.write_tum(tmp_path / "long.tum", traj)
    tracemalloc.start()
    try:
        stamps_ns, values, frame, body = tio.read_tum_table(tmp_path / "long.tum")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    table = stamps_ns.nbytes + values.nbytes
    assert table == 40_000 * 64 and peak < table + 700_000
    assert np.array_equal(stamps_ns, traj.stamps_ns) and (frame, body) == ("map", "base_link")
    np.testing.assert_array_equal(values, tio.read_tum_table(tmp_path / "long.tum")[1])


def test_lines_ended_by_carriage_returns_alone_grow_the_table(tmp_path, monkeypatch):
    """Old Mac line ends: `str.splitlines` splits them though no '\\n' counts them up front."""
    monkeypatch.setattr(tio, "_TUM_BLOCK_BYTES", 256)
    lines = ["# frame: base_link"] + [f"{10 + k}.5 {k} 0 0 0 0 0 2" for k in range(300)]
    (tmp_path / "cr.tum").write_bytes("\r".join(lines).encode())
    stamps_ns, values, _, _ = tio.read_tum_table(tmp_path / "cr.tum")
    assert stamps_ns.tolist() == [10_500_000_000 + k * 1_000_000_000 for k in range(300)]
    np.testing.assert_array_equal(values[:, 0], np.arange(300.0))
    np.testing.assert_array_equal(values[:, 3:], np.tile([0.0, 0.0, 0.0, 1.0], (300, 1)))
    lines[200] = "200.0 0 0 0 0 0 0 1"
    (tmp_path / "cr.tum").write_bytes("\r".join(lines).encode())
    with pytest.raises(DatasetError, match=r"cr.tum:201: timestamp not after the previous line's"):
        tio.read_tum_table(tmp_path / "cr.tum")


@pytest.mark.parametrize("seed, n, t0_ns", [(0, 1000, 1_700_000_000_000_000_001), (1, 150, -200_000_000_000), (2, 64, 0)])
def test_write_tum_gives_the_bytes_of_the_row_by_row_writer(tmp_path, monkeypatch, seed, n, t0_ns):
    monkeypatch.setattr(tio, "_POSE_BLOCK_ROWS", 64)
    traj = random_trajectory(n, seed, t0_ns)
    tio.write_tum(tmp_path / "t.tum", traj)
    assert (tmp_path / "t.tum").read_bytes() == whole_file_tum_text(traj).encode()
    assert np.array_equal(tio.read_tum(tmp_path / "t.tum").stamps_ns, traj.stamps_ns)


def test_bag_quaternions_equal_scipy_with_qw_non_negative():
    rng = np.random.default_rng(4)
    R = Rotation.random(2000, random_state=4).as_matrix()
    half_turns = Rotation.from_rotvec(np.pi * Rotation.random(200, random_state=5).apply([1.0, 0.0, 0.0])).as_matrix()
    yaws = Rotation.from_euler("z", rng.uniform(-np.pi, np.pi, (200, 1))).as_matrix()
    axes = np.array([np.diag(d) for d in ([1, -1, -1], [-1, 1, -1], [-1, -1, 1], [1, 1, 1], [1, 1, 1])], float)
    T = np.tile(np.eye(4), (2405, 1, 1))
    T[:, :3, :3] = np.concatenate([R, half_turns, yaws, axes])
    T[:, :3, 3] = rng.normal(size=(2405, 3))
    T[-1, :3, :3] *= 1.0 + 1e-9  # not orthogonal within 1e-12: scipy's projection is used
    xyz_ref, quat_ref = to_xyz_quat_xyzw(T)
    got = [translation_quat_xyzw(t) for t in T]
    xyz = np.array([g[0] for g in got])
    quat = np.array([g[1] for g in got])
    assert np.array_equal(xyz, xyz_ref)
    np.testing.assert_allclose(quat, quat_ref, rtol=0, atol=1e-12)
    assert (quat[:, 3] >= 0).all()
    assert np.array_equal(quat[-5:-1], [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
