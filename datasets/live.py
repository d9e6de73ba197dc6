"""The live wire: a Zenoh session, key expressions and CDR payloads (the one module importing zenoh).

    cfg = LiveConfig(connect=("tcp/127.0.0.1:7447",))
    with LiveSession(cfg) as session:
        stats = session.subscribe("odom", ODOMETRY, lambda record, arrival_ns: ...)  # records, decoded
        pub = session.publisher("amcl_pose", POSE_COV_STAMPED)
        pub.put(message)                 # a rosbags message;  pub.put_bytes(cdr) for bytes as they are

The session is a Zenoh peer with multicast and gossip scouting off: it talks only to the endpoints
named (by default it listens on tcp/127.0.0.1:7447; with `connect` and no `listen` it listens
nowhere). `zenoh_config` names a Zenoh configuration file (JSON5) passed through for TLS or
user/password authentication; the mode, scouting and endpoint rules above still apply on top of it.

Key expressions, by default as zenoh-bridge-ros2dds maps ROS 2 topics: the topic name without its
leading slash, under an optional namespace (`robot1/scan`). `key_style="rmw_zenoh"` uses the
rmw_zenoh layout `<domain>/<topic>/<pkg>::msg::dds_::<Type>_/<RIHS01 hash>` with the hash from
rosbags' typestore (see README: what was and was not verified against ROS 2).
"""

from __future__ import annotations

import json
import re
import socket
import threading
import time
from pathlib import Path
from typing import Any, Callable

import zenoh

from datasets.live_buffer import RateLimitedLog, TopicStats, log
from datasets.live_codec import MalformedMessageError, decode, encode, message_to_record
from datasets.live_config import DEFAULT_LISTEN, LiveConfig, TransportError, check_endpoint, endpoint_host_port, key_expr

__all__ = ["DEFAULT_LISTEN", "LiveConfig", "LivePublisher", "LiveSession", "TransportError", "check_endpoint",
           "key_expr", "wait_for_subscribers", "zenoh_config"]


# --- session ------------------------------------------------------------------------------------

def _endpoints(config: "zenoh.Config", key: str) -> list[str]:
    value = json.loads(config.get_json(key))
    if isinstance(value, dict):  # per-mode form {"router": [...], "peer": [...]}
        value = value.get("peer") or []
    return list(value)


# Settings of a Zenoh configuration that name files (TLS, user/password and public-key auth).
_FILE_KEYS = tuple(f"transport/link/tls/{name}" for name in (
    "root_ca_certificate", "listen_certificate", "listen_private_key", "connect_certificate",
    "connect_private_key")) + ("transport/auth/usrpwd/dictionary_file",) + tuple(
    f"transport/auth/pubkey/{name}" for name in ("public_key_file", "private_key_file", "known_keys_file"))


def _missing_named_file(config: "zenoh.Config", path: Path | None) -> str | None:
    """What names the first file the configuration names that does not exist, or None (Zenoh's own
    error names neither the setting nor the file)."""
    for key in _FILE_KEYS:
        try:
            named = json.loads(config.get_json(key))
        except (zenoh.ZError, ValueError):
            continue
        if isinstance(named, str) and not Path(named).expanduser().is_file():
            return f"{path}: {key.replace('/', '.')} names {named}, which does not exist"
    return None


def _open_failure(zenoh_error: str) -> str:
    """One line for a session that does not open: a listener's port taken by another process
    named as such, else Zenoh's first line without the Rust source location it ends with."""
    first = zenoh_error.splitlines()[0] if zenoh_error else ""
    taken = re.search(r"listener bound to (\S+?):? .*Address already in use", first)
    if taken:
        return (f"cannot listen on {taken.group(1)}: another process listens there "
                "(stop it, or give this one another port with --listen)")
    reason = re.sub(r" at /\S+.*$", "", first)
    return f"cannot open the Zenoh session ({reason[:200]})"


def _unknown_host(endpoints: list[str]) -> str | None:
    """The first endpoint to connect to whose host name does not resolve, in words, else None: Zenoh
    would retry it in the background for ever and the process would wait for data from nowhere."""
    for endpoint in endpoints:
        host, port = endpoint_host_port(endpoint)
        try:
            socket.getaddrinfo(host, port)
        except socket.gaierror as exc:
            if exc.errno in (socket.EAI_NONAME, getattr(socket, "EAI_NODATA", socket.EAI_NONAME)):
                return f"cannot connect to {endpoint}: no address is known for the host name {host} ({exc.strerror})"
    return None


def zenoh_config(cfg: LiveConfig) -> "zenoh.Config":
    """The Zenoh configuration of `cfg`: the file (if any), then peer mode, no scouting, endpoints."""
    try:
        config = zenoh.Config.from_file(str(cfg.zenoh_config)) if cfg.zenoh_config else zenoh.Config()
    except zenoh.ZError as exc:
        raise TransportError(f"{cfg.zenoh_config}: not a valid Zenoh configuration ({str(exc).splitlines()[0][:200]})") from None
    from_file_listen = _endpoints(config, "listen/endpoints") if cfg.zenoh_config else []
    from_file_connect = _endpoints(config, "connect/endpoints") if cfg.zenoh_config else []
    listen = list(cfg.listen) or from_file_listen
    connect = list(cfg.connect) or from_file_connect
    if not listen and not connect:
        listen = [DEFAULT_LISTEN]
    for endpoint in listen + connect:
        check_endpoint(endpoint)
    try:
        config.insert_json5("mode", '"peer"')
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("scouting/gossip/enabled", "false")
        # An explicit empty list: Zenoh's peer default would listen on every interface.
        config.insert_json5("listen/endpoints", json.dumps(listen))
        config.insert_json5("connect/endpoints", json.dumps(connect))
    except zenoh.ZError as exc:
        raise TransportError(f"invalid Zenoh endpoint ({str(exc).splitlines()[0][:200]})") from None
    return config


class LivePublisher:
    """Publishes one topic: rosbags messages (encoded to CDR) or CDR bytes as they are."""

    def __init__(self, publisher, topic: str, msgtype: str, distro: str):
        self._publisher = publisher
        self.topic = topic
        self.msgtype = msgtype
        self._distro = distro
        self.sent = 0

    def put(self, message) -> None:
        self.put_bytes(encode(self.msgtype, message, self._distro))

    def put_bytes(self, payload: bytes) -> None:
        self._publisher.put(payload)
        self.sent += 1

    @property
    def matched(self) -> bool:
        """Whether a subscriber of this key is connected."""
        return bool(self._publisher.matching_status.matching)


Sink = Callable[[Any, int], None]  # (record, arrival monotonic ns)


class LiveSession:
    """One Zenoh peer session with typed publishers and decoding subscribers."""

    def __init__(self, cfg: LiveConfig | None = None):
        self.cfg = cfg or LiveConfig()
        config = zenoh_config(self.cfg)
        unknown = _unknown_host(_endpoints(config, "connect/endpoints"))
        if unknown:
            raise TransportError(unknown)
        try:
            self._session = zenoh.open(config)
        except zenoh.ZError as exc:
            missing = _missing_named_file(config, self.cfg.zenoh_config) if self.cfg.zenoh_config else None
            raise TransportError(missing or _open_failure(str(exc))) from None
        self._subscribers: list = []
        self._publishers: list = []
        self.stats: dict[str, TopicStats] = {}
        self.problems = RateLimitedLog()

    def key(self, topic: str, msgtype: str) -> str:
        return key_expr(topic, msgtype, self.cfg)

    def peer_count(self) -> int:
        """How many other processes this session is connected to now."""
        return len(list(self._session.info.peers_zid()))

    def publisher(self, topic: str, msgtype: str, drop_when_congested: bool = True) -> LivePublisher:
        congestion = zenoh.CongestionControl.DROP if drop_when_congested else zenoh.CongestionControl.BLOCK
        pub = self._session.declare_publisher(self.key(topic, msgtype), congestion_control=congestion)
        self._publishers.append(pub)
        return LivePublisher(pub, topic, msgtype, self.cfg.distro)

    def subscribe(self, topic: str, msgtype: str, sink: Sink, convert: Callable[[str, Any], Any] | None = None) -> TopicStats:
        """Decode every sample of `topic` into a record (`convert(msgtype, message)`, by default
        `message_to_record`) and hand it to `sink(record, arrival_ns)` on the transport's thread.
        Malformed payloads are counted and logged (once per topic, then rate-limited), never raised."""
        stats = self.stats.setdefault(topic, TopicStats(topic))
        convert = convert or message_to_record
        distro = self.cfg.distro

        def on_sample(sample) -> None:
            arrival_ns = time.monotonic_ns()
            stats.count("received")
            try:
                record = convert(msgtype, decode(msgtype, sample.payload.to_bytes(), distro))
            except MalformedMessageError as exc:
                stats.count("malformed")
                self.problems.warning(topic, f"malformed message skipped: {exc}")
                return
            try:
                sink(record, arrival_ns)
            except Exception as exc:  # a consumer bug must not kill the transport thread
                stats.drop("consumer_error")
                self.problems.warning(topic, f"consumer failed on a message ({type(exc).__name__}: {exc})")

        self._subscribers.append(self._session.declare_subscriber(self.key(topic, msgtype), on_sample))
        return stats

    def subscribe_raw(self, topic: str, msgtype: str, sink: Sink) -> TopicStats:
        """Hand every payload of `topic` to `sink(bytes, arrival_ns)` undecoded (recorders, bridges)."""
        stats = self.stats.setdefault(topic, TopicStats(topic))

        def on_sample(sample) -> None:
            arrival_ns = time.monotonic_ns()
            stats.count("received")
            sink(sample.payload.to_bytes(), arrival_ns)

        self._subscribers.append(self._session.declare_subscriber(self.key(topic, msgtype), on_sample))
        return stats

    def probe_keys(self, topic: str, msgtype: str) -> set[str]:
        """The keys `topic` arrives on under any namespace or domain, this session's own included:
        a set filled on the transport's thread, for telling a user why nothing comes on the key
        this session uses. Payloads are not read."""
        name = topic.strip("/")
        pattern = f"**/{name}" if self.cfg.key_style == "bridge" else f"*/**/{name}/**"
        keys: set[str] = set()

        def on_sample(sample) -> None:
            key = str(sample.key_expr)
            if key not in keys:
                keys.add(key)

        self._subscribers.append(self._session.declare_subscriber(pattern, on_sample))
        return keys

    def close(self) -> None:
        if self._session is None:
            return
        session, self._session = self._session, None
        for entity in self._subscribers + self._publishers:
            try:
                entity.undeclare()
            except zenoh.ZError:
                pass
        try:
            session.close()
        except zenoh.ZError as exc:
            log.warning("closing the Zenoh session: %s", exc)

    def __enter__(self) -> "LiveSession":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def wait_for_subscribers(publishers: list[LivePublisher], timeout_s: float, stop: threading.Event | None = None,
                         settle_s: float = 0.5) -> bool:
    """Wait until one publisher has a matching subscriber, then up to `settle_s` more for the
    others (a consumer rarely wants every topic); False when none matched within the timeout."""
    deadline = time.monotonic() + timeout_s
    while not any(p.matched for p in publishers):
        if time.monotonic() >= deadline or (stop is not None and stop.is_set()):
            return False
        time.sleep(0.01)
    settle = time.monotonic() + settle_s
    while not all(p.matched for p in publishers) and time.monotonic() < settle:
        time.sleep(0.01)
    return True
