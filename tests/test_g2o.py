"""g2o 2D/3D and TORO 2D pose-graph files: reading, writing, odometry-chain initialisation, bad input."""

import numpy as np
import pytest

from conftest import require_file
from datasets.errors import DatasetError
from datasets.g2o import (
    G2O_2D, G2O_3D, TORO_2D, matrices_to_quaternion_xyzw, quaternion_xyzw_to_matrices, read_pose_graph,
    se2_matrices, write_pose_graph,
)

SQUARE_2D = """\
VERTEX_SE2 0 0 0 0
VERTEX_SE2 1 1 0 1.5707963267948966
VERTEX_SE2 2 1 1 3.141592653589793
VERTEX_SE2 3 0 1 -1.5707963267948966
EDGE_SE2 0 1 1 0 1.5707963267948966 100 1 2 200 3 400
EDGE_SE2 1 2 1 0 1.5707963267948966 100 0 0 100 0 400
EDGE_SE2 2 3 1 0 1.5707963267948966 100 0 0 100 0 400
EDGE_SE2 3 0 1 0 1.5707963267948966 100 0 0 100 0 400
"""


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_g2o_2d_file_reads_with_poses_measurements_and_information_in_g2o_order(tmp_path):
    graph = read_pose_graph(write(tmp_path, "square.g2o", SQUARE_2D))
    assert graph.format == G2O_2D and graph.dim == 2 and graph.vertices_from_file
    assert graph.ids.tolist() == [0, 1, 2, 3]
    assert np.allclose(graph.poses[2][:2, 2], [1, 1])
    assert np.allclose(graph.measurements[0], se2_matrices([[1, 0, np.pi / 2]])[0])
    assert np.allclose(graph.information[0], [[100, 1, 2], [1, 200, 3], [2, 3, 400]])


def test_toro_information_order_is_converted_to_g2o_order_and_back(tmp_path):
    # TORO: I11 I12 I22 I33 I13 I23
    text = "VERTEX2 0 0 0 0\nVERTEX2 1 1 0 0\nEDGE2 0 1 1 0 0 100 1 200 400 2 3\n"
    graph = read_pose_graph(write(tmp_path, "a.graph", text))
    assert graph.format == TORO_2D
    assert np.allclose(graph.information[0], [[100, 1, 2], [1, 200, 3], [2, 3, 400]])
    write_pose_graph(tmp_path / "b.graph", graph)
    assert "EDGE2 0 1 1.0 0.0 0.0 100.0 1.0 200.0 400.0 2.0 3.0" in (tmp_path / "b.graph").read_text()


def test_writing_keeps_the_input_edges_verbatim_and_the_new_vertices(tmp_path):
    graph = read_pose_graph(write(tmp_path, "square.g2o", SQUARE_2D))
    moved = graph.poses.copy()
    moved[:, 0, 2] += 0.25
    write_pose_graph(tmp_path / "out.g2o", graph.with_poses(moved))
    again = read_pose_graph(tmp_path / "out.g2o")
    assert np.allclose(again.poses, moved, atol=1e-12)
    assert np.array_equal(again.edge_values, graph.edge_values)
    assert np.array_equal(again.information, graph.information)


def test_a_3d_graph_round_trips_with_quaternions_in_xyzw_order(tmp_path):
    q = np.array([0.1, -0.2, 0.3, 0.9])
    q /= np.linalg.norm(q)
    upper = " ".join(map(str, np.diag([1.0, 2, 3, 40, 50, 60])[np.triu_indices(6)]))
    text = (f"VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 1 2 3 {' '.join(map(str, q))}\n"
            f"EDGE_SE3:QUAT 0 1 1 2 3 {' '.join(map(str, q))} {upper}\n")
    graph = read_pose_graph(write(tmp_path, "a.g2o", text))
    assert graph.format == G2O_3D and graph.dim == 3
    assert np.allclose(graph.poses[1][:3, :3], quaternion_xyzw_to_matrices(q)[0])
    assert np.allclose(np.diag(graph.information[0]), [1, 2, 3, 40, 50, 60])
    write_pose_graph(tmp_path / "b.g2o", graph)
    again = read_pose_graph(tmp_path / "b.g2o")
    assert np.allclose(again.poses, graph.poses, atol=1e-12)
    assert np.allclose(matrices_to_quaternion_xyzw(again.poses[1:, :3, :3])[0], q)


def test_a_file_without_vertex_lines_starts_from_the_odometry_chain(tmp_path):
    edges = "\n".join(line for line in SQUARE_2D.splitlines() if line.startswith("EDGE"))
    graph = read_pose_graph(write(tmp_path, "edges_only.g2o", edges + "\n"))
    assert not graph.vertices_from_file
    # The chain 0-1-2-3 (consecutive ids) is composed, not the closing edge 3-0.
    assert np.allclose(graph.poses[:, :2, 2], [[0, 0], [1, 0], [1, 1], [0, 1]], atol=1e-12)


def test_the_odometry_chain_bridges_gaps_in_the_ids_with_loop_edges(tmp_path):
    text = ("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n"
            "EDGE_SE2 5 1 -2 0 0 1 0 0 1 0 1\n"  # vertex 5 hangs off vertex 1, measured from 5
            "EDGE_SE2 5 6 1 0 0 1 0 0 1 0 1\n")
    graph = read_pose_graph(write(tmp_path, "gap.g2o", text))
    assert np.allclose(graph.poses[:, :2, 2], [[0, 0], [1, 0], [3, 0], [4, 0]], atol=1e-12)


@pytest.mark.parametrize("text, message", [
    ("VERTEX_SE2 0 0 0\n", r"bad\.g2o:1: VERTEX_SE2 needs 4 values, got 3"),
    ("VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 x\n", r"bad\.g2o:2: EDGE_SE2: 'x' is not a number"),
    ("# comment\nVERTEX_XY 0 1 2\n", r"bad\.g2o:2: VERTEX_XY: landmark vertices are not supported"),
    ("FOO 1 2\n", r"bad\.g2o:1: unknown record 'FOO'"),
    ("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE2 1 2 1 0 0 1 0 1 1 0 0\n", r"bad\.g2o:2: EDGE2 in a g2o-2d file"),
    ("EDGE_SE2 0 1 1 0 0 1 0 0 -1 0 1\n", r"bad\.g2o:1: information matrix is not positive definite"),
    ("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 2 3 1 0 0 1 0 0 1 0 1\n", r"the graph is not connected: vertex 2"),
    ("VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n", r"bad\.g2o:2: edge names vertex 1, which has no vertex line"),
    ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 0 9 1 0 0 1 0 0 1 0 1\n"
     "EDGE_SE2 1 5 1 0 0 1 0 0 1 0 1\n", r"^\S*bad\.g2o:4: edge names vertex 9, which has no vertex line$"),
    ("".join(f"VERTEX_SE2 {i} {i} 0 0\n" for i in range(4)) + "FIX 0 2\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n"
     "EDGE_SE2 2 3 1 0 0 1 0 0 1 0 1\n",
     r"^\S*bad\.g2o: the graph is not connected: vertex 2 cannot be reached from vertex 0 \(2 of 4 vertices cut off\)$"),
    ("".join(f"VERTEX_SE2 {i} {i} 0 0\n" for i in range(3)) + "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n",
     r"^\S*bad\.g2o: the graph is not connected: vertex 2 cannot be reached from vertex 0 \(1 of 3 vertices cut off\)$"),
    ("VERTEX_SE2 0 0 0 0\n", r"bad\.g2o: no edges"),
    ("EDGE_SE2 1 1 1 0 0 1 0 0 1 0 1\n", r"bad\.g2o:1: edge from vertex 1 to itself"),
    ("EDGE_SE3:QUAT 0 1 0 0 0 0 0 0 2 " + " ".join(["1"] * 21) + "\n", r"bad\.g2o:1: quaternion has norm 2"),
    ("EDGE3 0 1 0 0 0 0 0 0\n", r"bad\.g2o:1: EDGE3: TORO 3D is not supported"),
])
def test_a_malformed_file_is_reported_with_file_and_line(tmp_path, text, message):
    with pytest.raises(DatasetError, match=message):
        read_pose_graph(write(tmp_path, "bad.g2o", text))


def test_a_missing_file_is_named(tmp_path):
    with pytest.raises(DatasetError, match=r"nothere\.g2o: no such pose-graph file"):
        read_pose_graph(tmp_path / "nothere.g2o")


def test_the_shared_benchmark_files_read_with_their_sizes(shared_data):
    sizes = {"intel": (1728, 2512, True), "CSAIL": (1045, 1172, False), "parking-garage": (1661, 6275, True)}
    for name, (n_vertices, n_edges, with_vertices) in sizes.items():
        graph = read_pose_graph(require_file(shared_data / "posegraphs" / f"{name}.g2o"))
        assert (len(graph.ids), len(graph.edges), graph.vertices_from_file) == (n_vertices, n_edges, with_vertices)
