"""`orchard-navigate --live`: the waypoint mission as a live node on the transport.

Subscribes `amcl_pose` and `tf` (map -> odom, from `orchard-localize --live`), `odom`, `points` or
`scan`, `tf_static` (the LiDAR's mounting) and, when a simulator publishes it, `ground_truth`
(scoring only); publishes `cmd_vel` (geometry_msgs/Twist) every control period from the same
`WaypointController` the offline loop drives (costmaps, global plan, replanning, DWA, arrival).

The pose is map -> odom of the latest `tf` composed with the latest odometry, as a ROS controller
reads it. The node commands zero velocity, and counts why, whenever it must not drive:
- no `amcl_pose` for `pose_timeout_s` (the localiser publishes none while it is lost, or it stopped);
- the pose's standard deviation above `max_position_sigma_m` (the localiser is unsure);
- no odometry for `odom_timeout_s`, or no scan for `scan_timeout_s` (blind to new obstacles).
Mission time counts only while it drives, so that a pause does not eat the blocked timeouts.
SIGINT/SIGTERM end it: zero velocity, then `summary.json`, `path.csv` and `config.yaml`; during
its start-up (the map's checks, the session, the warm-up) they stop it at once: exit 130, no results.
"""

from __future__ import annotations

import csv
import dataclasses
import logging
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from datasets.errors import DatasetError
from datasets.records import LaserScan2D, LidarScan, OccupancyGrid
from navigation.config import NavigationConfig
from navigation.errors import NavigationError
from navigation.mission import Mission

log = logging.getLogger("orchard.navigate")
SCAN_SOURCES = ("auto", "points", "scan")
AT_FIRST_WAYPOINT_M = 0.5   # a robot this close stands at it: a stop further off is a missed waypoint (navigation.cli)


@dataclass(frozen=True)
class LiveNavTopics:
    amcl_pose: str = "amcl_pose"
    tf: str = "tf"
    odom: str = "odom"
    points: str = "points"
    scan: str = "scan"
    tf_static: str = "tf_static"
    cmd_vel: str = "cmd_vel"
    ground_truth: str = "ground_truth"


@dataclass(frozen=True)
class LiveNavConfig:
    """pose_timeout_s / odom_timeout_s / scan_timeout_s : age (wall clock) past which the input
    counts as stale and the robot is stopped.  max_position_sigma_m : largest sqrt of the pose's
    x or y variance driven on.  wait_for_pose_s : how long to wait for the first pose (None: forever).
    settle_s : zero commands sent at the end, so that the robot has stopped when the node exits."""

    navigation: NavigationConfig = field(default_factory=NavigationConfig)
    topics: LiveNavTopics = field(default_factory=LiveNavTopics)
    scan_source: str = "auto"
    odom_frame: str = "odom"
    base_frame: str = "base_link"
    pose_timeout_s: float = 1.0
    odom_timeout_s: float = 0.5
    scan_timeout_s: float = 1.0
    max_position_sigma_m: float = 0.5
    wait_for_pose_s: float | None = None
    settle_s: float = 0.5

    def __post_init__(self):
        if self.scan_source not in SCAN_SOURCES:
            raise NavigationError(f"scan source must be one of {', '.join(SCAN_SOURCES)}, got '{self.scan_source}'")
        if min(self.pose_timeout_s, self.odom_timeout_s, self.scan_timeout_s, self.max_position_sigma_m) <= 0:
            raise NavigationError("pose, odometry and scan timeouts and max_position_sigma_m must be positive")
        if self.settle_s < 0 or (self.wait_for_pose_s is not None and self.wait_for_pose_s <= 0):
            raise NavigationError("settle_s must be >= 0 and wait_for_pose_s positive")


class _Inputs:
    """The latest message of each input and its arrival (monotonic s), written by transport threads."""

    def __init__(self):
        self._lock = threading.Lock()
        self._latest: dict[str, tuple[object, float]] = {}
        self.history = None  # navigation.localisation.OdometryHistory, under the lock

    def put(self, name: str):
        def sink(record, _arrival_ns) -> None:
            with self._lock:
                self._latest[name] = (record, time.monotonic())
                if name == "odom":
                    self.history.add(record)
        return sink

    def get(self, name: str):
        """(record, age_s) or (None, inf)."""
        with self._lock:
            item = self._latest.get(name)
        return (None, np.inf) if item is None else (item[0], time.monotonic() - item[1])

    def odom_at(self, stamp_ns: int) -> np.ndarray | None:
        with self._lock:
            return None if not self.history.stamps_ns else self.history.at(stamp_ns)


class LiveNavigator:
    """The controller between one live session's subscriptions and its cmd_vel publisher."""

    def __init__(self, grid: OccupancyGrid, mission: Mission, session, cfg: LiveNavConfig | None = None):
        from datasets import live_codec as lc
        from datasets.live_codec import MessageBuilder
        from navigation.controller import WaypointController
        from navigation.costmaps import costmap_from_grid
        from navigation.footprint import outline_points
        from navigation.localisation import OdometryHistory

        self.cfg = cfg = cfg or LiveNavConfig()
        nav = cfg.navigation
        self.grid, self.session = grid, session
        # As offline: without a `start`, the first waypoint is where the mission starts (`_join_first`).
        self.mission = mission
        self.waypoints = mission.waypoints if mission.start else mission.waypoints[1:] or mission.waypoints
        self.controller = WaypointController(grid, nav)
        self.static_costmap = costmap_from_grid(grid, nav.costmap, nav.footprint)  # scoring: true footprint vs map
        self.outline = outline_points(nav.footprint, 0.02)
        self.inputs = _Inputs()
        self.inputs.history = OdometryHistory()
        self._builder = MessageBuilder(session.cfg.distro)
        # Decoders ready before the subscriptions: a first PointCloud2 would hold the interpreter
        # for ~1.5 s of control ticks.
        scans = [lc.POINTCLOUD2] * (cfg.scan_source in ("auto", "points")) + [lc.LASERSCAN] * (cfg.scan_source in ("auto", "scan"))
        lc.warm_up(scans + [lc.POSE_COV_STAMPED, lc.TFMESSAGE, lc.ODOMETRY], session.cfg.distro)
        self._extrinsics: dict[str, np.ndarray] = {}
        self._last_scan = None
        self.stops: dict[str, int] = {}
        self.results: list[dict] = []
        self.rows: list[tuple] = []
        self.step_ms: list[float] = []
        self.closest_m, self.collided = np.inf, False
        self.truth_seen = False
        self._subscribe()

    def _subscribe(self) -> None:
        from datasets.live_codec import LASERSCAN, ODOMETRY, POINTCLOUD2, POSE_COV_STAMPED, TFMESSAGE, TWIST

        t, s, put = self.cfg.topics, self.session, self.inputs.put
        s.subscribe(t.amcl_pose, POSE_COV_STAMPED, put("amcl_pose"))
        s.subscribe(t.tf, TFMESSAGE, self._on_tf)
        s.subscribe(t.odom, ODOMETRY, put("odom"))
        s.subscribe(t.tf_static, TFMESSAGE, self._on_tf_static)
        s.subscribe(t.ground_truth, ODOMETRY, put("ground_truth"))
        if self.cfg.scan_source in ("auto", "points"):
            s.subscribe(t.points, POINTCLOUD2, put("points"))
        if self.cfg.scan_source in ("auto", "scan"):
            s.subscribe(t.scan, LASERSCAN, put("scan"))
        self.pub_cmd = s.publisher(t.cmd_vel, TWIST)

    def _on_tf(self, transforms, arrival_ns) -> None:
        for tr in transforms:
            if tr.parent.lstrip("/") == self.grid.frame and tr.child.lstrip("/") == self.cfg.odom_frame:
                self.inputs.put("map_odom")(tr.T_parent_child, arrival_ns)

    def _on_tf_static(self, transforms, arrival_ns) -> None:
        from datasets.tf import TfTree

        self.inputs.put("tf_static")(TfTree(list(transforms)), arrival_ns)

    # 1. What the robot has now.
    def pose_now(self) -> tuple[np.ndarray | None, str]:
        """(3,) the pose of base_link in the map now, or None and why the robot may not drive."""
        from navigation.localisation import compose, planar_pose

        c = self.cfg
        amcl, amcl_age = self.inputs.get("amcl_pose")
        T_map_odom, _ = self.inputs.get("map_odom")
        odom, odom_age = self.inputs.get("odom")
        if amcl is None or T_map_odom is None:
            return None, "no_pose_yet"
        if amcl_age > c.pose_timeout_s:
            return None, "stale_pose"
        if np.sqrt(max(amcl.covariance[0, 0], amcl.covariance[1, 1])) > c.max_position_sigma_m:
            return None, "uncertain_pose"
        if odom is None or odom_age > c.odom_timeout_s:
            return None, "stale_odometry"
        return compose(planar_pose(T_map_odom), planar_pose(odom.T_odom_base)), ""

    def observe_scan(self) -> bool:
        """The newest scan into the obstacle layer, placed with the pose at its stamp; False when
        none is fresh."""
        from navigation.localisation import compose, planar_pose, scan_time_ns

        points, points_age = self.inputs.get("points")
        scan, scan_age = self.inputs.get("scan")
        record, age = (points, points_age) if points_age <= scan_age else (scan, scan_age)
        if record is None or age > self.cfg.scan_timeout_s:
            return False
        if record is self._last_scan:  # already in the obstacle layer
            return True
        T_map_odom, _ = self.inputs.get("map_odom")
        if isinstance(record, LidarScan):
            T_base_sensor = self._extrinsic(record.frame)
            if T_base_sensor is None:
                return False
            stamp = int(np.median(record.point_stamps_ns)) if len(record) else record.stamp_ns
        else:
            T_base_sensor = np.eye(4) if record.frame == self.cfg.base_frame else self._extrinsic(record.frame)
            if T_base_sensor is None:
                return False
            stamp = scan_time_ns(record)
        odom_pose = self.inputs.odom_at(stamp)
        if odom_pose is None:
            return False
        pose = compose(planar_pose(T_map_odom), odom_pose)
        self._last_scan = record
        if isinstance(record, LaserScan2D):
            self.controller.observe(record, T_base_sensor, pose)
        else:
            self.controller.observe_points(record.points, T_base_sensor, pose)
        return True

    def _extrinsic(self, frame: str) -> np.ndarray | None:
        if frame not in self._extrinsics:
            tree, _ = self.inputs.get("tf_static")
            if tree is None:
                return None
            try:
                self._extrinsics[frame] = tree.lookup(self.cfg.base_frame, frame)
            except DatasetError:  # not (yet) connected to base_link: no scan for the costmap
                return None
        return self._extrinsics[frame]

    def truth_now(self) -> np.ndarray | None:
        from navigation.localisation import planar_pose

        truth, age = self.inputs.get("ground_truth")
        if truth is None or age > self.cfg.pose_timeout_s:
            return None
        self.truth_seen = True
        return planar_pose(truth.T_odom_base)

    # 2. The loop.
    def run(self, stop: threading.Event) -> dict:
        """Drive the mission until it ends or `stop` is set; returns the summary."""
        from navigation.footprint import transform
        from navigation.kinematics import limit_command

        nav = self.cfg.navigation
        dt = nav.dwa.control_period_s
        wall0 = time.monotonic()
        mission_t, index, dwell_until, at_goal = 0.0, 0, None, None
        status, first_pose_s = "interrupted", None
        self.controller.start(self.waypoints[0], 0)
        tick, next_tick = 0, wall0
        while not stop.is_set():
            tick += 1
            now = time.monotonic()
            next_tick = max(next_tick + dt, now)  # a late tick is skipped, not made up in a burst
            pose, why = self.pose_now()
            truth = self.truth_now()
            if truth is not None:
                d = float(self._map_clearance_m(transform(self.outline, truth)).min())
                self.closest_m, self.collided = min(self.closest_m, d), self.collided or d <= 0.0
            if first_pose_s is None:
                if pose is not None:
                    first_pose_s = now - wall0
                    self._join_first(pose)
                elif self.cfg.wait_for_pose_s is not None and now - wall0 > self.cfg.wait_for_pose_s:
                    status = "no_pose"
                    self.controller.reason = f"no pose (amcl_pose and tf map -> odom) within {self.cfg.wait_for_pose_s:g} s"
                    break
            v = w = 0.0
            mode = why
            if pose is not None and not self.observe_scan():
                pose, mode = None, "stale_scan"
            if pose is not None and dwell_until is not None:
                mode = "dwell"
                if now >= dwell_until:
                    dwell_until, index = None, index + 1
                    if index == len(self.waypoints):
                        status = "completed"
                        break
                    self.controller.start(self.waypoints[index], index)
            elif pose is not None:
                if mission_t > nav.mission.max_duration_s:
                    status = "timeout"
                    self.controller.reason = f"waypoint {index} not reached within {nav.mission.max_duration_s:.0f} s"
                    break
                odom, _ = self.inputs.get("odom")
                cpu0 = time.thread_time_ns()
                step = self.controller.step(mission_t, pose, (float(odom.linear_mps[0]), float(odom.angular_radps[2])))
                self.step_ms.append((time.thread_time_ns() - cpu0) * 1e-6)
                mission_t += dt
                if step.outcome is not None:
                    status = step.outcome
                    break
                mode, v, w = step.mode, step.v_mps, step.omega_radps
                # From the first align (or arrived) on DWA holds the goal reached: where the robot came to rest.
                at_goal = (at_goal or (pose, truth)) if mode in ("align", "arrived") else None
                if mode == "arrived":
                    wp = self.waypoints[index]
                    self.results.append(self._stop_record(wp, pose, truth, at_goal))
                    log.info("waypoint %d reached", index)
                    dwell_until = now + wp.dwell_s
            if pose is None:
                self.stops[mode] = self.stops.get(mode, 0) + 1
            v, w = limit_command(v, w, nav.kinematics) if (v or w) else (0.0, 0.0)
            self.pub_cmd.put(self._builder.twist(float(v), float(w)))
            self._row(now - wall0, pose, truth, (v, w), mode)
            stop.wait(max(0.0, next_tick - time.monotonic()))
        self._settle(stop)
        return self.summary(status, time.monotonic() - wall0, first_pose_s, tick)

    def _join_first(self, pose: np.ndarray) -> None:
        """Without a `start` the first waypoint stands for where the mission starts: offline the
        robot is put there; a live robot stands where it is, and one that stands away from it drives
        to it first (it was left out without a word: its dwell too)."""
        first = self.mission.waypoints[0]
        away_m = float(np.hypot(pose[0] - first.x, pose[1] - first.y))
        if self.mission.start is not None or len(self.mission.waypoints) < 2 or away_m <= AT_FIRST_WAYPOINT_M:
            return
        log.info("the mission has no start and the robot stands %.2f m from its first waypoint (%.2f, %.2f): "
                 "driving to it first", away_m, first.x, first.y)
        self.waypoints = self.mission.waypoints
        self.controller.start(self.waypoints[0], 0)

    def _stop_record(self, wp, pose: np.ndarray, truth: np.ndarray | None, at_goal: tuple) -> dict:
        """The stop error at an arrival (of the truth when there is one) and its two parts, taken
        when DWA held the goal reached (the robot at rest; it only turns on the spot after that):
        where the node believed it was against the truth (localisation) and against the waypoint
        (control). The stamps (sensor clock) are those of the inputs of the arrival's pose."""
        from navigation.run_metrics import waypoint_error

        believed, true_then = at_goal
        record = {**waypoint_error(truth if truth is not None else pose, wp, self.controller.path),
                  "scored_with": "ground_truth" if truth is not None else "amcl_pose",
                  "believed_xy_yaw": [float(v) for v in pose],
                  "at_goal_believed_xy_yaw": [float(v) for v in believed],
                  "at_goal_believed_to_waypoint_m": float(np.hypot(believed[0] - wp.x, believed[1] - wp.y)),
                  "at_goal_believed_to_truth_m": (float(np.hypot(*(believed[:2] - true_then[:2])))
                                                  if true_then is not None else None)}
        for name in ("amcl_pose", "odom", "ground_truth"):
            item, _ = self.inputs.get(name)
            record[f"{name}_stamp_ns"] = None if item is None else int(item.stamp_ns)
        return record

    def _settle(self, stop: threading.Event) -> None:
        """Zero commands for settle_s (a robot with a cmd_vel timeout stops anyway; this stops it now)."""
        end = time.monotonic() + self.cfg.settle_s
        while True:
            self.pub_cmd.put(self._builder.twist(0.0, 0.0))
            if time.monotonic() >= end:
                break
            time.sleep(self.cfg.navigation.dwa.control_period_s)

    def _map_clearance_m(self, points_xy: np.ndarray) -> np.ndarray:
        """(N, 2) -> (N,) metres from each point to the nearest lethal map cell (<= 0 inside)."""
        cm = self.static_costmap
        rc = cm.world_to_grid(points_xy)
        inside = cm.inside(rc)
        rc = np.clip(rc, 0, np.array(cm.shape) - 1)
        d = cm.distance_m[rc[:, 0], rc[:, 1]] - 0.5 * cm.resolution_m
        return np.where(inside, np.maximum(d, 0.0), np.inf)

    def _row(self, t_s, pose, truth, command, mode) -> None:
        nan3 = (np.nan, np.nan, np.nan)
        self.rows.append((t_s, *(pose if pose is not None else nan3), *(truth if truth is not None else nan3),
                          *command, mode))

    # 3. Figures.
    def summary(self, status: str, wall_s: float, first_pose_s, ticks: int) -> dict:
        results = self.results
        figures = {
            "status": status, "reason": self.controller.reason if status not in ("completed", "interrupted") else "",
            "waypoints_reached": len(results), "waypoints_total": len(self.waypoints), "waypoints": results,
            "stop_errors_from": ("ground_truth" if results and all(r["scored_with"] == "ground_truth" for r in results)
                                 else "amcl_pose" if results else None),
            "replans": self.controller.replans, "escapes": self.controller.escapes, "blocked_steps": self.controller.blocked_steps,
            "wall_s": wall_s, "first_pose_s": first_pose_s, "control_ticks": ticks,
            "commands_sent": self.pub_cmd.sent, "stopped_ticks": dict(sorted(self.stops.items())),
            "collided": bool(self.collided) if self.truth_seen else None,
            "closest_obstacle_m": float(self.closest_m) if np.isfinite(self.closest_m) else None,
            "messages": {topic: stats.as_dict() for topic, stats in sorted(self.session.stats.items())},
        }
        for key in ("lateral_m", "longitudinal_m", "heading_deg"):
            values = np.abs([r[key] for r in results]) if results else np.array([np.nan])
            figures[f"{key}_mean"] = float(np.mean(values))
        if self.step_ms:
            ms = np.asarray(self.step_ms)
            figures["step_cpu_ms"] = {"p50": float(np.median(ms)), "p99": float(np.percentile(ms, 99)), "max": float(ms.max())}
        return figures

    def write_path(self, path: Path) -> None:
        from datasets.atomic_write import written_atomically

        with written_atomically(path) as tmp, open(tmp, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["t_s", "x", "y", "yaw", "true_x", "true_y", "true_yaw", "cmd_v", "cmd_omega", "mode"])
            for row in self.rows:
                writer.writerow([f"{v:.4f}" if isinstance(v, float) else v for v in row])


def run_live_navigation(grid: OccupancyGrid, mission: Mission, out_dir, live_cfg=None, cfg: LiveNavConfig | None = None,
                        stop: threading.Event | None = None) -> dict:
    """Drive `mission` live until it ends or `stop` is set; write summary.json, path.csv and
    config.yaml into `out_dir`; return the summary. live_cfg : datasets.live.LiveConfig."""
    from datasets.cli_common import to_json, write_text_whole
    from datasets.config import dump_yaml
    from datasets.live import LiveConfig, LiveSession
    from datasets.live_heap import settle_heap
    from datasets.live_signals import interrupt_while_starting

    cfg = cfg or LiveNavConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stop = stop or threading.Event()
    with LiveSession(live_cfg or LiveConfig()) as session:
        with interrupt_while_starting(stop):  # the warm-up: seconds that do not look at `stop`
            node = LiveNavigator(grid, mission, session, cfg)
        settle_heap()
        summary = {"listen": list(session.cfg.listen), "connect": list(session.cfg.connect), **node.run(stop)}
    node.write_path(out / "path.csv")
    write_text_whole(out / "config.yaml", dump_yaml(cfg))
    write_text_whole(out / "summary.json", to_json(summary) + "\n")
    return summary


def live_command(map_path, waypoints_path, output, nav_cfg: NavigationConfig, live_cfg, scan_source: str = "auto",
                 wait_for_pose_s: float | None = None) -> tuple[dict, Path]:
    """`orchard-navigate --live`: load the map and mission, drive until the mission ends or
    SIGINT/SIGTERM; returns the summary and the results folder."""
    from datasets.results_folder import results_dir
    from datasets.live_signals import interrupt_while_starting, stop_on_signals

    logging.basicConfig(format="orchard-navigate: %(message)s", level=logging.INFO)
    with stop_on_signals() as stop:
        with interrupt_while_starting(stop):  # Ctrl-C or SIGTERM from here on: exit 130, no results
            from datasets.map_io import load_map
            from navigation.mission import load_mission
            from navigation.navigate_job import check_waypoints

            grid = load_map(map_path)
            mission = load_mission(waypoints_path)
            # a waypoint no plan can reach is refused before anything drives, as offline
            waypoints = mission.waypoints if mission.start else mission.waypoints[1:] or mission.waypoints
            check_waypoints(grid, waypoints, nav_cfg, first_index=len(mission.waypoints) - len(waypoints))
        cfg = LiveNavConfig(navigation=nav_cfg, scan_source=scan_source, wait_for_pose_s=wait_for_pose_s)
        out = results_dir("orchard-navigate", output)
        summary = run_live_navigation(grid, mission, out, live_cfg, cfg, stop)
    return summary, out
