"""Coarse alignment for when the motion between scans is unknown (from rest, after dropped scans).

The fine registration (slam/registration.py) starts from a prediction and reaches a few times its
adaptive threshold. From rest the prediction is "no motion", and scans of a throttled topic, a
car or a fast robot lie metres apart: the fine stage stops a fraction of the way, and a local
search of any kind is drawn to the nearest look-alike (an orchard row repeats every tree spacing:
KISS-ICP locks on the tree behind). So, coarse to fine:
1. a translation search: the scan's voxels against the map's for every shift of the guess within
   `search_m` (horizontal, plus a voxel up and down), off the ground (its rings move with the
   sensor and match at "no motion"); the best few distinct shifts are candidates, the guess too;
2. a few iterations of KISS-ICP's point-to-point registration from each candidate, scored;
3. the candidates that screened about as well as the best registered to the end, at decreasing
   voxel sizes;
4. the one that puts most scan points near map points wins, if clearly more than the guess.
The cost is that of a few KISS-ICP registrations and one vectorised voxel lookup, whatever the
displacement.
"""

from __future__ import annotations

import numpy as np

from datasets.transforms import nearest_rigid
from slam.map_index import MapIndex, column_floor, voxel_subsample


def off_ground(points: np.ndarray, cell_m: float = 2.0, band_m: float = 0.3, centre_xy=(0.0, 0.0),
               radius_m: float = np.inf) -> np.ndarray:
    """Mask (N,) of the points (N, 3) within `radius_m` of `centre_xy` (horizontally) that lie more
    than `band_m` above the lowest of those in their `cell_m` column: the ground a spinning LiDAR
    sees is drawn as rings centred on the sensor, which move with it, so matched against an earlier
    scan's rings they pull towards "no motion"."""
    return points[:, 2] > column_floor(points, cell_m, centre_xy, radius_m) + band_m


class _Occupancy:
    """The voxels (cells of a grid) that map points occupy within a box of cells [lo, hi], as a
    dense boolean grid: looking up a shifted scan voxel is one index, not a search among keys."""

    def __init__(self, map_cells: np.ndarray, lo: np.ndarray, hi: np.ndarray):
        shape = hi - lo + 1
        self.lo = lo
        self.strides = np.array([shape[1] * shape[2], shape[2], 1], dtype=np.int64)
        rel, size = (map_cells - lo).astype(np.uint64), shape.astype(np.uint64)  # below lo wraps to a huge value
        inside = (rel[:, 0] < size[0]) & (rel[:, 1] < size[1]) & (rel[:, 2] < size[2])
        self.flat = np.zeros(int(np.prod(shape)), dtype=bool)
        self.flat[self.index(map_cells[inside])] = True

    def index(self, cells: np.ndarray) -> np.ndarray:
        """(N,) flat indices of cells (N, 3) inside the box; shifts (S, 3) map to index offsets with `offset`."""
        s = self.strides
        return (cells[:, 0] - self.lo[0]) * s[0] + (cells[:, 1] - self.lo[1]) * s[1] + (cells[:, 2] - self.lo[2])

    def offset(self, shifts: np.ndarray) -> np.ndarray:
        return shifts @ self.strides


def probe_cells(scan_world: np.ndarray, voxel_m: float, probes: int = 500) -> np.ndarray:
    """The voxels (P, 3) that the points (N, 3) occupy, a sample of `probes` of them at most (a
    sample discriminates the shifts as well as all of them)."""
    cells = np.floor(scan_world[voxel_subsample(scan_world, voxel_m)] / voxel_m).astype(np.int64)
    if len(cells) > probes:
        cells = cells[np.random.default_rng(0).choice(len(cells), probes, replace=False)]
    return cells


def search_shifts(voxel_m: float, search_m: float) -> np.ndarray:
    """(S, 3) voxel shifts: horizontal within `search_m` on the voxel grid, one voxel up or down."""
    n = int(np.ceil(search_m / voxel_m))
    r = np.arange(-n, n + 1)
    shifts = np.stack(np.meshgrid(r, r, np.arange(-1, 2), indexing="ij"), axis=-1).reshape(-1, 3)
    return shifts[np.hypot(shifts[:, 0], shifts[:, 1]) <= n]


def shift_hits(occupied: _Occupancy, cells: np.ndarray, shifts: np.ndarray) -> np.ndarray:
    """(S,) the share of the scan's voxels `cells` (P, 3) that are map voxels once shifted by each
    of `shifts` (S, 3); the box of `occupied` must hold every shifted voxel."""
    found = occupied.flat[occupied.offset(shifts)[:, None] + occupied.index(cells)[None, :]]
    return found.sum(axis=1) / len(cells)


def _yawed(T: np.ndarray, yaw_rad: float) -> np.ndarray:
    """T (4, 4) turned by yaw_rad about the world z axis through its own position."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    out = T.copy()
    out[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ T[:3, :3]
    return out


def start_candidates(map_structure: np.ndarray, scan_structure: np.ndarray, T_guess: np.ndarray, search_m: float,
                     voxel_m: float, yaws_rad: tuple[float, ...], count: int) -> list[np.ndarray]:
    """The `count` best starts (4, 4) by voxel hits (`shift_hits`) over the shifts within `search_m`
    and the yaw offsets `yaws_rad` of the guess, at least two voxels or one yaw step apart."""
    shifts = search_shifts(voxel_m, search_m)
    probes = [probe_cells(scan_structure @ T[:3, :3].T + T[:3, 3], voxel_m)
              for T in (_yawed(T_guess, yaw) for yaw in yaws_rad)]
    every = np.concatenate(probes)
    occupied = _Occupancy(np.floor(map_structure / voxel_m).astype(np.int64),
                          every.min(axis=0) + shifts.min(axis=0), every.max(axis=0) + shifts.max(axis=0))
    pooled = []
    for yaw, cells in zip(yaws_rad, probes):
        hits = shift_hits(occupied, cells, shifts)
        for i in np.argsort(-hits, kind="stable")[: 4 * count]:
            pooled.append((hits[i], yaw, shifts[i] * voxel_m))
    pooled.sort(key=lambda h: -h[0])
    chosen: list[tuple[float, np.ndarray]] = []
    for _, yaw, shift in pooled:
        if len(chosen) == count:
            break
        if all(yaw != y or np.abs(shift - c).max() >= 2 * voxel_m for y, c in chosen):
            chosen.append((yaw, shift))
    starts = []
    for yaw, shift in chosen:
        T = _yawed(T_guess, yaw)
        T[:3, 3] += shift
        starts.append(T)
    return starts


SCREEN_POINTS = 300  # the starts are screened on every k-th of the scan's first-level points, this many or more
SCAN_REACH_M = 40.0  # beyond this a scan overlaps the map too little to count: the search looks within it


def overlap_radius_m(search_m: float) -> float:
    """How far from the guess (horizontally) map points can overlap a scan searched within `search_m`."""
    return SCAN_REACH_M + search_m


def fit_share(index: MapIndex, source_body: np.ndarray, T_world_body: np.ndarray, radius_m: float) -> float:
    """Share of the points `source_body` (N, 3) that land within `radius_m` of a map point at T (4, 4)."""
    world = source_body @ T_world_body[:3, :3].T + T_world_body[:3, 3]
    return float(np.isfinite(index.nearest(world, radius_m)[0]).mean())


def distinct_starts(screened: list[np.ndarray], fits: np.ndarray, eligible: np.ndarray, points: np.ndarray,
                    apart_m: float) -> list[int]:
    """Ascending indices of the `eligible` (S,) screened poses (S of (4, 4)) that are worth
    refining: of those that place every one of `points` (N, 3) within `apart_m` of where another
    places it, only the best fitting (`fits` (S,); the first of equals). Screening brings the starts
    of one basin together (KITTI from rest: the guess and a shift 1 m on, 6 cm apart after 5
    iterations), and each would be refined to the same pose."""
    chosen: list[int] = []
    for i in np.argsort(-fits, kind="stable"):
        if eligible[i] and all(_largest_move(screened[i], screened[j], points) >= apart_m for j in chosen):
            chosen.append(int(i))
    return sorted(chosen)


def _largest_move(A: np.ndarray, B: np.ndarray, points: np.ndarray) -> float:
    """How far apart the poses A and B (4, 4) place the farthest apart of `points` (N, 3)."""
    D = A - B
    return float(np.linalg.norm(points @ D[:3, :3].T + D[:3, 3], axis=1).max())


def nested_subsample(points: np.ndarray, fine: np.ndarray, fine_m: float, voxel_m: float) -> np.ndarray:
    """(M, 3) one point per voxel of `voxel_m` of `points` (N, 3) (voxel_subsample's), taken from
    `fine`, their subsample at `fine_m`, where the grids nest (a power-of-two ratio): the first point
    of a voxel is the first of its sub-voxel too, and a sub-voxel's is among `fine` in the same order."""
    ratio = voxel_m / fine_m
    nested = ratio >= 1.0 and float(ratio).is_integer() and (int(ratio) & (int(ratio) - 1)) == 0
    source = fine if nested else points
    return source[voxel_subsample(source, voxel_m)]


def coarse_align(source_body: np.ndarray, map_world: np.ndarray, T_guess: np.ndarray, search_m: float,
                 search_voxel_m: float, voxels_m: tuple[float, ...], candidates: int, threads: int,
                 yaws_rad: tuple[float, ...] = (0.0,), T_rival: np.ndarray | None = None,
                 margin: float = 0.05, screen_iterations: int = 5) -> np.ndarray:
    """T_world_body (4, 4) aligning `source_body` (N, 3) to `map_world` (M, 3): the best of the guess
    `T_guess` (4, 4), `T_rival` (another estimate, e.g. a fine registration that did not converge)
    and the KISS-ICP refinements (at `voxels_m`, coarse first, kernel one voxel) of the starts: the
    guess and the `candidates` best starts within `search_m` and `yaws_rad` of it (grid
    `search_voxel_m`), each screened by `screen_iterations` at the first voxel size; those within
    `margin` of the best screened fit are refined; a refinement must put a share `margin` more of
    the scan near the map than the first of them."""
    from kiss_icp.pybind import kiss_icp_pybind as kp

    T_guess = nearest_rigid(T_guess)
    rivals = ([nearest_rigid(T_rival)] if T_rival is not None else []) + [T_guess]
    if not voxels_m or len(map_world) < 3 or len(source_body) < 3:
        return rivals[0]
    scan_structure = source_body[off_ground(source_body)]
    map_structure = map_world[off_ground(map_world, centre_xy=T_guess[:2, 3], radius_m=overlap_radius_m(search_m))]
    if len(scan_structure) < 3 or len(map_structure) < 3:
        return rivals[0]
    fine_m = min(voxels_m)
    map_fine = map_structure[voxel_subsample(map_structure, 0.25 * fine_m)]  # the others are taken from it
    # 1. Starts: the guess and the best shifted (and turned) copies of it (one map point per cell will do)
    starts = [T_guess] + start_candidates(nested_subsample(map_structure, map_fine, 0.25 * fine_m, search_voxel_m),
                                          scan_structure, T_guess, search_m, search_voxel_m, yaws_rad, candidates)
    # The score: the share of the scan near map points
    # Rows for as many cells as points, at most: the default reserve (2^17 cells, for a growing
    # map) costs more to set up than this index's few thousand cells (14k points: 3.1-4.7 -> 1.7-3.3 ms)
    index = MapIndex(0.5 * fine_m, rows=len(map_fine))
    index.insert(map_fine)
    probe = scan_structure[voxel_subsample(scan_structure, 0.5 * fine_m)]
    scores = [fit_share(index, probe, T, 0.5 * fine_m) for T in rivals]
    # 2. KISS-ICP on voxel maps of the structure at decreasing resolution. Starts in the right basin
    # score near their converged fit within a few iterations and the others far below it (scans
    # 4 m apart: 0.83 against 0.26-0.46 after 3), so every start is screened for a few iterations
    # and only those within `margin` of the best screened fit are registered to the end: one where
    # the winner is clear, all of them where the starts are alike (then as if none were screened).
    levels = []
    for voxel_m in voxels_m:
        voxel_map = kp._VoxelHashMap(voxel_size=voxel_m, max_distance=1e9, max_points_per_voxel=20)
        voxel_map._add_points(kp._Vector3dVector(nested_subsample(map_structure, map_fine, 0.25 * fine_m, 0.5 * voxel_m)))
        levels.append((voxel_map, kp._Vector3dVector(scan_structure[voxel_subsample(scan_structure, 1.5 * voxel_m)]), voxel_m))

    def refine(registration, T, level):
        voxel_map, source, voxel_m = level
        return np.asarray(registration._align_points_to_map(points=source, voxel_map=voxel_map, initial_guess=T,
                                                            max_correspondance_distance=3.0 * voxel_m, kernel=voxel_m))

    if len(starts) > 1:
        screen = kp._Registration(max_num_iterations=screen_iterations, convergence_criterion=1e-4,
                                  max_num_threads=threads)
        sample = probe[:: max(1, len(probe) // 1000)]  # the same points for every start: the ranking is paired
        # A few hundred of the first level's points rank the starts as all of them do (KITTI from
        # rest: fits 0.867 / 0.871 / 0.505 against 0.869 / 0.873 / 0.513 with all 1175, 1 ms an iteration)
        voxel_map, source, voxel_m = levels[0]
        first = np.asarray(source)
        few = (voxel_map, kp._Vector3dVector(first[:: max(1, len(first) // SCREEN_POINTS)]), voxel_m)
        screened = [nearest_rigid(refine(screen, T, few)) for T in starts]
        fits = np.array([fit_share(index, sample, T, 0.5 * fine_m) for T in screened])
        kept = distinct_starts(screened, fits, fits >= fits.max() - margin, sample, 0.25 * voxels_m[0])
        starts = [starts[i] for i in kept]
    registration = kp._Registration(max_num_iterations=500, convergence_criterion=1e-4, max_num_threads=threads)
    results = list(rivals)
    for T in starts:
        for level in levels:
            T = refine(registration, T, level)
        results.append(nearest_rigid(T))
        scores.append(fit_share(index, probe, results[-1], 0.5 * fine_m))
    # 3. The best fit, by a margin over the first (the rival, else the guess): near the truth every
    # start fits about as well, and the fine stage is the better judge there
    best = int(np.argmax(scores))
    return results[best] if scores[best] > scores[0] + margin else results[0]
