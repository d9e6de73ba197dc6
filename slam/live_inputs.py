"""What arrives for the live localiser: the subscriptions, fed by the transport's threads into
bounded buffers, and what the processing thread takes from them.

- scans (`points` PointCloud2 and/or `scan` LaserScan): the newest wins, every scan passed over is
  counted; with both subscribed, point clouds win while they come;
- sweeps with their point times read from the header stamp where it lies (`LiveSweepStamps`, told
  by their arrival on the odometry's clock);
- the IMU's samples for levelling the sweeps on the base's tilt (`slam.live_levelling`);
- odometry into a window (`slam.live_odometry`), `tf_static` into the extrinsics, and the
  transforms of `tf` that do not change (`TfMounts`: robots that publish their mounts there),
  `initialpose` held until the next scan applies it;
- a scan the odometry does not reach yet, or whose mount is not known yet, or a sweep the IMU
  has not reached yet, held for it (`slam.live_held_scans`, in arrival order with the scans after
  it): offline would use it;
- silence of the scan source (`ScanGaps`), and what to tell a user when nothing gets localised.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter

import numpy as np

from datasets.live_buffer import LatestBuffer, TopicStats
from datasets.live_config import DEFAULT_LISTEN, key_expr
from datasets.records import StaticTransform
from datasets.tf import TfTree
from slam.live_held_scans import HeldScans
from slam.live_levelling import LiveLevelling
from slam.live_odometry import OdometryWindow
from slam.live_sweep_stamps import LiveSweepStamps

log = logging.getLogger("orchard.localize")


class ScanGaps:
    """A scan source silent for `timeout_s` is a sensor gap: logged once and counted; gaps count
    from the first scan on."""

    def __init__(self, timeout_s: float):
        self.timeout_s = timeout_s
        self.count = 0
        self._last_scan_wall: float | None = None
        self._in_gap = False

    def scan_came(self) -> None:
        now = time.monotonic()
        if self._in_gap:
            log.warning("scans back after %.1f s", now - self._last_scan_wall)
            self._in_gap = False
        self._last_scan_wall = now

    def check(self) -> None:
        """Called while no scan comes."""
        if self._last_scan_wall is None:
            return
        silent_s = time.monotonic() - self._last_scan_wall
        if not self._in_gap and silent_s > self.timeout_s:
            self._in_gap = True
            self.count += 1
            log.warning("no scan for %.1f s: publishing nothing until scans come back", silent_s)


class TfMounts:
    """The transforms of /tf that stay the same: a mount published there (older ROS 1 drivers and
    robot_state_publisher) is taken once two messages agree, and dropped for good when it changes;
    the robot's own motion (odom -> base, map -> odom) is never one."""

    def __init__(self, base_frame: str, map_frame: str):
        self.base_frame, self.map_frame = base_frame, map_frame
        self._seen: dict[tuple[str, str], tuple[StaticTransform, int]] = {}
        self._moving: set[tuple[str, str]] = set()

    def add(self, transforms) -> bool:
        """Take one TFMessage's transforms; True when the set of mounts changed."""
        changed = False
        for tr in transforms:
            key = (tr.parent.lstrip("/"), tr.child.lstrip("/"))
            if key in self._moving or self._is_motion(*key):
                continue
            first, count = self._seen.get(key, (tr, 0))
            if not np.allclose(first.T_parent_child, tr.T_parent_child, rtol=0.0, atol=1e-9):
                self._moving.add(key)
                changed |= self._seen.pop(key)[1] >= 2
                continue
            self._seen[key] = (first, count + 1)
            changed |= count + 1 == 2
        return changed

    def transforms(self) -> list[StaticTransform]:
        return [tr for tr, count in self._seen.values() if count >= 2]

    def _is_motion(self, parent: str, child: str) -> bool:
        from slam.extrinsics import same_frame

        return same_frame(child, self.base_frame) or same_frame(parent, self.map_frame)


class LiveInputs:
    """The subscriptions of one live session (cfg : slam.live_localize.LiveLocalizeConfig; initial
    poses are taken in `map_frame` only)."""

    def __init__(self, session, cfg, map_frame: str):
        from datasets.live_codec import LASERSCAN, ODOMETRY, POINTCLOUD2, POSE_COV_STAMPED, TFMESSAGE

        self.session, self.cfg, self.map_frame = session, cfg, map_frame
        self.extrinsics_source: str | None = None
        self._wake = threading.Condition()
        self._static: list[StaticTransform] = []
        self._mounts = TfMounts(cfg.localize.base_frame, map_frame)
        self._tf = TfTree()
        self._tf_lock = threading.Lock()
        self._extrinsics: dict[str, np.ndarray] = {}
        self._lidar_mount_told = False
        self._pending_pose = None
        self._points_wall = -np.inf
        self._tf_version = 0   # counts the changes of the transforms
        self._imu_mount: tuple = (None, None)   # ((frame, _tf_version), its Extrinsic or None)
        self.held = HeldScans(self._held_state)
        t = cfg.topics
        self.stats: dict[str, TopicStats] = {}
        self.buffers: dict[str, LatestBuffer] = {}
        self._probes: dict[str, tuple[str, set[str]]] = {}
        # Sweeps with their point times read from the header where it lies, as offline.
        self.sweep_stamps = LiveSweepStamps(t.points, cfg.localize.lio.lidar_header_stamp)
        for name, topic, msgtype in (("points", t.points, POINTCLOUD2), ("scan", t.scan, LASERSCAN)):
            if cfg.scan_source in ("auto", name):
                stats = session.stats.setdefault(topic, TopicStats(topic))
                self.buffers[name] = LatestBuffer(stats, cfg.scan_buffer, self._wake)
                convert = self.sweep_stamps.convert if name == "points" else None
                self.stats[topic] = session.subscribe(topic, msgtype, self.buffers[name].put, convert)
                if hasattr(session, "probe_keys"):   # where the scans go instead, if nothing comes
                    self._probes[topic] = (key_expr(topic, msgtype, session.cfg), session.probe_keys(topic, msgtype))
        odom_stats = session.stats.setdefault(t.odom, TopicStats(t.odom))
        self.odometry = OdometryWindow(odom_stats, cfg.odometry_window_s, cfg.odometry_jump_speed_mps,
                                       cfg.odometry_jump_yaw_rate_radps, max_gap_s=cfg.localize.max_odometry_gap_s,
                                       max_extrapolation_s=cfg.max_extrapolation_s)
        self._odom_stats = odom_stats
        self._odom_mounts: dict[str, np.ndarray | None] = {}
        self._odom_unjoined: str | None = None   # what a dropped odometry's child frame lacks
        self._odom_frame_named = False
        self.stats[t.odom] = session.subscribe(t.odom, ODOMETRY, self._on_odometry)
        # The IMU's samples level the sweeps on the base's tilt, as offline (none: sliced as they stand).
        self.levelling = LiveLevelling(session, t.imu, cfg.localize, self.imu_mount, self._wake_held)
        self.stats[t.tf_static] = session.subscribe(t.tf_static, TFMESSAGE, self._on_tf_static)
        self.stats[t.tf] = session.subscribe(t.tf, TFMESSAGE, self._on_tf)
        self.stats[t.initialpose] = session.subscribe(t.initialpose, POSE_COV_STAMPED, self._on_initialpose)

    # Transport threads.
    def _on_tf_static(self, transforms, _arrival_ns) -> None:
        with self._tf_lock:
            self._static = TfTree(self._static + list(transforms)).transforms  # a repeated message replaces its edges
            self._rebuild_tree()
        self.stats[self.cfg.topics.tf_static].count("processed")
        self._wake_held()

    def _on_tf(self, transforms, _arrival_ns) -> None:
        with self._tf_lock:
            changed = self._mounts.add(transforms)
            if changed:
                self._rebuild_tree()
        self.stats[self.cfg.topics.tf].count("processed")
        if changed:
            self._wake_held()

    def _rebuild_tree(self) -> None:
        """/tf_static, then the unchanging /tf transforms of frames it does not name; called under the lock."""
        named = {tr.child.lstrip("/") for tr in self._static}
        self._tf = TfTree(self._static + [tr for tr in self._mounts.transforms() if tr.child.lstrip("/") not in named])
        self._extrinsics.clear()
        self._odom_mounts.clear()
        self._tf_version += 1

    def _held_state(self, reason: str):
        """What the scans held for `reason` wait to change."""
        if reason == "no_extrinsics":
            return self._tf_version
        return self.levelling.newest_ns() if reason == "no_imu" else self.odometry.newest_ns()

    def _wake_held(self) -> None:
        if len(self.held):
            with self._wake:
                self._wake.notify_all()

    def _on_odometry(self, record, _arrival_ns) -> None:
        """Odometry of a child frame off the base (an IMU's, a wheel encoder's) is moved onto the base
        with the mounts known so far; while none joins them it is dropped ('unknown_child_frame'),
        said with the frame."""
        from slam.wheel_increments import odometry_in_base, odometry_mount, unknown_mount

        c, topic, child = self.cfg.localize, self.cfg.topics.odom, record.child_frame
        self.sweep_stamps.odometry_came(record.stamp_ns)   # the sensors' clock against this machine's
        self._name_odometry_frame(record.frame)
        with self._tf_lock:
            if child not in self._odom_mounts:
                self._odom_mounts[child] = odometry_mount(child, c.base_frame, self._tf, c.urdf)
            T_base_child = self._odom_mounts[child]
        if T_base_child is None:
            self._odom_unjoined = unknown_mount(topic, child, c.base_frame)
            self._odom_stats.drop("unknown_child_frame")
            self.session.problems.warning(topic, f"dropped until tf_static joins '{child}' to {c.base_frame}: the "
                                                 f"messages give the poses of '{child}' (their child_frame_id), "
                                                 f"not {c.base_frame}'s")
            return
        self.odometry.add(odometry_in_base(record, T_base_child, c.base_frame))
        self._wake_held()

    def _name_odometry_frame(self, frame: str) -> None:
        """map -> odom goes out to the configured odometry frame: one of another name is said once."""
        from slam.extrinsics import same_frame

        if self._odom_frame_named or not frame or same_frame(frame, self.cfg.odom_frame):
            return
        self._odom_frame_named = True
        log.warning("%s is in frame '%s': map -> odom is published as %s -> %s (set odom_frame to match)",
                    self.cfg.topics.odom, frame, self.map_frame, self.cfg.odom_frame)

    def _on_initialpose(self, pose, _arrival_ns) -> None:
        frame = self.map_frame
        if pose.frame.lstrip("/") not in (frame, ""):
            self.stats[self.cfg.topics.initialpose].drop("wrong_frame")
            self.session.problems.warning(self.cfg.topics.initialpose,
                                          f"initial pose in frame '{pose.frame}', not the map's '{frame}': ignored")
            return
        self._pending_pose = pose

    # The processing thread.
    def next_scan(self, timeout_s: float):
        """(arrival_ns, record) of the newest waiting scan (waiting up to `timeout_s` for one), or None;
        first the oldest held scan due another try (what it waits for changed, or its hold is over)."""
        with self._wake:
            self._wake.wait_for(lambda: self.scan_waiting() or self.held.any_due(), timeout_s)
        held = self.held.take_due()
        if held is not None:
            return held
        points, scans = self.buffers.get("points"), self.buffers.get("scan")
        if points is not None:
            item = points.take_newest()
            if item is not None:
                self._points_wall = time.monotonic()
                if scans is not None:  # auto: points win while they come
                    scans.stats.drop("points_preferred", len(scans.take_all()))
                return item
        if scans is not None:
            recent_points = time.monotonic() - self._points_wall < self.cfg.sensor_timeout_s
            if recent_points:
                scans.stats.drop("points_preferred", len(scans.take_all()))
                return None
            return scans.take_newest()
        return None

    def scan_waiting(self) -> bool:
        return any(len(b) for b in self.buffers.values())

    def hold(self, arrival_ns: int, record, reason: str, until=None) -> bool:
        """Hold a scan (True) that lacks its extrinsic ('no_extrinsics'), its odometry
        ('no_odometry') or the IMU's samples over it ('no_imu', the caller asked
        `levelling.should_wait`) while that may still come: for the odometry, while fewer than two
        poses came or the newest lies before the scan's end. until : for the IMU, the stamp it waits
        for. False: its hold is over (the caller drops it, or, for the IMU, levels it on what came)."""
        from datasets.records import LidarScan

        lidar = isinstance(record, LidarScan)
        if reason == "no_odometry":
            end_ns = max(int(record.point_stamps_ns.max()), record.stamp_ns) if lidar and len(record) else record.stamp_ns
            newest = self.odometry.newest_ns()
            if len(self.odometry) >= 2 and newest >= end_ns:
                return False
        stats = self.stats[self.cfg.topics.points if lidar else self.cfg.topics.scan]
        return self.held.hold(arrival_ns, record, stats, reason, until)

    def imu_waits(self) -> dict:
        """The sweeps held for the IMU, and those whose hold ran out (levelled on what had come)."""
        return {"sweeps": self.held.started["no_imu"], "given_up": self.held.expired["no_imu"]}

    def drop_held(self) -> None:
        """The held scans given up as the run stops, counted by what they waited for."""
        self.held.drop_all()

    def take_initial_pose(self):
        """The initial pose received since the last call, or None."""
        pose, self._pending_pose = self._pending_pose, None
        return pose

    def extrinsic(self, frame: str, lidar: bool) -> np.ndarray | None:
        """(4, 4) T_base_sensor of the scan's `frame` (configured, tf_static or URDF), None while unknown."""
        from slam.errors import ExtrinsicsError
        from slam.extrinsics import resolve

        with self._tf_lock:
            if frame not in self._extrinsics:
                c = self.cfg.localize
                if not lidar:
                    self._tell_lidar_mount_unused()
                configured = c.T_base_lidar if lidar else c.T_base_laser
                try:
                    ext = resolve("lidar" if lidar else "laser", frame, c.base_frame, None, configured, self._tf, c.urdf)
                except ExtrinsicsError:
                    return None
                self._extrinsics[frame] = ext.T_base_sensor
                self.extrinsics_source = self._source_of(ext.source, frame)
            return self._extrinsics[frame]

    def _tell_lidar_mount_unused(self) -> None:
        """Once, at the first LaserScan while no PointCloud2 came: T_base_lidar is the 3D LiDAR's mount,
        not the laser's (offline refuses it for a LaserScan bag; live subscribes to both, so it can only say so)."""
        points = self.stats.get(self.cfg.topics.points)
        if self._lidar_mount_told or self.cfg.localize.T_base_lidar is None or (points and points.received):
            return
        self._lidar_mount_told = True
        log.warning("%s: T_base_lidar (--T-base-lidar) mounts a PointCloud2 LiDAR, and this is a LaserScan: it is not "
                    "used for the laser (set the laser's mount as T_base_laser: 'x,y,z,qx,qy,qz,qw' in a --config "
                    "file, or publish it on tf_static)", self.cfg.topics.scan)

    def imu_mount(self, frame: str):
        """slam.extrinsics.Extrinsic of the IMU's `frame` (configured, tf_static or URDF), None while
        unknown; resolved again only once the transforms change."""
        from slam.errors import ExtrinsicsError
        from slam.extrinsics import resolve

        with self._tf_lock:
            key = (frame, self._tf_version)
            if self._imu_mount[0] != key:
                c = self.cfg.localize
                try:
                    mount = resolve("imu", frame, c.base_frame, c.lio.T_base_imu, None, self._tf, c.urdf)
                except ExtrinsicsError:
                    mount = None
                self._imu_mount = (key, mount)
            return self._imu_mount[1]

    def _source_of(self, source: str, frame: str) -> str:
        if source == "/tf_static" and frame.lstrip("/") not in {tr.child.lstrip("/") for tr in self._static}:
            return f"/{self.cfg.topics.tf.lstrip('/')} (unchanging transforms)"
        return source

    # What a user starting the node is told.
    def scan_topics(self) -> list[str]:
        t = self.cfg.topics
        return [topic for name, topic in (("points", t.points), ("scan", t.scan)) if name in self.buffers]

    def scan_keys(self) -> list[str]:
        from datasets.live_codec import LASERSCAN, POINTCLOUD2

        t = self.cfg.topics
        return [key_expr(topic, msgtype, self.session.cfg) for name, topic, msgtype in
                (("points", t.points, POINTCLOUD2), ("scan", t.scan, LASERSCAN)) if name in self.buffers]

    def _listening(self) -> list[str]:
        c = self.session.cfg
        return list(c.listen) or ([] if c.connect else [DEFAULT_LISTEN])

    def ready_line(self) -> str:
        """Where the node listens and what it waits for (a user starting it sees it is up)."""
        from datasets.live_codec import ODOMETRY, TFMESSAGE

        c = self.session.cfg
        listen = self._listening()
        where = "; ".join(part for part in (f"listening on {', '.join(listen)}" if listen else "",
                                            f"connected to {', '.join(c.connect)}" if c.connect else "") if part)
        t = self.cfg.topics
        return (f"ready ({where}): waiting for {' or '.join(self.scan_keys())}, "
                f"{key_expr(t.odom, ODOMETRY, c)} and {key_expr(t.tf_static, TFMESSAGE, c)} "
                f"(or unchanging mounts on {key_expr(t.tf, TFMESSAGE, c)})")

    def _unconnected(self) -> str | None:
        """'no process is connected (...)' naming the endpoints when the session has no peer, else None
        (also where the session cannot tell)."""
        count = getattr(self.session, "peer_count", None)
        if count is None or count() > 0:
            return None
        c, listen = self.session.cfg, self._listening()
        parts = ([f"nothing answers at {', '.join(c.connect)}"] if c.connect else []) + (
            [f"nothing has connected to {', '.join(listen)}"] if listen else [])
        return f"no process is connected ({'; '.join(parts)}): is the robot or orchard-replay running there?"

    def _keys_elsewhere(self) -> list[str]:
        """The keys the scan topics arrived on, other than those subscribed."""
        return sorted(key for own, keys in self._probes.values() for key in list(keys) if key != own)

    def starved_message(self) -> str | None:
        """What keeps the node from localising when no scan has been localised yet, else None:
        nothing on the scan keys (a topic name, namespace or endpoint that does not match), or
        scans all dropped (no odometry, no extrinsic)."""
        from datasets.live_codec import ODOMETRY, TFMESSAGE

        scan_stats = [self.stats[topic] for topic in self.scan_topics()]
        if any(s.processed for s in scan_stats):
            return None
        if not any(s.received for s in scan_stats):
            elsewhere = self._keys_elsewhere()
            if elsewhere:
                return (f"no scan on {' or '.join(self.scan_keys())} yet, but they arrive on {', '.join(elsewhere)}: "
                        f"published under another --namespace{', --domain-id' if self.session.cfg.key_style != 'bridge' else ''} "
                        f"than this node's ({self.session.cfg.namespace.strip('/') or 'none'})")
            alone = self._unconnected()
            if alone:
                return f"no scan on {' or '.join(self.scan_keys())} yet: still waiting, and {alone}"
            return (f"no scan on {' or '.join(self.scan_keys())} yet: still waiting "
                    "(is the topic name, --namespace or endpoint right?)")
        dropped = Counter()
        for s in scan_stats:
            dropped.update(s.dropped)
        dropped.update(self.held.reasons())   # waiting for what has not come
        if not dropped:
            return None
        reasons = ", ".join(f"{n} {reason}" for reason, n in dropped.most_common())
        t, c = self.cfg.topics, self.session.cfg
        hints = {"no_odometry": f"no odometry on {key_expr(t.odom, ODOMETRY, c)}",
                 "no_extrinsics": f"no transform from {self.cfg.localize.base_frame} to the scan's frame "
                                  f"(tf_static, an unchanging one on {key_expr(t.tf, TFMESSAGE, c)}, --T-base-lidar)"}
        if self._odom_unjoined is not None:
            hints["no_odometry"] = f"{self._odom_unjoined} (publish it on tf_static)"
        first = dropped.most_common(1)[0][0]
        hint = hints.get(first)
        if hint and first != "no_odometry" and not self._odom_stats.received:   # the next thing missing, said now
            hint += f"; and nothing on {key_expr(t.odom, ODOMETRY, c)} yet"
        return f"scans arrive but none was localised (dropped: {reasons})" + (f": {hint}" if hint else "")
