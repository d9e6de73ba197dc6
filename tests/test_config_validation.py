"""Every numeric setting of the odometry and loop-closure sections is checked: a negative value
(none of them has a meaning below zero) is refused with a message naming it."""

import dataclasses

import pytest

from slam.config import AmclConfig, BackendConfig, IcpConfig, ImuConfig, ScanConfig
from slam.loop_closure import GraphConfig, LoopClosureConfig, VerificationConfig

# laser_*_range <= 0 means "the scan's own range" (Nav2's convention); the seed is any integer
MEANINGFUL_BELOW_ZERO = {"laser_min_range", "laser_max_range", "seed"}
SECTIONS = [ScanConfig, IcpConfig, ImuConfig, BackendConfig, AmclConfig, VerificationConfig, GraphConfig, LoopClosureConfig]


def _numeric_fields(cls):
    base = cls()
    for f in dataclasses.fields(cls):
        value = getattr(base, f.name)
        if isinstance(value, (int, float)) and not isinstance(value, bool) and f.name not in MEANINGFUL_BELOW_ZERO:
            yield f.name, value


@pytest.mark.parametrize("cls", SECTIONS, ids=lambda c: c.__name__)
def test_a_negative_setting_is_refused_by_name(cls):
    names = list(_numeric_fields(cls))
    assert names, f"{cls.__name__} has no numeric settings"
    for name, value in names:
        with pytest.raises(ValueError, match=name):
            cls(**{name: -abs(value) - 1})
