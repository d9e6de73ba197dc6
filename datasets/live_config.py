"""Settings of the live transport, its endpoint rules and key expressions (no Zenoh import here)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from datasets.errors import DatasetError

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
KEY_STYLES = ("bridge", "rmw_zenoh")
_IP_ENDPOINT = re.compile(r"^(tcp|tls|udp|quic|ws)/(\[[0-9a-fA-F:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})([?#].*)?$")
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")


class TransportError(DatasetError):
    """The live transport cannot be set up as asked (endpoint, configuration, key)."""


@dataclass(frozen=True)
class LiveConfig:
    """Where the session listens and connects, and how topics map to keys.

    listen / connect : Zenoh endpoints such as tcp/127.0.0.1:7447 (listen defaults to that one
    when neither is given, here or in the configuration file).  zenoh_config : JSON5 file.
    namespace : prefix of every key ("" none).  key_style : bridge or rmw_zenoh.
    domain_id : ROS_DOMAIN_ID of the rmw_zenoh keys.  distro : humble or jazzy (type hashes).
    """

    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    zenoh_config: Path | None = None
    namespace: str = ""
    key_style: str = "bridge"
    domain_id: int = 0
    distro: str = "humble"

    def __post_init__(self):
        object.__setattr__(self, "listen", tuple(self.listen))
        object.__setattr__(self, "connect", tuple(self.connect))
        for endpoint in self.listen + self.connect:
            check_endpoint(endpoint)
        if self.key_style not in KEY_STYLES:
            raise TransportError(f"key style must be one of {', '.join(KEY_STYLES)}, got '{self.key_style}'")
        if self.namespace and not _NAME.match(self.namespace.strip("/")):
            raise TransportError(f"namespace '{self.namespace}' is not a ROS name (letters, digits, '_', '/')")
        if not 0 <= self.domain_id <= 232:
            raise TransportError(f"ROS domain id must be in 0..232, got {self.domain_id}")


def check_endpoint(endpoint: str) -> str:
    """An endpoint with an explicit address and port (tcp/127.0.0.1:7447), or TransportError."""
    match = _IP_ENDPOINT.match(endpoint)
    if match is None:
        meant = _meant_endpoint(endpoint)
        hint = f": did you mean {meant}?" if meant else " (e.g. tcp/127.0.0.1:7447)"
        raise TransportError(f"endpoint '{endpoint}' is not <protocol>/<address>:<port>{hint}")
    if not 0 <= int(match.group(3)) <= 65535:
        raise TransportError(f"endpoint '{endpoint}': port {match.group(3)} is out of range")
    if int(match.group(3)) == 0:  # the system would pick a port that no other process is told
        raise TransportError(f"endpoint '{endpoint}': port 0 is not a port another process can reach; give its number (e.g. 7447)")
    return endpoint


def _meant_endpoint(endpoint: str) -> str | None:
    """The endpoint a common slip stands for: spaces around it, a URL's '://', no protocol (tcp)."""
    text = endpoint.strip()
    url = re.fullmatch(r"(tcp|tls|udp|quic|ws)://(.*)", text)
    for guess in (text, f"{url[1]}/{url[2]}" if url else None, f"tcp/{text}"):
        if guess and guess != endpoint and _IP_ENDPOINT.match(guess):
            return guess
    return None


def endpoint_host_port(endpoint: str) -> tuple[str, int]:
    """The address (brackets of an IPv6 one removed) and port of a checked endpoint."""
    match = _IP_ENDPOINT.match(check_endpoint(endpoint))
    return match.group(2).strip("[]"), int(match.group(3))


# --- key expressions ----------------------------------------------------------------------------

def key_expr(topic: str, msgtype: str, cfg: LiveConfig) -> str:
    """The Zenoh key of a ROS topic carrying `msgtype` ('pkg/msg/Name')."""
    name = topic.strip("/")
    if not _NAME.match(name):
        raise TransportError(f"topic '{topic}' is not a ROS name (letters, digits, '_', '/')")
    namespace = cfg.namespace.strip("/")
    full = f"{namespace}/{name}" if namespace else name
    if cfg.key_style == "bridge":
        return full
    pkg, _, type_name = msgtype.partition("/msg/")
    from datasets.live_codec import type_hash  # rosbags' typestore: not on the way to --help or a refusal

    digest = type_hash(msgtype, cfg.distro)
    return f"{cfg.domain_id}/{full}/{pkg}::msg::dds_::{type_name}_/{digest}"
