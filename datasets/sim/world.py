"""The orchard world: ground, trees (trunk + irregular canopy), posts, fence, buildings, obstacles.

Rows run along +x, row j at y = origin_y + j * row_spacing; the first tree of row 0 sits at
`origin_xy`. Every solid is a closed triangle mesh tagged with a material (its LiDAR
reflectivity). Obstacles can be added and removed after construction (temporary obstacles: what
appeared after the map was made); the ray-casting scenes are rebuilt lazily when that happens.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datasets.sim import meshes
from datasets.sim.config import GROUND_MARGIN_M, ObstacleConfig, WorldConfig
from datasets.sim.errors import SimError
from datasets.sim.terrain import Ground

# Diffuse reflectivity at 905 nm (0..1): leaves are bright in the near infrared, bark darker.
REFLECTIVITY = {"ground": 0.25, "trunk": 0.35, "canopy": 0.55, "post": 0.6, "fence": 0.5,
                "building": 0.3, "obstacle": 0.7}
# Mean depth (m) a beam travels into the material before a return: foliage is not a hard shell,
# leaf returns come from inside the canopy's outer layer (exponentially distributed depth).
PENETRATION_M = {"canopy": 0.15}
SINK_M = 0.15           # solids start below the ground so slopes leave no gap


@dataclass
class Solid:
    material: str
    vertices: np.ndarray   # (V, 3)
    triangles: np.ndarray  # (T, 3)
    temporary: bool = False


def _uniform(rng, bounds) -> float:
    return float(rng.uniform(bounds[0], bounds[1]))


class World:
    """Geometry of one seeded orchard. `ground.height(x, y)`, `solids`, `trees`, `scene(...)`."""

    def __init__(self, cfg: WorldConfig, seed: int = 0):
        self.cfg = cfg
        rng = np.random.default_rng([seed, 1])
        ox, oy = cfg.origin_xy
        self.rows_y = oy + cfg.row_spacing_m * np.arange(cfg.rows)
        self.row_x_range = (ox, ox + cfg.row_length_m)
        h = cfg.headland_m
        self.fence_bounds_xy = (ox - h, oy - h, ox + cfg.row_length_m + h, float(self.rows_y[-1]) + h)
        fx0, fy0, fx1, fy1 = self.fence_bounds_xy
        m = GROUND_MARGIN_M
        self.bounds_xy = (fx0 - m, fy0 - m, fx1 + m, fy1 + m)
        self.ground = Ground(cfg.ground, self.bounds_xy, rng)
        self.solids: list[Solid] = []
        self.trees: list[dict] = []
        self.obstacles: dict[int, ObstacleConfig] = {}
        self._obstacle_solids: dict[int, Solid] = {}
        self._next_id = 0
        self._scenes: dict = {}
        self._build_trees(rng)
        self._build_posts()
        if cfg.fence:
            self._build_fence()
        self._build_buildings(cfg.buildings)
        for obstacle in cfg.obstacles:
            self.add_obstacle(obstacle)

    # -- construction -------------------------------------------------------------------------
    def _z(self, x: float, y: float) -> float:
        return float(self.ground.height(x, y))

    def _add(self, material: str, mesh, xyz, yaw_rad: float = 0.0) -> None:
        vertices, triangles = mesh
        self.solids.append(Solid(material, meshes.place(vertices, xyz, yaw_rad), triangles))

    def _build_trees(self, rng) -> None:
        c = self.cfg
        n_per_row = int(np.floor(c.row_length_m / c.tree_spacing_m + 1e-9)) + 1
        for row, y in enumerate(self.rows_y):
            for i in range(n_per_row):
                present = rng.random() >= c.missing_tree_probability
                jitter = rng.normal(0.0, c.tree_position_jitter_m, 2)
                x, ty = self.row_x_range[0] + i * c.tree_spacing_m + jitter[0], y + jitter[1]
                trunk_r, trunk_h = _uniform(rng, c.trunk_radius_m), _uniform(rng, c.trunk_height_m)
                along, across = _uniform(rng, c.canopy_radius_along_m), _uniform(rng, c.canopy_radius_across_m)
                canopy_h = _uniform(rng, c.canopy_height_m)
                low = rng.random() < c.canopy_low_branch_probability
                if not present:
                    continue
                z = self._z(x, ty)
                self._add("trunk", meshes.cylinder(trunk_r, trunk_h + 0.4 * canopy_h + SINK_M), (x, ty, z - SINK_M))
                centre_z = z + trunk_h + canopy_h / 2
                for _ in range(c.canopy_lobes):
                    radii = np.array([along, across, canopy_h / 2]) * rng.uniform(0.55, 0.85, 3)
                    offset = rng.uniform(-0.45, 0.45, 3) * [along, across, canopy_h / 2]
                    lobe = meshes.blob(radii, 0.3, rng)
                    self._add("canopy", lobe, (x + offset[0], ty + offset[1], centre_z + offset[2]), rng.uniform(0, np.pi))
                low_bottom = None
                if low:
                    r = rng.uniform(0.35, 0.6)
                    low_bottom = float(rng.uniform(1.2, 1.7))
                    side = rng.choice([-1.0, 1.0])
                    lobe = meshes.blob((r * 1.3, r, r), 0.25, rng)
                    self._add("canopy", lobe, (x + rng.uniform(-0.5, 0.5), ty + side * across * 0.8, z + low_bottom + r))
                self.trees.append({"row": row, "index": i, "xy": [float(x), float(ty)], "ground_z_m": z,
                                   "trunk_radius_m": trunk_r, "trunk_height_m": trunk_h,
                                   "canopy_radius_along_m": along, "canopy_radius_across_m": across,
                                   "canopy_height_m": canopy_h, "low_branch_bottom_m": low_bottom})

    def _build_posts(self) -> None:
        c = self.cfg
        for y in self.rows_y:
            for x in (self.row_x_range[0] - 1.0, self.row_x_range[1] + 1.0):
                size = (c.post_size_m, c.post_size_m, c.post_height_m + SINK_M)
                self._add("post", meshes.box(size), (x, y, self._z(x, y) - SINK_M))

    def _build_fence(self) -> None:
        x0, y0, x1, y1 = self.fence_bounds_xy
        corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]])
        height = self.cfg.fence_height_m
        for a, b in zip(corners[:-1], corners[1:]):
            length = float(np.linalg.norm(b - a))
            yaw = float(np.arctan2(*(b - a)[::-1]))
            for s in np.arange(0.0, length, 3.0):
                x, y = a + (b - a) * s / length
                self._add("fence", meshes.cylinder(0.04, height + SINK_M, 8), (x, y, self._z(x, y) - SINK_M))
            mid = (a + b) / 2
            for rail_z in (0.5 * height, 0.95 * height):
                base = self._z(*mid) + rail_z
                self._add("fence", meshes.box((length, 0.06, 0.06)), (mid[0], mid[1], base), yaw)

    def _build_buildings(self, count: int) -> None:
        x0, y0, x1, y1 = self.fence_bounds_xy
        spots = [((x1 + 5.0, y1 - 4.0), 0.0), ((x0 - 5.0, y0 + 4.0), 0.0), ((x1 - 6.0, y0 - 5.0), 0.1), ((x0 + 6.0, y1 + 5.0), -0.1)]
        for (x, y), yaw in spots[:count]:
            self._add("building", meshes.box((6.0, 8.0, 3.5 + SINK_M)), (x, y, self._z(x, y) - SINK_M), yaw)

    # -- obstacles ----------------------------------------------------------------------------
    def add_obstacle(self, obstacle: ObstacleConfig) -> int:
        """Place an obstacle on the ground; returns its id (for `remove_obstacle`)."""
        x, y = obstacle.xy
        z = self._z(x, y) - SINK_M
        if obstacle.kind == "box":
            size = (obstacle.size[0], obstacle.size[1], obstacle.size[2] + SINK_M)
            mesh = meshes.box(size)
        elif obstacle.kind == "cylinder":
            mesh = meshes.cylinder(obstacle.size[0], obstacle.size[2] + SINK_M)
        else:
            mesh = meshes.cylinder(0.25, 1.75 + SINK_M)
        vertices, triangles = mesh
        solid = Solid("obstacle", meshes.place(vertices, (x, y, z), obstacle.yaw_rad), triangles, obstacle.temporary)
        oid = self._next_id
        self._next_id += 1
        self.obstacles[oid] = obstacle
        self._obstacle_solids[oid] = solid
        self._scenes.clear()
        return oid

    def remove_obstacle(self, obstacle_id: int) -> None:
        if obstacle_id not in self.obstacles:
            raise SimError(f"no obstacle with id {obstacle_id} (placed: {sorted(self.obstacles)})")
        del self.obstacles[obstacle_id]
        del self._obstacle_solids[obstacle_id]
        self._scenes.clear()

    def all_solids(self, include_temporary: bool = True) -> list[Solid]:
        extra = [s for s in self._obstacle_solids.values() if include_temporary or not s.temporary]
        return self.solids + extra

    # -- ray casting --------------------------------------------------------------------------
    def scene(self, include_ground: bool = True, include_temporary: bool = True):
        """(RaycastingScene, surface table (G, 2) float32 per geometry id: reflectivity, mean
        penetration depth m), built once per obstacle set."""
        key = (include_ground, include_temporary)
        if key not in self._scenes:
            self._scenes[key] = self._build_scene(include_ground, include_temporary)
        return self._scenes[key]

    def _build_scene(self, include_ground: bool, include_temporary: bool):
        from datasets.sim.open3d_core import open3d
        o3d = open3d()

        groups: dict[str, list[Solid]] = {}
        for solid in self.all_solids(include_temporary):
            groups.setdefault(solid.material, []).append(solid)
        if include_ground:
            groups["ground"] = [Solid("ground", *self.ground.mesh())]
        scene = o3d.t.geometry.RaycastingScene()
        reflectivity = {}
        for material in sorted(groups):
            vertices, triangles, offset = [], [], 0
            for solid in groups[material]:
                vertices.append(solid.vertices)
                triangles.append(solid.triangles + offset)
                offset += solid.vertices.shape[0]
            gid = scene.add_triangles(o3d.core.Tensor(np.vstack(vertices).astype(np.float32)),
                                      o3d.core.Tensor(np.vstack(triangles).astype(np.uint32)))
            reflectivity[gid] = (REFLECTIVITY[material], PENETRATION_M.get(material, 0.0))
        # Embree builds its BVH on the first cast: here, on all cores, rather than in a sweep's thread.
        scene.cast_rays(o3d.core.Tensor(np.zeros((1, 6), np.float32)))
        table = np.zeros((max(reflectivity, default=0) + 2, 2), dtype=np.float32)
        for gid, value in reflectivity.items():
            table[gid] = value
        return scene, table

    def describe(self) -> dict:
        """The world as plain data (for world.yaml)."""
        return {
            "rows_y_m": [float(y) for y in self.rows_y],
            "row_x_range_m": [float(v) for v in self.row_x_range],
            "fence_bounds_xy_m": [float(v) for v in self.fence_bounds_xy],
            "ground_bounds_xy_m": [float(v) for v in self.bounds_xy],
            "trees": self.trees,
            "bumps": [{"xy": [float(a), float(b)], "height_m": float(h), "radius_m": float(r)}
                      for (a, b), h, r in zip(self.ground.bump_xy, self.ground.bump_height_m, self.ground.bump_radius_m)],
            "obstacles": [{"id": oid, "kind": o.kind, "xy": list(o.xy), "size": list(o.size), "yaw_rad": o.yaw_rad,
                           "temporary": o.temporary} for oid, o in self.obstacles.items()],
        }
