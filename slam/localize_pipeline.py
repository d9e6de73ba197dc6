"""`run_localization`: a map and a recording in, poses in the map frame and their figures out.

Owns the files and the progress; the estimation itself is `ParticleFilter.update`. The inputs
come from `slam.localize_inputs` (any object with `observations(progress)` and `scan_count`
will do, so a live source can stand in for a recording).
"""

from __future__ import annotations

import json
import time
import warnings
from pathlib import Path
from typing import Callable

import numpy as np
import yaml

from datasets.records import OccupancyGrid, Trajectory
from datasets.transforms import radians_check
from slam.config import LocalizeConfig
from slam.errors import SlamError
from slam.localize_outputs import LocalizationRun, accuracy, planar, summary_figures, write_run_files

MAX_SNAPSHOT_PARTICLES = 3000


def map_frame_of(map_path: Path) -> str:
    """The frame a map is in: a `frame:` key of its YAML (Nav2 ignores unknown keys), else the
    `frame` of the `orchard-map` summary.json beside it, else "map"."""
    map_path = Path(map_path)
    try:
        doc = yaml.safe_load(map_path.read_text())
        if isinstance(doc, dict) and isinstance(doc.get("frame"), str):
            return doc["frame"]
    except (OSError, yaml.YAMLError, UnicodeDecodeError):
        pass  # load_map names what is wrong with the file
    summary = map_path.parent / "summary.json"
    if summary.is_file():
        try:
            frame = json.loads(summary.read_text()).get("frame")
        except (OSError, ValueError, AttributeError):
            frame = None
        if isinstance(frame, str):
            return frame
    return "map"


def load_localization_map(map_path) -> OccupancyGrid:
    """The map, refused when no cell is occupied: the filter would have nothing to weigh scans by."""
    from datasets.map_io import load_map, read_map_metadata
    from slam.sensor_model import free_mask, occupied_mask

    map_path = Path(map_path)
    grid = load_map(map_path, frame=map_frame_of(map_path))
    if not occupied_mask(grid).any():
        free = int(free_mask(grid).sum())
        hint = ("; mode raw reads pixel values 0-100 as occupancy percentages, a map_saver image "
                "(0 occupied, 254 free, 205 unknown) is mode trinary") if read_map_metadata(map_path).mode == "raw" else ""
        raise SlamError(f"map {map_path}: no cell is occupied ({free} free, {grid.data.size - free} not free): "
                        f"scans have nothing to be matched against{hint}")
    return grid


def parse_initial_pose(text: str) -> np.ndarray:
    """'x,y,yaw' (metres, radians) -> (3,). A yaw beyond a full turn was most likely written in
    degrees (orchard-navigate refuses such a waypoint yaw too): the filter started from it lost
    the pose for 9 s."""
    try:
        values = [float(v) for v in str(text).replace(" ", "").split(",")]
    except ValueError:
        values = []
    if len(values) != 3 or not np.isfinite(values).all():
        raise SlamError(f"--initial-pose must be 'x,y,yaw' (metres, radians), got '{text}'")
    if why := radians_check(values[2], "--initial-pose yaw"):
        raise SlamError(why)
    return np.asarray(values)


def load_reference(path, grid: OccupancyGrid, recording) -> Trajectory:
    """Ground truth of base_link in the map's frame: a TUM file, or (for a CARMEN log) its
    corrected log, matched scan by scan."""
    from datasets.carmen import is_carmen_log

    path = Path(path)
    if is_carmen_log(path):
        from datasets.carmen_reference import read_corrected_poses, reference_for_scans

        if recording is None:  # live: the replayed log's scans keep its logger stamps
            reference = read_corrected_poses(path, body="base")
            rising = np.r_[True, np.diff(reference.stamps_ns) > 0]  # a burst's rounded stamps repeat
            reference = Trajectory(reference.stamps_ns[rising], reference.poses[rising], reference.frame, reference.body)
        elif recording.carmen_log is None:
            raise SlamError(f"ground truth {path} is a CARMEN log; it matches only a CARMEN SOURCE")
        else:
            _, reference = reference_for_scans(recording.carmen_log, path, body="base")
    else:
        from datasets.trajectory_io import read_tum

        reference = read_tum(path, default_frame=grid.frame)
    if reference.frame != grid.frame:
        raise SlamError(f"ground truth {path.name} is in frame '{reference.frame}' but the map is in frame "
                        f"'{grid.frame}': the map frame cannot match")
    if reference.body != "base_link":
        raise SlamError(f"ground truth {path.name} describes '{reference.body}', not base_link")
    return reference


def refuse_reference_on_another_clock(path, reference: Trajectory, odometry_ns: tuple[int, int], max_gap_ns: int) -> None:
    """A reference whose poses all lie before or after the recording (stamps from 0 against a bag
    in Unix time) would score no scan: refused before the filter runs, with both spans."""
    lo, hi = int(reference.stamps_ns[0]), int(reference.stamps_ns[-1])
    if hi < odometry_ns[0] - max_gap_ns or lo > odometry_ns[1] + max_gap_ns:
        raise SlamError(f"no pose of the ground truth {path} lies within the recording's time span (ground truth "
                        f"{lo * 1e-9:.3f}-{hi * 1e-9:.3f} s, odometry {odometry_ns[0] * 1e-9:.3f}-"
                        f"{odometry_ns[1] * 1e-9:.3f} s: another clock?)")


def reference_gap_ns(path, scan_matched: bool = True, reference: Trajectory | None = None) -> int:
    """How far from a reference pose a scan may be and still be scored: a corrected CARMEN log
    is matched scan by scan (its own stamps only: the logger bunches stamps of buffered scans);
    live, without the log's scans, within the match window of its rounded stamps; a TUM ground
    truth (`reference`) is interpolated within one median spacing of its poses, at least 10 ms: a
    10 Hz track (GNSS/INS, another run's trajectory) scored no scan posed at mid-sweep, while a
    dropout in it still scores none."""
    from datasets.carmen_reference import DEFAULT_MATCH_DT_NS
    from datasets.carmen import is_carmen_log

    if is_carmen_log(Path(path)):
        return 0 if scan_matched else DEFAULT_MATCH_DT_NS
    spacing_ns = np.diff(reference.stamps_ns) if reference is not None else np.empty(0)
    return max(10_000_000, int(np.median(spacing_ns))) if spacing_ns.size else 10_000_000


def stamps_span(stamps_ns) -> str:
    """'12.300 s', or '12.300-45.600 s' from the first to the last of `stamps_ns` (ns)."""
    first, last = int(stamps_ns[0]) * 1e-9, int(stamps_ns[-1]) * 1e-9
    return f"{first:.3f} s" if len(stamps_ns) == 1 else f"{first:.3f}-{last:.3f} s"


def _unscored(path, reference: Trajectory, stamps_ns, gap_ns: int) -> str:
    """Why a run against ground truth has no error figures (a reference of another part of the
    recording than the scans chosen: one on another clock is refused before the run)."""
    which = (f"the one scan ({stamps_span(stamps_ns)}) does not lie" if len(stamps_ns) == 1 else
             f"none of the {len(stamps_ns)} scans ({stamps_span(stamps_ns)}) lies")
    return (f"no scan was scored: {which} within {gap_ns * 1e-9:g} s of a pose of the ground truth {path} "
            f"({stamps_span(reference.stamps_ns)})")


def _snapshot_indices(count: int, snapshots: int) -> set[int]:
    return set(np.round(np.linspace(0, max(count - 1, 0), snapshots)).astype(int).tolist())


def localize(pf, recording, cfg: LocalizeConfig, progress: Callable | None = None) -> LocalizationRun:
    """Feed every observation of `recording` to the filter `pf`; one row per scan."""
    from slam.particle_filter import beam_scan_from_laser

    run = LocalizationRun()
    snap_at = _snapshot_indices(recording.scan_count, cfg.particle_snapshots)
    def snapshot(stamp_ns: int) -> None:
        particles = np.array(pf.particles, dtype=np.float64)
        step = max(1, particles.shape[0] // MAX_SNAPSHOT_PARTICLES)
        run.snapshots.append((stamp_ns, particles[::step]))

    for k, obs in enumerate(recording.observations(progress)):
        odom_pose = planar(obs.T_odom_base)
        beams = beam_scan_from_laser(obs.scan, obs.T_base_sensor)
        if k == 0:
            snapshot(obs.stamp_ns)  # the cloud the filter starts from
        t0 = time.perf_counter()
        estimate = pf.update(odom_pose, beams, obs.stamp_ns)
        run.add(estimate, odom_pose, (time.perf_counter() - t0) * 1e3)
        if k in snap_at and k > 0:
            snapshot(obs.stamp_ns)
    return run


def _no_scan_reason(recording, start_s: float | None, end_s: float | None, cfg: LocalizeConfig) -> str:
    """Why no scan was localised: the time range held none (no scan was even passed over), the
    sweeps were empty or missed the height band, else the odometry covered none of them."""
    if (start_s is not None or end_s is not None) and not any(recording.skipped.values()):
        bounds = " ".join(f"{word} {value} s" for word, value in (("from", start_s), ("to", end_s)) if value is not None)
        return f"no scan of {recording.path} lies within the time range {bounds} (seconds after its first scan)"
    empty, outside = recording.skipped.get("empty_slice", 0), recording.skipped.get("outside_odometry", 0)
    if empty:  # said as the odometry's span, a robot whose sweeps are all empty was sent to its clocks
        band = f"{cfg.projection.min_height_m:g}-{cfg.projection.max_height_m:g} m above the local ground"
        also = f"; {outside} more lie outside the odometry's time span" if outside else ""
        return (f"no scan of {recording.path} could be localised: {'all ' if not outside else ''}{empty} "
                f"sweep{'s' if empty != 1 else ''} had no point, or none in the map's height band ({band}){also}")
    return f"no scan of {recording.path} lies within the odometry's time span"


def run_localization(map_path, source, out_dir, config: LocalizeConfig | None = None,
                     initial_pose: str | np.ndarray | None = None, ground_truth=None, odometry: str = "wheel",
                     lidar_topic: str | None = None, scan_topic: str | None = None, odom_topic: str | None = None,
                     progress: Callable[[float, float], None] | None = None, recording=None,
                     start_s: float | None = None, end_s: float | None = None, imu_topic: str | None = None) -> dict:
    """Localise SOURCE (bag or CARMEN log) in the map; write the results files into `out_dir`.

    initial_pose : 'x,y,yaw' or (3,) in the map frame; None: global localisation over the map's
    free space. ground_truth : TUM file of base_link in the map's frame (or the corrected CARMEN
    log of a CARMEN SOURCE). odometry : 'wheel', 'lio' or a .tum file. start_s, end_s : the
    scans to use, seconds from the first scan. imu_topic : the IMU that levels the sweeps (None: the
    bag's one IMU topic). recording : an opened source instead of SOURCE
    (e.g. a live one). Returns the summary (also summary.json).
    """
    from datasets.cli_common import to_json, write_text_whole
    from datasets.config import dump_yaml
    from slam.amcl_alternatives import relocalisation_figures
    from slam.localize_inputs import open_recording
    from slam.particle_filter import ParticleFilter

    cfg = config or LocalizeConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    wall0, cpu0 = time.perf_counter(), time.process_time()

    # 1. The map and the start, checked before any input is read.
    grid = load_localization_map(map_path)
    pf = ParticleFilter(grid, cfg.amcl)
    if initial_pose is not None:
        pose = parse_initial_pose(initial_pose) if isinstance(initial_pose, str) else np.asarray(initial_pose, float)
        pf.set_initial_pose(pose)
    else:
        pf.set_global()

    # 2. The inputs and the reference.
    if recording is None:
        recording = open_recording(source, odometry, lidar_topic, scan_topic, odom_topic, cfg, start_s, end_s, imu_topic)
    reference = load_reference(ground_truth, grid, recording) if ground_truth is not None else None
    if reference is not None:
        gap_ns = reference_gap_ns(ground_truth, reference=reference)
        refuse_reference_on_another_clock(ground_truth, reference, recording.odometry.span_ns, gap_ns)

    # 3. The filter over every scan.
    run = localize(pf, recording, cfg, progress)
    if not run.stamps_ns:
        raise SlamError(_no_scan_reason(recording, start_s, end_s, cfg))

    # 4. Results.
    summary: dict = {"input": str(recording.path), "map": str(map_path), "frame": grid.frame,
                     "start": "initial pose" if initial_pose is not None else "global",
                     **recording.description, "skipped": dict(recording.skipped)}
    restarted_ns = pf.relocalisations[-1].stamp_ns if pf.relocalisations else None
    summary.update(summary_figures(run, restarted_ns))
    summary["relocalised"] = relocalisation_figures(pf.relocalisations, run.stamps_ns[0])
    if reference is not None:
        summary["ground_truth"] = str(ground_truth)
        summary.update(accuracy(run, reference, cfg.converged_error_m, gap_ns, restarted_ns))
        if not summary["matched"]:
            warnings.warn(_unscored(ground_truth, reference, run.stamps_ns, gap_ns))
    write_run_files(out, run, grid, reference)
    wall_s = time.perf_counter() - wall0
    summary["wall_s"] = wall_s
    summary["cpu_s"] = time.process_time() - cpu0
    summary["realtime_factor"] = summary.get("duration_s", 0.0) / wall_s if wall_s > 0 else None
    write_text_whole(out / "config.yaml", dump_yaml(cfg))
    write_text_whole(out / "summary.json", to_json(summary) + "\n")
    return summary
