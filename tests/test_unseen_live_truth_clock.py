"""orchard-localize --live --ground-truth FILE whose poses lie on another clock than the scans. Offline
such a file is refused before the filter runs (test_unseen_localize_truth_clock); live the scans'
times are known only at the end. Before, the run ended with 'matched: 0', no error figures and no
word why (the 15 s orchard-rows bag, seed 23, replayed at 4x against its ground truth 1000 s late).
Now the node says so as it stops, with both time spans."""

import numpy as np

from datasets.map_io import save_map
from datasets.records import Trajectory
from datasets.trajectory_io import read_tum, write_tum
from slam.localize_outputs import se2_matrices
from test_replay import T0, localize_replayed, write_bag
from test_unseen_live_start import open_grid


def test_a_ground_truth_on_another_clock_is_named_when_the_live_run_stops(tmp_path):
    bag = write_bag(tmp_path / "bag", seconds=2.0)
    save_map(open_grid(), tmp_path / "map.yaml")
    stamps = T0 + 1000 * 10**9 + np.arange(0, 3 * 10**9, 10**7)  # 1000 s after the bag
    write_tum(tmp_path / "truth.tum", Trajectory(stamps, se2_matrices(np.zeros((len(stamps), 3))), "map", "base_link"))
    summary, lines = localize_replayed(bag, tmp_path / "map.yaml", tmp_path / "out", "--initial-pose", "0,0,0",
                                       "--ground-truth", str(tmp_path / "truth.tum"))
    assert summary["matched"] == 0 and summary["scans"] >= 10, lines
    posed = read_tum(tmp_path / "out" / "trajectory.tum").stamps_ns  # the scans that came (the first may not)
    assert len(posed) == summary["scans"] and posed[-1] == T0 + 1_900_000_000
    assert (f"orchard-localize: no scan was scored: none of the {len(posed)} scans ({posed[0] * 1e-9:.3f}-1700000001.900 s) "
            f"has a pose of the ground truth {tmp_path / 'truth.tum'} (1700001000.000-1700001002.990 s) near it: another "
            "clock?") in lines
