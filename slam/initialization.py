"""The initial gravity direction and biases, from a static start or while already moving."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datasets.messages import gravity_in_si_units
from slam.config import ImuConfig
from slam.errors import ImuUnitsError

# chi-square 0.999 quantile, 3 dof: a change of the mean rate or specific force within the window
STEP_CHI2 = 16.27
# At rest the scatter of the samples is their white noise; a margin over it keeps a noisy (or fast)
# IMU at rest steady where the configured static limits assume a quieter one.
STATIC_NOISE_MARGIN = 1.5
Z_0999 = 3.090232306167813  # standard normal 0.999 quantile, for `chi2_0999_over_dof`


@dataclass(frozen=True)
class InitialState:
    """R_world_imu (3, 3) gravity-aligned with yaw 0; biases in the IMU frame."""

    R_world_imu: np.ndarray
    gyro_bias_radps: np.ndarray
    accel_bias_mps2: np.ndarray
    static: bool
    path: str  # "static" or "moving": which way gravity and velocity were found


def gravity_alignment(specific_force: np.ndarray) -> np.ndarray:
    """R_world_imu (3, 3) that turns the mean specific force (3,) onto world +z, with zero yaw."""
    f = specific_force / np.linalg.norm(specific_force)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(f, z)
    s, c = np.linalg.norm(axis), float(f @ z)
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    R = np.eye(3) + s * K + (1 - c) * K @ K
    yaw = np.arctan2(R[1, 0], R[0, 0])
    cy, sy = np.cos(-yaw), np.sin(-yaw)
    return np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]]) @ R


def white_noise(samples: np.ndarray) -> np.ndarray:
    """(3,) per-sample standard deviation of the white noise in (N, 3) samples, from the differences
    of consecutive samples: a motion smooth over one sampling interval cancels in them, noise that is
    independent from sample to sample adds twice its variance. At rest or not."""
    if len(samples) < 3:
        return np.zeros(3)
    return np.diff(samples, axis=0).std(axis=0) / np.sqrt(2.0)


def noise_density(stamps_ns: np.ndarray, samples: np.ndarray) -> float:
    """The white-noise density (units/sqrt(Hz)) of (N, 3) samples at `stamps_ns` (N,): `white_noise`,
    RMS over the axes, over the square root of the sampling rate."""
    rate_hz = 1e9 / float(np.median(np.diff(np.asarray(stamps_ns, np.int64))))
    return float(np.sqrt(np.mean(white_noise(samples) ** 2) / rate_hz))


def density_in_use(measured: float, configured: float, count: int) -> float:
    """The measured density where the samples show it above the configured one beyond their own
    scatter (chi-square 0.999 on the variance of the `count` samples' differences, 3 axes; consecutive
    differences share a sample, which leaves about 2 (count - 1) degrees of freedom), else the
    configured one: a quieter IMU than configured keeps the configured noise, and so does one measured
    as configured within its scatter."""
    dof = max(2 * (count - 1), 1)
    return measured if (measured / configured) ** 2 > chi2_0999_over_dof(dof) else configured


def chi2_0999_over_dof(dof: int) -> float:
    """The chi-square 0.999 quantile over its degrees of freedom, by Wilson-Hilferty (within 0.1 % of
    the exact one from 50 dof on, 0.015 % at a 0.5 s window's 198): scipy.stats would add 0.5 s of
    import to every run."""
    a = 2.0 / (9.0 * dof)
    return (1.0 - a + Z_0999 * np.sqrt(a)) ** 3


def steps_within(samples: np.ndarray) -> bool:
    """Whether the mean of (N, 3) samples moves between the window's halves by more than their own
    scatter explains (chi-square, 3 dof, 0.999): the robot set off or began to turn inside it."""
    first, second = samples[: len(samples) // 2], samples[len(samples) // 2:]
    scatter = (((first - first.mean(axis=0)) ** 2).sum(axis=0) + ((second - second.mean(axis=0)) ** 2).sum(axis=0))
    var = np.maximum(scatter / max(len(samples) - 2, 1), 1e-30) * (1 / len(first) + 1 / len(second))
    return bool(np.sum((second.mean(axis=0) - first.mean(axis=0)) ** 2 / var) > STEP_CHI2)


def start_kind(gyro: np.ndarray, accel: np.ndarray, config: ImuConfig, registered_speed_mps: float | None = None,
               covered_s: float | None = None) -> str | None:
    """"static", "moving", or None while the evidence is not in (wait for the next scan).

    A steady IMU alone cannot tell rest from constant velocity, nor from a constant acceleration:
    an IMU whose first sample comes as the robot sets off reads steady. The registered speed is the
    mean over the window, and a drive-off from rest at the window's start ends it at twice its mean:
    only below half `static_speed_mps` is the robot at rest at the window's end whatever it did
    before. Between half and the whole of it, or with a step of the rate or specific force inside the
    window (a set-off within it), the next scans tell: a robot setting off reads well above
    `static_speed_mps` one window later, registrations wandering at rest do not. `covered_s`: how
    long the registrations and the IMU have both run; once they cover two windows the start is
    decided (static below `static_speed_mps` without a step). None: decided now.
    """
    gyro_limit = max(config.static_gyro_std_radps, STATIC_NOISE_MARGIN * float(np.linalg.norm(white_noise(gyro))))
    accel_limit = max(config.static_accel_std_mps2, STATIC_NOISE_MARGIN * float(np.linalg.norm(white_noise(accel))))
    steady = bool(np.linalg.norm(gyro.std(axis=0)) < gyro_limit and np.linalg.norm(accel.std(axis=0)) < accel_limit)
    speed = 0.0 if registered_speed_mps is None else registered_speed_mps
    if not steady or speed >= config.static_speed_mps:
        return "moving"
    step = steps_within(gyro) or steps_within(accel)
    if not step and speed < config.static_speed_mps / 2:
        return "static"
    if covered_s is not None and covered_s < 2 * config.init_window_s:
        return None
    return "moving" if step else "static"


# A moving start's gravity is the mean specific force less the robot's own acceleration, which
# only the registered positions give. Their jitter (5-10 mm) makes a fit over the 6 scans of a
# 0.5 s window scatter by 0.33 m/s^2 per centimetre (at constant speed 1.5-4.3 deg of tilt, where
# the specific force alone is right to 0.3-0.4 deg); over 1.5 s (16 scans) by 0.026 m/s^2.
MOVING_FIT_S = 1.5


def registered_acceleration(stamps_ns: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """(3,) the mean world acceleration the registered positions (N, 3) at `stamps_ns` (N,) show:
    twice the t^2 coefficient of their least-squares quadratic in time; zero from fewer than 4."""
    if len(stamps_ns) < 4:
        return np.zeros(3)
    t = (np.asarray(stamps_ns, np.int64) - int(stamps_ns[0])) * 1e-9
    t -= t.mean()  # centred: a well-conditioned fit
    basis = np.column_stack([np.ones_like(t), t, t * t])
    return 2.0 * np.linalg.lstsq(basis, np.asarray(positions, float), rcond=None)[0][2]


def moving_gravity_direction(force_world: np.ndarray, stamps_ns: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """(3,) the direction of -gravity (up, unnormalised) in the world frame on a moving start: the
    mean of the specific force samples (M, 3), each turned into the world by the registered pose at
    its time, less the acceleration the registered positions (N, 3) at `stamps_ns` (N,) show over
    the same span. A drive-off accelerates at about 1.2 m/s^2: taken for gravity, 7 deg of tilt."""
    return force_world.mean(axis=0) - registered_acceleration(stamps_ns, positions)


def refuse_other_units(specific_force_at_rest_mps2: float, gravity_mps2: float) -> None:
    """At rest the accelerometer reads g; half of g away is no bias but readings in g or cm/s^2
    (`gravity_in_si_units`), which the smoother would take for a bias it then resets on at every scan."""
    if not gravity_in_si_units(specific_force_at_rest_mps2, gravity_mps2):
        raise ImuUnitsError(f"the IMU's specific force at rest is {specific_force_at_rest_mps2:.2f} m/s^2, not about "
                            f"{gravity_mps2:.2f}: accelerations in g or another unit instead of m/s^2? "
                            "(use_imu: false runs LiDAR-only)")


def initialise(gyro: np.ndarray, accel: np.ndarray, config: ImuConfig, registered_speed_mps: float | None = None,
               covered_s: float | None = None) -> InitialState | None:
    """gyro, accel : (N, 3) samples of the initial window; None while `start_kind` waits.

    Static: gyro bias = mean rate, gravity = mean specific force, accelerometer bias = its excess
    over g along gravity. Moving: gravity from the mean specific force, biases zero under the usual
    bias priors; the velocity comes from the first registrations. The mean specific force holds the
    robot's own acceleration too, and it is not subtracted here: from the positions of the window (6
    scans in 0.5 s) the acceleration is known only to 0.33 m/s^2 per centimetre of registration
    jitter, and subtracted it tilts a start at constant speed by 4.3-5.9 deg instead of 0.3-0.5. The
    odometry levels such a start again once its registrations span MOVING_FIT_S
    (`moving_gravity_direction`; a bag that starts inside a drive-off, 1.2 m/s^2, is levelled 5-7 deg
    off until then). `registered_speed_mps` (from the first scan registrations, when there are any)
    and `covered_s` as `start_kind` takes them.
    """
    kind = start_kind(gyro, accel, config, registered_speed_mps, covered_s)
    if kind is None:
        return None
    mean_f = accel.mean(axis=0)
    R = gravity_alignment(mean_f)
    if kind == "static":
        norm = np.linalg.norm(mean_f)
        refuse_other_units(norm, config.gravity_mps2)
        return InitialState(R, gyro.mean(axis=0), (norm - config.gravity_mps2) * mean_f / norm, True, "static")
    return InitialState(R, np.zeros(3), np.zeros(3), False, "moving")
