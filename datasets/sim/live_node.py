"""`orchard-sim --live`: the simulated robot as a live node on the transport.

At real time (scaled by `real_time_factor`) the node steps the plant with the latest `cmd_vel`
(geometry_msgs/Twist; the robot stops when none came for `cmd_timeout_s` of simulated time), and
publishes what a robot's drivers would: `odom` (nav_msgs/Odometry) at the odometry rate, `points`
(PointCloud2 in lidar_link) or `scan` (LaserScan in base_link) at the LiDAR rate, with `points` the
IMU on `imu` (sensor_msgs/Imu in imu_link, one per control tick, `datasets.sim.live_imu`: a
localiser levels its sweeps on it), and `tf_static` every `tf_static_every_s` (Zenoh has no
latching: late joiners learn the extrinsics within a period).
Stamps are the wall clock at the start plus simulated time. The true trajectory is written to
`ground_truth.tum` when the node stops, and published on `ground_truth` (nav_msgs/Odometry in the
map frame, as Gazebo's ground-truth plugin does) with the odometry, for scoring only. Once the
clock starts it says in one line where it listens, where the robot starts (a localiser's
`--initial-pose`) and the keys it publishes and drives from; and, while it runs, when it falls
behind real time (`datasets.sim.live_pace`).
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datasets.records import LaserScan2D, LidarScan, Trajectory, WheelOdometry
from datasets.sim.config import SimConfig
from datasets.sim.errors import SimError
from datasets.sim.live_pace import PaceNotice

SENSORS = ("points", "scan")
log = logging.getLogger("orchard.sim")


@dataclass(frozen=True)
class LiveSimConfig:
    """sensor : points (3D sweeps) or scan (the 2D band).  control_rate_hz : plant steps per second.
    duration_s : None runs until stopped.  start_xy / start_yaw_rad : None takes the scenario's."""

    sensor: str = "points"
    control_rate_hz: float = 50.0
    cmd_timeout_s: float = 0.5
    tf_static_every_s: float = 1.0
    real_time_factor: float = 1.0
    duration_s: float | None = None
    start_xy: tuple[float, float] | None = None
    start_yaw_rad: float | None = None
    points_topic: str = "points"
    scan_topic: str = "scan"
    odom_topic: str = "odom"
    imu_topic: str | None = "imu"   # with the points sensor (None, or the IMU disabled: none)
    tf_static_topic: str = "tf_static"
    cmd_vel_topic: str = "cmd_vel"
    ground_truth_topic: str | None = "ground_truth"  # None: the truth stays in ground_truth.tum

    def __post_init__(self):
        if self.sensor not in SENSORS:
            raise SimError(f"live sensor must be points or scan, got '{self.sensor}'")
        if not (self.control_rate_hz > 0 and self.cmd_timeout_s > 0 and self.tf_static_every_s > 0
                and self.real_time_factor > 0):
            raise SimError("control_rate_hz, cmd_timeout_s, tf_static_every_s and real_time_factor must be positive")
        if self.duration_s is not None and not self.duration_s > 0:
            raise SimError(f"duration must be positive, got {self.duration_s}")


class _Command:
    """The latest velocity command (transport thread -> loop) and the simulated time it came at:
    the tick that first sees it. The timeout is simulated time, as Gazebo's: a loaded machine that
    runs the simulation slower than asked (or stalls the sender and the loop together) does not
    cut a drive short."""

    def __init__(self):
        self.v_mps = self.omega_radps = 0.0
        self.count = 0
        self._seen = 0
        self._arrival_sim_s = -np.inf
        self._lock = threading.Lock()

    def set(self, command, _arrival_ns) -> None:
        with self._lock:
            self.v_mps, self.omega_radps = command.v_mps, command.omega_radps
            self.count += 1

    def get(self, t_s: float, timeout_s: float) -> tuple[float, float]:
        """(v, omega) at simulated time `t_s`; zero when none came for `timeout_s` of it."""
        with self._lock:
            if self.count != self._seen:
                self._seen, self._arrival_sim_s = self.count, t_s
            if t_s - self._arrival_sim_s > timeout_s:
                return 0.0, 0.0
            return self.v_mps, self.omega_radps


def ready_line(session, live: LiveSimConfig, T_map_base: np.ndarray, imu: bool = False, mounts: bool = True) -> str:
    """Where the node listens, where the robot starts and what it publishes (a user starting a
    localiser on it needs all three; imu: the IMU too; mounts: False where tf_static is sent empty,
    the world's tf_static mode omit, so that a localiser waits for mounts that never come)."""
    from datasets.live_codec import IMU, LASERSCAN, ODOMETRY, POINTCLOUD2, TFMESSAGE, TWIST
    from datasets.live_config import DEFAULT_LISTEN, key_expr
    from datasets.transforms import yaw_of

    c = session.cfg
    listen = list(c.listen) or ([] if c.connect else [DEFAULT_LISTEN])
    where = "; ".join(part for part in (f"listening on {', '.join(listen)}" if listen else "",
                                        f"connected to {', '.join(c.connect)}" if c.connect else "") if part)
    scan = key_expr(live.points_topic, POINTCLOUD2, c) if live.sensor == "points" else key_expr(live.scan_topic, LASERSCAN, c)
    if imu:
        scan += f", {key_expr(live.imu_topic, IMU, c)}"
    x, y, yaw = T_map_base[0, 3], T_map_base[1, 3], yaw_of(T_map_base)
    return (f"ready ({where}): the robot starts at ({x:.2f}, {y:.2f}, {yaw:.2f}) in the map (--initial-pose "
            f"{x:.2f},{y:.2f},{yaw:.2f}); publishing {scan}, {key_expr(live.odom_topic, ODOMETRY, c)} and "
            f"{key_expr(live.tf_static_topic, TFMESSAGE, c)}{'' if mounts else ' (empty: tf_static mode omit)'}, "
            f"driving from {key_expr(live.cmd_vel_topic, TWIST, c)}")


def _restamp(record, offset_ns: int):
    if isinstance(record, LidarScan):
        return LidarScan(record.stamp_ns + offset_ns, record.points, record.point_stamps_ns + offset_ns, record.frame,
                         record.deskewable, record.intensity, record.ring)
    if isinstance(record, LaserScan2D):
        return LaserScan2D(record.stamp_ns + offset_ns, record.angle_min_rad, record.angle_increment_rad, record.ranges_m,
                           record.range_min_m, record.range_max_m, record.frame, record.intensities, record.time_increment_s)
    return WheelOdometry(record.stamp_ns + offset_ns, record.T_odom_base, record.linear_mps, record.angular_radps,
                         "odom", "base_link")


def live_command(cfg: SimConfig, live: LiveSimConfig, endpoints, output) -> tuple[dict, Path]:
    """`orchard-sim --live`: the robot on a session of `endpoints` (datasets.live.LiveConfig) until
    SIGINT/SIGTERM or the duration; (summary, results folder). A signal while it starts (the results
    folder, Zenoh's import, the session, the world and its scene) stops it at once:
    KeyboardInterrupt, the command exits 130."""
    from datasets.results_folder import results_dir
    from datasets.live_signals import interrupt_while_starting, stop_on_signals

    logging.basicConfig(format="orchard-sim: %(message)s", level=logging.INFO)
    with stop_on_signals() as stop:
        with interrupt_while_starting(stop):
            from datasets.live import LiveSession

            out = results_dir("orchard-sim", output)
            session = LiveSession(endpoints)
        with session:
            return run_live_sim(cfg, session, live, out, stop=stop), out


def run_live_sim(cfg: SimConfig, session, live: LiveSimConfig | None = None, out_dir=None,
                 stop: threading.Event | None = None, ready: threading.Event | None = None) -> dict:
    """Run the robot of `cfg` on `session` (datasets.live.LiveSession) until `stop` or the duration."""
    from datasets.live_codec import IMU, LASERSCAN, ODOMETRY, POINTCLOUD2, TFMESSAGE, TWIST, MessageBuilder
    from datasets.live_heap import settle_heap
    from datasets.live_signals import interrupt_while_starting
    from datasets.sim.mounting import static_transforms

    live = live or LiveSimConfig()
    stop = stop or threading.Event()
    # 1. The robot, its sensors, the wire (a signal meanwhile interrupts: the loop alone looks at `stop`).
    with interrupt_while_starting(stop):
        from datasets.sim.closed_loop import ClosedLoopSim

        sim = ClosedLoopSim(cfg, start_xy=live.start_xy, start_yaw_rad=live.start_yaw_rad)
    builder = MessageBuilder(session.cfg.distro, "ouster")
    command = _Command()
    session.subscribe(live.cmd_vel_topic, TWIST, command.set)
    pub_odom = session.publisher(live.odom_topic, ODOMETRY)
    pub_tf = session.publisher(live.tf_static_topic, TFMESSAGE)
    pub_truth = session.publisher(live.ground_truth_topic, ODOMETRY) if live.ground_truth_topic else None
    pub_scan = (session.publisher(live.points_topic, POINTCLOUD2) if live.sensor == "points"
                else session.publisher(live.scan_topic, LASERSCAN))
    imu = None
    if live.sensor == "points" and live.imu_topic and cfg.imu.enabled:
        from datasets.cdr_fast import imu_to_cdr
        from datasets.sim.live_imu import LiveImu

        imu = LiveImu(cfg.imu, sim.mounts["imu_link"], live.control_rate_hz, cfg.seed)
        pub_imu = session.publisher(live.imu_topic, IMU)
    tf_static = static_transforms(sim.mounts, cfg.tf_static, cfg.seed)
    if out_dir is not None:  # the map a localiser can load before the robot moves
        from datasets.map_io import save_map

        Path(out_dir).mkdir(parents=True, exist_ok=True)
        save_map(sim.ground_truth_map(), Path(out_dir) / "ground_truth_map.yaml")
    # Sweeps from a standing sensor: every point carries the sweep's stamp (nothing to deskew).
    scan_record = sim.scan3d if live.sensor == "points" else sim.scan2d
    with interrupt_while_starting(stop):
        scan_record()  # builds the ray-casting scene (about a second) before the clock starts
    settle_heap()

    # 2. The loop: one plant step per tick, sensors when due, sleeping off the rest of the tick.
    dt_s = 1.0 / live.control_rate_hz
    odom_every = max(1, int(round(live.control_rate_hz / cfg.odometry.rate_hz)))
    scan_every = max(1, int(round(live.control_rate_hz / cfg.lidar.rate_hz)))
    epoch_ns = time.time_ns() - int(round(sim.plant.t_s * 1e9))
    stamps, poses = [], []
    counts = {"odom": 0, "scans": 0, "imu": 0, "late_ticks": 0}
    if ready is not None:
        ready.set()
    log.info("%s", ready_line(session, live, sim.pose(), imu is not None, bool(tf_static)))
    wall0, next_tf = time.monotonic(), 0.0
    slipped_s = 0.0  # wall time the schedule gave up: a starved node slows down rather than step blind
    pace = PaceNotice(live.real_time_factor)
    k = 0
    while not stop.is_set():
        t_s = k * dt_s
        if live.duration_s is not None and t_s >= live.duration_s:
            break
        now = time.monotonic() - wall0
        if now >= next_tf:
            pub_tf.put(builder.tf(tf_static, epoch_ns + int(round(sim.plant.t_s * 1e9))))
            next_tf = now + live.tf_static_every_s
        stamps.append(epoch_ns + int(round(sim.plant.t_s * 1e9)))
        poses.append(sim.pose())
        sample = None if imu is None else imu.add(stamps[-1], poses[-1])
        if sample is not None:
            pub_imu.put_bytes(imu_to_cdr(sample.stamp_ns, sample.frame, sample.gyro, sample.accel))
            counts["imu"] += 1
        if k % odom_every == 0:
            pub_odom.put(builder.record(_restamp(sim.wheel_odometry(), epoch_ns))[1])
            counts["odom"] += 1
            if pub_truth is not None:
                state = sim.state
                pub_truth.put(builder.record(WheelOdometry(
                    stamps[-1], sim.pose(), np.array([state.v_mps, 0.0, 0.0]), np.array([0.0, 0.0, state.omega_radps]),
                    "map", "base_link"))[1])
        if k % scan_every == 0:
            pub_scan.put(builder.record(_restamp(scan_record(), epoch_ns))[1])
            counts["scans"] += 1
        v, omega = command.get(t_s, live.cmd_timeout_s)
        sim.step(v, omega, dt_s)
        k += 1
        wait = wall0 + slipped_s + k * dt_s / live.real_time_factor - time.monotonic()
        if wait > 0:
            stop.wait(wait)
        else:
            counts["late_ticks"] += 1
            # More than a tick behind: catching up would drive on the last command with no one
            # able to react (as Gazebo, simulated time runs slower than the wall clock instead).
            if wait < -dt_s / live.real_time_factor:
                slipped_s -= wait
                if line := pace.check(k * dt_s, time.monotonic() - wall0, slipped_s):
                    log.warning("%s", line)

    # 3. What happened, and the truth.
    summary = {"scenario": cfg.scenario, "sensor": live.sensor, "sim_s": k * dt_s, "wall_s": time.monotonic() - wall0,
               "odometry_messages": counts["odom"], "scan_messages": counts["scans"],
               "imu_messages": counts["imu"], "late_ticks": counts["late_ticks"],
               "slipped_s": slipped_s,
               "commands_received": command.count,
               "final_pose_xy_yaw": [float(sim.state.x_m), float(sim.state.y_m), float(sim.state.yaw_rad)]}
    if out_dir is not None and stamps:
        from datasets.trajectory_io import write_tum

        write_tum(Path(out_dir) / "ground_truth.tum",
                  Trajectory(np.array(stamps, np.int64), np.array(poses), "map", "base_link"))
    return summary
