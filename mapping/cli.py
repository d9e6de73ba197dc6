"""`orchard-clean-map MAP.yaml -o OUT.yaml`: clean a saved map, write it with a before/after picture."""

from __future__ import annotations

from datasets.cli_start import quiet_interrupt_while_starting

quiet_interrupt_while_starting()  # before the heavy imports

from pathlib import Path
from typing import Optional

import typer

from datasets.cli_common import (
    ConfigOpt, DumpConfigOpt, JsonOpt, VersionOpt, dump_config_and_exit, guarded, make_app, print_summary,
    write_results,
)

clean_map_app = make_app("Clean a map_server map: speckle, blobs in orchard lanes (tree rows found), gaps, leaks, "
                         "operational boundary, keep-out zones.")


@clean_map_app.command()
@guarded("orchard-clean-map")
def clean(
    map_yaml: Path = typer.Argument(..., help="The map_server YAML of the map to clean."),
    output: Path = typer.Option(..., "-o", "--output", help="OUT.yaml; OUT.pgm, OUT.png and the tree rows "
                                "(OUT_rows.csv, OUT_rows.geojson) are written beside it."),
    trajectory: Optional[Path] = typer.Option(None, "--trajectory", help="TUM trajectory of the robot (map frame): "
                                              "the boundary and leak passes keep what it can reach."),
    polygons: Optional[Path] = typer.Option(None, "--polygons", help="Keep-out / keep-in zones (YAML or GeoJSON)."),
    config: Optional[Path] = ConfigOpt,
    dump_config: bool = DumpConfigOpt,
    json_out: bool = JsonOpt,
    version: bool = VersionOpt,
) -> None:
    import dataclasses

    from datasets.config import load_config
    from mapping.config import CleanupConfig

    cfg = load_config(CleanupConfig, config)
    if polygons is not None:
        cfg = dataclasses.replace(cfg, polygons_path=str(polygons))
    if dump_config:
        dump_config_and_exit(cfg)
    from mapping.clean_files import clean_map_file

    summary = clean_map_file(map_yaml, output, cfg, trajectory_path=trajectory)
    write_results(None, summary, as_json=json_out)
    if not json_out:
        print_summary(f"orchard-clean-map -> {output}", {**summary["passes"], "rounds": summary["rounds"],
                                                          "site": summary["site"], "tree rows": summary["rows"]["rows"]})


def clean_map_main() -> None:
    clean_map_app()
