"""A disk that fills up (or a file that cannot be written) while orchard-odometry / orchard-map write
their results. Before: a cut map.pcd stayed behind (200 KB of a 658 KB map under a 200 KB file-size
limit) and the one line named no file ('orchard-map: error: File too large'). Now each result file is
written under a temporary name and renamed into place: the file is whole or absent, an earlier run's
stays as it was, and the line names the file and the cause."""

import errno
import os
import resource
import signal
import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from datasets.errors import DatasetError, MapFileError
from datasets.records import OccupancyGrid

runner = CliRunner()
NO_SPACE = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


class FillingFile:
    """A real file that takes `room` bytes and then fails as a full disk does."""

    def __init__(self, f, room: int):
        self._f, self._room = f, room

    def write(self, data) -> int:
        if len(data) > self._room:
            self._f.write(data[: self._room])
            self._room = 0
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self._room -= len(data)
        return self._f.write(data)

    def __getattr__(self, name):
        return getattr(self._f, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._f.close()


def disk_with_room(room: int):
    def opener(path, mode="r", *args, **kwargs):
        return FillingFile(open(path, mode, *args, **kwargs), room)
    return opener


def leftovers(folder) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if ".partial" in p.name)


@pytest.fixture(scope="module")
def sim_bag(tmp_path_factory):
    from datasets.config import from_dict
    from datasets.sim.config import SimConfig
    from datasets.sim.run import simulate

    out = tmp_path_factory.mktemp("sim")
    simulate(from_dict(SimConfig, {"duration_s": 2.0, "seed": 2}), out)
    return out / "bag"


def test_orchard_odometry_on_a_full_disk_names_the_map_and_leaves_no_cut_one(tmp_path, sim_bag, monkeypatch):
    import datasets.pcd
    from slam.cli import odometry_app

    monkeypatch.setattr(datasets.pcd, "open", disk_with_room(100_000), raising=False)
    result = runner.invoke(odometry_app, [str(sim_bag), "-o", str(tmp_path / "run")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"orchard-odometry: error: cannot write {tmp_path / 'run' / 'map.pcd'}: No space left on device")
    assert not (tmp_path / "run" / "map.pcd").exists() and leftovers(tmp_path / "run") == []


def test_the_trajectory_goes_the_same_way(tmp_path, sim_bag, monkeypatch):
    import datasets.trajectory_io
    from slam.cli import odometry_app

    def cut_tum(path, trajectory):
        with open(path, "w") as f:
            f.write("# frame: base_link\n1.0 0 0")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(datasets.trajectory_io, "write_tum", cut_tum)
    result = runner.invoke(odometry_app, [str(sim_bag), "-o", str(tmp_path / "run")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"orchard-odometry: error: cannot write {tmp_path / 'run' / 'trajectory.tum'}: No space left on device")
    assert not (tmp_path / "run" / "trajectory.tum").exists() and leftovers(tmp_path / "run") == []
    assert (tmp_path / "run" / "map.pcd").stat().st_size > 100_000  # written whole before


def test_a_full_disk_keeps_the_map_an_earlier_run_wrote(tmp_path, monkeypatch):
    import datasets.pcd
    from datasets.pcd import read_pcd, write_pcd

    points = np.random.default_rng(0).uniform(-20, 20, (50_000, 3))
    write_pcd(tmp_path / "map.pcd", points)
    before = (tmp_path / "map.pcd").read_bytes()
    monkeypatch.setattr(datasets.pcd, "open", disk_with_room(300_000), raising=False)
    with pytest.raises(DatasetError, match=r"^cannot write .*/map\.pcd: No space left on device$"):
        write_pcd(tmp_path / "map.pcd", points[::-1])
    assert (tmp_path / "map.pcd").read_bytes() == before and leftovers(tmp_path) == []
    assert len(read_pcd(tmp_path / "map.pcd")) == 50_000


def test_a_full_disk_while_saving_the_grid_names_the_image(tmp_path, monkeypatch):
    from pathlib import Path

    from datasets.map_io import save_map

    def cut_bytes(self, data):
        with open(self, "wb") as f:
            f.write(data[: len(data) // 2])
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    grid = OccupancyGrid(np.zeros((200, 300), np.int8), 0.05, np.array([-5.0, -5.0]), "odom")
    monkeypatch.setattr(Path, "write_bytes", cut_bytes)
    with pytest.raises(MapFileError, match=r"^cannot write .*/map\.pgm: No space left on device$"):
        save_map(grid, tmp_path / "map.yaml")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_an_unwritable_results_folder_is_named(tmp_path):
    from datasets.pcd import write_pcd

    (tmp_path / "map.pcd").mkdir()  # a folder in the file's place: cannot be replaced by a file
    with pytest.raises(DatasetError, match=r"^cannot write .*/map\.pcd: Is a directory$"):
        write_pcd(tmp_path / "map.pcd", np.zeros((10, 3)))
    assert leftovers(tmp_path) == []


def limit_file_size():
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit then fails with EFBIG
    resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))


def test_orchard_map_past_a_file_size_limit_names_the_file_in_one_line(tmp_path, sim_bag):
    from datasets.pcd import read_pcd

    command = [os.path.join(os.path.dirname(sys.executable), "orchard-map"), str(sim_bag), "-o", str(tmp_path / "map")]
    done = subprocess.run(command, capture_output=True, text=True, preexec_fn=limit_file_size, timeout=300)
    assert done.returncode == 1
    # the 2 s map.pcd fits in 200 KB, its 0.05 m grid image does not
    assert done.stderr.strip().splitlines() == [
        f"orchard-map: error: cannot write {tmp_path / 'map' / 'map.pgm'}: File too large"]
    assert not (tmp_path / "map" / "map.pgm").exists() and leftovers(tmp_path / "map") == []
    assert len(read_pcd(tmp_path / "map" / "map.pcd")) > 1000
