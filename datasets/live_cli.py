"""Command-line options of the live commands (`--listen`, `--connect`, `--zenoh-config`...).

Kept apart from datasets.live so that `--help` never loads Zenoh.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

ListenOpt = typer.Option(None, "--listen", help="Zenoh endpoint to listen on (repeatable; default tcp/127.0.0.1:7447 "
                                              "unless --connect is given).")
ConnectOpt = typer.Option(None, "--connect", help="Zenoh endpoint to connect to, e.g. a router or bridge (repeatable).")
ZenohConfigOpt = typer.Option(None, "--zenoh-config", help="Zenoh JSON5 configuration (TLS, user/password); "
                                                          "peer mode, no scouting and the endpoints above still apply.")
NamespaceOpt = typer.Option("", "--namespace", help="Prefix of every topic key (e.g. robot1).")
KeyStyleOpt = typer.Option("bridge", "--key-style", help="bridge (zenoh-bridge-ros2dds keys) or rmw_zenoh.")
DomainOpt = typer.Option(0, "--domain-id", help="ROS_DOMAIN_ID of rmw_zenoh keys.")


def live_config(listen: Optional[list[str]], connect: Optional[list[str]], zenoh_config: Optional[Path] = None,
                namespace: str = "", key_style: str = "bridge", domain_id: int = 0):
    """The LiveConfig of the options above."""
    from datasets.live_config import LiveConfig

    if zenoh_config is not None and not Path(zenoh_config).is_file():
        from datasets.errors import ConfigError

        raise ConfigError(f"{zenoh_config}: no such Zenoh configuration file")
    return LiveConfig(tuple(listen or ()), tuple(connect or ()), zenoh_config, namespace, key_style, domain_id)


def refuse_without_live(listen: Optional[list[str]], connect: Optional[list[str]], zenoh_config: Optional[Path],
                        namespace: str, key_style: str, domain_id: int, without: str, others: tuple[str, ...] = ()) -> None:
    """The live options above (and `others`, names of options given) given to a run without --live,
    refused: they would be ignored without a word. without : what the run does instead."""
    from datasets.errors import ConfigError

    given = [name for name, value, default in (
        ("--listen", listen, None), ("--connect", connect, None), ("--zenoh-config", zenoh_config, None),
        ("--namespace", namespace, ""), ("--key-style", key_style, "bridge"), ("--domain-id", domain_id, 0))
        if value not in (default, [], ())] + list(others)
    if given:
        raise ConfigError(f"{', '.join(given)} {'go' if len(given) > 1 else 'goes'} with --live only: without it {without}")
