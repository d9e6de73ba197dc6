"""Information so large that the optimiser's sums overflow is named, not optimised into garbage."""

import subprocess
import sys
from pathlib import Path

import pytest

from datasets.errors import DatasetError
from datasets.g2o import read_pose_graph

POSEGRAPH = str(Path(sys.executable).with_name("orchard-posegraph"))


def _graph(tmp_path, information):
    i = information
    path = tmp_path / "rigid.g2o"
    path.write_text("\n".join([
        "VERTEX_SE2 0 0 0 0", "VERTEX_SE2 1 1 0 0", "VERTEX_SE2 2 2 0 0",
        f"EDGE_SE2 0 1 1 0 0 {i} 0 0 {i} 0 {i}", f"EDGE_SE2 1 2 1 0 0 {i} 0 0 {i} 0 {i}",
        "EDGE_SE2 0 2 2.5 0 0 1 0 0 1 0 1"]) + "\n")
    return path


def test_an_information_of_1e308_names_the_line_and_the_bound(tmp_path):
    with pytest.raises(DatasetError, match=r"rigid.g2o:4: information entry 1e\+308 is beyond 1e\+200: the "
                                           r"optimiser's sums would overflow; scale the file's information down "
                                           r"\(a common factor leaves the optimum where it is\)$"):
        read_pose_graph(_graph(tmp_path, "1e308"))


def test_the_command_refuses_it_in_one_line_instead_of_writing_moved_vertices(tmp_path):
    run = subprocess.run([POSEGRAPH, str(_graph(tmp_path, "1e308")), "-o", str(tmp_path / "out")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 1
    assert run.stderr.strip().splitlines()[-1].startswith("orchard-posegraph: error: ")
    assert "information entry 1e+308 is beyond 1e+200" in run.stderr
    assert not (tmp_path / "out" / "optimized.g2o").exists()


def test_a_rigid_chain_of_1e150_still_holds_its_vertices_and_bends_the_loop(tmp_path):
    out = tmp_path / "out"
    subprocess.run([POSEGRAPH, str(_graph(tmp_path, "1e150")), "-o", str(out)], check=True,
                   capture_output=True, timeout=120)
    x = [float(line.split()[2]) for line in (out / "optimized.g2o").read_text().splitlines()[:3]]
    assert x == pytest.approx([0.0, 1.0, 2.0], abs=1e-9)
