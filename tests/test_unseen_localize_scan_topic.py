"""orchard-localize says which scans it localised with. Before, the topic the run picked (a
PointCloud2 sliced, or a LaserScan) was put into the summary under 'scans' and then overwritten by
the number of scans, so neither the printed table nor summary.json named it: on a bag with both
/points and /scan nothing said that /points was taken. Now `scan_source` names the topic and kind."""

import json

from tests.test_localize_cli import localize, room_run


def test_the_summary_names_the_scan_topic_it_used(tmp_path):
    bag, map_yaml, _ = room_run(tmp_path / "room", duration_s=4.0)
    result = localize(bag, "--map", map_yaml, "--initial-pose", "1.25,2.2,0.08", "-o", tmp_path / "out", "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    assert summary["scan_source"] == "/scan (LaserScan)" and summary["scans"] == 20
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["scan_source"] == "/scan (LaserScan)"
