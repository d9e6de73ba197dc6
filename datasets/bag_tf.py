"""The mounts a bag records: every transform of /tf_static, or, in older recordings that publish
the mounts on /tf, the transforms there that never change."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from datasets.messages import tfmessage_to_transforms
from datasets.records import StaticTransform


def all_transforms(messages: Iterable[Any]) -> list[StaticTransform]:
    """Every transform of the TFMessages `messages`, in order."""
    transforms = []
    for message in messages:
        transforms.extend(tfmessage_to_transforms(message))
    return transforms


def unchanging_transforms(messages: Iterable[Any]) -> list[StaticTransform]:
    """The transforms of the TFMessages `messages` whose every message gives the same
    T_parent_child (to 1e-9)."""
    import numpy as np

    first: dict[tuple[str, str], StaticTransform] = {}
    moving: set[tuple[str, str]] = set()
    for message in messages:
        for tr in tfmessage_to_transforms(message):
            key = (tr.parent, tr.child)
            seen = first.setdefault(key, tr)
            if key not in moving and not np.allclose(seen.T_parent_child, tr.T_parent_child, rtol=0.0, atol=1e-9):
                moving.add(key)
    return [tr for key, tr in first.items() if key not in moving]
