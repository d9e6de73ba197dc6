"""The plan picture: the costmap with the path (OpenCV only)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datasets.pictures import write_image
from navigation.costmap import INSCRIBED, LETHAL, UNKNOWN, Costmap


def costmap_image(costmap: Costmap) -> np.ndarray:
    """(H, W, 3) uint8 BGR, north up: free white, inflation shading to blue, inscribed cyan, lethal black, unknown grey."""
    cost = costmap.cost
    img = np.full(cost.shape + (3,), 255, dtype=np.uint8)
    shade = (255 - (cost.astype(np.int32) * 200) // 252).clip(55, 255).astype(np.uint8)
    inflated = (cost > 0) & (cost < INSCRIBED)
    img[inflated, 1] = shade[inflated]
    img[inflated, 2] = shade[inflated]
    img[cost == INSCRIBED] = (200, 200, 60)
    img[cost == LETHAL] = (0, 0, 0)
    img[cost == UNKNOWN] = (128, 128, 128)
    return img[::-1].copy()


def draw_plan(path: str | Path, costmap: Costmap, paths_xy: dict[str, np.ndarray], max_side_px: int = 1000,
              lines_xy: list[np.ndarray] = ()) -> None:
    """The costmap with each labelled path, and unlabelled `lines_xy` (each (K, 2), e.g. tree rows) beneath."""
    import cv2

    img = costmap_image(costmap)
    h, w = costmap.shape
    scale = max(1, int(max_side_px // max(h, w)))
    img = cv2.resize(img, (w * scale, h * scale), interpolation=cv2.INTER_NEAREST)

    def pixels(xy):
        cols = (xy[:, 0] - costmap.origin_xy[0]) / costmap.resolution_m * scale
        rows = h * scale - (xy[:, 1] - costmap.origin_xy[1]) / costmap.resolution_m * scale
        return np.round(np.column_stack([cols, rows])).astype(np.int32).reshape(-1, 1, 2)

    for xy in lines_xy:
        cv2.polylines(img, [pixels(np.asarray(xy, float))], False, (40, 140, 40), max(1, scale), cv2.LINE_AA)
    colours = [(0, 0, 220), (0, 160, 0), (200, 0, 200), (0, 120, 255)]
    for k, (label, xy) in enumerate(paths_xy.items()):
        if xy is None or len(xy) < 2:
            continue
        pts = pixels(xy)
        colour = colours[k % len(colours)]
        cv2.polylines(img, [pts], False, colour, max(1, scale // 2 + 1), cv2.LINE_AA)
        cv2.putText(img, label, (10, 25 + 22 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.6, colour, 2, cv2.LINE_AA)
    write_image(path, img)  # whole or not at all; a full disk names the file
