"""The console table of a command printed `nan` and `None` where its summary.json has null:
orchard-navigate --live with no localiser (--wait-for-pose 1) showed lateral_m_mean nan,
first_pose_s None. Every command's table now shows "-" there, as summary.json means: no figure."""

import json
import math
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

from datasets.cli_common import NO_FIGURE, table_cell
from datasets.map_io import save_map
from navigation.experiments import framed
from navigation.synthetic_maps import orchard_grid

BIN = Path(sys.executable).parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_cell_without_a_figure_is_a_dash_and_figures_keep_their_format():
    for value in (None, math.nan, math.inf, -math.inf, np.float64("nan"), np.float32("nan")):
        assert table_cell(value) == NO_FIGURE == "-"
    assert table_cell(0.08287123) == "0.08287"
    assert table_cell(np.float32(2.5)) == "2.5"
    assert table_cell(np.int64(3)) == "3"
    assert [table_cell(v) for v in (0, False, "", "no_pose")] == ["0", "False", "", "no_pose"]


def test_orchard_navigate_without_a_pose_prints_dashes_where_its_summary_has_null(tmp_path):
    save_map(framed(orchard_grid(20, 20)), tmp_path / "orchard.yaml")
    (tmp_path / "wp.yaml").write_text(yaml.safe_dump({"waypoints": [{"x": 2.0, "y": 2.0, "yaw": 0.0}]}))
    res = subprocess.run([str(BIN / "orchard-navigate"), "--map", str(tmp_path / "orchard.yaml"), "--waypoints",
                          str(tmp_path / "wp.yaml"), "--live", "--wait-for-pose", "1", "--listen",
                          f"tcp/127.0.0.1:{free_port()}", "-o", str(tmp_path / "nav")],
                         capture_output=True, text=True, timeout=120)
    summary = json.loads((tmp_path / "nav" / "summary.json").read_text())
    assert summary["status"] == "no_pose", res.stderr
    rows = {cells[0]: cells[1] for line in res.stdout.splitlines()
            if len(cells := [c.strip() for c in line.strip("│ ").split("│")]) == 2}
    nulls = [key for key, value in summary.items() if value is None]
    assert set(nulls) >= {"lateral_m_mean", "longitudinal_m_mean", "heading_deg_mean", "first_pose_s",
                          "closest_obstacle_m", "collided"}
    assert {key: rows[key] for key in nulls} == {key: "-" for key in nulls}
    assert rows["status"] == "no_pose" and rows["waypoints_total"] == "1"
    assert "nan" not in res.stdout and "None" not in res.stdout
