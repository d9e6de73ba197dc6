"""`build_map`: odometry (or given poses), then the occupancy grid, cleanup and the results files.

Inputs: a bag with a 3D LiDAR topic (odometry runs unless `poses` is given), a bag with a planar
LaserScan topic (poses from `poses`, else 2D SLAM on the scans and the bag's wheel odometry), or a
CARMEN log (poses from `poses`: a corrected CARMEN log or a TUM file; else 2D SLAM on the log's
scans and odometry, `slam.slam2d`; with `laser_slam: false` the odometry alone), or a KITTI/PCD
frame folder (as a 3D LiDAR bag; its poses, when present, the ground truth). Writes into
`out_dir`: `map.yaml/.pgm` (as built), `map_clean.yaml/.pgm`, `trajectory.tum` (the poses the map
was built from), the 3D map `map.pcd` (3D input only), `map.png`, `config.yaml`, `summary.json`,
and `map_evidence.npz` (per-cell hit counts, read by `orchard-clean-map` when it cleans map.yaml),
each whole or not at all (`datasets.atomic_write`).
After 2D SLAM also `loop_closures.csv` and `trajectory.png` (`slam.slam2d_pipeline`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from datasets.carmen import is_carmen_log
from datasets.errors import DatasetError
from datasets.pcd import write_pcd
from datasets.records import LaserScan2D, LidarScan, Trajectory
from datasets.transforms import invert
from mapping.builder import MapBuilder
from mapping.config import MappingConfig
from slam.config import OdometryConfig
from slam.deskew import deskew_along, poses_at_ns
from slam.errors import PartialRunError, SlamError
from slam.extrinsics import resolve_scanner
from slam.loop_closure import LoopClosureConfig
from slam.slam2d_config import Slam2dConfig

# Poses per sweep for the grid, 1.6 ms apart at 10 Hz. benchmarks/mapping_quality.py: 64 raise the
# cleaned map's F1 from odometry poses 0.9475 -> 0.9492 against 16 at the same CPU; the odometry's
# 1024 cost 1.5 ms more a scan and gain nothing further (0.9486).
GRID_BUCKETS = 64
PICTURE_SIDE_PX = 2000  # map.png's panels: finer maps are drawn at a coarser cell


@dataclass
class MapPipelineConfig:
    """Settings of `orchard-map`: the odometry that makes the poses and the mapping that uses them."""

    mapping: MappingConfig = field(default_factory=MappingConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    loop_closure: LoopClosureConfig = field(default_factory=LoopClosureConfig)  # 3D bags after odometry
    scan_stride: int = 1            # use every n-th scan for the grid
    max_pose_gap_s: float = 0.5     # a scan further than this from any pose is skipped
    map_voxel_m: float = 0.1        # voxel of the 3D map written when poses are given
    laser_slam: bool = True         # planar laser without --poses: 2D SLAM (else the odometry alone)
    slam2d: Slam2dConfig = field(default_factory=Slam2dConfig)

    def __post_init__(self):
        if self.scan_stride < 1:
            raise ValueError("scan_stride must be at least 1")
        if self.max_pose_gap_s <= 0 or self.map_voxel_m <= 0:
            raise ValueError("max_pose_gap_s and map_voxel_m must be positive")


# --- poses ----------------------------------------------------------------------------------
def _read_poses(path: Path, default_body: str = "base_link") -> Trajectory:
    """A TUM file (its body `default_body` where no '# frame:' line names one), or a corrected CARMEN
    log (its laser poses)."""
    path = Path(path)
    if is_carmen_log(path):
        from datasets.carmen_reference import read_corrected_poses

        return read_corrected_poses(path, body="laser")
    from datasets.trajectory_io import read_tum

    return read_tum(path, default_body=default_body)


def poses_at(trajectory: Trajectory, stamps_ns: np.ndarray, max_gap_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """Poses interpolated at `stamps_ns` (N,) -> (valid (N,) bool, poses (N, 4, 4)); a stamp is valid
    inside the trajectory's span and within `max_gap_ns` of a pose."""
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    t = trajectory.stamps_ns
    j = np.clip(np.searchsorted(t, stamps_ns), 0, len(t) - 1)
    nearest = np.minimum(np.abs(t[j] - stamps_ns), np.abs(t[np.maximum(j - 1, 0)] - stamps_ns))
    valid = (stamps_ns >= t[0]) & (stamps_ns <= t[-1]) & (nearest <= max_gap_ns)
    return valid, poses_at_ns(t, trajectory.poses, stamps_ns)


def deskewed_points(scan: LidarScan, trajectory: Trajectory, T_base_lidar: np.ndarray, buckets: int = GRID_BUCKETS):
    """The scan's points (N, 3) in the trajectory frame, each moved with the trajectory's pose at
    its bucket's time (`slam.deskew.deskew_along`) -> points, T_world_lidar and T_world_base at the
    scan stamp."""
    points, T_world_base = deskew_along(trajectory.stamps_ns, trajectory.poses, scan.points, scan.point_stamps_ns,
                                        T_base_lidar, buckets, scan.stamp_ns)
    return points, T_world_base @ T_base_lidar, T_world_base


# --- inputs ---------------------------------------------------------------------------------
def _slam_poses(scans: list[LaserScan2D], T_odom_laser: np.ndarray, cfg: MapPipelineConfig, summary: dict,
                progress):
    """(T_world_laser (N, 4, 4) by 2D SLAM, its Slam2dResult) of scans with odometry laser poses."""
    from slam.pose2d import to_matrix4
    from slam.slam2d_pipeline import run_slam2d

    result = run_slam2d(scans, T_odom_laser, cfg.slam2d, progress)
    summary["slam2d"] = result.summary
    summary.setdefault("warnings", []).extend(result.warnings)
    T = to_matrix4(result.poses_xyt)
    if T_odom_laser is not None:
        T[:, 2, 3] = T_odom_laser[:, 2, 3]
    return T, result


def _carmen_observations(path: Path, poses_path, cfg: MapPipelineConfig, summary: dict, progress=None):
    """(scans, T_world_laser (N, 4, 4), trajectory of base poses, Slam2dResult or None)."""
    from datasets.carmen import mapped_laser, read_carmen
    from datasets.carmen_reference import reference_for_scans

    log, note = mapped_laser(read_carmen(path))
    if not log.scans:
        raise SlamError(f"{path}: no laser scans to map")
    summary["laser"] = "front" if log.scans[0].frame == "laser" else "rear (the log's only laser)"
    if note:
        summary.setdefault("warnings", []).append(note)
    if poses_path is not None and is_carmen_log(Path(poses_path)):
        idx, reference = reference_for_scans(log, poses_path, body="laser")
        summary["poses"] = f"corrected CARMEN log {poses_path}"
        T_world_laser, frame = reference.poses, reference.frame
    elif poses_path is not None:
        reference = _read_poses(Path(poses_path))
        valid, T_world_base = poses_at(reference, log.scan_stamps_ns, int(cfg.max_pose_gap_s * 1e9))
        idx = np.flatnonzero(valid)
        _refuse_no_scan_posed(path, reference.stamps_ns, log.scan_stamps_ns, idx)
        T_world_laser, frame = T_world_base[idx] @ log.T_base_laser, reference.frame
        summary["poses"] = f"TUM {poses_path} (base frame)"
    elif cfg.laser_slam:
        idx = np.arange(len(log.scans))
        T_world_laser, slam = _slam_poses(log.scans, log.scan_laser_poses.poses, cfg, summary, progress)
        frame = log.scan_laser_poses.frame
        summary["poses"] = "2D SLAM on the log's scans and odometry"
    else:
        idx = np.arange(len(log.scans))
        T_world_laser, frame = log.scan_laser_poses.poses, log.scan_laser_poses.frame
        summary["poses"] = "the log's own odometry"
    if len(idx) < len(log.scans):
        summary.setdefault("warnings", []).append(_poses_miss_scans(Path(poses_path), log.scan_stamps_ns, idx))
    keep = np.arange(0, len(idx), cfg.scan_stride)
    scans = [log.scans[i] for i in idx[keep]]
    T_world_laser = T_world_laser[keep]
    stamps = np.array([s.stamp_ns for s in scans], np.int64)
    trajectory = Trajectory(stamps, T_world_laser @ invert(log.T_base_laser), frame)
    return scans, T_world_laser, trajectory, (slam if poses_path is None and cfg.laser_slam else None)


def _refuse_no_scan_posed(source: Path, pose_stamps_ns: np.ndarray, scan_stamps_ns: np.ndarray, idx: np.ndarray) -> None:
    """The 3D path's refusal where poses were given to none (`idx` empty) of the scans."""
    if idx.size == 0:
        t, s = pose_stamps_ns / 1e9, scan_stamps_ns / 1e9
        raise SlamError(f"no scan of {source} lies within the poses' time span (poses {t[0]:.3f}-{t[-1]:.3f} s, "
                        f"scans {s[0]:.3f}-{s[-1]:.3f} s: another clock?)")


def _poses_miss_scans(poses_path: Path, stamps_ns: np.ndarray, idx: np.ndarray) -> str:
    """The warning for --poses that give poses to `idx` (some) of the scans stamped `stamps_ns` (N,) alone."""
    t, s = stamps_ns[idx] / 1e9, stamps_ns / 1e9
    return (f"{poses_path.name} gives poses to {idx.size} of the {s.size} scans (poses {t[0]:.3f}-{t[-1]:.3f} s, "
            f"scans {s[0]:.3f}-{s[-1]:.3f} s): only those are mapped")


def _wheel_trajectory(reader, odom: str, tf, cfg: MapPipelineConfig, summary: dict) -> Trajectory | None:
    """The base's poses from the wheel odometry on `odom`, moved from its child frame onto the base
    (as orchard-odometry and orchard-localize do); None, with a warning, where no transform joins
    them and scan matching can map alone."""
    from slam.wheel_increments import odometry_mount, poses_in_base, unknown_mount

    records = [r for _, r in reader.records([odom])]
    base = cfg.odometry.base_frame
    T_base_child = odometry_mount(records[0].child_frame, base, tf, cfg.odometry.urdf)
    if T_base_child is None:
        line = unknown_mount(odom, records[0].child_frame, base)
        if not cfg.laser_slam:
            raise SlamError(f"{line}: give --poses, or leave laser_slam on to map it by scan matching alone")
        summary.setdefault("warnings", []).append(f"{line}: mapped by scan matching alone")
        return None
    summary["poses"] = f"wheel odometry {odom}"
    poses = poses_in_base(np.stack([r.T_odom_base for r in records]), T_base_child)
    return Trajectory(np.array([r.stamp_ns for r in records]), poses, records[0].frame)


def _bag_scan_observations(reader, topic: str, poses_path, cfg: MapPipelineConfig, summary: dict, progress,
                           odom_topic: str | None = None):
    """(scans, T_world_sensor (N, 4, 4), trajectory of base poses) of a planar-scan bag."""
    tf = reader.static_transforms()
    if poses_path is not None:
        trajectory = _read_poses(Path(poses_path))
        summary["poses"] = f"{poses_path}"
    else:
        odom = reader.find_topic("odom", odom_topic)
        if odom is None and not cfg.laser_slam:
            raise SlamError("a LaserScan bag without wheel odometry needs poses: give --poses (TUM or corrected "
                            "CARMEN log), or leave laser_slam on to map it by scan matching alone")
        trajectory = None
        if odom is not None:
            trajectory = _wheel_trajectory(reader, odom, tf, cfg, summary)
    scans = [r for _, r in reader.records([topic], progress=progress)]
    if not scans:
        raise SlamError(f"no LaserScan messages on {topic}")
    _, ext = resolve_scanner("laser", scans[0].frame, cfg.odometry.base_frame, None, None, tf, cfg.odometry.urdf)
    T_base_laser, summary["extrinsics_scan"] = ext.T_base_sensor, ext.source
    slam = None
    if trajectory is None:  # scan matching alone: the first scan's base pose is the map's origin
        T_slam, slam = _slam_poses(scans, None, cfg, summary, progress)
        valid, T_world_base, frame = np.ones(len(scans), bool), T_slam @ invert(T_base_laser), "map"
        T_world_base[:, 2, 3] = 0.0
        summary["poses"] = "2D SLAM on the scans alone (no odometry: constant-velocity guess)"
    else:
        stamps_ns = np.array([s.stamp_ns for s in scans], np.int64)
        valid, T_world_base = poses_at(trajectory, stamps_ns, int(cfg.max_pose_gap_s * 1e9))
        frame = trajectory.frame
        if poses_path is not None:
            _refuse_no_scan_posed(Path(reader.path), trajectory.stamps_ns, stamps_ns, np.flatnonzero(valid))
            if not valid.all():
                summary.setdefault("warnings", []).append(_poses_miss_scans(Path(poses_path), stamps_ns,
                                                                            np.flatnonzero(valid)))
    if trajectory is not None and poses_path is None and cfg.laser_slam:
        valid_idx = np.flatnonzero(valid)
        T_slam, slam = _slam_poses([scans[i] for i in valid_idx], T_world_base[valid_idx] @ T_base_laser, cfg,
                                   summary, progress)
        T_world_base[valid_idx] = T_slam @ invert(T_base_laser)
        summary["poses"] = f"2D SLAM on the scans and {summary['poses']}"
    idx = np.flatnonzero(valid)[::cfg.scan_stride]
    stamps = np.array([scans[i].stamp_ns for i in idx], np.int64)
    used = Trajectory(stamps, T_world_base[idx], frame)
    return [scans[i] for i in idx], T_world_base[idx] @ T_base_laser, used, slam


# --- outputs --------------------------------------------------------------------------------
def _write_outputs(out: Path, builder: MapBuilder, cfg: MapPipelineConfig, trajectory: Trajectory,
                   write_trajectory: bool, summary: dict) -> None:
    from datasets.cli_common import write_text_whole
    from datasets.config import dump_yaml
    from datasets.map_io import save_map
    from datasets.pictures import draw_top_view, grid_image, side_by_side
    from datasets.records import OccupancyGrid
    from mapping.cleanup import clean_map, uncleaned_report
    from mapping.evidence import evidence_path, write_evidence

    grid, hits, weak = builder.finish()
    save_map(grid, out / "map.yaml")
    write_evidence(evidence_path(out / "map.yaml"), hits, weak)
    hits = _protecting_hits(hits, cfg.mapping.cleanup.protect_hits)  # the cleanup holds 1 byte a cell of them
    t0 = time.perf_counter()
    if (grid.data == OccupancyGrid.FREE).any():
        cleaned, report = clean_map(grid, cfg.mapping.cleanup, trajectory_xy=trajectory.positions_xyz[:, :2],
                                    hits=hits, weak=weak)
    else:  # every pass keeps, removes or fills around free cells: without any it fills the unseen as occupied
        cleaned, report = grid, uncleaned_report(grid, "no free cell")
        scans = "one scan" if builder.scans == 1 else f"{builder.scans} scans"
        summary.setdefault("warnings", []).append(
            f"the map has no free cell: its {scans} crossed no cell often enough to clear it (a cell "
            f"reads free below probability {cfg.mapping.grid.free_probability:g}, after several scans' misses); "
            f"map_clean.yaml is the map as built: map a longer recording")
    summary["cleanup_s"] = time.perf_counter() - t0
    del hits
    save_map(cleaned, out / "map_clean.yaml")
    if write_trajectory:
        from datasets.trajectory_io import write_tum

        write_tum(out / "trajectory.tum", trajectory)
    built_px, cleaned_px = _picture_grid(grid), _picture_grid(cleaned)
    top = draw_top_view(None, {"trajectory": trajectory.positions_xyz[:, :2]}, grid=cleaned_px)  # a panel of map.png
    side_by_side(out / "map.png", [grid_image(built_px), grid_image(cleaned_px), top],
                 ["as built", "cleaned", "trajectory"])
    del built_px, cleaned_px
    write_text_whole(out / "config.yaml", dump_yaml(cfg))
    summary.update({
        "map_shape": list(grid.shape), "resolution_m": grid.resolution_m, "origin_xy": list(grid.origin_xy),
        "frame": grid.frame, "cleanup": report["passes"], "cleanup_rounds": report["rounds"],
        "site": report["site"], "tree_rows": report["rows"],
        "occupied_cells": report["after"]["occupied"], "free_cells": report["after"]["free"],
        "rays": builder.log_odds.rays_cast, "hits": builder.log_odds.hits_inserted, "scans_mapped": builder.scans,
    })


def _protecting_hits(hits: np.ndarray, protect_hits: int) -> np.ndarray:
    """The hit counts (H, W) as the cleanup reads them, cells hit `protect_hits` times or more
    protected: clipped there into uint8 where it fits (the cleanup's outcome the same)."""
    if protect_hits > np.iinfo(np.uint8).max:
        return hits
    return np.clip(hits, 0, protect_hits, out=np.empty(hits.shape, np.uint8), casting="unsafe")


def _picture_grid(grid):
    """`grid` as map.png draws it: at most PICTURE_SIDE_PX cells a side (`mapping.map_blocks.thumbnail`,
    as orchard-clean-map's picture), so that a fine map's picture holds no RGB copies of all of its cells."""
    from mapping.map_blocks import thumbnail

    return thumbnail(grid, PICTURE_SIDE_PX)


def build_map(source, out_dir, config: MapPipelineConfig | None = None, poses=None,
              progress: Callable[[float, float], None] | None = None, config_path=None,
              lidar_topic: str | None = None, scan_topic: str | None = None, ground_truth=None,
              imu_topic: str | None = None, odom_topic: str | None = None) -> dict:
    """Build `map.yaml` / `map_clean.yaml` and the other results of `orchard-map` into `out_dir`.

    source : bag (3D LiDAR or LaserScan), KITTI/PCD frame folder or CARMEN log.  poses : TUM file (base frame) or corrected
    CARMEN log; given, no odometry runs.  config / config_path : MapPipelineConfig or its YAML.
    ground_truth : TUM file of the base frame; the odometry then reports ATE/RPE against it.
    Returns the summary (also written as summary.json).
    """
    from datasets.cli_common import to_json, write_text_whole
    from datasets.config import load_config

    cfg = config or load_config(MapPipelineConfig, config_path)
    source, out = Path(source), Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if not source.exists():
        raise SlamError(f"input not found: {source}")
    from datasets.kitti import is_frame_folder

    if is_frame_folder(source):
        return _map_frame_folder(source, out, cfg, poses, progress, ground_truth)
    wall0 = time.perf_counter()
    summary: dict = {"input": str(source)}
    builder = None

    if is_carmen_log(source):
        scans, T_world_laser, trajectory, slam = _carmen_observations(source, poses, cfg, summary, progress)
        summary.update(_planar_accuracy(trajectory, ground_truth))
        builder = _grid_from_scans(scans, T_world_laser, cfg, trajectory.frame, progress, summary)
        _write_outputs(out, builder, cfg, trajectory, True, summary)
        _write_slam_outputs(out, slam)
    else:
        from datasets.bags import BagReader

        with BagReader(source) as reader:
            lidar = reader.find_topic("lidar", lidar_topic) if scan_topic is None or lidar_topic else None
            scan = None if lidar else reader.find_topic("scan", scan_topic)  # --scan-topic alone: the planar laser
            if lidar is None and scan is None:
                unread = "".join(f": {line}" for line in reader.unread_lidar()[:1])  # a driver's own format
                raise SlamError(f"no PointCloud2 or LaserScan topic in {source} "
                                f"(topics: {', '.join(sorted(reader.topics)) or 'none'}){unread}")
            if scan is not None:
                if lidar_topic is None and scan_topic is None:  # the 3D LiDAR's own format: said, not guessed
                    summary.setdefault("warnings", []).extend(
                        f"{line}: mapped from the LaserScan {scan} in 2D" for line in reader.unread_lidar())
                scans, T_world_laser, trajectory, slam = _bag_scan_observations(reader, scan, poses, cfg, summary,
                                                                                progress, odom_topic)
                summary.update(_planar_accuracy(trajectory, ground_truth))
                builder = _grid_from_scans(scans, T_world_laser, cfg, trajectory.frame, progress, summary)
        if builder is not None:
            _write_outputs(out, builder, cfg, trajectory, True, summary)
            _write_slam_outputs(out, slam)
        else:
            builder, trajectory, ran_odometry = _grid_from_lidar_bag(source, lidar, poses, cfg, out, progress, summary,
                                                                     ground_truth, imu_topic=imu_topic,
                                                                     odom_topic=odom_topic)
            if not ran_odometry:  # the poses given: scored here, as the odometry scores its own
                summary.update(_planar_accuracy(trajectory, ground_truth))
            _write_outputs(out, builder, cfg, trajectory, not ran_odometry, summary)
    summary["wall_s"] = time.perf_counter() - wall0
    write_text_whole(out / "summary.json", to_json(summary) + "\n")
    if summary.get("complete") is False:  # the odometry stopped at a damaged part of the bag
        raise PartialRunError(f"{summary['error']}; the results up to {summary['stopped_at_s']:.3f} s are in {out}",
                              DatasetError(summary["error"]), None)
    return summary


def _planar_accuracy(trajectory: Trajectory, ground_truth) -> dict:
    """ATE of the mapped base poses of a planar laser's run (2D SLAM, or the poses given; a 3D
    LiDAR's run with poses given too) against
    `ground_truth` (TUM of the base frame, a corrected CARMEN log, or a Trajectory: a frame folder's own
    poses) after their SE(2) alignment in the plane (an SE(3) one turns a straight drive about its own
    line). None: nothing."""
    if ground_truth is None:
        return {}
    from datasets.carmen import is_carmen_log
    from datasets.carmen_reference import read_corrected_poses
    from datasets.metrics import DEFAULT_MAX_DT_NS, matched_poses
    from datasets.trajectory_io import associate, read_tum
    from slam.slam2d_eval import trajectory_error

    if isinstance(ground_truth, Trajectory):
        reference, ground_truth = ground_truth, "the frame folder's poses"
    elif is_carmen_log(ground_truth):
        reference = read_corrected_poses(ground_truth, body="base")
    else:
        reference = read_tum(ground_truth)
    if not associate(trajectory.stamps_ns, reference.stamps_ns, DEFAULT_MAX_DT_NS)[0].size:  # as the odometry says it
        t, s = reference.stamps_ns * 1e-9, trajectory.stamps_ns * 1e-9
        disjoint = ": another clock?" if t[-1] < s[0] or t[0] > s[-1] else ""
        raise SlamError(f"no pose of the ground truth {ground_truth} lies within {DEFAULT_MAX_DT_NS * 1e-9:g} s of a "
                        f"scan (ground truth {t[0]:.3f}-{t[-1]:.3f} s, scans {s[0]:.3f}-{s[-1]:.3f} s{disjoint})")
    est, ref, _ = matched_poses(trajectory, reference)
    figures = trajectory_error(*(np.column_stack([T[:, 0, 3], T[:, 1, 3], np.arctan2(T[:, 1, 0], T[:, 0, 0])])
                                 for T in (est, ref)))
    figures["ate_poses"] = figures.pop("poses")  # the summary's "poses" says where the poses came from
    return {"ground_truth": str(ground_truth), **figures}


def _map_frame_folder(folder: Path, out: Path, cfg: MapPipelineConfig, poses, progress, ground_truth) -> dict:
    """A KITTI/PCD frame folder, mapped as orchard-odometry reads it: through a temporary bag of its
    clouds, its poses (when it has them) the ground truth."""
    from datasets.cli_common import to_json, write_text_whole
    from datasets.kitti import frames_as_bag

    with frames_as_bag(folder) as (bag, reference):
        summary = build_map(bag, out, cfg, poses=poses, progress=progress, ground_truth=ground_truth or reference)
    summary["input"] = str(folder)
    write_text_whole(out / "summary.json", to_json(summary) + "\n")
    return summary


def _spans_text(source: Path, lidar: str, trajectory: Trajectory) -> str:
    """'poses A-B s, scans C-D s' (stamps in seconds), for a message about poses that miss the scans."""
    from datasets.bags import BagReader

    with BagReader(source) as reader:
        first_ns, last_ns = reader.time_spans_ns().get(lidar, (reader.start_ns, reader.end_ns))
    t = trajectory.stamps_ns
    return f"poses {t[0] / 1e9:.3f}-{t[-1] / 1e9:.3f} s, scans {first_ns / 1e9:.3f}-{last_ns / 1e9:.3f} s"


def _write_slam_outputs(out: Path, slam) -> None:
    if slam is not None:
        from slam.slam2d_pipeline import write_slam2d_outputs

        write_slam2d_outputs(out, slam)


def _grid_from_scans(scans: list[LaserScan2D], T_world_laser: np.ndarray, cfg: MapPipelineConfig, frame: str,
                     progress, summary: dict) -> MapBuilder:
    builder = MapBuilder(cfg.mapping, frame)
    t0 = time.perf_counter()
    for k, (scan, T) in enumerate(zip(scans, T_world_laser)):  # one bulk update per scan
        builder.add_laser_scan(scan, T)
        if progress is not None and k % 50 == 0:
            progress(k, len(scans))
    summary["grid_s"] = time.perf_counter() - t0
    return builder


def grid_of_poses(source: Path, lidar: str, trajectory, base: str, body: str | None, cfg: MapPipelineConfig, progress,
                  summary: dict, builder: MapBuilder | None, keep_points: bool, end_ns: int | None = None):
    """The scans of `lidar` within reach of `trajectory`'s poses (of `body`, None: the odometry's base)
    into the grid (`builder`, made here for the first session), deskewed, projected and ray cast on both
    cores (`slam.lidar_grid`), up to `end_ns` when given. -> (builder, slam.lidar_grid.GridPass)."""
    from slam.lidar_grid import grid_pass, lidar_extrinsics

    builder = builder or MapBuilder(cfg.mapping, trajectory.frame)  # the map is in the frame of its poses
    T_base_lidar, summary["extrinsics_lidar"] = lidar_extrinsics(source, lidar, base, cfg.odometry, body)
    done = grid_pass(source, lidar, trajectory, T_base_lidar, builder, cfg.max_pose_gap_s, keep_points,
                     cfg.scan_stride, progress=progress, end_ns=end_ns)
    if not done.scans:
        raise SlamError(f"no LiDAR scan of {source} lies within the poses' time span "
                        f"({_spans_text(source, lidar, trajectory)}: another clock?)")
    summary.update({"grid_s": done.wall_s, "grid_cpu_s": done.cpu_s, "grid_workers": done.workers})
    return builder, done


def mapped_poses(done, frame: str) -> Trajectory:
    """The poses of the scans a grid pass mapped (`done`: slam.lidar_grid.GridPass)."""
    return Trajectory(np.array([r.stamp_ns for r in done.scans], np.int64),
                      np.stack([r.T_world_base for r in done.scans]), frame)


def _grid_from_lidar_bag(source: Path, lidar: str, poses, cfg: MapPipelineConfig, out: Path, progress,
                         summary: dict, ground_truth=None, builder: MapBuilder | None = None,
                         imu_topic: str | None = None, odom_topic: str | None = None):
    """Odometry (unless poses are given) and loop closure when the run is long, then a second pass
    over the scans into the grid (into `builder` when given: several sessions, one map)."""
    ran_odometry, stopped = poses is None, None
    if ran_odometry:
        from slam.pipeline import run_odometry

        t0 = time.perf_counter()
        try:
            result = run_odometry(source, out, cfg.odometry, lidar_topic=lidar, imu_topic=imu_topic,
                                  odom_topic=odom_topic, ground_truth=ground_truth, progress=progress)
        except PartialRunError as exc:  # a bag damaged mid-stream: the map of the poses up to there
            stopped, result = exc, exc.result
            summary.update({k: result.summary[k] for k in ("complete", "stopped_at_s", "error")})
        summary["odometry_s"] = time.perf_counter() - t0
        summary["odometry"] = {k: v for k, v in result.summary.items() if not isinstance(v, (dict, list))}
        summary["warnings"] = list(result.warnings)  # orchard-map prints them as orchard-odometry does
        trajectory, base = result.trajectory, result.base_frame
        summary["poses"] = f"odometry ({result.mode})"
        from slam.loop_pipeline import Session, close_session_loops, should_close_loops

        if stopped is None and should_close_loops(cfg.loop_closure, [trajectory]):  # its keyframes read the whole bag
            trajectory = close_session_loops([Session(source, lidar, trajectory, base, ground_truth)], cfg.loop_closure,
                                             cfg.odometry, out, summary)[0]
            summary["poses"] = f"odometry ({result.mode}) + loop closure"
    else:
        trajectory = _read_poses(Path(poses), default_body="")
        base = cfg.odometry.base_frame
        summary["poses"] = str(poses)
    end_ns = None if stopped is None else int(trajectory.stamps_ns[-1])  # a stopped run's up to its damage
    builder, done = grid_of_poses(source, lidar, trajectory, base, None if ran_odometry else trajectory.body, cfg,
                                  progress, summary, builder, keep_points=not ran_odometry, end_ns=end_ns)
    if not ran_odometry:
        cloud = np.vstack([r.sample_xyz for r in done.scans])
        keys = np.unique(np.floor(cloud / cfg.map_voxel_m).astype(np.int64), axis=0, return_index=True)[1]
        write_pcd(out / "map.pcd", cloud[np.sort(keys)])
        trajectory = mapped_poses(done, trajectory.frame)
    return builder, trajectory, ran_odometry

