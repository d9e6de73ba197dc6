"""orchard-map of a recording too short to clear any cell: the Ouster OS-1-128 capture (3 sweeps,
2 mapped). A cell reads free after several scans' misses, so its map has obstacles and unknown
cells only. Every cleanup pass keeps, removes or fills around free cells: without any, the
unknown pockets enclosed by obstacles were filled as occupied (9539 cells) and 6706 occupied
cells removed as speckle, silently (exit 0). Now map_clean is the map as built, with a warning;
orchard-clean-map refuses such a map in the same way."""

import json

import numpy as np
from typer.testing import CliRunner

from conftest import require_file
from slam.cli import map_app


def test_a_map_without_free_cells_is_left_uncleaned_and_said_so(shared_data, tmp_path):
    from datasets.map_io import load_map

    bag = require_file(shared_data / "ouster" / "OS-1-128_lb_n3_converted.bag")
    out = tmp_path / "out"
    result = CliRunner().invoke(map_app, [str(bag), "-o", str(out), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    line = ("the map has no free cell: its 2 scans crossed no cell often enough to clear it (a cell reads free below "
            "probability 0.35, after several scans' misses); map_clean.yaml is the map as built: map a longer recording")
    assert line in summary["warnings"]
    assert f"orchard-map: warning: {line}" in result.stderr
    built, cleaned = load_map(out / "map.yaml"), load_map(out / "map_clean.yaml")
    assert not (built.data == 0).any()
    np.testing.assert_array_equal(cleaned.data, built.data)
    assert summary["site"] == "not cleaned: no free cell" and summary["free_cells"] == 0
    assert summary["occupied_cells"] == int((built.data == 100).sum())
    assert set(summary["cleanup"].values()) == {0}
