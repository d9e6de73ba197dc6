"""A static TF tree: look up `T_target_source` between any two connected frames."""

from __future__ import annotations

from collections import deque

import numpy as np

from datasets.errors import DatasetError
from datasets.records import StaticTransform
from datasets.transforms import invert


class TfTree:
    """The frames and edges of a set of static transforms (later edges replace earlier ones).

    lookup(target, source) -> (4, 4) `T_target_source`, mapping points from `source` into `target`.
    """

    def __init__(self, transforms: list[StaticTransform] | tuple = ()):
        self._edges: dict[tuple[str, str], StaticTransform] = {}
        for tr in transforms:
            self._edges.pop((tr.child, tr.parent), None)
            self._edges[(tr.parent, tr.child)] = tr
        # neighbour -> T_frame_neighbour for a walk in either direction
        self._adjacent: dict[str, dict[str, np.ndarray]] = {}
        for (parent, child), tr in self._edges.items():
            self._adjacent.setdefault(parent, {})[child] = tr.T_parent_child
            self._adjacent.setdefault(child, {})[parent] = invert(tr.T_parent_child)

    @property
    def transforms(self) -> list[StaticTransform]:
        return list(self._edges.values())

    @property
    def frames(self) -> list[str]:
        return sorted(self._adjacent)

    def has(self, frame: str) -> bool:
        return frame in self._adjacent

    def __len__(self) -> int:
        return len(self._edges)

    def lookup(self, target: str, source: str) -> np.ndarray:
        """(4, 4) `T_target_source`; raises DatasetError naming both frames when not connected."""
        if target == source:
            return np.eye(4)
        for frame in (target, source):
            if frame not in self._adjacent:
                known = ", ".join(self.frames) or "none"
                raise DatasetError(f"no transform from '{source}' to '{target}': frame '{frame}' is not in the static TF tree (frames: {known})")
        # Breadth-first from the target, accumulating T_target_frame along the way.
        found = {target: np.eye(4)}
        queue = deque([target])
        while queue:
            frame = queue.popleft()
            for neighbour, T_frame_neighbour in self._adjacent[frame].items():
                if neighbour not in found:
                    found[neighbour] = found[frame] @ T_frame_neighbour
                    if neighbour == source:
                        return found[neighbour]
                    queue.append(neighbour)
        raise DatasetError(f"no transform from '{source}' to '{target}': the frames are in disconnected TF trees")
