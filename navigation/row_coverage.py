"""A coverage route of every lane of an orchard, from the row model of its map.

Lanes are the centre lines between adjacent tree rows, plus the outer lanes half a row spacing
beyond the first and last rows when the costmap leaves room there (the whole line clear of
inscribed, lethal and unknown cells). Each lane is entered and left `margin_m` beyond the row
ends (pulled back towards the rows where the headland is too short), and the lanes are visited
boustrophedon: starting from the lane nearest the start, entered from its nearer end, each
next lane the neighbour of the last, in alternating directions. When the first lane is an inner
one the sweep goes to the nearer edge of the block first and then jumps once to the lanes
left on the other side. The route through these waypoints is planned leg by leg with the
global planner, so the turns around the row ends keep clear of the trees.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from datasets.records import OccupancyGrid
from mapping.row_model import RowModel
from mapping.rows import detect_rows
from navigation.config import NavigationConfig
from navigation.costmap import INSCRIBED, Costmap
from navigation.errors import NavigationError, NoPathFound, NoTreeRows, StartOccupied, StartOutsideMap
from navigation.planners import GlobalPlanner, Plan, traversable
from navigation.planners.endpoints import endpoint_cell
from navigation.planners.postprocess import densify


@dataclass(frozen=True)
class Lane:
    """One lane's centre line from `entry_xy` to `exit_xy` (the direction it is driven);
    `index` counts the lanes across the block, in the order of the rows' offsets; `span_xy` (2, 2)
    the ends of the whole line its coverage is measured on (entry to exit, and on to the row ends
    where an end was pulled back short of them), in driving order."""

    index: int
    entry_xy: np.ndarray
    exit_xy: np.ndarray
    span_xy: np.ndarray | None = None
    dead_end: bool = False  # walled off beyond its exit: entered at its entry only

    @property
    def measured(self) -> "Lane":
        return self if self.span_xy is None else Lane(self.index, self.span_xy[0], self.span_xy[1])

    @property
    def yaw_rad(self) -> float:
        d = self.exit_xy - self.entry_xy
        return float(np.arctan2(d[1], d[0]))

    def reversed(self) -> "Lane":
        return Lane(self.index, self.exit_xy, self.entry_xy, None if self.span_xy is None else self.span_xy[::-1],
                    self.dead_end)

    def samples_xy(self, step_m: float) -> np.ndarray:
        """(N, 2) points along the centre line every `step_m`, both ends included."""
        n = max(int(np.ceil(np.linalg.norm(self.exit_xy - self.entry_xy) / step_m)), 1) + 1
        t = np.linspace(0.0, 1.0, n)[:, None]
        return self.entry_xy + t * (self.exit_xy - self.entry_xy)


@dataclass(frozen=True)
class CoverageRoute:
    """lanes in visiting order; path_xy (N, 2), yaw_rad (N,) the whole route; coverage (L,) the
    share of each lane's centre line (visiting order) within `coverage_radius_m` of the route."""

    lanes: tuple[Lane, ...]
    path_xy: np.ndarray
    yaw_rad: np.ndarray
    legs: tuple[Plan, ...]
    coverage: np.ndarray
    coverage_radius_m: float
    left_out: tuple[str, ...] = ()

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(np.diff(self.path_xy, axis=0), axis=1).sum())

    def waypoints(self) -> list[dict]:
        """Mission entries: each lane's entry and exit, facing along the lane."""
        out = []
        for lane in self.lanes:
            for xy in (lane.entry_xy, lane.exit_xy):
                out.append({"x": round(float(xy[0]), 3), "y": round(float(xy[1]), 3),
                            "yaw": round(lane.yaw_rad, 4), "dwell_s": 0.0})
        return out

    def summary(self) -> dict:
        return {"lanes": len(self.lanes), "lane_order": [lane.index for lane in self.lanes],
                "route_length_m": round(self.length_m, 3), "coverage_radius_m": self.coverage_radius_m,
                "coverage_min": round(float(self.coverage.min()), 4),
                "coverage_mean": round(float(self.coverage.mean()), 4),
                "coverage_per_lane": [round(float(c), 4) for c in self.coverage],
                "n_waypoints": 2 * len(self.lanes), "n_poses": int(len(self.path_xy)),
                "min_clearance_m": round(min(p.min_clearance_m for p in self.legs), 3),
                "plan_time_s": round(sum(p.time_s for p in self.legs), 3),
                **({"lanes_left_out": list(self.left_out)} if self.left_out else {})}


def _clear(costmap: Costmap, xy: np.ndarray) -> np.ndarray:
    return costmap.cost_at(xy) < INSCRIBED


def _passable_at(costmap: Costmap, passable: np.ndarray, xy: np.ndarray) -> np.ndarray:
    rc = costmap.world_to_grid(xy)
    inside = costmap.inside(rc)
    out = np.zeros(len(xy), bool)
    out[inside] = passable[rc[inside, 0], rc[inside, 1]]
    return out


def _pull_back(costmap: Costmap, passable: np.ndarray, end_xy: np.ndarray, inward_xy: np.ndarray,
               step_m: float) -> np.ndarray:
    """The first point from `end_xy` towards `inward_xy` where a plan may end (the end itself when
    it may, or when no point may)."""
    line = Lane(0, end_xy, inward_xy).samples_xy(step_m)
    ok = np.flatnonzero(_passable_at(costmap, passable, line))
    return line[ok[0]] if ok.size else end_xy


def _walled_ends(costmap: Costmap, passable: np.ndarray, entry_xy: np.ndarray, exit_xy: np.ndarray,
                 u: np.ndarray, lo: float, hi: float, step_m: float,
                 back_off_m: float = 0.0) -> tuple[np.ndarray, np.ndarray, bool, bool]:
    """The lane's ends moved in front of a wall across it beyond the rows (a fence, a crate at the
    row ends): the stretch of the line past the wall lies in the headland, reachable round the
    block, so a leg to it went round and came back into the lane through the trees. Only where
    the lane is open over the rows' span [lo, hi] (along `u`); anything blocking it there is left
    to the planner and the coverage warning. A walled end keeps `back_off_m` more from the wall
    than a plan's end needs: the controller stopped 0.17 m short of an end 0.5 m from the fence,
    with no admissible motion left. -> entry, exit, whether each was walled."""
    line = Lane(0, entry_xy, exit_xy).samples_xy(step_m)
    ok = _passable_at(costmap, passable, line)
    along = line @ u
    in_span = (along >= min(lo, hi)) & (along <= max(lo, hi))
    inner = np.flatnonzero(in_span)
    if inner.size == 0 or ok.all() or not ok[in_span].all():
        return entry_xy, exit_xy, False, False
    blocked = np.flatnonzero(~ok)
    first = blocked[blocked < inner[0]]  # walls between the entry and the rows' first free sample
    last = blocked[blocked > inner[-1]]
    entry_walled, exit_walled = first.size > 0, last.size > 0
    back = int(round(back_off_m / step_m))
    entry = line[min(first[-1] + 1 + back, inner[-1])] if entry_walled else entry_xy
    exit_ = line[max(last[0] - 1 - back, inner[0])] if exit_walled else exit_xy
    return entry, exit_, entry_walled, exit_walled


def lane_lines(model: RowModel, costmap: Costmap, margin_m: float = 1.5, passable: np.ndarray | None = None,
               left_out: list[str] | None = None, fits: np.ndarray | None = None,
               wall_back_off_m: float = 0.0) -> list[Lane]:
    """The lanes of the rows (ordered across the block), each from its low-along end to its high
    (a lane walled off at one end from its open end, `dead_end`).
    passable : (H, W) cells where a plan may end (default: below inscribed cost); each lane end is
    pulled back along the lane onto them, so a block mapped only up to its row ends still has lanes
    (given the cells reachable from the start, a block explored only partway along its rows too).
    A lane with no free cell anywhere on its line (unseen space) is left out, its reason appended
    to `left_out`; one walled off from the start keeps its ends, for the planner to name. fits : (H, W)
    the cells the robot's footprint clears, reached from the start or not (default: `passable`): a
    lane with an end no plan may take, none of its line between the row ends reached and most of
    it not clearing the footprint is left out too (rows closer than the robot fits between)."""
    rows = model.rows
    u = rows[0].direction_xy
    normal = np.array([-u[1], u[0]])
    offsets = np.array([float(r.point_xy @ normal) for r in rows])
    spans = np.array([sorted((float(r.start_xy @ u), float(r.end_xy @ u))) for r in rows])  # (R, 2)
    gap = float(np.median(np.diff(offsets)))
    # outer lanes first and last, kept only when their whole centre line is clear
    candidates = [(offsets[0] - gap / 2, spans[0], True)]
    candidates += [((offsets[i] + offsets[i + 1]) / 2, (min(spans[i, 0], spans[i + 1, 0]),
                                                      max(spans[i, 1], spans[i + 1, 1])), False)
                   for i in range(len(rows) - 1)]
    candidates += [(offsets[-1] + gap / 2, spans[-1], True)]
    step = costmap.resolution_m
    passable = costmap.cost < INSCRIBED if passable is None else passable
    left_out = [] if left_out is None else left_out
    lanes = []
    for c, (lo, hi), outer in candidates:
        a = c * normal + lo * u
        b = c * normal + hi * u
        if outer and not _clear(costmap, Lane(0, a, b).samples_xy(step)).all():
            continue
        line = Lane(0, a - margin_m * u, b + margin_m * u).samples_xy(step)
        if not _passable_at(costmap, passable, line).any() and not _clear(costmap, line).any():
            left_out.append(f"lane {len(lanes) + len(left_out)} from ({a[0]:.2f}, {a[1]:.2f}) to ({b[0]:.2f}, "
                            f"{b[1]:.2f}): no free cell of the map on it (unseen space)")
            continue
        entry = _pull_back(costmap, passable, a - margin_m * u, b, step)
        exit_ = _pull_back(costmap, passable, b + margin_m * u, a, step)
        # an end no plan may take, and a line the start reaches nowhere between the row ends that
        # mostly does not clear the footprint: the rows stand closer than the robot fits between
        # (1.5 m rows: 0 % reached, 10 % clear); a lane walled off from the start clears it all along
        ends_ok = _passable_at(costmap, passable, np.vstack([entry, exit_]))
        span_line = Lane(0, a, b).samples_xy(step)
        if not ends_ok.all() and not _passable_at(costmap, passable, span_line).any() and \
                _passable_at(costmap, passable if fits is None else fits, span_line).mean() < 0.5:
            left_out.append(f"lane {len(lanes) + len(left_out)} from ({a[0]:.2f}, {a[1]:.2f}) to ({b[0]:.2f}, "
                            f"{b[1]:.2f}): the robot does not fit between its rows (the start reaches no cell of it "
                            f"between the row ends)")
            continue
        entry, exit_, entry_walled, exit_walled = _walled_ends(costmap, passable, entry, exit_, u, lo, hi, step,
                                                               wall_back_off_m)
        # coverage is measured up to the row ends, so a lane cut short by unreached space says so;
        # a walled end ends the lane (the footprint's front reaches past the last trees there)
        along = np.array([float(entry @ u) if entry_walled else min(float(entry @ u), lo),
                          float(exit_ @ u) if exit_walled else max(float(exit_ @ u), hi)])
        span = c * normal + along[:, None] * u
        lane = Lane(len(lanes) + len(left_out), entry, exit_, span, entry_walled or exit_walled)
        # a lane walled at one end is driven in from the other and out again the way it came
        lanes.append(lane.reversed() if entry_walled and not exit_walled else lane)
    return lanes


def serpentine(lanes: list[Lane], start_xy) -> list[Lane]:
    """Visiting order and directions: the lane nearest the start first, entered from its nearer
    end; then towards the nearer edge of the block, neighbour after neighbour, alternating
    directions; then the lanes on the other side of the first one."""
    start = np.asarray(start_xy, float)

    def distance(lane: Lane) -> float:
        d = lane.exit_xy - lane.entry_xy
        t = np.clip((start - lane.entry_xy) @ d / max(d @ d, 1e-12), 0.0, 1.0)
        return float(np.linalg.norm(lane.entry_xy + t * d - start))

    k = int(np.argmin([distance(lane) for lane in lanes]))
    n = len(lanes)
    if k <= n - 1 - k:
        order = list(range(k, -1, -1)) + list(range(k + 1, n))
    else:
        order = list(range(k, n)) + list(range(k - 1, -1, -1))
    out, here = [], start
    for i in order:
        lane = lanes[i]
        if not lane.dead_end and np.linalg.norm(lane.exit_xy - here) < np.linalg.norm(lane.entry_xy - here):
            lane = lane.reversed()
        out.append(lane)
        here = lane.exit_xy
    return out


def lane_coverage(lanes: list[Lane], path_xy: np.ndarray, radius_m: float, step_m: float = 0.05) -> np.ndarray:
    """(L,) share of each lane's centre line (sampled every `step_m`) within `radius_m` of the
    route `path_xy` (N, 2), the route densified to `step_m / 2`."""
    tree = cKDTree(densify(path_xy, step_m / 2))
    return np.array([float((tree.query(lane.measured.samples_xy(step_m))[0] <= radius_m).mean()) for lane in lanes])


def _reachable_from(costmap: Costmap, passable: np.ndarray, start_xy, snap_tolerance_m: float) -> np.ndarray:
    """(H, W) the `passable` cells joined to the start's cell through passable cells (8-connected, as
    the planner searches): a lane end on a passable pocket the start cannot reach is no end."""
    from scipy import ndimage

    start = endpoint_cell(costmap, passable, np.asarray(start_xy, float), "start", snap_tolerance_m)
    labels, _ = ndimage.label(passable, structure=np.ones((3, 3), bool))
    return labels == labels[start[0], start[1]]


def _leg_failure(lane: Lane, end: int, n_lanes: int, n_rows: int, exc: Exception) -> str:
    """A leg's planner error with the lane it was for: its goal is a lane end the user never gave."""
    (ax, ay), (bx, by) = lane.entry_xy, lane.exit_xy
    return (f"lane {lane.index} of the {n_lanes} between the {n_rows} tree rows found, from ({ax:.2f}, {ay:.2f}) "
            f"to ({bx:.2f}, {by:.2f}): its {('entry', 'exit')[end]}: {exc}")


def plan_row_coverage(grid: OccupancyGrid, costmap: Costmap, start_xy, config: NavigationConfig,
                      margin_m: float = 1.5, coverage_radius_m: float = 0.3,
                      model: RowModel | None = None, map_name: str = "the map") -> tuple[CoverageRoute, RowModel]:
    """The coverage route of every lane of `grid`'s rows, planned on `costmap` from `start_xy`.
    Raises NoTreeRows when the map holds no rows, NoPathFound when no lane has a free cell on it, and
    the planner's errors for a leg; lanes in unseen space are left out (the route's `left_out`)."""
    model = model if model is not None else detect_rows(grid)
    if not model.found:
        raise NoTreeRows(f"no tree rows found in {map_name}: --rows needs an orchard map")
    # lane ends where the planner itself may end a leg (its clearance margin, its rule on unknown cells)
    fits = traversable(costmap, config.planner.allow_unknown, config.planner.clearance_margin_m)
    passable = _reachable_from(costmap, fits, start_xy, config.planner.snap_tolerance_m)
    left_out: list[str] = []
    found = lane_lines(model, costmap, margin_m, passable, left_out, fits, config.footprint.length_m / 2)
    if not found:
        if any("does not fit" in reason for reason in left_out):
            raise NoPathFound(f"no lane of the {len(left_out)} between the {len(model.rows)} tree rows found in "
                              f"{map_name} can be driven: the robot does not fit between its rows")
        raise NoPathFound(f"no lane of the {len(left_out)} between the {len(model.rows)} tree rows found in {map_name} "
                          f"has a free cell of the map on it: the rows lie in unseen space")
    lanes = serpentine(found, start_xy)
    planner = GlobalPlanner(config.planner)
    targets = [xy for lane in lanes for xy in (lane.entry_xy, lane.exit_xy)]
    yaws = [lane.yaw_rad for lane in lanes for _ in range(2)]
    legs, here = [], np.asarray(start_xy, float)
    for k, (goal, yaw) in enumerate(zip(targets, yaws)):  # one plan per waypoint: 2 per lane, a few dozen at most
        try:
            legs.append(planner.plan(costmap, tuple(here), tuple(goal), yaw))
        except NavigationError as exc:
            if k == 0 and isinstance(exc, (StartOccupied, StartOutsideMap)):
                raise  # the user's own start: the planner's line names it
            raise type(exc)(_leg_failure(lanes[k // 2], k % 2, len(lanes), len(model.rows), exc)) from None
        here = legs[-1].path_xy[-1]
    path = np.vstack([legs[0].path_xy] + [leg.path_xy[1:] for leg in legs[1:]])
    yaw = np.concatenate([legs[0].yaw_rad] + [leg.yaw_rad[1:] for leg in legs[1:]])
    coverage = lane_coverage(lanes, path, coverage_radius_m)
    return CoverageRoute(tuple(lanes), path, yaw, tuple(legs), coverage, coverage_radius_m, tuple(left_out)), model
