"""`orchard-localize --live`: AMCL as a long-lived process on the live transport.

Subscribes `points` (PointCloud2, sliced through the map's height band as offline) or `scan`
(LaserScan), `odom`, `imu` (levels the sweeps on the base's tilt; `--imu-topic` names another, as
offline), `tf_static`, `tf` (for the mounts a robot publishes there unchanging,
`slam.live_inputs.TfMounts`) and `initialpose`; publishes per processed scan `amcl_pose`
(PoseWithCovarianceStamped, stamped with the scan's header stamp and giving the pose at that
stamp), `tf` (map -> odom, in the robot's own odometry frame) and, throttled, `particle_cloud`.
This module runs the session and writes the results folder; the parts, one job each:

- `slam.live_localize_config`: the settings (`LiveLocalizeConfig`, `LiveTopics`);
- `slam.live_inputs`: what arrives, in bounded buffers (the newest scan wins, every scan passed
  over is counted), and silence of the scan source;
- `slam.live_sweep_stamps`: where a sweep's header stamp lies (`--lidar-header-stamp`, else the
  first sweeps' arrival), as offline;
- `slam.live_localizer`: the step per scan (`LiveLocalizer.spin_once`), the filter as offline;
- `slam.live_publish`: what is published;
- `slam.live_stats` and `slam.live_outputs`: the run's timings and rows, for its summary and files.

Defined behaviour for a misbehaving stream:
- malformed payloads: counted per topic and logged (rate-limited) by the transport, skipped;
- scans with a stamp not after the last processed one: dropped ("duplicate", "out_of_order");
- scans the odometry does not reach (before its window, after it by more than the allowed
  extrapolation, or across a gap): dropped ("no_odometry"), but for one ahead of the odometry (at
  start-up, a sweep before any odometry), held until the odometry over it comes, a newer scan
  does or `slam.live_inputs.ODOMETRY_HOLD_S` pass; odometry jumps are bridged
  (`slam.live_odometry`); scans whose frame has no extrinsic yet (configured, on `tf_static`, on
  `tf` once two messages agree, or the URDF; a transform on `tf` that changes is never one):
  dropped ("no_extrinsics");
- a scan source silent for `sensor_timeout_s`: logged and counted in `sensor_gaps`; nothing is
  published meanwhile, and the first pose after it comes from a fresh scan;
- an estimate the filter flags `lost` is not published on amcl_pose (counted in `lost_scans`); lost
  on every scan, the node says so while it runs (rate-limited) and as it stops.
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

import numpy as np

from slam.config import LocalizeConfig
from slam.errors import SlamError
from slam.live_localize_config import SCAN_SOURCES, LiveLocalizeConfig, LiveTopics
from slam.live_localizer import LiveLocalizer

__all__ = ["SCAN_SOURCES", "LiveLocalizeConfig", "LiveLocalizer", "LiveTopics", "live_command", "live_topics",
           "run_live_localization"]
log = logging.getLogger("orchard.localize")


def run_live_localization(map_path, out_dir, live_cfg=None, cfg: LiveLocalizeConfig | None = None,
                          initial_pose: str | np.ndarray | None = None, ground_truth=None,
                          stop: threading.Event | None = None, ready: threading.Event | None = None) -> dict:
    """Localise live until `stop` is set; write trajectory.tum, covariance.csv, map_to_odom.tum,
    localization.png, config.yaml and summary.json into `out_dir`; return the summary.

    live_cfg : datasets.live.LiveConfig (endpoints, key style).  ready : set once subscribed.
    """
    from datasets.cli_common import to_json, write_text_whole
    from datasets.config import dump_yaml
    from datasets.live import LiveConfig, LiveSession
    from datasets.live_heap import settle_heap
    from datasets.live_signals import interrupt_while_starting
    from slam.live_outputs import StreamingRun
    from slam.live_stats import localisation_warning
    from slam.localize_outputs import accuracy, draw_localization
    from slam.localize_pipeline import load_localization_map, load_reference, parse_initial_pose, reference_gap_ns

    cfg = cfg or LiveLocalizeConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stop = stop or threading.Event()
    grid = load_localization_map(map_path)
    if isinstance(initial_pose, str):
        initial_pose = parse_initial_pose(initial_pose)
    reference = load_reference(ground_truth, grid, None) if ground_truth is not None else None
    wall0 = time.monotonic()
    with LiveSession(live_cfg or LiveConfig()) as session:
        with interrupt_while_starting(stop):  # the warm-up: seconds that do not look at `stop`
            node = LiveLocalizer(grid, session, cfg, initial_pose)
        # The files are opened once the start can no longer be refused: a refused one leaves `out` as it was.
        node.run_rows = rows = StreamingRun(out, grid.frame)
        settle_heap()
        try:
            node.run(stop, ready)
        finally:
            rows.close()
        stopped = time.monotonic()
        summary = {"map": str(map_path), "frame": grid.frame, "listen": list(session.cfg.listen),
                   "connect": list(session.cfg.connect), **node.summary()}
        if "points" in node.inputs.buffers:
            summary["lidar_header_stamp"] = node.inputs.sweep_stamps.position
    if lost := localisation_warning(summary):
        log.warning("warning: %s", lost)  # the whole run's count, as offline
    phases = {"close_s": time.monotonic() - stopped}
    summary["wall_s"] = time.monotonic() - wall0
    if rows.count and (reference is not None or cfg.picture):
        run = rows.full_run()
        if reference is not None:
            summary["ground_truth"] = str(ground_truth)
            gap_ns = reference_gap_ns(ground_truth, scan_matched=False, reference=reference)
            summary.update(accuracy(run, reference, cfg.localize.converged_error_m, gap_ns, node.restarted_ns))
            if not summary["matched"]:
                log.warning("%s", _unscored(ground_truth, reference, run.stamps_ns))
        if cfg.picture:
            draw_localization(out / "localization.png", run, grid, reference)
    phases["files_s"] = time.monotonic() - stopped
    summary["shutdown_s"] = phases
    write_text_whole(out / "config.yaml", dump_yaml(cfg))
    write_text_whole(out / "summary.json", to_json(summary) + "\n")
    log.info("stopped; results in %s after %.2f s", out, time.monotonic() - stopped)
    return summary


def _unscored(path, reference, stamps_ns) -> str:
    """Why a run against ground truth has no error figures: no scan has a reference pose near it
    (offline, such a file is refused before the run; live, the scans' times are known only now)."""
    from slam.localize_pipeline import stamps_span

    which = (f"the one scan ({stamps_span(stamps_ns)}) has no" if len(stamps_ns) == 1 else
             f"none of the {len(stamps_ns)} scans ({stamps_span(stamps_ns)}) has a")
    return (f"no scan was scored: {which} pose of the ground truth {path} ({stamps_span(reference.stamps_ns)}) near it: "
            "another clock?")


# Offline options the live node has no use for, and why: given, they would be ignored without a word.
_OFFLINE_ONLY = {
    "--odometry": "the odometry comes on the odom topic (--odom-topic names another)",
    "--start": "scans are localised as they come (orchard-replay --start / --end replays a part of a bag)",
    "--end": "scans are localised as they come (orchard-replay --start / --end replays a part of a bag)",
}


def live_command(source, map_path, output, localize_cfg: LocalizeConfig, live_cfg, initial_pose, ground_truth,
                 lidar_topic: str | None, scan_topic: str | None, odom_topic: str | None,
                 offline: dict | None = None, imu_topic: str | None = None) -> tuple[dict, Path]:
    """`orchard-localize --live`: the options of the offline command mapped onto the live node, run
    until SIGINT/SIGTERM; returns the summary and the results folder. offline : option -> value
    given of the offline-only options (None where not given); any given is refused. A topic given is
    checked as a key before the map is read (a bad name: one line)."""
    from datasets.results_folder import results_dir
    from datasets.live_signals import stop_on_signals

    if source is not None:
        raise SlamError(f"--live takes no SOURCE ({source}): scans and odometry come over Zenoh")
    for option, value in (offline or {}).items():
        if value is not None:
            raise SlamError(f"--live takes no {option} ({value}): {_OFFLINE_ONLY[option]}")
    logging.basicConfig(format="orchard-localize: %(message)s", level=logging.INFO)
    topics = live_topics(live_cfg, lidar_topic, scan_topic, odom_topic, imu_topic)
    source_kind = "scan" if scan_topic else "points" if lidar_topic else "auto"
    cfg = LiveLocalizeConfig(localize=localize_cfg, topics=topics, scan_source=source_kind)
    out = results_dir("orchard-localize", output)
    with stop_on_signals() as stop:
        summary = run_live_localization(map_path, out, live_cfg, cfg, initial_pose, ground_truth, stop=stop)
    return summary, out


def live_topics(live_cfg, lidar_topic: str | None = None, scan_topic: str | None = None,
                odom_topic: str | None = None, imu_topic: str | None = None) -> LiveTopics:
    """The topics of the command's options (None: the default name), each given one checked as the
    key it subscribes to under `live_cfg` (datasets.live.LiveConfig: namespace, key style): a name
    that is not a ROS name is refused in one line naming the option."""
    from datasets.live_codec import IMU, LASERSCAN, ODOMETRY, POINTCLOUD2
    from datasets.live_config import LiveConfig, TransportError, key_expr

    given = {"--lidar-topic": (lidar_topic, POINTCLOUD2), "--scan-topic": (scan_topic, LASERSCAN),
             "--odom-topic": (odom_topic, ODOMETRY), "--imu-topic": (imu_topic, IMU)}
    for option, (topic, msgtype) in given.items():
        if topic is None:
            continue
        try:
            key_expr(topic, msgtype, live_cfg or LiveConfig())
        except TransportError as exc:
            raise SlamError(f"{option}: {exc}") from None
    defaults = LiveTopics()
    return LiveTopics(points=lidar_topic or defaults.points, scan=scan_topic or defaults.scan,
                      odom=odom_topic or defaults.odom, imu=imu_topic or defaults.imu)
