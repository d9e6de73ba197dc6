"""Vertex ids are integers as written: ids past float precision or past int64 are not mangled."""

import numpy as np
import pytest

from datasets.errors import DatasetError
from datasets.g2o import read_pose_graph, write_pose_graph

EDGE_INFO = "1 0 0 1 0 1"


def _write(tmp_path, lines, name="graph.g2o"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def test_ids_next_to_each_other_beyond_two_to_the_53_stay_two_vertices(tmp_path):
    a, b = 2**53, 2**53 + 1  # the same float
    path = _write(tmp_path, [f"VERTEX_SE2 {a} 0 0 0", f"VERTEX_SE2 {b} 1 0 0", f"EDGE_SE2 {a} {b} 1 0 0 {EDGE_INFO}"])
    graph = read_pose_graph(path)
    assert graph.ids.tolist() == [a, b]
    assert graph.edges.tolist() == [[a, b]]
    write_pose_graph(tmp_path / "out.g2o", graph)
    assert (tmp_path / "out.g2o").read_text().splitlines()[1].startswith(f"VERTEX_SE2 {b} 1.0 ")


def test_an_id_beyond_int64_is_named_not_wrapped(tmp_path):
    big = "99999999999999999999"
    path = _write(tmp_path, ["VERTEX_SE2 0 0 0 0", f"VERTEX_SE2 {big} 1 0 0", f"EDGE_SE2 0 {big} 1 0 0 {EDGE_INFO}"])
    with pytest.raises(DatasetError, match=rf"graph.g2o:2: VERTEX_SE2: vertex id {big} is beyond 2\^63 - 1$"):
        read_pose_graph(path)


def test_ids_written_as_whole_floats_still_read(tmp_path):
    path = _write(tmp_path, ["VERTEX_SE2 0 0 0 0", "VERTEX_SE2 1.0 1 0 0", f"EDGE_SE2 0 1e0 1 0 0 {EDGE_INFO}"])
    assert read_pose_graph(path).ids.tolist() == [0, 1]
    bad = _write(tmp_path, ["VERTEX_SE2 0 0 0 0", "VERTEX_SE2 1.5 1 0 0", f"EDGE_SE2 0 1.5 1 0 0 {EDGE_INFO}"], "half.g2o")
    with pytest.raises(DatasetError, match=r"half.g2o:2: VERTEX_SE2: vertex ids must be non-negative integers"):
        read_pose_graph(bad)
    assert np.issubdtype(read_pose_graph(path).edges.dtype, np.integer)
