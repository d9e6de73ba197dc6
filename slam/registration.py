"""Scan-to-map registration on a KISS-ICP-style voxel map, and the information it carries.

KISS-ICP's bindings return only a pose and expose no correspondences or normals. The map here is
slam/map_index.py: it fills and forgets by KISS-ICP's rules, grows with each scan, caches normals
and rebuilds nothing per scan. A subsample of the scan is registered on it point-to-plane with
KISS-ICP's adaptive threshold and robust weights; the Gauss-Newton Hessian at convergence is the
factor's information, so directions the geometry does not observe (along a row of trunks) stay weak.
"""

from __future__ import annotations

from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from datasets.transforms import exp_so3, nearest_rigid
from slam.coarse_registration import off_ground
from slam.config import IcpConfig, ScanConfig
from slam.map_index import Clearance, MapIndex, load_kernels, voxel_subsample
from slam.stage_clock import NO_CLOCK, timed

# The map's changes run in one worker thread, in the order asked: a scan's insert overlaps the next
# scan's deskewing and preintegration (the index's kernels release the GIL), and whatever reads the
# map waits for them first, so every registration sees the map it saw when they ran inline.
_MAP_WORKER = ThreadPoolExecutor(max_workers=1, thread_name_prefix="map-insert")
# The ground a sensor's height is measured on (ScanMatcher.sensor_height): a 2.65 m mast's lowest beam
# (-15 deg) reaches it at 10 m, and within 20 m an orchard's slopes move it by centimetres.
SENSOR_GROUND_RADIUS_M = 20.0


@dataclass(frozen=True)
class _LastFit:
    """What a registration of `points` source points leaves for registering them again: the
    subsample's indices (M,), its Clearance, its last matches (M,) and the map's change count."""

    points: int
    chosen: np.ndarray
    clearance: Clearance
    match: np.ndarray
    map_changes: int


@dataclass(frozen=True)
class Registration:
    """T_world_body (4, 4); information (6, 6) in GTSAM's Pose3 tangent order (rotation, translation)."""

    T_world_body: np.ndarray
    information: np.ndarray
    correspondences: int
    eigenvalues: np.ndarray      # (6,) of the Hessian, ascending
    translation_ratio: float     # smallest / largest eigenvalue of the translation block
    degenerate: bool
    threshold_m: float
    iterations: int = 0          # point-to-plane Gauss-Newton iterations to convergence
    final_step: float = 0.0      # |last step| (rad and m): below refine_convergence, converged
    stalled: bool = False        # gave up still stepping far (register's give_up_stalled)


class ScanMatcher:
    """Voxel map (KISS-ICP's rules, slam/map_index.py) + KISS-ICP's adaptive threshold and robust
    kernel, point-to-plane registration with an information estimate. KISS-ICP's own map object is
    kept only for the methods where KISS-ICP registers (it needs it); otherwise the index, which
    holds the same points, is the map."""

    def __init__(self, scan: ScanConfig, icp: IcpConfig):
        from kiss_icp.pybind import kiss_icp_pybind as kp

        self._kp = kp
        self.scan, self.icp = scan, icp
        self._map = self._registration = None
        if icp.method != "point_to_plane":
            # Made only where used: KISS-ICP's first registration object in a process sets the
            # thread count of all later ones (a static TBB limit); the coarse stage's asks for one
            # thread, and with two its sums, and so the whole run, differed from run to run.
            self._map = kp._VoxelHashMap(voxel_size=scan.map_voxel_m, max_distance=scan.max_range_m,
                                         max_points_per_voxel=scan.max_points_per_voxel)
            self._registration = kp._Registration(max_num_iterations=icp.max_iterations,
                                                  convergence_criterion=icp.convergence, max_num_threads=icp.threads)
        self._threshold = None  # made at the first registration: `_adaptive_threshold`
        load_kernels()  # here, not on the first scans that use them
        self._index = self._new_index()
        self._since_prune = 0
        self._delayed: deque[tuple[np.ndarray, np.ndarray]] = deque()  # (map points, sensor position) not yet searchable, oldest first
        self._recent: deque[tuple[np.ndarray, np.ndarray]] | None = None  # (world points, sensor position): remember_sweeps
        self._rng = np.random.default_rng(0)
        self._structure_rng = np.random.default_rng(1)  # _subsample
        self._change: Future | None = None  # the map change in flight (_MAP_WORKER)
        self._map_changes = 0  # changes asked for so far: a registration's clearance holds while none follows
        self._last_fit: _LastFit | None = None  # what register_again reuses
        self.sensor_in_body: np.ndarray | None = None  # the LiDAR's origin (3,) in the body frame, where known
        self.sensor_axis_in_body: np.ndarray | None = None  # the LiDAR's spin axis (3,) in the body frame, where known
        # for this sensor's mount, from the first insert on (_mount_settings)
        self._normal_neighbours, self._correlation_points = icp.normal_neighbours, icp.correlation_points
        self._on_its_side = False
        self._delay_scans = icp.index_delay_scans  # for this sensor's height, from the first insert on
        self._height_measured = False
        self.clock = NO_CLOCK  # a pipeline's StageClock when the run is timed

    @timed("voxel subsample")
    def insert_subset(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) -> indices of the points that go into the map: one per insert voxel. Taken before
        deskewing, so only these points are deskewed (the choice barely depends on the skew)."""
        return voxel_subsample(points, self.scan.insert_voxel_m)

    def source_of(self, insert: np.ndarray) -> np.ndarray:
        """The subsample of the insert points (M, 3) that is registered: one per source voxel."""
        return insert[self.source_index(insert)]

    @timed("voxel subsample")
    def source_index(self, insert: np.ndarray) -> np.ndarray:
        """Indices of `source_of`'s points in the insert points (M, 3)."""
        return voxel_subsample(insert, self.scan.source_voxel_m)

    def voxelize(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) -> (source points to register, points to insert into the map)."""
        insert = points[self.insert_subset(points)]
        return self.source_of(insert), insert

    @timed("registration")
    def register(self, source: np.ndarray, T_guess: np.ndarray, halve_far_steps: bool = False,
                 give_up_stalled: bool = False) -> Registration:
        """Align `source` (N, 3, body frame) to the map starting from `T_guess` (4, 4).
        `halve_far_steps`: the steps far from the end on every other point; `give_up_stalled`: stop
        where the steps stay long (icp.stall_iterations; _gauss_newton), not `converging` then.

        KISS-ICP's point-to-point solution is biased towards "no motion" along a row: the rings a
        16-beam sensor draws on flat ground and canopy move with the sensor. A point-to-plane
        refinement on the map's normals, started from the guess, removes that bias; the
        along-row direction is then observed by the trunks only, as it should be.
        """
        return self._register(source, T_guess, None, halve_far_steps, give_up_stalled)

    @timed("registration")
    def register_again(self, source: np.ndarray, T_guess: np.ndarray, halve_far_steps: bool = False) -> Registration:
        """`register` of the last registration's points again, moved by centimetres (deskewed anew:
        the same N points in the same order) or started elsewhere, the map unchanged since: its
        subsample, its matches as the searches' first bound and its clearance are kept, so the
        first linearisation searches again only where points moved out of their clearance (a fresh
        one searches every point: 3-4x a later iteration's cost). Otherwise as `register`."""
        last = self._last_fit
        if last is None or last.points != len(source) or last.map_changes != self._map_changes:
            return self._register(source, T_guess, None, halve_far_steps)
        return self._register(source, T_guess, last, halve_far_steps)

    def _register(self, source: np.ndarray, T_guess: np.ndarray, last: "_LastFit | None",
                  halve_far_steps: bool, give_up_stalled: bool = False) -> Registration:
        self._settle()
        if self._threshold is None:
            self._threshold = self._adaptive_threshold(source)
        sigma = float(self._threshold._compute_threshold())
        if self.icp.method in ("kiss", "kiss_point_to_plane"):
            T = np.asarray(self._registration._align_points_to_map(
                points=self._kp._Vector3dVector(source), voxel_map=self._map, initial_guess=nearest_rigid(T_guess),
                max_correspondance_distance=3.0 * sigma, kernel=sigma))
        else:
            T = T_guess
        if last is None:
            chosen = self._subsample(source, T)
            clearance, hint = Clearance(len(chosen)), None  # the later iterations skip the searches it proves needless
        else:
            chosen, clearance, hint = last.chosen, last.clearance, last.match
        sub = source[chosen]
        H, g, n, match = self._linearise(sub, T, sigma, hint, clearance)
        if self.icp.method != "kiss":
            T, H, n, iterations, step, match, stalled = self._gauss_newton(sub, T, sigma, H, g, n, match, clearance,
                                                                           halve_far_steps, give_up_stalled)
        else:
            iterations, step, stalled = 0, 0.0, False
        self._last_fit = _LastFit(len(source), chosen, clearance, match, self._map_changes)
        T = nearest_rigid(T)
        self._threshold._update_model_deviation(model_deviation=nearest_rigid(np.linalg.inv(T_guess) @ T))
        return self._result(T, H, n, sigma, iterations, step, stalled)

    def _adaptive_threshold(self, source: np.ndarray):
        """KISS-ICP's adaptive threshold with its rotation term at the range that 90 % of the first
        registered scan's points (N, 3, body frame) are within, not at max_range_m: a rotation error
        moves nearly all points by no more than that, and in an orchard most are within a few metres
        of a 60 m maximum (a 1 deg error of a noisy gyro's prediction: 1.05 m at 60 m, grew the
        threshold to 1.8 m). At the median range a throttled fast drive's turns (2 m between scans)
        went astray."""
        typical_m = float(np.percentile(np.linalg.norm(source, axis=1), 90)) if len(source) else self.scan.max_range_m
        return self._kp._AdaptiveThreshold(initial_threshold=self.icp.initial_threshold_m,
                                           min_motion_th=self.icp.min_motion_m, max_range=typical_m)

    def _subsample(self, source: np.ndarray, T: np.ndarray) -> np.ndarray:
        """Indices of the points of `source` (N, 3, body frame at T) that are registered: a random
        hessian_points of them, and more off the ground where fewer than structure_share x
        hessian_points of those are (icp config); the ground's share is kept."""
        count = self.icp.hessian_points
        if len(source) <= count:
            return np.arange(len(source))
        chosen = self._rng.choice(len(source), count, replace=False)
        if self.icp.structure_share == 0:
            return chosen
        structure = off_ground(source @ T[:3, :3].T + T[:3, 3])
        missing = round(self.icp.structure_share * count) - int(structure[chosen].sum())
        if missing <= 0:
            return chosen
        structure[chosen] = False
        spare = np.flatnonzero(structure)
        # Drawn from a stream of their own: the subsamples of later scans stay those without them.
        extra = self._structure_rng.choice(spare, min(missing, len(spare)), replace=False)
        return np.concatenate([chosen, extra])

    def converging(self, reg: Registration) -> bool:
        """Whether `reg` converged, or ran out of iterations while still creeping (steps below
        unconverged_step: along a weakly observed direction, near where it would stop); a stalled
        one did not."""
        if reg.stalled:
            return False
        return reg.iterations < self.icp.refine_iterations or reg.final_step <= self.icp.unconverged_step

    def _gauss_newton(self, p, T, sigma, H, g, n, match, clearance, halve_far_steps=False, give_up_stalled=False):
        """Damped point-to-plane Gauss-Newton from T; steps capped at the threshold (translation) and
        icp.refine_max_rotation_step_rad (rotation). Returns T, H, the count, the iterations, the
        last step's norm (0 without a step), the last matches and whether it stalled.

        With `give_up_stalled` it stops after icp.stall_iterations or more where each of the last
        three steps was longer than icp.stall_step: a registration out of its basin (a guess 18 deg
        off) steps 0.06-0.15 m an iteration as long as it runs, one that converges has shrunk its
        steps by then; the search that follows a stalled one need not wait for the iterations' end.
        A stalled one's H and count are those of its last step's points (half of them, maybe): it is
        searched, and registered again where the search keeps it.

        With `halve_far_steps`, while the steps are longer than icp.unconverged_step the pose is far
        from its end (a guess degrees off, the 10 iterations before a search): every other point
        steers such a step as well as all of them, at half the cost; the steps near the end, and so
        H and the count the registration returns, use all of them. The LiDAR-only step asks for it;
        the LIO step's few far steps (a start on the move) keep all points: on half of them the
        late-IMU starts of tests/test_odometry_pipeline.py reached ATE 0.0144 / 0.0140 m against
        0.0124 untouched."""
        min_count = max(30, len(p) // 10)
        done, step, partial, long_steps, stalled = 0, 0.0, False, 0, False
        stall_after = self.icp.stall_iterations if give_up_stalled and self.icp.stall_iterations > 0 else None
        every_other = slice(0, None, 2)
        for _ in range(self.icp.refine_iterations):
            if n < min_count:
                break
            delta, far = self._step(H, g, sigma)
            far = far and halve_far_steps
            T_new = _retract(T, delta)
            if far:
                half = clearance.part(every_other)
                H_new, g_new, n_new, half_match = self._linearise(p[every_other], T_new, sigma, match[every_other], half)
                clearance.put(every_other, half)
                match = match.copy()
                match[every_other] = half_match
                n_new *= 2
            else:
                H_new, g_new, n_new, match = self._linearise(p, T_new, sigma, match, clearance)
            if n_new < min_count:
                break
            T, H, g, n, partial = T_new, H_new, g_new, n_new, far
            done += 1
            step = float(np.linalg.norm(delta))
            if step < self.icp.refine_convergence:
                break
            long_steps = long_steps + 1 if step > self.icp.stall_step else 0
            if stall_after is not None and stall_after <= done < self.icp.refine_iterations and long_steps >= 3:
                stalled = True
                break
        if partial and not stalled:  # out of iterations while still far (a stalled one is searched first)
            H, g, n, match = self._linearise(p, T, sigma, match, clearance)
        if done == self.icp.refine_iterations:
            # Out of iterations: whether it is still stepping (`converging`) is told by the step it
            # would take next on all its points, not by the last one, taken on half of them maybe.
            step = float(np.linalg.norm(self._step(H, g, sigma)[0]))
        return T, H, n, done, step, match, stalled

    def _step(self, H: np.ndarray, g: np.ndarray, sigma: float) -> tuple[np.ndarray, bool]:
        """The damped Gauss-Newton step (6,) of the system H, g, capped, and whether it is far from
        the end (longer than icp.unconverged_step before the caps)."""
        damping = self.icp.refine_damping * np.trace(H) / 6 + 1e-9
        delta = -np.linalg.solve(H + damping * np.eye(6), g)
        far = bool(np.linalg.norm(delta) > self.icp.unconverged_step)
        delta[:3] *= min(1.0, self.icp.refine_max_rotation_step_rad / max(np.linalg.norm(delta[:3]), 1e-12))
        delta[3:] *= min(1.0, sigma / max(np.linalg.norm(delta[3:]), 1e-12))
        return delta, far

    def _linearise(self, p: np.ndarray, T: np.ndarray, sigma: float, hint: np.ndarray | None = None,
                   clearance: Clearance | None = None):
        """Point-to-plane Gauss-Newton system at T with KISS-ICP's robust weights: H (6, 6), g (6,),
        count, and the matches (N,) that seed the next iteration's search (one compiled pass,
        slam/map_index.py: MapIndex.plane_system; `clearance` as there)."""
        # The search radius is bounded: it sets the cost of a query (the cells within it) when the
        # threshold has grown after large deviations; the coarse stage covers larger ones.
        return self._index.plane_system(p, T, min(3.0 * sigma, self.icp.max_correspondence_m), sigma,
                                        self._normal_neighbours, hint, clearance)

    def update_map(self, insert: np.ndarray, T_world_body: np.ndarray) -> None:
        """Insert the body points (N, 3) at T_world_body (4, 4), in the map's thread."""
        self._change_map(self._update_map, np.array(insert, dtype=np.float64), np.array(T_world_body, dtype=np.float64))

    def _change_map(self, change, *args) -> None:
        """Run `change(*args)` in the map's thread after the change before it; returns at once."""
        self._settle()
        self._change = _MAP_WORKER.submit(change, *args)
        self._map_changes += 1

    def _settle(self) -> None:
        """Wait for the map change in flight (its error is raised here)."""
        if self._change is not None:
            change, self._change = self._change, None
            change.result()

    @timed("map insert")
    def _update_map(self, insert: np.ndarray, T_world_body: np.ndarray) -> None:
        T = nearest_rigid(T_world_body)
        if self._map is not None:
            self._map._update(self._kp._Vector3dVector(insert), T)
        # A scan's points join the map at once but become searchable only index_delay_scans later:
        # the rings a 16-beam sensor draws on the ground move with it, and matched against the last
        # scans' rings the point-to-plane solution is drawn towards "no motion" along a row (60 s
        # bench bag: 0.13 m ATE without the delay, 0.017 m with 20 scans). For the same reason the
        # map forgets only beyond max_range_m, as KISS-ICP's does: pruning at 40 m let fresher
        # points replace established ones and doubled the ATE of a 356 m run. The first scan is
        # searchable at once.
        # The rings are the problem only while the sensor is near where they were drawn: scans far
        # apart (a throttled topic, a car) become searchable once it has moved index_delay_m on.
        world = insert @ T[:3, :3].T + T[:3, 3]
        if not self._height_measured:
            self._delay_scans, self._height_measured = self._delay_for_height(world, T), True
            self._on_its_side = self._lies_on_its_side(T)
            self._normal_neighbours, self._correlation_points = self._mount_settings(T)
        if self._recent is not None:
            self._recent.append((world, T[:3, 3].copy()))
        self._index_sweep(world, T[:3, 3])
        self._since_prune += 1
        if self._since_prune >= self.icp.index_prune_scans:
            self._index.prune(T[:3, 3], self.scan.max_range_m)
            self._since_prune = 0

    def _index_sweep(self, world: np.ndarray, position: np.ndarray) -> None:
        """A sweep's world points into the index, searchable after the delay (update_map)."""
        self._delayed.append((self._index.add(world), position.copy()))
        while self._delayed and (self._index.searchable == 0 or self._delay_over(position)):
            self._index.publish(self._delayed.popleft()[0])

    def _delay_over(self, position: np.ndarray) -> bool:
        """Whether the oldest delayed sweep may be searched, the sensor now at `position`: after
        index_delay_scans once the sensor has moved index_delay_min_m on (0 by default: the count
        alone), or once it has moved index_delay_m, or after index_delay_max_scans (icp config)."""
        moved = np.linalg.norm(position - self._delayed[0][1])
        waited = len(self._delayed)
        return (moved > self.icp.index_delay_m or waited > self.icp.index_delay_max_scans
                or (waited > self._delay_scans and moved >= self.icp.index_delay_min_m))

    @property
    def delay_scans(self) -> int:
        """The scans a sweep waits before it is searchable: index_delay_scans, for this sensor's
        height from the first insert on."""
        self._settle()
        return self._delay_scans

    def _delay_for_height(self, world: np.ndarray, T: np.ndarray) -> int:
        """index_delay_scans, grown in proportion to the LiDAR's height above the ground beyond
        index_delay_height_m: the rings it draws on the ground lie at distances set by that height
        (h / tan of each beam's depression), so a higher sensor must move on proportionally further
        before its sweeps are matched. The height is measured on the first
        sweep's world points (N, 3) with the body at T (4, 4): the sensor above the median of its
        ground (`off_ground`'s) within SENSOR_GROUND_RADIUS_M."""
        height = self.sensor_height(world, T)
        if not np.isfinite(height) or height <= self.icp.index_delay_height_m:
            return self.icp.index_delay_scans
        return int(round(self.icp.index_delay_scans * height / self.icp.index_delay_height_m))

    @property
    def mount_settings(self) -> tuple[int, float]:
        """(normal neighbours, correlation points) in use: the icp config's, or its sideways_* ones for
        a LiDAR on its side, from the first insert on."""
        self._settle()
        return self._normal_neighbours, self._correlation_points

    @property
    def on_its_side(self) -> bool:
        """Whether the LiDAR lies on its side (_lies_on_its_side), from the first insert on."""
        self._settle()
        return self._on_its_side

    def _lies_on_its_side(self, T: np.ndarray) -> bool:
        """Whether the LiDAR's spin axis leans more than sideways_tilt_deg from the vertical, the body
        at the first insert's pose T (4, 4), levelled; False where the axis is not known."""
        return self.sensor_axis_in_body is not None and self.mount_tilt_deg(T) > self.icp.sideways_tilt_deg

    def _mount_settings(self, T: np.ndarray) -> tuple[int, float]:
        """(normal neighbours, correlation points) for the LiDAR's spin axis with the body at the first
        insert's pose T (4, 4), levelled: a LiDAR on its side (axis more than sideways_tilt_deg from the
        vertical) draws its rings up the trunks and along the travel line, each ring a vertical line
        whose few neighbours across it lie one ring spacing away, and its matches crowd into fewer
        places (icp config: sideways_*)."""
        if not self._lies_on_its_side(T):
            return self.icp.normal_neighbours, self.icp.correlation_points
        return self.icp.sideways_normal_neighbours, self.icp.sideways_correlation_points

    def mount_tilt_deg(self, T: np.ndarray) -> float:
        """The angle (deg) of the LiDAR's spin axis from the world's vertical, the body at T (4, 4); nan
        where the axis is not known."""
        if self.sensor_axis_in_body is None:
            return float("nan")
        axis = T[:3, :3] @ self.sensor_axis_in_body
        return float(np.degrees(np.arccos(min(1.0, abs(axis[2]) / np.linalg.norm(axis)))))

    def sensor_height(self, world: np.ndarray, T: np.ndarray) -> float:
        """The LiDAR's height (m) above the ground of a sweep's world points (N, 3), the body at T
        (4, 4); nan where its position in the body is not known or it sees no ground near it."""
        if self.sensor_in_body is None:
            return float("nan")
        sensor = T[:3, :3] @ self.sensor_in_body + T[:3, 3]
        ground = ~off_ground(world, centre_xy=sensor[:2], radius_m=SENSOR_GROUND_RADIUS_M)
        ground &= np.linalg.norm(world[:, :2] - sensor[:2], axis=1) <= SENSOR_GROUND_RADIUS_M
        return float(sensor[2] - np.median(world[ground, 2])) if ground.any() else float("nan")

    def remember_sweeps(self, count: int) -> None:
        """Keep the last `count` sweeps inserted from now on, for restart_map."""
        self._settle()
        self._recent = deque(maxlen=count)

    def restart_map(self) -> None:
        """The map of the remembered sweeps only, built by update_map's rules as if the odometry had
        started with them: what it registered before them (a start in motion) is forgotten. Ends
        the remembering."""
        self._change_map(self._restart_map)

    @timed("map insert")
    def _restart_map(self) -> None:
        sweeps, self._recent = list(self._recent), None
        if self._map is not None:
            self._map._clear()
            self._map._add_points(self._kp._Vector3dVector(np.concatenate([w for w, _ in sweeps])))
        self._index = self._new_index()
        self._delayed.clear()
        for world, position in sweeps:
            self._index_sweep(world, position)

    def reset_map(self, points_world: np.ndarray) -> None:
        """Replace the map's content (e.g. after re-levelling the odometry frame)."""
        self._change_map(self._reset_map, np.array(points_world, dtype=np.float64))

    @timed("map insert")
    def _reset_map(self, points_world: np.ndarray) -> None:
        if self._map is not None:
            self._map._clear()
            self._map._add_points(self._kp._Vector3dVector(points_world))
        self._index = self._new_index()
        self._index.insert(points_world)
        self._delayed.clear()

    def map_points(self) -> np.ndarray:
        """(M, 3) world points of the local map."""
        self._settle()
        return self._index.voxel_points()

    def map_points_near(self, centre_xy: np.ndarray, radius_m: float) -> np.ndarray:
        """(M, 3) those of `map_points` within `radius_m` of `centre_xy` (2,) horizontally, in its order."""
        self._settle()
        return self._index.voxel_points_near(centre_xy, radius_m)

    def _new_index(self) -> MapIndex:
        return MapIndex(self.scan.map_voxel_m, self.scan.max_points_per_voxel, line_ratio=self.icp.line_ratio,
                        refresh_share=self.icp.normal_refresh_share)

    def _result(self, T: np.ndarray, H: np.ndarray, count: int, sigma: float, iterations: int, step: float,
                stalled: bool = False) -> Registration:
        scale = 1.0 / (self.icp.point_sigma_m**2 * self._correlation_points)
        ev_t = np.linalg.eigvalsh(H[3:, 3:])
        ratio = float(ev_t[0] / ev_t[-1]) if ev_t[-1] > 0 else 0.0
        return Registration(T, H * scale, count, np.linalg.eigvalsh(H), ratio,
                            ratio < self.icp.degenerate_ratio, sigma, iterations, step, stalled)


def _retract(T: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """T Exp(delta), delta = (rotation (3,), translation (3,)) in the body frame (first order in translation)."""
    out = T.copy()
    out[:3, :3] = T[:3, :3] @ exp_so3(delta[:3])
    out[:3, 3] = T[:3, 3] + T[:3, :3] @ delta[3:]
    return out
