"""Pictures a person would rather look at than read, drawn with OpenCV only.

Images are BGR `(H, W, 3) uint8`, north (max y) up. `draw_top_view`, `plot_series` and
`side_by_side` write a PNG (parent folders created) and also return the image they wrote.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datasets.atomic_write import written_atomically
from datasets.errors import DatasetError
from datasets.records import OccupancyGrid

# Distinct BGR colours, in the order labels are drawn.
PALETTE_BGR = (
    (200, 60, 0),     # blue
    (0, 120, 255),    # orange
    (40, 160, 40),    # green
    (40, 40, 220),    # red
    (180, 80, 150),   # purple
    (60, 90, 140),    # brown
    (190, 120, 230),  # pink
    (160, 160, 0),    # teal
)
POINT_BGR = (90, 90, 90)
UNKNOWN_GREY = 205
FONT = 0  # cv2.FONT_HERSHEY_SIMPLEX


def _cv2():
    import cv2

    return cv2


def colour_of(index: int) -> tuple[int, int, int]:
    """The BGR colour of the `index`-th label."""
    return PALETTE_BGR[index % len(PALETTE_BGR)]


def write_image(path, image: np.ndarray) -> np.ndarray:
    """`image` into `path` (format by its suffix), encoded first, then written whole or not at all
    (`written_atomically`): cv2.imwrite on a full disk says only False. Returns `image`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        ok, encoded = _cv2().imencode(path.suffix, image)
    except _cv2().error:
        ok = False
    if not ok:
        raise DatasetError(f"cannot write picture {path} (unsupported extension '{path.suffix}')")
    with written_atomically(path) as tmp:
        tmp.write_bytes(encoded.tobytes())
    return image


def grid_image(grid: OccupancyGrid) -> np.ndarray:
    """(H, W, 3) uint8 of a grid, north up: unknown grey, free white, occupied black.

    Intermediate occupancy values shade linearly from white (0) to black (100).
    """
    data = grid.data.astype(np.int16)
    grey = np.where(data < 0, UNKNOWN_GREY, 255 - np.clip(data, 0, 100) * 255 // 100).astype(np.uint8)
    # Row 0 of the grid is the lowest y: flip so that the top image row is north.
    return np.repeat(grey[::-1, :, None], 3, axis=2).copy()


def _nice_step(span: float, target_count: int) -> float:
    """A 1/2/5 x 10^k step giving about `target_count` intervals over `span`."""
    if not np.isfinite(span) or span <= 0:
        return 1.0
    raw = span / max(target_count, 1)
    power = 10.0 ** np.floor(np.log10(raw))
    for mult in (1.0, 2.0, 5.0, 10.0):
        if mult * power >= raw:
            return float(mult * power)
    return float(10.0 * power)


def _format_tick(value: float, step: float) -> str:
    decimals = max(0, int(-np.floor(np.log10(step)))) if step < 1 else 0
    return f"{value:.{decimals}f}"


class _WorldToPixel:
    """Maps world metres to pixel (u, v) with equal scale on both axes, y up."""

    def __init__(self, lo_xy: np.ndarray, hi_xy: np.ndarray, max_side_px: int, margin_px: int):
        span = np.maximum(hi_xy - lo_xy, 1e-6)
        self.px_per_m = (max_side_px - 2 * margin_px) / float(span.max())
        self.lo, self.hi, self.margin = lo_xy, hi_xy, margin_px
        self.width = int(np.ceil(span[0] * self.px_per_m)) + 2 * margin_px
        self.height = int(np.ceil(span[1] * self.px_per_m)) + 2 * margin_px

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) metres -> (N, 2) float pixel (u, v)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        u = self.margin + (xy[:, 0] - self.lo[0]) * self.px_per_m
        v = self.margin + (self.hi[1] - xy[:, 1]) * self.px_per_m
        return np.column_stack([u, v])

    def pixel_centres_world(self) -> np.ndarray:
        """(H, W, 2) world xy of every pixel centre."""
        u = np.arange(self.width) + 0.5
        v = np.arange(self.height) + 0.5
        x = self.lo[0] + (u - self.margin) / self.px_per_m
        y = self.hi[1] - (v - self.margin) / self.px_per_m
        return np.stack(np.meshgrid(x, y), axis=-1)


def _bounds(trajectories: dict, points_xy, grid: OccupancyGrid | None) -> tuple[np.ndarray, np.ndarray]:
    chunks = [np.asarray(xy, dtype=np.float64).reshape(-1, 2) for xy in trajectories.values()]
    if points_xy is not None:
        chunks.append(np.asarray(points_xy, dtype=np.float64).reshape(-1, 2))
    if grid is not None:
        h, w = grid.shape
        origin = np.asarray(grid.origin_xy)
        chunks.append(np.vstack([origin, origin + grid.resolution_m * np.array([w, h])]))
    stacked = np.vstack(chunks) if chunks else np.zeros((0, 2))
    stacked = stacked[np.isfinite(stacked).all(axis=1)]
    if stacked.shape[0] == 0:
        raise DatasetError("top view: nothing to draw (no finite trajectory, point or grid)")
    lo, hi = stacked.min(axis=0), stacked.max(axis=0)
    pad = np.maximum(0.05 * (hi - lo).max(), 0.5)
    return lo - pad, hi + pad


def _draw_grid_background(canvas: np.ndarray, to_px: _WorldToPixel, grid: OccupancyGrid) -> None:
    rc = grid.world_to_grid(to_px.pixel_centres_world())
    inside = grid.inside(rc)
    grey = np.ascontiguousarray(grid_image(grid)[::-1, :, 0])  # back to grid row order
    cells_per_px = 1.0 / (grid.resolution_m * to_px.px_per_m)
    if cells_per_px > 1.0:
        # Coarser picture than grid: keep the darkest cell under each pixel so thin obstacles
        # (a trunk one cell wide) stay visible.
        size = int(np.ceil(cells_per_px))
        grey = _cv2().erode(grey, np.ones((size, size), np.uint8))
    canvas[inside] = grey[rc[inside][:, 0], rc[inside][:, 1], None]


def _draw_scale_bar(canvas: np.ndarray, to_px: _WorldToPixel) -> None:
    cv2 = _cv2()
    span_m = canvas.shape[1] / to_px.px_per_m
    length_m = _nice_step(span_m / 5.0, 1)
    length_px = int(round(length_m * to_px.px_per_m))
    x0, y0 = 15, canvas.shape[0] - 15
    cv2.rectangle(canvas, (x0 - 4, y0 - 28), (x0 + length_px + 4, y0 + 6), (255, 255, 255), -1)
    cv2.line(canvas, (x0, y0), (x0 + length_px, y0), (0, 0, 0), 3)
    for end in (x0, x0 + length_px):
        cv2.line(canvas, (end, y0 - 6), (end, y0 + 4), (0, 0, 0), 2)
    label = f"{length_m:g} m"
    cv2.putText(canvas, label, (x0, y0 - 10), FONT, 0.5, (0, 0, 0), 1, cv2.LINE_AA)


def _draw_legend(canvas: np.ndarray, labels: list[str], colours: list[tuple], right_px: int = 10, top_px: int = 10) -> None:
    cv2 = _cv2()
    if not labels:
        return
    widths = [cv2.getTextSize(label, FONT, 0.5, 1)[0][0] for label in labels]
    box_w, box_h = 40 + max(widths), 8 + 20 * len(labels)
    x0, y0 = canvas.shape[1] - box_w - right_px, top_px
    cv2.rectangle(canvas, (x0, y0), (x0 + box_w, y0 + box_h), (255, 255, 255), -1)
    cv2.rectangle(canvas, (x0, y0), (x0 + box_w, y0 + box_h), (0, 0, 0), 1)
    for i, (label, colour) in enumerate(zip(labels, colours)):
        y = y0 + 18 + 20 * i
        cv2.line(canvas, (x0 + 6, y - 4), (x0 + 30, y - 4), colour, 3)
        cv2.putText(canvas, label, (x0 + 35, y), FONT, 0.5, (0, 0, 0), 1, cv2.LINE_AA)


def draw_top_view(
    path,
    trajectories: dict[str, np.ndarray],
    points_xy: np.ndarray | None = None,
    grid: OccupancyGrid | None = None,
    max_side_px: int = 1000,
    point_bgr: tuple[int, int, int] = POINT_BGR,
    point_radius_px: int = 0,
) -> np.ndarray:
    """Trajectories seen from above, north up, with legend and a scale bar in metres.

    trajectories : label -> (N, 2) xy metres, one distinct colour per label (in order).
    points_xy : (M, 2) metres drawn as dots of `point_bgr`, `point_radius_px` around one pixel.
    grid : drawn underneath. Returns the (H, W, 3) uint8 image, written to `path` unless it is None.
    """
    cv2 = _cv2()
    lo, hi = _bounds(trajectories, points_xy, grid)
    to_px = _WorldToPixel(lo, hi, max_side_px, margin_px=20)
    canvas = np.full((to_px.height, to_px.width, 3), 255, np.uint8)
    if grid is not None:
        _draw_grid_background(canvas, to_px, grid)
    if points_xy is not None:
        uv = np.floor(to_px(points_xy)).astype(np.int64)
        keep = (uv >= 0).all(axis=1) & (uv[:, 0] < to_px.width) & (uv[:, 1] < to_px.height)
        for du in range(-point_radius_px, point_radius_px + 1):
            for dv in range(-point_radius_px, point_radius_px + 1):  # a few shifted copies, not a loop per point
                u = np.clip(uv[keep, 0] + du, 0, to_px.width - 1)
                v = np.clip(uv[keep, 1] + dv, 0, to_px.height - 1)
                canvas[v, u] = point_bgr
    colours = []
    for i, xy in enumerate(trajectories.values()):
        colour = colour_of(i)
        colours.append(colour)
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        xy = xy[np.isfinite(xy).all(axis=1)]
        if xy.shape[0] == 0:
            continue
        uv = np.round(to_px(xy)).astype(np.int32)
        cv2.polylines(canvas, [uv.reshape(-1, 1, 2)], False, colour, 2, cv2.LINE_AA)
        cv2.circle(canvas, tuple(int(c) for c in uv[0]), 5, colour, 2, cv2.LINE_AA)  # start marker
    _draw_legend(canvas, list(trajectories.keys()), colours)
    _draw_scale_bar(canvas, to_px)
    return write_image(path, canvas) if path is not None else canvas


def _vertical_text(text: str, scale: float = 0.55) -> np.ndarray:
    cv2 = _cv2()
    (w, h), base = cv2.getTextSize(text, FONT, scale, 1)
    patch = np.full((h + base + 4, w + 4, 3), 255, np.uint8)
    cv2.putText(patch, text, (2, h + 2), FONT, scale, (0, 0, 0), 1, cv2.LINE_AA)
    return np.ascontiguousarray(np.rot90(patch))


def plot_series(
    path,
    series: dict[str, tuple[np.ndarray, np.ndarray]],
    x_label: str,
    y_label: str,
    title: str = "",
    size_px: tuple[int, int] = (900, 560),
) -> np.ndarray:
    """Line plot of several (t (N,), y (N,)) series with axes, ticks, labels and a legend.

    Returns the (H, W, 3) uint8 image, written to `path` unless it is None.
    """
    cv2 = _cv2()
    width, height = size_px
    left, right, top, bottom = 90, 20, 40, 60
    canvas = np.full((height, width, 3), 255, np.uint8)
    data = {}
    for label, (t, y) in series.items():
        t, y = np.asarray(t, np.float64).reshape(-1), np.asarray(y, np.float64).reshape(-1)
        if t.shape != y.shape:
            raise DatasetError(f"plot series '{label}': x has {t.shape[0]} values, y has {y.shape[0]}")
        keep = np.isfinite(t) & np.isfinite(y)
        data[label] = (t[keep], y[keep])
    all_t = np.concatenate([t for t, _ in data.values()]) if data else np.zeros(0)
    all_y = np.concatenate([y for _, y in data.values()]) if data else np.zeros(0)
    if all_t.size == 0:
        raise DatasetError(f"plot {Path(path).name}: no finite values to plot")
    t_lo, t_hi, y_lo, y_hi = all_t.min(), all_t.max(), all_y.min(), all_y.max()
    if t_hi - t_lo <= 0:
        t_lo, t_hi = t_lo - 0.5, t_hi + 0.5
    if y_hi - y_lo <= 0:
        y_lo, y_hi = y_lo - 0.5, y_hi + 0.5
    y_pad = 0.05 * (y_hi - y_lo)
    y_lo, y_hi = y_lo - y_pad, y_hi + y_pad
    plot_w, plot_h = width - left - right, height - top - bottom

    def to_px(t, y):
        u = left + (t - t_lo) / (t_hi - t_lo) * plot_w
        v = top + (y_hi - y) / (y_hi - y_lo) * plot_h
        return np.column_stack([u, v])

    # Ticks and grid lines.
    for lo, hi, axis in ((t_lo, t_hi, "x"), (y_lo, y_hi, "y")):
        step = _nice_step(hi - lo, 6)
        for value in np.arange(np.ceil(lo / step) * step, hi + 1e-9 * step, step):
            text = _format_tick(value, step)
            (tw, th), _ = cv2.getTextSize(text, FONT, 0.45, 1)
            if axis == "x":
                u = int(round(to_px(np.array([value]), np.array([y_lo]))[0, 0]))
                cv2.line(canvas, (u, top), (u, top + plot_h), (230, 230, 230), 1)
                cv2.line(canvas, (u, top + plot_h), (u, top + plot_h + 5), (0, 0, 0), 1)
                cv2.putText(canvas, text, (u - tw // 2, top + plot_h + 8 + th), FONT, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
            else:
                v = int(round(to_px(np.array([t_lo]), np.array([value]))[0, 1]))
                cv2.line(canvas, (left, v), (left + plot_w, v), (230, 230, 230), 1)
                cv2.line(canvas, (left - 5, v), (left, v), (0, 0, 0), 1)
                cv2.putText(canvas, text, (left - 8 - tw, v + th // 2), FONT, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.rectangle(canvas, (left, top), (left + plot_w, top + plot_h), (0, 0, 0), 1)

    colours = []
    for i, (t, y) in enumerate(data.values()):
        colours.append(colour_of(i))
        if t.size == 0:
            continue
        uv = np.round(to_px(t, y)).astype(np.int32)
        if uv.shape[0] == 1:
            cv2.circle(canvas, tuple(int(c) for c in uv[0]), 3, colours[-1], -1, cv2.LINE_AA)
        cv2.polylines(canvas, [uv.reshape(-1, 1, 2)], False, colours[-1], 2, cv2.LINE_AA)

    # Labels, title, legend.
    (tw, _), _ = cv2.getTextSize(x_label, FONT, 0.55, 1)
    cv2.putText(canvas, x_label, (left + (plot_w - tw) // 2, height - 12), FONT, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    patch = _vertical_text(y_label)
    ph, pw = patch.shape[:2]
    v0 = max(0, top + (plot_h - ph) // 2)
    ph = min(ph, height - v0)
    canvas[v0:v0 + ph, 8:8 + pw] = patch[:ph]
    if title:
        (tw, _), _ = cv2.getTextSize(title, FONT, 0.65, 2)
        cv2.putText(canvas, title, ((width - tw) // 2, 26), FONT, 0.65, (0, 0, 0), 2, cv2.LINE_AA)
    _draw_legend(canvas, list(data.keys()), colours, right_px=right + 8, top_px=top + 8)
    return write_image(path, canvas) if path is not None else canvas


def _as_bgr(image) -> np.ndarray:
    if isinstance(image, (str, Path)):
        loaded = _cv2().imread(str(image), 1)
        if loaded is None:
            raise DatasetError(f"cannot read picture {image}")
        return loaded
    image = np.asarray(image)
    if image.ndim == 2:
        image = np.repeat(image[:, :, None], 3, axis=2)
    if image.ndim != 3 or image.shape[2] != 3:
        raise DatasetError(f"side by side: expected (H, W) or (H, W, 3) images, got shape {image.shape}")
    if image.dtype != np.uint8:
        image = np.clip(image, 0, 255).astype(np.uint8)
    return image


def side_by_side(path, images, titles, height_px: int | None = None) -> np.ndarray:
    """Images (arrays (H, W[, 3]) or file paths) scaled to one height, a title above each.

    Returns the (H, W, 3) uint8 image, written to `path` unless it is None.
    """
    cv2 = _cv2()
    images = [_as_bgr(image) for image in images]
    titles = list(titles)
    if not images:
        raise DatasetError("side by side: no images given")
    if len(titles) != len(images):
        raise DatasetError(f"side by side: {len(images)} images but {len(titles)} titles")
    height = height_px or max(image.shape[0] for image in images)
    band, gap = 34, 10
    panels = []
    for image, title in zip(images, titles):
        scale = height / image.shape[0]
        width = max(1, int(round(image.shape[1] * scale)))
        interp = cv2.INTER_NEAREST if scale >= 1 else cv2.INTER_AREA
        resized = cv2.resize(image, (width, height), interpolation=interp)
        panel = np.full((height + band, width, 3), 255, np.uint8)
        panel[band:] = resized
        (tw, _), _ = cv2.getTextSize(title, FONT, 0.6, 1)
        cv2.putText(panel, title, (max(2, (width - tw) // 2), 24), FONT, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
        panels.append(panel)
        panels.append(np.full((height + band, gap, 3), 255, np.uint8))
    image = np.hstack(panels[:-1])
    return write_image(path, image) if path is not None else image
