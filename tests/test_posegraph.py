"""Pose-graph optimisation: SE-Sync objective and weights, initialisations, the published optima,
outlier rejection, and the `orchard-posegraph` command."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import require_file
from datasets.g2o import G2O_3D, PoseGraph, quaternion_xyzw_to_matrices, read_pose_graph
from slam.cli import posegraph_app
from slam.posegraph import PoseGraphConfig, optimise_pose_graph
from slam.posegraph_outliers import add_wrong_loop_edges
from slam.rotation_init import chordal_rotations
from slam.sesync_objective import sesync_objective, sesync_weights

# SE-Sync (Rosen et al., IJRR 2019), Table 2: optimal values of the isotropic problem.
PUBLISHED_OPTIMA = {"intel": 52.35, "CSAIL": 31.70, "parking-garage": 1.263}


def random_rotations(rng, n):
    return quaternion_xyzw_to_matrices(rng.normal(size=(n, 4)))


def synthetic_3d_graph(rng, n=60, noise_rad=0.01, noise_m=0.02):
    """A helix of n poses with odometry and loop edges every 10 poses; (graph, true poses)."""
    k = np.arange(n)
    truth = np.tile(np.eye(4), (n, 1, 1))
    yaw = 2 * np.pi * k / 20
    truth[:, :3, 3] = np.column_stack([3 * np.cos(yaw), 3 * np.sin(yaw), 0.05 * k])
    truth[:, :3, :3] = random_rotations(rng, n)
    pairs = [(i, i + 1) for i in range(n - 1)] + [(i, i + 20) for i in range(0, n - 20, 3)]
    edges = np.array(pairs)
    rel = np.linalg.inv(truth[edges[:, 0]]) @ truth[edges[:, 1]]
    noisy = rel.copy()
    small = rng.normal(scale=noise_rad, size=(len(edges), 3))
    angle = np.linalg.norm(small, axis=1, keepdims=True)
    q = np.column_stack([small / angle * np.sin(angle / 2), np.cos(angle / 2)])
    noisy[:, :3, :3] = rel[:, :3, :3] @ quaternion_xyzw_to_matrices(q)
    noisy[:, :3, 3] += rng.normal(scale=noise_m, size=(len(edges), 3))
    information = np.repeat(np.diag([1 / noise_m**2] * 3 + [1 / noise_rad**2] * 3)[None], len(edges), axis=0)
    start = np.tile(np.eye(4), (n, 1, 1))
    start[0] = truth[0]
    graph = PoseGraph(G2O_3D, k, start, edges, noisy, information)
    return graph, truth


def test_sesync_weights_follow_its_g2o_reader():
    info_2d = np.diag([4.0, 1.0, 9.0])[None]
    kappa, tau = sesync_weights(info_2d)
    assert kappa[0] == pytest.approx(9.0) and tau[0] == pytest.approx(2 / (0.25 + 1.0))
    info_3d = np.diag([1.0, 2.0, 4.0, 10.0, 20.0, 40.0])[None]
    kappa, tau = sesync_weights(info_3d)
    assert tau[0] == pytest.approx(3 / 1.75) and kappa[0] == pytest.approx(3 / (2 * 0.175))


def test_the_objective_is_zero_at_the_truth_of_noise_free_measurements():
    graph, truth = synthetic_3d_graph(np.random.default_rng(0), noise_rad=1e-9, noise_m=1e-9)
    exact = graph.with_edges(graph.edges, np.linalg.inv(truth[graph.edges[:, 0]]) @ truth[graph.edges[:, 1]],
                             graph.information)
    assert sesync_objective(truth, exact.edge_indices, exact.measurements, np.eye(6)[None].repeat(len(exact.edges), 0)) < 1e-20


def test_the_chordal_relaxation_recovers_noise_free_rotations():
    rng = np.random.default_rng(1)
    R = random_rotations(rng, 30)
    R[0] = np.eye(3)
    edges = np.array([(i, j) for i in range(30) for j in range(i + 1, 30) if (j - i) in (1, 7)])
    R_meas = np.transpose(R[edges[:, 0]], (0, 2, 1)) @ R[edges[:, 1]]
    estimate = chordal_rotations(30, edges, R_meas, np.ones(len(edges)))
    assert np.abs(estimate - R).max() < 1e-9


@pytest.mark.parametrize("initialisation", ["chordal", "odometry", "shonan"])
def test_a_noisy_helix_is_recovered_within_its_noise_from_each_initialisation(initialisation):
    graph, truth = synthetic_3d_graph(np.random.default_rng(2))
    result = optimise_pose_graph(graph, PoseGraphConfig(initialisation=initialisation))
    error_m = np.linalg.norm(result.poses[:, :3, 3] - truth[:, :3, 3], axis=1)
    assert np.sqrt(np.mean(error_m**2)) < 0.1
    assert result.summary["sesync_objective"] < result.summary["sesync_objective_initial"] + 1e-9


def posegraph_file(shared_data, name):
    return require_file(shared_data / "posegraphs" / f"{name}.g2o")


@pytest.mark.parametrize("name", sorted(PUBLISHED_OPTIMA))
def test_the_isotropic_problem_reaches_the_published_sesync_optimum(shared_data, name):
    graph = read_pose_graph(posegraph_file(shared_data, name))
    for initialisation in ("chordal", "odometry"):
        result = optimise_pose_graph(graph, PoseGraphConfig(initialisation=initialisation, isotropic=True))
        assert result.summary["sesync_objective"] == pytest.approx(PUBLISHED_OPTIMA[name], rel=1e-3), initialisation


def test_the_full_information_optimum_of_csail_scores_higher_on_the_sesync_objective(shared_data):
    graph = read_pose_graph(posegraph_file(shared_data, "CSAIL"))
    result = optimise_pose_graph(graph, PoseGraphConfig(isotropic=False))
    assert result.summary["sesync_objective"] == pytest.approx(53.49, abs=0.05)


def test_shonan_averaging_certifies_the_intel_rotations(shared_data):
    graph = read_pose_graph(posegraph_file(shared_data, "intel"))
    result = optimise_pose_graph(graph, PoseGraphConfig(initialisation="shonan", isotropic=True))
    assert result.summary["shonan"]["certified"]
    assert result.summary["sesync_objective"] == pytest.approx(PUBLISHED_OPTIMA["intel"], rel=1e-3)


def test_ten_percent_wrong_loop_edges_on_intel_are_all_rejected_and_the_clean_optimum_returns(shared_data):
    graph = read_pose_graph(posegraph_file(shared_data, "intel"))
    clean = optimise_pose_graph(graph, PoseGraphConfig(isotropic=True))
    corrupted, wrong = add_wrong_loop_edges(graph, 0.10, seed=0)
    assert wrong.sum() == 251
    result = optimise_pose_graph(corrupted, PoseGraphConfig(isotropic=True, robust="gnc"))
    assert np.array_equal(~result.inliers, wrong)
    rmse_m = np.sqrt(np.mean(np.sum((result.poses[:, :2, 2] - clean.poses[:, :2, 2]) ** 2, axis=1)))
    assert rmse_m < 0.1
    # Without rejection the wrong edges wreck the map.
    plain = optimise_pose_graph(corrupted, PoseGraphConfig(isotropic=True, max_iterations=10))
    assert np.sqrt(np.mean(np.sum((plain.poses[:, :2, 2] - clean.poses[:, :2, 2]) ** 2, axis=1))) > 1.0


def test_wrong_loop_edges_in_a_3d_graph_are_rejected_by_gnc_and_dampened_by_cauchy():
    graph, truth = synthetic_3d_graph(np.random.default_rng(3))
    corrupted, wrong = add_wrong_loop_edges(graph, 0.1, seed=1)
    clean = optimise_pose_graph(graph, PoseGraphConfig())
    for robust in ("gnc", "gnc-gtsam"):
        result = optimise_pose_graph(corrupted, PoseGraphConfig(robust=robust))
        assert np.array_equal(~result.inliers, wrong), robust
        assert np.abs(result.poses[:, :3, 3] - clean.poses[:, :3, 3]).max() < 1e-6, robust
    cauchy = optimise_pose_graph(corrupted, PoseGraphConfig(robust="cauchy"))
    plain = optimise_pose_graph(corrupted, PoseGraphConfig())
    error = lambda P: np.sqrt(np.mean(np.sum((P[:, :3, 3] - truth[:, :3, 3]) ** 2, axis=1)))  # noqa: E731
    assert error(cauchy.poses) < 0.5 * error(plain.poses)


@pytest.mark.parametrize("initialisation", ["chordal", "odometry"])
def test_a_fix_vertex_stays_where_the_file_puts_it(tmp_path, initialisation):
    path = tmp_path / "fixed.graph"
    path.write_text("VERTEX2 0 0 0 0\nVERTEX2 1 1.1 0 0.2\nVERTEX2 2 2.2 0.1 0\nFIX 1\n"
                    "EDGE2 0 1 1 0 0 100 0 100 1000 0 0\nEDGE2 1 2 1 0 0 100 0 100 1000 0 0\n"
                    "EDGE2 0 2 2 0 0 100 0 100 1000 0 0\n")
    graph = read_pose_graph(path)
    result = optimise_pose_graph(graph, PoseGraphConfig(initialisation=initialisation))
    assert np.allclose(result.poses[1], graph.poses[1], atol=1e-6)
    assert result.summary["g2o_chi2"] < 1e-9


def test_bad_settings_are_rejected_with_a_message():
    with pytest.raises(ValueError, match="initialisation must be one of chordal, shonan, odometry, file"):
        PoseGraphConfig(initialisation="random")
    with pytest.raises(ValueError, match="robust must be one of"):
        PoseGraphConfig(robust="ransac")


def test_the_command_writes_the_results_folder(shared_data, tmp_path):
    source = posegraph_file(shared_data, "CSAIL")
    out = tmp_path / "out"
    run = CliRunner().invoke(posegraph_app, [str(source), "-o", str(out), "--isotropic", "--json"])
    assert run.exit_code == 0, run.output
    summary = json.loads(run.stdout)
    assert summary["sesync_objective"] == pytest.approx(PUBLISHED_OPTIMA["CSAIL"], rel=1e-3)
    assert sorted(p.name for p in out.iterdir()) == ["config.yaml", "optimized.g2o", "posegraph.png", "summary.json"]
    optimised = read_pose_graph(out / "optimized.g2o")
    original = read_pose_graph(source)
    assert optimised.vertices_from_file and np.array_equal(optimised.edge_values, original.edge_values)
    assert sesync_objective(optimised.poses, optimised.edge_indices, optimised.measurements,
                            optimised.information) == pytest.approx(summary["sesync_objective"], rel=1e-9)
    assert "isotropic: true" in (out / "config.yaml").read_text()


def test_the_command_reports_a_bad_file_in_one_line(tmp_path):
    bad = tmp_path / "bad.g2o"
    bad.write_text("EDGE_SE2 0 1 1 0\n")
    run = CliRunner().invoke(posegraph_app, [str(bad), "-o", str(tmp_path / "out")])
    assert run.exit_code == 1
    assert run.output.strip().splitlines() == [f"orchard-posegraph: error: {bad}:1: EDGE_SE2 needs 11 values, got 4"]


def test_the_command_rejects_an_unknown_initialisation(tmp_path):
    bad = tmp_path / "g.g2o"
    bad.write_text("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n")
    run = CliRunner().invoke(posegraph_app, [str(bad), "--init", "magic", "-o", str(tmp_path / "out")])
    assert run.exit_code == 1
    assert "initialisation must be one of chordal, shonan, odometry, file, got 'magic'" in run.output
