"""`build_session_map`: several recordings of one site into one graph and one map.

Each bag runs the odometry; the keyframes of all sessions go into one loop-closure graph
(sessions linked by place recognition and verification, no shared start assumed); each bag's
scans then go into one grid with its optimised trajectory, in the map frame (session 0's
odometry frame). `--prior-map DIR` adds the bag of an earlier `orchard-map` run as session 0.
A bag that stops reading mid-stream ends the run without a map (the keyframes of the loop closure
read every bag whole): the odometry up to its damage is kept, and the line says where.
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
    from datasets.pcd import write_pcd
    from slam.loop_pipeline import Session, close_session_loops
    from slam.map_pipeline import MapPipelineConfig, _grid_from_lidar_bag, _write_outputs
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
    sessions = []
    for n, (bag, gt) in enumerate(zip(sources, ground_truths)):
        with BagReader(bag) as reader:
            lidar = reader.find_topic("lidar", lidar_topic)
        if lidar is None:
            raise SlamError(f"several sessions need 3D LiDAR bags: no PointCloud2 topic in {bag}")
        try:
            result = run_odometry(bag, out / f"session{n}", cfg.odometry, lidar_topic=lidar, imu_topic=imu_topic,
                                  odom_topic=odom_topic, ground_truth=gt, progress=progress)
        except PartialRunError as exc:
            _stopped(exc, n, len(sources), out, summary)
        summary["sessions"].append({k: v for k, v in result.summary.items() if not isinstance(v, (dict, list))})
        summary["warnings"] += [f"session {n} ({bag.name}): {w}" for w in result.warnings]  # printed as orchard-map's
        sessions.append(Session(bag, lidar, result.trajectory, result.base_frame, gt))
    trajectories = close_session_loops(sessions, cfg.loop_closure, cfg.odometry, out, summary)
    builder, used = None, []
    for n, (s, trajectory) in enumerate(zip(sessions, trajectories)):
        from datasets.trajectory_io import write_tum

        poses = out / f"trajectory_session{n}.tum"
        write_tum(poses, trajectory)
        builder, t, _ = _grid_from_lidar_bag(s.bag, s.lidar, poses, cfg, out, progress, summary, builder=builder)
        used.append(t)
    (out / "map.pcd").unlink(missing_ok=True)  # the grid pass wrote the last session's points only
    summary["poses"] = f"{len(sessions)} sessions, odometry + loop closure"
    _write_outputs(out, builder, cfg, used[0], False, summary)
    summary["wall_s"] = time.perf_counter() - wall0
    write_text_whole(out / "summary.json", to_json(summary) + "\n")
    return summary


def _stopped(exc: PartialRunError, n: int, n_bags: int, out: Path, summary: dict) -> None:
    """Ends a run whose bag `n` stopped mid-stream: summary.json ("complete" false) and a line that says
    what is kept, each read session's odometry folder; then PartialRunError."""
    from datasets.cli_common import to_json, write_text_whole

    result = exc.result
    summary["sessions"].append({k: v for k, v in result.summary.items() if not isinstance(v, (dict, list))})
    summary.update({"complete": False, "stopped_session": n, "stopped_at_s": result.summary["stopped_at_s"],
                    "error": str(exc.cause)})
    write_text_whole(out / "summary.json", to_json(summary) + "\n")
    kept = f"the odometry up to {summary['stopped_at_s']:.3f} s is in {out / f'session{n}'}"
    if n:
        kept += f", that of the bag{'s' * (n > 1)} before it in {', '.join(str(out / f'session{k}') for k in range(n))}"
    later = n_bags - 1 - n
    if later:
        kept += "; the bag after it was not read" if later == 1 else f"; the {later} after it were not read"
    raise PartialRunError(f"{exc.cause}; no map (the loop closure reads every bag whole): {kept}", exc.cause,
                          result) from None
