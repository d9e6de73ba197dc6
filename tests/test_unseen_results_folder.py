"""-o naming an existing file, or a folder under a file: the results folder cannot be made. Before,
the bare OSError came out as 'File exists: m.yaml' or 'Not a directory: m.yaml/sub', naming
neither the option nor what was wrong; now the line says it is the results folder that cannot be
made, and the file is left as it was."""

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
    graph.write_text(GRAPH)
    out = tmp_path / "a" / "b"
    result = runner.invoke(posegraph_app, [str(graph), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert (out / "optimized.g2o").is_file()
