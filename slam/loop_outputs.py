"""Files of the loop-closure back end: `loop_closures.csv` and the closures on `trajectory.png`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datasets.atomic_write import written_atomically

CLOSURE_COLUMNS = ("session_i", "stamp_i_s", "session_j", "stamp_j_s", "source", "descriptor_distance", "overlap",
                   "rmse_m", "chi2", "dx_m", "dy_m", "dz_m", "dyaw_rad", "status")


def write_closures_csv(path: Path, rows: list) -> None:
    """One line per verified candidate: where, how it was found, the registration and the verdict."""
    lines = [",".join(CLOSURE_COLUMNS)]
    for r in rows:
        T = r["T_i_j"]
        yaw = float(np.arctan2(T[1, 0], T[0, 0]))
        values = [r["session_i"], f"{r['stamp_i_ns'] * 1e-9:.3f}", r["session_j"], f"{r['stamp_j_ns'] * 1e-9:.3f}",
                  r["source"], f"{r['descriptor_distance']:.4f}", f"{r['overlap']:.4f}", f"{r['rmse_m']:.4f}",
                  f"{r.get('chi2', float('nan')):.3g}", f"{T[0, 3]:.4f}", f"{T[1, 3]:.4f}", f"{T[2, 3]:.4f}",
                  f"{yaw:.5f}", r["status"]]
        lines.append(",".join(str(v) for v in values))
    with written_atomically(path) as tmp:  # whole or not at all; a full disk names the file
        tmp.write_text("\n".join(lines) + "\n")


def draw_closures(path: Path, tracks: dict, positions_xy: np.ndarray, rows: list, points_xy=None) -> None:
    """`tracks` (label -> (N, 2)) from above, with accepted closures (and rejected ones, thin)
    drawn between the keyframes' optimised `positions_xy` (K, 2)."""
    from datasets.pictures import _bounds, _WorldToPixel, colour_of, draw_top_view, write_image

    import cv2

    labels = {**tracks, "accepted closures": np.zeros((0, 2)), "rejected closures": np.zeros((0, 2))}
    canvas = draw_top_view(path, labels, points_xy=points_xy)
    lo, hi = _bounds(labels, points_xy, None)
    to_px = _WorldToPixel(lo, hi, 1000, margin_px=20)  # as draw_top_view places the picture
    accepted_colour, rejected_colour = colour_of(len(tracks)), colour_of(len(tracks) + 1)
    for r in sorted(rows, key=lambda r: r["status"] == "accepted"):  # accepted drawn on top
        ok = r["status"] == "accepted"
        a, b = np.round(to_px(positions_xy[[r["i"], r["j"]]])).astype(int)
        cv2.line(canvas, tuple(int(v) for v in a), tuple(int(v) for v in b),
                 accepted_colour if ok else rejected_colour, 2 if ok else 1, cv2.LINE_AA)
    write_image(path, canvas)
