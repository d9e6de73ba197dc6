"""The voxel map's changes, kept while a moving start's level may still change: levelled again,
they are made again in the turned frame, as if the run had started level."""

from __future__ import annotations

import numpy as np

from slam.registration import ScanMatcher


# Map changes kept for a moving start's second levelling, since the map's last reset (the first
# levelling at the initialisation resets it): it comes once the registrations span MOVING_FIT_S,
# 15-25 sweeps later at 10 Hz.
MAP_CHANGES_KEPT = 100


class MapChanges:
    """The matcher's map, changed through `update` and `reset`; `keep` False logs nothing (a
    LiDAR-only run, a static start, a level that is final)."""

    def __init__(self, matcher: ScanMatcher, keep: bool):
        self.matcher = matcher
        self.keep = keep
        # Since the last reset (or the first scan). None: more than MAP_CHANGES_KEPT since then.
        self.changes: list[tuple] | None = []

    def update(self, body: np.ndarray, T_world_body: np.ndarray) -> None:
        """Insert the body points (N, 3) at T_world_body (4, 4)."""
        self.matcher.update_map(body, T_world_body)
        self._log(body, T_world_body)

    def reset(self, points_world: np.ndarray) -> None:
        """Replace the map by the world points (N, 3)."""
        self.matcher.reset_map(points_world)
        self._log(points_world, None)

    def stop(self) -> None:
        """The level is final: keep nothing more."""
        self.keep, self.changes = False, None

    def turn(self, T_fix: np.ndarray, again: bool = False) -> None:
        """Turn the map by T_fix (4, 4). `again` (a moving start levelled again): the changes are
        made again turned, where they were kept; a reset with the turned map points would make the
        last sweeps searchable before their delay (ATE +1.1 mm on the drive-off bag of
        tests/test_odometry_pipeline.py)."""
        if not (again and self.keep and self.changes is not None):
            self.reset(self.matcher.map_points() @ T_fix[:3, :3].T)
            return
        changes = self.changes
        self.stop()
        self.matcher.reset_map(np.empty((0, 3)))
        for points, T in changes:  # from the last reset on, or from the first scan
            if T is None:
                self.matcher.reset_map(points @ T_fix[:3, :3].T)
            else:
                self.matcher.update_map(points, T_fix @ T)

    def _log(self, points: np.ndarray, T_world_body: np.ndarray | None) -> None:
        """Body points and pose; world points and None for a reset. Beyond MAP_CHANGES_KEPT since
        the last reset the second levelling resets the map with its turned points instead."""
        if not self.keep:
            return
        if T_world_body is None:  # a reset replaces all that came before
            self.changes = []
        if self.changes is not None:
            self.changes.append((points, T_world_body))
            if len(self.changes) > MAP_CHANGES_KEPT:
                self.changes = None
