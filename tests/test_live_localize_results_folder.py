"""`orchard-localize --live` settles its results folder as every other command does once it is
stopped: without -o, `results/latest` leads to the run's folder; into an -o folder that holds an
earlier run's files, a warning names them (before: the command left the process from inside its
body, so neither happened)."""

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

BIN = Path(sys.executable).parent


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stopped_once_ready(args: list[str], cwd: Path) -> tuple[int, str]:
    """Run the live localiser, SIGINT it once it says it is ready; (exit status, stderr)."""
    node = subprocess.Popen(args, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        first = node.stderr.readline()  # 'orchard-localize: ready (listening on ...)': the start-up is over
        assert first.startswith("orchard-localize: ready"), first
        node.send_signal(signal.SIGINT)
        _, err = node.communicate(timeout=60)
        return node.returncode, first + err
    finally:
        if node.poll() is None:
            node.kill()


def walled_map(path: Path) -> Path:
    from datasets.map_io import save_map
    from datasets.records import OccupancyGrid

    walls = np.zeros((100, 100), np.int8)
    walls[[0, -1], :] = walls[:, [0, -1]] = 100
    save_map(OccupancyGrid(walls, 0.1, (-5.0, -5.0)), path)
    return path


def live_localize(map_yaml: Path, *extra: str) -> list[str]:
    return [str(BIN / "orchard-localize"), "--map", str(map_yaml), "--live",
            "--listen", f"tcp/127.0.0.1:{free_port()}", "--initial-pose", "0,0,0", *extra]


def test_without_output_the_latest_link_leads_to_the_live_runs_folder(tmp_path):
    map_yaml = walled_map(tmp_path / "map.yaml")
    status, err = stopped_once_ready(live_localize(map_yaml), tmp_path)
    assert status == 0, err
    folders = sorted(p.name for p in (tmp_path / "results").iterdir() if p.name != "latest")
    assert len(folders) == 1 and folders[0].startswith("orchard-localize-"), folders
    latest = tmp_path / "results" / "latest"
    assert latest.is_symlink() and str(latest.readlink()) == folders[0]   # before: no link at all
    assert (latest / "summary.json").is_file()


def test_a_live_run_into_a_folder_with_an_earlier_runs_files_names_them(tmp_path):
    map_yaml = walled_map(tmp_path / "map.yaml")
    out = tmp_path / "loc"
    out.mkdir()
    (out / "loop_closures.csv").write_text("earlier\n")
    old = time.time() - 60
    import os

    os.utime(out / "loop_closures.csv", (old, old))
    status, err = stopped_once_ready(live_localize(map_yaml, "-o", str(out)), tmp_path)
    assert status == 0, err
    assert (f"orchard-localize: warning: {out} also holds 1 file this run did not write (an earlier run's?): "
            "loop_closures.csv") in err.splitlines(), err                  # before: not said
