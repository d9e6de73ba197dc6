"""Pose-graph files: g2o 2D (`VERTEX_SE2`/`EDGE_SE2`), g2o 3D (`VERTEX_SE3:QUAT`/`EDGE_SE3:QUAT`)
and TORO 2D (`VERTEX2`/`EDGE2`).

Conventions, as the formats define them:

- A vertex is the pose `T_world_vertex`; an edge `i j` measures `T_i_j = T_world_i^-1 T_world_j`.
- g2o 2D information is the upper triangle of the 3x3 matrix over (x, y, theta) row by row:
  `I11 I12 I13 I22 I23 I33`; TORO 2D writes `I11 I12 I22 I33 I13 I23` (theta last).
- g2o 3D: translation `x y z`, quaternion `qx qy qz qw`, then the upper triangle of the 6x6
  information over (x, y, z, rx, ry, rz) row by row (21 numbers).
- `FIX id` holds a vertex in place. `#` starts a comment.

Files without vertex lines (CSAIL, manhattan as published) get their poses from the odometry
chain: edges composed outward from the first vertex along a spanning tree that prefers edges
between consecutive ids. A malformed file raises `DatasetError` naming the file and line; so
does a graph in parts (no gauge in common: every initialisation would be singular).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from datasets.atomic_write import written_atomically
from datasets.errors import DatasetError

G2O_2D, G2O_3D, TORO_2D = "g2o-2d", "g2o-3d", "toro-2d"
# tag -> (format, kind, number of values after the tag)
_TAGS = {
    "VERTEX_SE2": (G2O_2D, "vertex", 4),
    "EDGE_SE2": (G2O_2D, "edge", 11),
    "VERTEX_SE3:QUAT": (G2O_3D, "vertex", 8),
    "EDGE_SE3:QUAT": (G2O_3D, "edge", 30),
    "VERTEX2": (TORO_2D, "vertex", 4),
    "EDGE2": (TORO_2D, "edge", 11),
}
_UNSUPPORTED = {
    "VERTEX3": "TORO 3D is not supported (convert it to g2o EDGE_SE3:QUAT)",
    "EDGE3": "TORO 3D is not supported (convert it to g2o EDGE_SE3:QUAT)",
    "VERTEX_XY": "landmark vertices are not supported (pose graphs only)",
    "EDGE_SE2_XY": "landmark edges are not supported (pose graphs only)",
    "VERTEX_TRACKXYZ": "landmark vertices are not supported (pose graphs only)",
    "EDGE_SE3_TRACKXYZ": "landmark edges are not supported (pose graphs only)",
}
CARMEN_TAGS = ("PARAM", "ODOM", "FLASER", "RLASER", "ROBOTLASER1", "ROBOTLASER2", "RAWLASER1", "RAWLASER2")
MAX_INFORMATION = 1e200  # a standard deviation of 1e-100: every real graph is far below
_TORO_TO_G2O_2D = [0, 1, 4, 2, 5, 3]  # TORO's I11 I12 I22 I33 I13 I23 -> g2o's I11 I12 I13 I22 I23 I33


@dataclass(frozen=True)
class PoseGraph:
    """A pose graph as read from a file.

    format : G2O_2D, G2O_3D or TORO_2D (writing uses the same).
    ids : (N,) int vertex ids, ascending.
    poses : (N, d+1, d+1) T_world_vertex, d = 2 or 3 (from the file, or the odometry chain).
    edges : (M, 2) int vertex ids (i, j) of each edge, in file order.
    measurements : (M, d+1, d+1) measured T_i_j.
    information : (M, k, k) symmetric information, k = 3 over (x, y, theta) or k = 6 over
        (x, y, z, rx, ry, rz), in the g2o order whatever the file format.
    fixed_ids : ids named on FIX lines.
    vertices_from_file : False when the file had no vertex lines.
    edge_values : (M, K) the numbers of each edge line after the two ids, as read (written back
        verbatim, so an edge survives a read/write cycle bit for bit); None for built graphs.
    """

    format: str
    ids: np.ndarray
    poses: np.ndarray
    edges: np.ndarray
    measurements: np.ndarray
    information: np.ndarray
    fixed_ids: tuple = ()
    vertices_from_file: bool = True
    edge_values: np.ndarray | None = None

    @property
    def dim(self) -> int:
        return self.poses.shape[1] - 1

    @property
    def edge_indices(self) -> np.ndarray:
        """(M, 2) positions of each edge's vertices in `ids` / `poses`."""
        return np.searchsorted(self.ids, self.edges)

    def with_poses(self, poses: np.ndarray) -> "PoseGraph":
        return replace(self, poses=np.asarray(poses, dtype=float))

    def with_edges(self, edges: np.ndarray, measurements: np.ndarray, information: np.ndarray) -> "PoseGraph":
        return replace(self, edges=np.asarray(edges, dtype=np.int64),
                       measurements=np.asarray(measurements, dtype=float),
                       information=np.asarray(information, dtype=float), edge_values=None)


# ---------------------------------------------------------------------------------------------
# Small SE(2)/SE(3) helpers (vectorised over the leading axis).


def se2_matrices(xytheta: np.ndarray) -> np.ndarray:
    """(N, 3) x, y, theta -> (N, 3, 3) homogeneous transforms."""
    xytheta = np.asarray(xytheta, dtype=float).reshape(-1, 3)
    c, s = np.cos(xytheta[:, 2]), np.sin(xytheta[:, 2])
    out = np.zeros((len(xytheta), 3, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1] = c, -s, s, c
    out[:, :2, 2] = xytheta[:, :2]
    out[:, 2, 2] = 1.0
    return out


def quaternion_xyzw_to_matrices(q_xyzw: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions qx qy qz qw (normalised here) -> (N, 3, 3) rotation matrices."""
    q = np.asarray(q_xyzw, dtype=float).reshape(-1, 4)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=1)


def matrices_to_quaternion_xyzw(R: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices -> (N, 4) quaternions qx qy qz qw with qw >= 0."""
    R = np.asarray(R, dtype=float).reshape(-1, 3, 3)
    # Shepperd: build from the largest of the four diagonal combinations for accuracy.
    trace = np.trace(R, axis1=1, axis2=2)
    cand = np.stack([trace, R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1)
    pick = np.argmax(cand, axis=1)
    q = np.empty((len(R), 4))
    for k in range(4):
        m = pick == k
        if not np.any(m):
            continue
        r = R[m]
        if k == 0:
            s = 2.0 * np.sqrt(1.0 + trace[m])
            q[m] = np.stack([(r[:, 2, 1] - r[:, 1, 2]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s,
                             (r[:, 1, 0] - r[:, 0, 1]) / s, 0.25 * s], axis=1)
        else:
            i = k - 1
            j, l = (i + 1) % 3, (i + 2) % 3
            s = 2.0 * np.sqrt(1.0 + r[:, i, i] - r[:, j, j] - r[:, l, l])
            qq = np.empty((len(r), 4))
            qq[:, i] = 0.25 * s
            qq[:, j] = (r[:, j, i] + r[:, i, j]) / s
            qq[:, l] = (r[:, l, i] + r[:, i, l]) / s
            qq[:, 3] = (r[:, l, j] - r[:, j, l]) / s
            q[m] = qq
    q *= np.where(q[:, 3:4] < 0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _upper_to_symmetric(upper: np.ndarray, k: int) -> np.ndarray:
    """(M, k(k+1)/2) row-wise upper triangles -> (M, k, k) symmetric matrices."""
    rows, cols = np.triu_indices(k)
    out = np.zeros((len(upper), k, k))
    out[:, rows, cols] = upper
    out[:, cols, rows] = upper
    return out


# ---------------------------------------------------------------------------------------------
# Reading


def read_pose_graph(path) -> PoseGraph:
    """Read a g2o (2D or 3D) or TORO 2D file; see the module docstring for the conventions."""
    path = Path(path)
    if path.is_dir():
        raise DatasetError(f"{path}: a folder, not a pose-graph file (g2o or TORO text)")
    if not path.is_file():
        raise DatasetError(f"{path}: no such pose-graph file")
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise DatasetError(f"{path}: not a text file (g2o/TORO pose graphs are text)") from None
    fmt = None
    rows: dict[str, list] = {"vertex": [], "edge": []}
    line_of: dict[str, list] = {"vertex": [], "edge": []}
    id_rows: dict[str, list] = {"vertex": [], "edge": []}  # as integers: a float holds ids up to 2^53 only
    fixed = []
    for number, line in enumerate(text.splitlines(), start=1):
        tokens = line.split("#", 1)[0].split()
        if not tokens:
            continue
        tag = tokens[0]
        where = f"{path}:{number}"
        if tag == "FIX":
            try:
                fixed.extend(int(t) for t in tokens[1:])
            except ValueError:
                raise DatasetError(f"{where}: FIX expects vertex ids, got {' '.join(tokens[1:])!r}") from None
            continue
        if tag in _UNSUPPORTED:
            raise DatasetError(f"{where}: {tag}: {_UNSUPPORTED[tag]}")
        if tag in CARMEN_TAGS:
            raise DatasetError(f"{where}: {tag}: a CARMEN log, not a pose graph: orchard-map maps it")
        if tag not in _TAGS:
            raise DatasetError(f"{where}: unknown record {tag!r} (expected one of {', '.join(_TAGS)}, FIX)")
        tag_format, kind, count = _TAGS[tag]
        if fmt is None:
            fmt = tag_format
        elif tag_format != fmt:
            raise DatasetError(f"{where}: {tag} in a {fmt} file (one format per file)")
        if len(tokens) - 1 != count:
            raise DatasetError(f"{where}: {tag} needs {count} values, got {len(tokens) - 1}")
        try:
            values = [float(t) for t in tokens[1:]]
        except ValueError:
            bad = next(t for t in tokens[1:] if not _is_number(t))
            raise DatasetError(f"{where}: {tag}: {bad!r} is not a number") from None
        n_ids = 1 if kind == "vertex" else 2
        ids = [_vertex_id(t, where, tag) for t in tokens[1:1 + n_ids]]
        if not np.all(np.isfinite(values)):
            raise DatasetError(f"{where}: {tag}: values must be finite")
        rows[kind].append(values)
        id_rows[kind].append(ids)
        line_of[kind].append(number)
    if not rows["edge"]:
        raise DatasetError(f"{path}: no edges (EDGE_SE2, EDGE_SE3:QUAT or EDGE2 lines)")
    return _assemble(path, fmt, rows, line_of, fixed, id_rows)


def _vertex_id(token: str, where: str, tag: str) -> int:
    """A vertex id as written (`7`, or a whole float such as `7.0`), within int64."""
    try:
        value = int(token)
    except ValueError:
        number = float(token)
        if not (np.isfinite(number) and number == int(number)):
            raise DatasetError(f"{where}: {tag}: vertex ids must be non-negative integers") from None
        value = int(number)
    if value < 0:
        raise DatasetError(f"{where}: {tag}: vertex ids must be non-negative integers")
    if value > np.iinfo(np.int64).max:
        raise DatasetError(f"{where}: {tag}: vertex id {token} is beyond 2^63 - 1")
    return value


def _is_number(token: str) -> bool:
    try:
        float(token)
        return True
    except ValueError:
        return False


def _assemble(path: Path, fmt: str, rows: dict, line_of: dict, fixed: list, id_rows: dict) -> PoseGraph:
    edge_rows = np.asarray(rows["edge"], dtype=float)
    edges = np.asarray(id_rows["edge"], dtype=np.int64)
    self_loops = np.flatnonzero(edges[:, 0] == edges[:, 1])
    if len(self_loops):
        raise DatasetError(f"{path}:{line_of['edge'][self_loops[0]]}: edge from vertex {edges[self_loops[0], 0]} to itself")
    if fmt == G2O_3D:
        t = edge_rows[:, 2:5]
        q = edge_rows[:, 5:9]
        _check_quaternions(path, q, line_of["edge"])
        measurements = np.tile(np.eye(4), (len(edges), 1, 1))
        measurements[:, :3, :3] = quaternion_xyzw_to_matrices(q)
        measurements[:, :3, 3] = t
        information = _upper_to_symmetric(edge_rows[:, 9:], 6)
    else:
        measurements = se2_matrices(edge_rows[:, 2:5])
        upper = edge_rows[:, 5:]
        if fmt == TORO_2D:
            upper = upper[:, _TORO_TO_G2O_2D]
        information = _upper_to_symmetric(upper, 3)
    _check_information(path, information, line_of["edge"])

    edge_ids = np.unique(edges)
    if rows["vertex"]:
        vertex_rows = np.asarray(rows["vertex"], dtype=float)
        ids = np.asarray(id_rows["vertex"], dtype=np.int64)[:, 0]
        order = np.argsort(ids, kind="stable")
        ids, vertex_rows = ids[order], vertex_rows[order]
        lines = np.asarray(line_of["vertex"])[order]
        dup = np.flatnonzero(np.diff(ids) == 0)
        if len(dup):
            raise DatasetError(f"{path}:{lines[dup[0] + 1]}: vertex {ids[dup[0]]} defined twice")
        missing = np.setdiff1d(edge_ids, ids)
        if len(missing):
            k = int(np.flatnonzero(np.isin(edges, missing).any(axis=1))[0])
            absent = edges[k][np.isin(edges[k], missing)][0]  # the id that this line names
            raise DatasetError(f"{path}:{line_of['edge'][k]}: edge names vertex {absent}, which has no vertex line")
        if fmt == G2O_3D:
            _check_quaternions(path, vertex_rows[:, 4:8], lines)
            poses = np.tile(np.eye(4), (len(ids), 1, 1))
            poses[:, :3, :3] = quaternion_xyzw_to_matrices(vertex_rows[:, 4:8])
            poses[:, :3, 3] = vertex_rows[:, 1:4]
        else:
            poses = se2_matrices(vertex_rows[:, 1:4])
        graph = PoseGraph(fmt, ids, poses, edges, measurements, information, tuple(fixed), True, edge_rows[:, 2:])
    else:
        ids = edge_ids
        eye = np.tile(np.eye(measurements.shape[1]), (len(ids), 1, 1))
        graph = PoseGraph(fmt, ids, eye, edges, measurements, information, tuple(fixed), False, edge_rows[:, 2:])
        graph = graph.with_poses(odometry_chain_poses(graph, path))
    unknown_fixed = sorted(set(fixed) - set(ids.tolist()))
    if unknown_fixed:
        raise DatasetError(f"{path}: FIX names vertex {unknown_fixed[0]}, which is not in the graph")
    _check_connected(path, graph)
    return graph


def _check_connected(path: Path, graph: PoseGraph) -> None:
    """Every vertex must be joined by edges to the first one: a part that is not has no gauge in
    common with it (the initialisations and the optimiser's system are singular)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(graph.ids)
    idx = graph.edge_indices
    _, component = connected_components(coo_matrix((np.ones(len(idx)), (idx[:, 0], idx[:, 1])), shape=(n, n)),
                                        directed=False)
    cut_off = np.flatnonzero(component != component[0])
    if len(cut_off):
        raise DatasetError(f"{path}: the graph is not connected: vertex {graph.ids[cut_off[0]]} cannot be reached "
                           f"from vertex {graph.ids[0]} ({len(cut_off)} of {n} vertices cut off)")


def _check_quaternions(path: Path, q: np.ndarray, lines) -> None:
    norms = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(np.abs(norms - 1.0) > 1e-3)
    if len(bad):
        raise DatasetError(f"{path}:{lines[bad[0]]}: quaternion has norm {norms[bad[0]]:.6g}, expected 1")


def _check_information(path: Path, information: np.ndarray, lines) -> None:
    # Bounded: the optimiser sums information over a vertex's edges, and near the float range
    # those sums overflow (1e308 chains came out with vertices moved).
    largest = np.abs(information).max(axis=(1, 2))
    huge = np.flatnonzero(largest > MAX_INFORMATION)
    if len(huge):
        raise DatasetError(f"{path}:{lines[huge[0]]}: information entry {largest[huge[0]]:.3g} is beyond "
                           f"{MAX_INFORMATION:.0e}: the optimiser's sums would overflow; scale the file's information "
                           f"down (a common factor leaves the optimum where it is)")
    # Positive definite, as every Gaussian information matrix is.
    smallest = np.linalg.eigvalsh(information)[:, 0]
    bad = np.flatnonzero(~(smallest > 1e-12 * np.maximum(largest, 1e-300)))
    if len(bad):
        raise DatasetError(f"{path}:{lines[bad[0]]}: information matrix is not positive definite "
                           f"(smallest eigenvalue {smallest[bad[0]]:.3g})")


# ---------------------------------------------------------------------------------------------
# Odometry chain


def odometry_chain_poses(graph: PoseGraph, path=None) -> np.ndarray:
    """(N, d+1, d+1) poses composed from the edges along a spanning tree rooted at the first id.

    Edges between consecutive ids (the odometry) are preferred; other edges bridge gaps only.
    The root keeps its pose in `graph.poses`. Raises DatasetError when the graph is not connected.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order, minimum_spanning_tree

    n = len(graph.ids)
    idx = graph.edge_indices
    odometry = np.abs(graph.edges[:, 1] - graph.edges[:, 0]) == 1
    weight = np.where(odometry, 1.0, 2.0)
    # One entry per vertex pair: the cheapest edge (odometry first, then file order).
    order = np.lexsort((np.arange(len(idx)), weight))
    pairs = np.sort(idx[order], axis=1)
    _, first = np.unique(pairs[:, 0] * n + pairs[:, 1], return_index=True)
    chosen = order[first]
    a, b = idx[chosen, 0], idx[chosen, 1]
    adjacency = coo_matrix((weight[chosen], (a, b)), shape=(n, n)).tocsr()
    tree = minimum_spanning_tree(adjacency + adjacency.T)
    tree = tree + tree.T
    visit, parent = breadth_first_order(tree, 0, directed=False, return_predecessors=True)
    if len(visit) < n:
        lonely = graph.ids[np.setdiff1d(np.arange(n), visit)[0]]
        where = f"{path}: " if path is not None else ""
        raise DatasetError(f"{where}the graph is not connected: vertex {lonely} cannot be reached from vertex {graph.ids[0]}")
    # Measurement of each tree link, oriented parent -> child.
    lookup = {}
    for k, (i, j) in zip(chosen.tolist(), zip(a.tolist(), b.tolist())):
        lookup[(i, j)] = graph.measurements[k]
        lookup[(j, i)] = None
    poses = graph.poses.copy()
    inverse_cache = {}
    for child in visit[1:].tolist():  # sequential by nature: each pose builds on its parent
        p = int(parent[child])
        T = lookup.get((p, child))
        if T is None:
            key = (child, p)
            if key not in inverse_cache:
                inverse_cache[key] = np.linalg.inv(lookup[key])
            T = inverse_cache[key]
        poses[child] = poses[p] @ T
    return poses


# ---------------------------------------------------------------------------------------------
# Writing


def write_pose_graph(path, graph: PoseGraph) -> None:
    """Write `graph` in its own format: vertex lines (all vertices), FIX lines, then the edges."""
    path = Path(path)
    lines = []
    ids = graph.ids
    if graph.format == G2O_3D:
        q = matrices_to_quaternion_xyzw(graph.poses[:, :3, :3])
        t = graph.poses[:, :3, 3]
        for k in range(len(ids)):
            lines.append("VERTEX_SE3:QUAT " + _join([ids[k]], t[k], q[k]))
    else:
        tag = "VERTEX_SE2" if graph.format == G2O_2D else "VERTEX2"
        theta = np.arctan2(graph.poses[:, 1, 0], graph.poses[:, 0, 0])
        xy = graph.poses[:, :2, 2]
        for k in range(len(ids)):
            lines.append(f"{tag} " + _join([ids[k]], xy[k], [theta[k]]))
    if graph.fixed_ids:
        lines.append("FIX " + " ".join(str(int(i)) for i in graph.fixed_ids))
    lines.extend(format_edges(graph))
    with written_atomically(path) as tmp:  # whole or not at all; a full disk names the file
        tmp.write_text("\n".join(lines) + "\n")


def format_edges(graph: PoseGraph) -> list[str]:
    """The edge lines of `graph` in its format (numbers written to round-trip exactly)."""
    out = []
    M = graph.measurements
    tag = {G2O_2D: "EDGE_SE2", G2O_3D: "EDGE_SE3:QUAT", TORO_2D: "EDGE2"}[graph.format]
    if graph.edge_values is not None:
        return [f"{tag} " + _join(graph.edges[k], graph.edge_values[k]) for k in range(len(M))]
    if graph.format == G2O_3D:
        rows, cols = np.triu_indices(6)
        upper = graph.information[:, rows, cols]
        q = matrices_to_quaternion_xyzw(M[:, :3, :3])
        for k in range(len(M)):
            out.append(f"{tag} " + _join(graph.edges[k], M[k, :3, 3], q[k], upper[k]))
    else:
        rows, cols = np.triu_indices(3)
        upper = graph.information[:, rows, cols]
        if graph.format == TORO_2D:
            upper = upper[:, np.argsort(_TORO_TO_G2O_2D)]
        theta = np.arctan2(M[:, 1, 0], M[:, 0, 0])
        for k in range(len(M)):
            out.append(f"{tag} " + _join(graph.edges[k], M[k, :2, 2], [theta[k]], upper[k]))
    return out


def _join(ids, *arrays) -> str:
    parts = [str(int(i)) for i in ids]
    for a in arrays:
        parts.extend(repr(float(v)) for v in np.asarray(a, dtype=float).ravel())
    return " ".join(parts)
