"""Settings written as YAML's .inf or .nan, or as numbers beyond a float, are refused by name.

Most checks compare (resolution_m > 0), which infinity passes: orchard-map with
`resolution_m: .inf` wrote a 5 x 5 map whose map.yaml read 'resolution: inf' and 'origin: [-inf,
-inf, 0.0]', exit 0; a 401-digit resolution ended in 'internal error (OverflowError: int too large
to convert to float)'.
"""

import pytest
from typer.testing import CliRunner

from datasets.config import load_config
from datasets.errors import ConfigError
from slam.map_pipeline import MapPipelineConfig


def _write(tmp_path, value):
    path = tmp_path / "config.yaml"
    path.write_text(f"mapping:\n  grid:\n    resolution_m: {value}\n")
    return path


@pytest.mark.parametrize("value, shown", [(".inf", "inf"), ("-.inf", "-inf"), (".nan", "nan"), ("1e999", "inf"),
                                          ("1" + "0" * 400, "an integer of 401 digits")])
def test_a_setting_that_is_not_a_finite_number_is_refused_by_name(tmp_path, value, shown):
    with pytest.raises(ConfigError) as err:
        load_config(MapPipelineConfig, _write(tmp_path, value))
    assert str(err.value) == f"setting 'mapping.grid.resolution_m' must be a finite number, got {shown}"


def test_finite_numbers_and_integers_still_read(tmp_path):
    assert load_config(MapPipelineConfig, _write(tmp_path, "1e-1")).mapping.grid.resolution_m == 0.1
    assert load_config(MapPipelineConfig, _write(tmp_path, "1")).mapping.grid.resolution_m == 1.0


def test_orchard_map_ends_with_the_line_before_any_work(tmp_path):
    from slam.cli import map_app

    result = CliRunner().invoke(map_app, [str(tmp_path / "no_bag"), "--config", str(_write(tmp_path, ".inf")),
                                          "-o", str(tmp_path / "out")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        "orchard-map: error: setting 'mapping.grid.resolution_m' must be a finite number, got inf")
    assert not (tmp_path / "out").exists()
