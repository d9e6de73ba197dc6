"""orchard-info on a folder of CARMEN logs or pose graphs, or on a pose-graph file, says what it
holds and what to give instead of calling it a broken ROS 2 bag or 'not a bag'."""

import pytest

from datasets.errors import DatasetError
from datasets.info import describe


def test_a_folder_of_carmen_logs_names_them(tmp_path):
    for name in ("intel.clf.bz2", "fr079.log.gz", "notes.txt"):
        (tmp_path / name).write_bytes(b"")
    with pytest.raises(DatasetError) as err:
        describe(tmp_path)
    assert str(err.value) == (f"{tmp_path}: a folder of CARMEN logs (fr079.log.gz, intel.clf.bz2), not a bag: "
                              "give orchard-info one of them")


def test_a_pose_graph_file_is_sent_to_orchard_posegraph(tmp_path):
    path = tmp_path / "intel.g2o"
    path.write_text("VERTEX_SE2 0 0 0 0\n")
    with pytest.raises(DatasetError) as err:
        describe(path)
    assert str(err.value) == f"{path}: a pose graph, not a bag or log: orchard-posegraph reads it"


def test_a_folder_of_pose_graphs_names_them(tmp_path):
    for name in ("sphere2500.g2o", "intel.g2o", "w10000.toro", "README.md"):
        (tmp_path / name).write_text("")
    with pytest.raises(DatasetError) as err:
        describe(tmp_path)
    assert str(err.value) == (f"{tmp_path}: a folder of pose graphs (intel.g2o, sphere2500.g2o, w10000.toro), not a bag: "
                              "orchard-posegraph reads each of them")


def test_an_empty_folder_keeps_its_line(tmp_path):
    with pytest.raises(DatasetError, match=r"not a ROS 2 bag folder \(no metadata.yaml, .db3 or .mcap inside\)$"):
        describe(tmp_path)
