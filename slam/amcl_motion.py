"""The particle filter's motion update: the odometry since the last prediction, applied once the
robot has moved update_min_d / update_min_a, and whether the next scan is due."""

from __future__ import annotations

import numpy as np

from slam.config import AmclConfig
from slam.motion_model import compose, relative, sample_motion


class MotionUpdate:
    """Odometry poses (3,) x, y, yaw of base_link, one per filter step.

    Nav2's model is for the accumulated step, not a sum of small noisy ones: the particles are
    predicted with the whole step since the last prediction; the motion below the gate is kept,
    not lost.
    """

    def __init__(self, config: AmclConfig):
        self.config = config
        self.anchor: np.ndarray | None = None   # odometry at the last prediction
        self.last: np.ndarray | None = None     # odometry of the last step
        self.sensor_pending = True              # the next scan runs the sensor update

    def moved(self, step: np.ndarray) -> bool:
        """Whether the step (3,) reaches update_min_d or update_min_a."""
        cfg = self.config
        return bool(np.hypot(step[0], step[1]) >= cfg.update_min_d or abs(step[2]) >= cfg.update_min_a)

    def sensor_due(self, odom: np.ndarray) -> bool:
        """Whether a scan at this odometry pose would be used: one is pending, or the robot has
        moved enough since the last prediction."""
        if self.sensor_pending or self.anchor is None:
            return True
        return self.moved(relative(self.anchor, odom))

    def predict(self, particles: np.ndarray, odom: np.ndarray, with_scan: bool,
                rng: np.random.Generator) -> np.ndarray:
        """The particles (M, 3) at `odom`, sampled with motion noise once the robot moved enough, or
        when a due scan (`with_scan`) needs them where it was taken; else as they were."""
        cfg = self.config
        if self.anchor is None:
            self.anchor = odom
        self.last = odom
        step = relative(self.anchor, odom)
        moved = self.moved(step)
        self.sensor_pending |= moved
        if moved or (with_scan and self.sensor_pending and np.any(step != 0.0)):
            particles = sample_motion(particles, self.anchor, odom,
                                      (cfg.alpha1, cfg.alpha2, cfg.alpha3, cfg.alpha4, cfg.alpha5),
                                      cfg.robot_model_type, rng)
            self.anchor = odom
        return particles

    def carried(self, particles: np.ndarray) -> np.ndarray:
        """The particles (M, 3) moved without noise by the odometry since the last prediction."""
        if self.anchor is None or np.array_equal(self.anchor, self.last):
            return particles
        step = relative(self.anchor, self.last)
        return compose(particles, np.broadcast_to(step, particles.shape))
