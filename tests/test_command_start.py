"""What a command's start-up costs that its work never uses: the garbage collector's passes over the
imports (`datasets/cli_start.py`, held until `cli_common.guarded` or the first progress report) and
rosbags' ROS 2 Humble typestore, built only for a bag that stores no message definitions."""

import shutil
import sqlite3
import subprocess
import sys

import pytest

from datasets.sim import cached_run

HELD_UNTIL_PROGRESS = """
import gc, sys
sys.argv[0] = "/usr/local/bin/orchard-test"
from datasets.cli_start import collector_off_while_starting
collector_off_while_starting()
assert not gc.isenabled()
import typer
from datasets.cli_common import guarded, progress_bar

app = typer.Typer()

@app.command()
@guarded("orchard-test", started_by_progress={by_progress})
def body():
    print("body", gc.isenabled())
    with progress_bar("test") as update:
        update(0.0, 1.0)
        print("progress", gc.isenabled(), gc.get_freeze_count() > 0)

app()
"""


def _run(script: str) -> list[str]:
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout.split("\n")[:2]


def test_the_collector_waits_through_the_body_set_up_until_the_first_progress_report():
    assert _run(HELD_UNTIL_PROGRESS.format(by_progress=True)) == ["body False", "progress True True"]


def test_the_collector_runs_from_the_body_on_in_other_commands():
    assert _run(HELD_UNTIL_PROGRESS.format(by_progress=False)) == ["body True", "progress True True"]


def test_a_program_that_imports_a_command_module_keeps_its_collector():
    script = "import gc; import slam.cli; print(gc.isenabled(), gc.get_freeze_count())"
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.stdout.split() == ["True", "0"], done.stderr


@pytest.fixture(scope="module")
def sim_bag():
    return cached_run("orchard-rows", 20.0, 0) / "bag"


def test_a_bag_that_stores_its_definitions_opens_without_the_humble_typestore(sim_bag):
    script = (f"import sys; from pathlib import Path; from datasets.bags import BagReader\n"
              f"with BagReader(Path({str(sim_bag)!r})) as r: n = sum(1 for _ in r.records(['/imu'], end_s=1.0))\n"
              f"print(n, 'rosbags.typesys.stores.ros2_humble' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.stdout.split() == ["201", "False"], done.stderr


def test_a_bag_without_stored_definitions_reads_with_humbles_types(sim_bag, tmp_path):
    from datasets.bags import BagReader

    bag = tmp_path / "bag"
    shutil.copytree(sim_bag, bag)
    with sqlite3.connect(bag / "bag.db3") as db:  # as a recorder before ROS 2 Iron leaves it
        db.execute("DELETE FROM message_definitions")
    with BagReader(sim_bag) as reader:
        expected = [(t, r.stamp_ns) for t, r in reader.records(["/imu", "/odom"], end_s=1.0)]
        tf = reader.static_transforms().lookup("base_link", "lidar_link")
    with BagReader(bag) as reader:
        assert [(t, r.stamp_ns) for t, r in reader.records(["/imu", "/odom"], end_s=1.0)] == expected
        assert (reader.static_transforms().lookup("base_link", "lidar_link") == tf).all()
