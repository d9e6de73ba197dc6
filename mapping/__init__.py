"""What the world looks like: 3D->2D projection, log-odds ray casting, map cleanup.

- `config`: GridConfig, ProjectionConfig, CleanupConfig, MappingConfig (the defaults document the system)
- `grid.LogOddsGrid`: growing log-odds grid, one bulk ray-casting update per observation
- `projection`: local robust ground and the obstacle band of a 3D scan, condensed to a virtual planar scan
- `builder.MapBuilder`: posed 3D clouds or planar scans into a grid
- `cleanup.clean_map`: speckle, blobs in orchard lanes, unknown pockets, gaps, leaks, operational
  boundary, keep-out/keep-in zones
- `rows.detect_rows`: the tree rows of an orchard map (lines, tree positions, spacing), or none
- `evidence`: hit counts and weak cells saved beside a built map (`map_evidence.npz`)
- `polygons`: zones from YAML or GeoJSON; `quality`: occupied F1, trunk recall, free accuracy
- `cli`: `orchard-clean-map`
"""
