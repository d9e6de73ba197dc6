"""Skid-steer kinematics of the reference robot (PAPER.md), front and rear wheels of a side synchronised.

Forward: v = (V_L + V_R) / 2, omega = (V_R - V_L) / c.  Inverse: V_L = v - omega c / 2,
V_R = v + omega c / 2, with c the track width. All functions take scalars or arrays of one shape.
"""

from __future__ import annotations

import numpy as np

from navigation.config import KinematicsConfig


def forward(v_left_mps, v_right_mps, track_width_m: float):
    """Wheel speeds -> body (v_mps, omega_radps)."""
    v_left, v_right = np.asarray(v_left_mps, float), np.asarray(v_right_mps, float)
    return 0.5 * (v_left + v_right), (v_right - v_left) / track_width_m


def inverse(v_mps, omega_radps, track_width_m: float):
    """Body (v_mps, omega_radps) -> wheel speeds (v_left_mps, v_right_mps)."""
    v, omega = np.asarray(v_mps, float), np.asarray(omega_radps, float)
    half = 0.5 * omega * track_width_m
    return v - half, v + half


def limit_command(v_mps, omega_radps, config: KinematicsConfig):
    """Scale (v, omega) down so that no wheel exceeds its speed limit, keeping the curvature.

    Scaling both together keeps the commanded arc, which is what the local planner checked for
    collisions; clipping the wheels separately would bend it.
    """
    v_left, v_right = inverse(v_mps, omega_radps, config.track_width_m)
    peak = np.maximum(np.abs(v_left), np.abs(v_right))
    scale = np.where(peak > config.max_wheel_speed_mps, config.max_wheel_speed_mps / np.maximum(peak, 1e-12), 1.0)
    return np.asarray(v_mps, float) * scale, np.asarray(omega_radps, float) * scale
