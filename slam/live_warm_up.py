"""The live localiser's path run once on synthetic data before the first real scan: the decoders
of the subscribed types, the filter's passes, deskew, slice and the outputs' encoders, so that
compiled kernels and serialisers are ready (the first call of each compiles or loads for up to a
second)."""

from __future__ import annotations

import numpy as np

from datasets.records import LaserScan2D, LidarScan


def warm_up(pf, builder, cfg, map_frame: str) -> None:
    """pf : slam.particle_filter.ParticleFilter.  builder : datasets.live_codec.MessageBuilder.
    cfg : slam.live_localize_config.LiveLocalizeConfig."""
    from datasets import live_codec
    from datasets.records import Trajectory
    from mapping.errors import MappingError
    from mapping.projection import load_far_fill
    from slam.extrinsics import resolve  # noqa: F401  (imported here, not on the first scan: ~30 ms)
    from slam.live_slice import planar_slice
    from slam.odometry_history import OdometryHistory
    from slam.particle_filter import beam_scan_from_laser

    sources = [live_codec.POINTCLOUD2, live_codec.LASERSCAN] if cfg.scan_source == "auto" else \
        [live_codec.POINTCLOUD2 if cfg.scan_source == "points" else live_codec.LASERSCAN]
    # The IMU's too where it levels the sweeps: the first sample would otherwise come after the first sweep.
    levels = cfg.localize.level_sweeps and cfg.scan_source != "scan"
    live_codec.warm_up(sources + [live_codec.ODOMETRY, live_codec.TFMESSAGE, live_codec.POSE_COV_STAMPED]
                       + ([live_codec.IMU] if levels else []), builder.distro)
    if levels:
        import slam.base_tilt  # noqa: F401  (imported here, not on the first sweep)
    n = 360
    # The range cap of the slices (a LaserScan's own cap is known only once one comes).
    range_max = cfg.localize.slice_range_max_m if cfg.scan_source != "scan" else 30.0
    scan = LaserScan2D(0, -np.pi, 2 * np.pi / n, np.full(n, 5.0), 0.1, range_max, "warm_up")
    pf.warm_up(beam_scan_from_laser(scan, np.eye(4)))
    builder.pose_with_covariance_cdr(0, map_frame, np.zeros(3), np.eye(3))
    builder.transform_cdr(map_frame, cfg.odom_frame, np.zeros(3), 0)
    builder.pose_array_cdr(0, map_frame, pf.particles)
    angles = np.linspace(-np.pi, np.pi, 2000)
    points = np.column_stack([5 * np.cos(angles), 5 * np.sin(angles), np.linspace(-1.0, 1.0, 2000)])
    sweep = LidarScan(0, points, np.linspace(0, 1e8, 2000).astype(np.int64), "warm_up")
    track = OdometryHistory.of(Trajectory(np.array([0, 100_000_000]), np.stack([np.eye(4), np.eye(4)]), "odom"),
                               "warm-up")
    try:
        planar_slice(sweep, track, np.eye(4), 50_000_000, cfg.localize)
    except MappingError:
        pass
    load_far_fill()  # the synthetic sweep has no point beyond the ground's reach
