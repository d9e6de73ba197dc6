"""`build_session_map`: several recordings of one site into one graph and one map.

Each bag runs the odometry; the keyframes of all sessions go into one loop-closure graph
(sessions linked by place recognition and verification, no shared start assumed); each bag's
scans then go into one grid with its optimised trajectory, in the map frame (session 0's
odometry frame). `--prior-map DIR` adds the bag of an earlier `orchard-map` run as session 0.
A bag that stops reading mid-stream ends the sessions there: the bags before it and its part up to
the damage are joined into the map (its keyframes and grid pass read it up to its last pose), the
later bags are not read, and the line says what the map covers.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable

from slam.errors import PartialRunError, SlamError


def prior_map_bag(prior_dir: Path) -> Path:
    """The input bag of an earlier `orchard-map` run (its summary.json names it)."""
    summary = Path(prior_dir) / "summary.json"
    if not summary.is_file():
        raise SlamError(f"--prior-map {prior_dir}: no summary.json of an orchard-map run there")
    bag = Path(json.loads(summary.read_text()).get("input", ""))
    if not bag.exists():
        raise SlamError(f"--prior-map {prior_dir}: its input bag {bag} is gone")
    return bag


def build_session_map(sources: list[Path], out_dir, config=None, progress: Callable | None = None,
                      lidar_topic: str | None = None, ground_truths: list | None = None,
                      imu_topic: str | None = None, odom_topic: str | None = None) -> dict:
    """Map of several bags (3D LiDAR) in one frame -> the summary (also summary.json).

    ground_truths : per bag a TUM file of the base frame (or None): ATE per session."""
    from datasets.bags import BagReader
    from datasets.cli_common import to_json, write_text_whole
    from slam.loop_pipeline import Session, close_session_loops
    from slam.map_pipeline import MapPipelineConfig, _write_outputs
    from slam.pipeline import run_odometry

    cfg = config or MapPipelineConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sources = [Path(s) for s in sources]
    missing = [str(s) for s in sources if not s.exists()]
    if missing:
        raise SlamError(f"input not found: {', '.join(missing)}")
    ground_truths = list(ground_truths or []) + [None] * (len(sources) - len(ground_truths or []))
    wall0 = time.perf_counter()
    summary: dict = {"input": [str(s) for s in sources], "sessions": [], "warnings": []}
    sessions, stopped = [], None
    for n, (bag, gt) in enumerate(zip(sources, ground_truths)):
        with BagReader(bag) as reader:
            lidar = reader.find_topic("lidar", lidar_topic)
        if lidar is None:
            raise SlamError(f"several sessions need 3D LiDAR bags: no PointCloud2 topic in {bag}")
        try:
            result = run_odometry(bag, out / f"session{n}", cfg.odometry, lidar_topic=lidar, imu_topic=imu_topic,
                                  odom_topic=odom_topic, ground_truth=gt, progress=progress)
        except PartialRunError as exc:  # the map of what read: this bag up to its damage, no later bag
            stopped, result = exc, exc.result
            summary.update({"complete": False, "stopped_session": n, "stopped_at_s": result.summary["stopped_at_s"],
                            "error": str(exc.cause)})
        summary["sessions"].append({k: v for k, v in result.summary.items() if not isinstance(v, (dict, list))})
        summary["warnings"] += [f"session {n} ({bag.name}): {w}" for w in result.warnings]  # printed as orchard-map's
        sessions.append(Session(bag, lidar, result.trajectory, result.base_frame, gt,
                                None if stopped is None else int(result.trajectory.stamps_ns[-1])))
        if stopped is not None:
            break
    trajectories = close_session_loops(sessions, cfg.loop_closure, cfg.odometry, out, summary)
    builder, used = None, []
    for n, (s, trajectory) in enumerate(zip(sessions, trajectories)):
        builder, t = _session_grid(s, trajectory, out / f"trajectory_session{n}.tum", cfg, progress, summary, builder)
        used.append(t)
    summary["poses"] = f"{len(sessions)} session{'s' * (len(sessions) > 1)}, odometry + loop closure"
    _write_outputs(out, builder, cfg, used[0], False, summary)
    summary["wall_s"] = time.perf_counter() - wall0
    write_text_whole(out / "summary.json", to_json(summary) + "\n")
    if stopped is not None:
        raise PartialRunError(f"{stopped.cause}; {_covered(summary, len(sessions) - 1, len(sources), out)}",
                              stopped.cause, stopped.result) from None
    return summary


def _session_grid(s, trajectory, poses: Path, cfg, progress, summary: dict, builder):
    """One session's scans into the map's grid (`builder`, made for the first) with its loop-closed poses
    (written to `poses` and read back, as `orchard-map --poses` reads them); a stopped session's up to
    its last pose. -> the builder and the poses of the scans mapped."""
    from datasets.trajectory_io import write_tum
    from slam.map_pipeline import _read_poses, grid_of_poses, mapped_poses

    write_tum(poses, trajectory)
    trajectory = _read_poses(poses, default_body="")
    builder, done = grid_of_poses(s.bag, s.lidar, trajectory, cfg.odometry.base_frame, trajectory.body, cfg, progress,
                                  summary, builder, keep_points=False, end_ns=s.end_ns)
    return builder, mapped_poses(done, trajectory.frame)


def _covered(summary: dict, n: int, n_bags: int, out: Path) -> str:
    """What the map of a run stopped in bag `n` covers: 'the map in OUT covers the bag before it and this
    one up to 9.900 s; the bag after it was not read'."""
    before = "" if n == 0 else "the bag before it and " if n == 1 else f"the {n} bags before it and "
    line = f"the map in {out} covers {before}{'this one' if n else 'this bag'} up to {summary['stopped_at_s']:.3f} s"
    later = n_bags - 1 - n
    if later:
        line += "; the bag after it was not read" if later == 1 else f"; the {later} after it were not read"
    return line
