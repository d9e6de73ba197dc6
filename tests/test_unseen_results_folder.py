"""-o naming an existing file, or a folder under a file: the results folder cannot be made. Before,
the bare OSError came out as 'File exists: m.yaml' or 'Not a directory: m.yaml/sub', naming
neither the option nor what was wrong; now the line says it is the results folder that cannot be
made, and the file is left as it was."""

import numpy as np
from typer.testing import CliRunner

from slam.cli import posegraph_app

runner = CliRunner()

GRAPH = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n"


def test_a_results_folder_that_is_an_existing_file_is_named_and_left_alone(tmp_path):
    graph = tmp_path / "g.g2o"
    graph.write_text(GRAPH)
    taken = tmp_path / "notes.txt"
    taken.write_text("keep me\n")
    result = runner.invoke(posegraph_app, [str(graph), "-o", str(taken)])
    assert result.exit_code == 1
    assert result.output.strip() == f"orchard-posegraph: error: cannot make results folder {taken}: a file of that name exists"
    assert taken.read_text() == "keep me\n"


def test_a_results_folder_under_a_file_names_the_folder(tmp_path):
    graph = tmp_path / "g.g2o"
    graph.write_text(GRAPH)
    (tmp_path / "notes.txt").write_text("x\n")
    inside = tmp_path / "notes.txt" / "run"
    result = runner.invoke(posegraph_app, [str(graph), "-o", str(inside)])
    assert result.exit_code == 1
    assert result.output.strip() == f"orchard-posegraph: error: cannot make results folder {inside}: Not a directory"


def test_a_new_results_folder_is_still_made_with_its_parents(tmp_path):
    graph = tmp_path / "g.g2o"
    graph.write_text(GRAPH.replace("VERTEX_SE2 1 1 0 0", "VERTEX_SE2 1 0.7 0.2 0.1"))  # a guess off the edge
    out = tmp_path / "a" / "b"
    result = runner.invoke(posegraph_app, [str(graph), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == ["config.yaml", "optimized.g2o", "posegraph.png", "summary.json"]
    # the one edge puts vertex 1 a metre ahead of vertex 0 (fixed at the origin), heading unchanged
    vertex = next(line.split() for line in (out / "optimized.g2o").read_text().splitlines()
                  if line.startswith("VERTEX_SE2 1 "))
    assert np.allclose([float(v) for v in vertex[2:]], [1.0, 0.0, 0.0], atol=1e-6), vertex
