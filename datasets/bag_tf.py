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


def _mount_text(tr: StaticTransform) -> str:
    from datasets.transforms import to_xyz_quat_xyzw

    xyz, quat = to_xyz_quat_xyzw(tr.T_parent_child)
    return (f"{tr.parent} -> {tr.child} translation " + " ".join(f"{v:.6g}" for v in xyz + 0.0)
            + ", quaternion " + " ".join(f"{v:.6g}" for v in quat + 0.0))


def replaced_transforms(transforms: list[StaticTransform], topic: str = "/tf_static") -> list[str]:
    """One line per child frame that `transforms` mount in different ways (another parent, or values
    beyond 1e-9 apart): the last replaces the earlier ones, as in tf2 (a recording whose mounts were
    republished after a calibration)."""
    import numpy as np

    mounts: dict[str, list[StaticTransform]] = {}
    for tr in transforms:
        seen = mounts.setdefault(tr.child, [])
        if not seen or seen[-1].parent != tr.parent or not np.allclose(
                seen[-1].T_parent_child, tr.T_parent_child, rtol=0.0, atol=1e-9):
            seen.append(tr)
    return [f"{topic} mounts {child} {len(seen)} ways, the last is used ({_mount_text(seen[-1])}; the first: "
            f"{_mount_text(seen[0])})" for child, seen in mounts.items() if len(seen) > 1]
