"""A disk that fills up (or a file that cannot be written) while orchard-odometry / orchard-map (and, at the
end, orchard-localize, orchard-plan, orchard-navigate and orchard-calibrate) write their results. Before: a cut map.pcd stayed behind (200 KB of a 658 KB map under a 200 KB file-size
limit) and the one line named no file ('orchard-map: error: File too large'). Now each result file is
written under a temporary name and renamed into place: the file is whole or absent, an earlier run's
stays as it was, and the line names the file and the cause."""

import errno
import json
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
from datasets.trajectory_io import read_tum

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


def disk_with_room_for(name: str, room: int):
    """`disk_with_room(room)` for the file `name` (or a temporary name of it), an open as usual for any other."""
    stem, suffix = os.path.splitext(name)

    def opener(path, mode="r", *args, **kwargs):
        base = os.path.basename(path)
        f = open(path, mode, *args, **kwargs)
        cut = base == name or (base.startswith(f".{stem}.") and base.endswith(suffix))
        return FillingFile(f, room) if cut and "w" in mode else f
    return opener


def leftovers(folder) -> list[str]:
    """The partials in `folder`; none where the run, having written nothing, removed the folder it made."""
    return sorted(p.name for p in folder.iterdir() if ".partial" in p.name) if folder.exists() else []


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

    monkeypatch.setattr(datasets.trajectory_io, "open", disk_with_room_for("trajectory.tum", 100), raising=False)
    result = runner.invoke(odometry_app, [str(sim_bag), "-o", str(tmp_path / "run")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"orchard-odometry: error: cannot write {tmp_path / 'run' / 'trajectory.tum'}: No space left on device")
    assert not (tmp_path / "run" / "trajectory.tum").exists() and leftovers(tmp_path / "run") == []
    # written whole before: the map of the same run on a disk with room
    monkeypatch.undo()
    whole = runner.invoke(odometry_app, [str(sim_bag), "-o", str(tmp_path / "whole")])
    assert whole.exit_code == 0, whole.output
    assert (tmp_path / "run" / "map.pcd").read_bytes() == (tmp_path / "whole" / "map.pcd").read_bytes()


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

    command = [os.path.join(os.path.dirname(sys.executable), "orchard-map"), str(sim_bag), "-o"]
    # once without the limit: kernels compiled on a first run write their cache files, past the limit too
    subprocess.run(command + [str(tmp_path / "warm")], capture_output=True, timeout=300, check=True)
    done = subprocess.run(command + [str(tmp_path / "map")], capture_output=True, text=True,
                          preexec_fn=limit_file_size, timeout=300)
    assert done.returncode == 1
    # the 2 s map.pcd fits in 200 KB, its 0.05 m grid image does not
    assert done.stderr.strip().splitlines() == [
        f"orchard-map: error: cannot write {tmp_path / 'map' / 'map.pgm'}: File too large"]
    assert not (tmp_path / "map" / "map.pgm").exists() and leftovers(tmp_path / "map") == []
    assert len(read_pcd(tmp_path / "map" / "map.pcd")) == len(read_pcd(tmp_path / "warm" / "map.pcd")) > 1000


# --- the rest of the results: summary.json, config.yaml, map.png, map_evidence.npz, --poses' trajectory.tum


def cut_text_of(name: str):
    """A Path.write_text that, for files named `name` (or a temporary name of it), writes half and
    then fails as a full disk does."""
    from pathlib import Path

    write_text = Path.write_text
    stem, suffix = os.path.splitext(name)

    def write(self, data, *args, **kwargs):
        if self.name == name or (self.name.startswith(f".{stem}.") and self.name.endswith(f".partial{suffix}")):
            write_text(self, data[: len(data) // 2], *args, **kwargs)
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return write_text(self, data, *args, **kwargs)

    return write


@pytest.mark.parametrize("name", ["summary.json", "config.yaml"])
def test_orchard_odometry_on_a_full_disk_keeps_the_earlier_summary_and_config_whole(tmp_path, sim_bag, monkeypatch,
                                                                                    name):
    from pathlib import Path

    from slam.cli import odometry_app

    run = tmp_path / "run"
    run.mkdir()
    (run / name).write_text("an earlier run's\n")
    monkeypatch.setattr(Path, "write_text", cut_text_of(name))
    result = runner.invoke(odometry_app, [str(sim_bag), "-o", str(run)])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"orchard-odometry: error: cannot write {run / name}: No space left on device")
    assert (run / name).read_text() == "an earlier run's\n" and leftovers(run) == []


@pytest.fixture(scope="module")
def poses(sim_bag):
    return sim_bag.parent / "ground_truth.tum"  # orchard-map --poses: no odometry, a quick map


@pytest.mark.parametrize("name", ["summary.json", "config.yaml"])
def test_orchard_map_on_a_full_disk_leaves_no_cut_summary_or_config(tmp_path, sim_bag, poses, monkeypatch, name):
    from pathlib import Path

    from slam.cli import map_app

    monkeypatch.setattr(Path, "write_text", cut_text_of(name))
    result = runner.invoke(map_app, [str(sim_bag), "--poses", str(poses), "-o", str(tmp_path / "map")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"orchard-map: error: cannot write {tmp_path / 'map' / name}: No space left on device")
    assert not (tmp_path / "map" / name).exists() and leftovers(tmp_path / "map") == []


def test_orchard_map_with_poses_on_a_full_disk_leaves_no_cut_trajectory(tmp_path, sim_bag, poses, monkeypatch):
    import datasets.trajectory_io
    from slam.cli import map_app

    monkeypatch.setattr(datasets.trajectory_io, "open", disk_with_room_for("trajectory.tum", 100), raising=False)
    result = runner.invoke(map_app, [str(sim_bag), "--poses", str(poses), "-o", str(tmp_path / "map")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"orchard-map: error: cannot write {tmp_path / 'map' / 'trajectory.tum'}: No space left on device")
    assert not (tmp_path / "map" / "trajectory.tum").exists() and leftovers(tmp_path / "map") == []


def test_orchard_map_on_a_full_disk_leaves_no_cut_evidence(tmp_path, sim_bag, poses, monkeypatch):
    import mapping.evidence
    from slam.cli import map_app

    write_member = mapping.evidence._write_member

    def cut_member(archive, name, array, dtype):  # the first member as far as the disk took it, then the error
        write_member(archive, name, array[:len(array) // 2], dtype)
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(mapping.evidence, "_write_member", cut_member)
    result = runner.invoke(map_app, [str(sim_bag), "--poses", str(poses), "-o", str(tmp_path / "map")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"orchard-map: error: cannot write {tmp_path / 'map' / 'map_evidence.npz'}: No space left on device")
    assert not (tmp_path / "map" / "map_evidence.npz").exists() and leftovers(tmp_path / "map") == []


def test_orchard_map_names_map_png_when_it_cannot_be_written(tmp_path, sim_bag, poses):
    from slam.cli import map_app

    (tmp_path / "map" / "map.png").mkdir(parents=True)  # before: 'cannot write picture ... (unsupported extension
    result = runner.invoke(map_app, [str(sim_bag), "--poses", str(poses), "-o", str(tmp_path / "map")])  # or ...)'
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"orchard-map: error: cannot write {tmp_path / 'map' / 'map.png'}: Is a directory")
    assert leftovers(tmp_path / "map") == [] and not (tmp_path / "map" / "map_top.png").exists()


def test_a_picture_past_a_file_size_limit_names_the_file_and_its_cause(tmp_path):
    script = ("import numpy as np; from datasets.pictures import side_by_side\n"
              "noise = np.random.default_rng(0).integers(0, 255, (400, 400, 3), dtype=np.uint8)\n"
              f"side_by_side({str(tmp_path / 'map.png')!r}, [noise, noise], ['a', 'b'])\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, preexec_fn=limit_file_size,
                          timeout=120)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines()[-1] == (
        f"datasets.errors.DatasetError: cannot write {tmp_path / 'map.png'}: File too large")
    assert not (tmp_path / "map.png").exists() and leftovers(tmp_path) == []


def test_the_live_localiser_on_a_full_disk_leaves_no_cut_summary(tmp_path, monkeypatch):
    import threading
    from pathlib import Path

    import datasets.live
    from datasets.map_io import save_map
    from slam.live_localize import run_live_localization
    from tests.test_unseen_live_start import FakeSession, open_grid

    class Session(FakeSession):
        def publisher(self, topic, msgtype, drop_when_congested=True):
            return type("Pub", (), {"put_bytes": lambda self, payload: None, "sent": 0})()

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            pass

    save_map(open_grid(), tmp_path / "map.yaml")
    monkeypatch.setattr(datasets.live, "LiveSession", Session)
    monkeypatch.setattr(Path, "write_text", cut_text_of("summary.json"))
    stop = threading.Event()
    stop.set()  # no scans: the session ends at once and writes its files
    with pytest.raises(DatasetError, match=r"^cannot write .*/live/summary\.json: No space left on device$"):
        run_live_localization(tmp_path / "map.yaml", tmp_path / "live", stop=stop)
    assert not (tmp_path / "live" / "summary.json").exists() and leftovers(tmp_path / "live") == []


def test_a_run_killed_while_writing_leaves_partials_that_the_next_command_into_the_folder_removes(tmp_path, sim_bag,
                                                                                                  poses):
    from slam.cli import map_app

    out = tmp_path / "map"
    out.mkdir()
    stale = [".map.0badc0de.partial.pcd", ".summary.1234abcd.partial.json", ".map_evidence.deadbeef.partial.npz"]
    for name in stale:
        (out / name).write_bytes(b"cut")
    (out / ".notes.partial.txt").write_text("a user's")  # not a name written_atomically makes: kept
    result = runner.invoke(map_app, [str(sim_bag), "--poses", str(poses), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert leftovers(out) == [".notes.partial.txt"]
    assert json.loads((out / "summary.json").read_text())["scans_mapped"] == 20  # the 2 s bag at 10 Hz
    from datasets.map_io import load_map
    from mapping.evidence import read_evidence

    grid = load_map(out / "map.yaml")
    hits, _ = read_evidence(out / "map_evidence.npz", grid.data.shape)  # whole, and of the map's shape
    assert (hits[grid.data == 100] > 0).all()  # no occupied cell without a hit


# --- the last writers: orchard-localize, several sessions of orchard-map, orchard-plan, orchard-navigate
# (simulated and live) and orchard-calibrate. Before, each left a cut file and said only
# 'error: No space left on device'.


def cut_bytes_of(name: str):
    """Path.write_bytes that, for files named `name` (or a temporary name of it), writes half and fails."""
    from pathlib import Path

    write_bytes = Path.write_bytes
    stem, suffix = os.path.splitext(name)

    def write(self, data):
        if self.name == name or (self.name.startswith(f".{stem}.") and self.name.endswith(f".partial{suffix}")):
            write_bytes(self, data[: len(data) // 2])
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return write_bytes(self, data)

    return write


def cut_savetxt_of(name: str):
    """np.savetxt that, for files named `name` (or a temporary name of it), writes a line and fails."""
    savetxt = np.savetxt
    stem, suffix = os.path.splitext(name)

    def write(path, rows, *args, **kwargs):
        base = os.path.basename(path)
        if base == name or (base.startswith(f".{stem}.") and base.endswith(f".partial{suffix}")):
            savetxt(path, rows[:1], *args, **kwargs)
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return savetxt(path, rows, *args, **kwargs)

    return write


def last_line_and_leftovers(result, out, command: str, name: str) -> None:
    assert result.exit_code == 1, result.output
    assert result.output.strip().splitlines()[-1] == (
        f"{command}: error: cannot write {out / name}: No space left on device")
    assert not (out / name).exists() and leftovers(out) == []


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    from tests.test_localize_cli import room_run

    return room_run(tmp_path_factory.mktemp("room"), duration_s=6.0)


@pytest.mark.parametrize("name", ["summary.json", "config.yaml", "covariance.csv", "localization.png"])
def test_orchard_localize_on_a_full_disk_leaves_no_cut_file(tmp_path, room, monkeypatch, name):
    from pathlib import Path

    from slam.cli import localize_app

    bag, map_yaml, _ = room
    if name.endswith(".png"):
        def cut_imwrite(path, image):  # cv2.imwrite on a full disk: a cut file
            cut_bytes_of(name)(Path(path), b"\x89PNG" * 100)

        monkeypatch.setattr(Path, "write_bytes", cut_bytes_of(name))
        monkeypatch.setattr("cv2.imwrite", cut_imwrite)
    else:
        monkeypatch.setattr(Path, "write_text", cut_text_of(name))
    out = tmp_path / "loc"
    result = runner.invoke(localize_app, [str(bag), "--map", str(map_yaml), "--initial-pose", "1.25,2.2,0.08",
                                          "-o", str(out)])
    last_line_and_leftovers(result, out, "orchard-localize", name)


def test_orchard_localize_leaves_no_cut_trajectory(tmp_path, room, monkeypatch):
    import datasets.trajectory_io
    from slam.cli import localize_app

    monkeypatch.setattr(datasets.trajectory_io, "open", disk_with_room_for("map_to_odom.tum", 100), raising=False)
    bag, map_yaml, _ = room
    out = tmp_path / "loc"
    result = runner.invoke(localize_app, [str(bag), "--map", str(map_yaml), "--initial-pose", "1.25,2.2,0.08",
                                          "-o", str(out)])
    last_line_and_leftovers(result, out, "orchard-localize", "map_to_odom.tum")
    assert len(read_tum(out / "trajectory.tum")) == 30  # written whole before: a pose per scan, 6 s at 5 Hz


def test_orchard_map_of_several_sessions_on_a_full_disk_leaves_no_cut_summary(tmp_path, sim_bag, monkeypatch):
    from pathlib import Path

    from slam.cli import map_app

    monkeypatch.setattr(Path, "write_text", cut_text_of("summary.json"))
    out = tmp_path / "map"
    result = runner.invoke(map_app, [str(sim_bag), str(sim_bag), "-o", str(out)])
    last_line_and_leftovers(result, out, "orchard-map", "summary.json")


@pytest.fixture(scope="module")
def orchard_map(tmp_path_factory):
    from datasets.map_io import save_map
    from navigation.synthetic_maps import orchard_grid
    from navigation.experiments import framed

    path = tmp_path_factory.mktemp("nav_map") / "orchard.yaml"
    save_map(framed(orchard_grid(20, 20)), path)
    return path


@pytest.mark.parametrize("name", ["plan.json", "plan.png", "path.csv"])
def test_orchard_plan_on_a_full_disk_leaves_no_cut_plan(tmp_path, orchard_map, monkeypatch, name):
    from pathlib import Path

    import navigation.plan_job
    from navigation.cli import plan_app

    if name == "plan.json":
        monkeypatch.setattr(Path, "write_text", cut_text_of(name))
    elif name == "plan.png":
        def cut_imwrite(path, image):  # cv2.imwrite on a full disk: a cut file
            cut_bytes_of(name)(Path(path), b"\x89PNG" * 100)

        monkeypatch.setattr(Path, "write_bytes", cut_bytes_of(name))
        monkeypatch.setattr("cv2.imwrite", cut_imwrite)
    else:
        monkeypatch.setattr(navigation.plan_job.np, "savetxt", cut_savetxt_of(name))
    out = tmp_path / "plan"
    result = runner.invoke(plan_app, ["--map", str(orchard_map), "--start", "2,2", "--goal", "18,18", "-o", str(out)])
    last_line_and_leftovers(result, out, "orchard-plan", name)


def test_orchard_plan_rows_on_a_full_disk_leaves_no_cut_waypoints(tmp_path, orchard_map, monkeypatch):
    from pathlib import Path

    from navigation.cli import plan_app

    monkeypatch.setattr(Path, "write_text", cut_text_of("waypoints.yaml"))
    out = tmp_path / "plan"
    result = runner.invoke(plan_app, ["--map", str(orchard_map), "--start", "2,2", "--rows", "-o", str(out)])
    last_line_and_leftovers(result, out, "orchard-plan", "waypoints.yaml")


def test_orchard_navigate_on_a_full_disk_leaves_no_cut_driven_csv(tmp_path, orchard_map, monkeypatch):
    import navigation.navigate_job
    from navigation.cli import navigate_app

    wp = tmp_path / "wp.yaml"
    wp.write_text("start: {x: 2.0, y: 2.0, yaw: 1.5708}\nwaypoints:\n  - {x: 2.0, y: 4.0, yaw: 1.5708}\n")
    monkeypatch.setattr(navigation.navigate_job.np, "savetxt", cut_savetxt_of("driven.csv"))
    out = tmp_path / "nav"
    result = runner.invoke(navigate_app, ["--map", str(orchard_map), "--waypoints", str(wp), "--sim", "-o", str(out)])
    last_line_and_leftovers(result, out, "orchard-navigate", "driven.csv")


@pytest.mark.parametrize("name", ["summary.json", "path.csv"])
def test_live_navigation_on_a_full_disk_leaves_no_cut_summary_or_path(tmp_path, monkeypatch, name):
    from pathlib import Path

    from datasets.live import LiveConfig
    from navigation.live_navigate import LiveNavConfig, run_live_navigation
    from navigation.mission import Mission, Waypoint
    from navigation.synthetic_maps import orchard_grid
    from tests.test_live_navigate import free_port

    if name == "path.csv":
        import navigation.live_navigate

        monkeypatch.setattr(navigation.live_navigate, "open", disk_with_room(10), raising=False)
    else:
        monkeypatch.setattr(Path, "write_text", cut_text_of(name))
    with pytest.raises(DatasetError, match=rf"^cannot write {tmp_path / 'live' / name}: No space left on device$"):
        run_live_navigation(orchard_grid(20.0, 12.0, seed=2), Mission([Waypoint(8.0, 2.0)], Waypoint(2.5, 2.0)),
                            tmp_path / "live", LiveConfig(listen=(f"tcp/127.0.0.1:{free_port()}",)),
                            LiveNavConfig(wait_for_pose_s=0.5, settle_s=0.1))  # no localiser: ends after 0.5 s
    assert not (tmp_path / "live" / name).exists() and leftovers(tmp_path / "live") == []


@pytest.mark.parametrize("name", ["calibration.yaml", "urdf_joint.xml", "static_transform.txt"])
def test_orchard_calibrate_on_a_full_disk_leaves_no_cut_calibration(tmp_path, monkeypatch, name):
    from pathlib import Path

    from calibration.cli import calibrate_app
    from datasets.sim import cached_run
    from datasets.trajectory_io import write_tum
    from tests.test_calibration_sim import OFFSET_S, _lidar_poses

    folder = cached_run("calibration", 30.0, 0, imu={"time_offset_s": OFFSET_S, "noise": False})
    write_tum(tmp_path / "lidar.tum", _lidar_poses(folder))
    monkeypatch.setattr(Path, "write_text", cut_text_of(name))
    out = tmp_path / "cal"
    result = runner.invoke(calibrate_app, [str(folder / "bag"), "--trajectory", str(tmp_path / "lidar.tum"),
                                           "-o", str(out)])
    last_line_and_leftovers(result, out, "orchard-calibrate", name)


# --- the writers of orchard-posegraph, the loop closures and the row model


def small_pose_graph(tmp_path):
    from datasets.g2o import read_pose_graph

    path = tmp_path / "in.g2o"
    path.write_text("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 2 0 0\n"
                    "EDGE_SE2 0 1 1 0 0 500 0 0 500 0 5000\nEDGE_SE2 1 2 1 0 0 500 0 0 500 0 5000\n")
    return read_pose_graph(path)


def empty_rows():
    from mapping.row_model import RowModel

    return RowModel(rows=(), across_tolerance_m=0.5, along_tolerance_m=0.5, headland_m=2.0)


def write_graph(path, tmp):
    from datasets.g2o import write_pose_graph

    write_pose_graph(path, small_pose_graph(tmp))


def write_closures(path, _tmp):
    from slam.loop_outputs import write_closures_csv

    write_closures_csv(path, [])


def write_rows(path, _tmp):
    from mapping.row_model import write_rows_csv

    write_rows_csv(path, empty_rows())


def write_geojson(path, _tmp):
    from mapping.row_model import write_rows_geojson

    write_rows_geojson(path, empty_rows(), "map")


@pytest.mark.parametrize("name", ["trajectory.tum", "trajectory.kitti"])
def test_a_trajectory_file_is_whole_or_absent_whoever_writes_it(tmp_path, monkeypatch, name):
    import datasets.trajectory_io
    from datasets.records import Trajectory
    from datasets.trajectory_io import write_kitti, write_tum

    write = write_tum if name.endswith(".tum") else write_kitti
    poses = np.tile(np.eye(4), (500, 1, 1))
    poses[:, 0, 3] = np.arange(500) * 0.1
    write(tmp_path / name, Trajectory(np.arange(500) * 100_000_000, poses, "odom", "base_link"))
    before = (tmp_path / name).read_bytes()
    monkeypatch.setattr(datasets.trajectory_io, "open", disk_with_room(1000), raising=False)
    with pytest.raises(DatasetError) as err:
        write(tmp_path / name, Trajectory(np.arange(500) * 100_000_000, poses[::-1], "odom", "base_link"))
    assert str(err.value) == f"cannot write {tmp_path / name}: No space left on device"
    assert (tmp_path / name).read_bytes() == before and leftovers(tmp_path) == []


WRITERS = {"optimized.g2o": write_graph, "loop_closures.csv": write_closures, "rows.csv": write_rows,
           "rows.geojson": write_geojson}


@pytest.mark.parametrize("name", sorted(WRITERS))
def test_the_pose_graph_closure_and_row_files_are_whole_or_absent(tmp_path, monkeypatch, name):
    from pathlib import Path

    write = WRITERS[name]
    out = tmp_path / "out"
    out.mkdir()
    write(out / name, tmp_path)  # once on a disk with room: the earlier run's file
    before = (out / name).read_bytes()
    monkeypatch.setattr(Path, "write_text", cut_text_of(name))
    with pytest.raises(DatasetError) as err:
        write(out / name, tmp_path)
    assert str(err.value) == f"cannot write {out / name}: No space left on device"
    assert (out / name).read_bytes() == before and leftovers(out) == []
