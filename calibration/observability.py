"""What the recording determines: per-axis excitation, 1-sigma or "unobservable" with the reason,
and the motion checklist for what is missing.

The information of the stacked (whitened) residuals is H = J^T J over (phi (3), b_g (3), d (1),
p (3), b_a (3), gravity (2)); its inverse gives the covariance. Rotation and lever arm are judged
by the eigen-decomposition of their marginal covariance (LiDAR frame): an eigen-direction whose
1-sigma exceeds the config's limit is unobservable, and so is an axis that lies mostly (> 50 %)
in such directions. Those directions keep the prior.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration.config import CalibrationConfig

AXES = ("x", "y", "z")
SLICES = {"rotation": slice(0, 3), "gyro_bias": slice(3, 6), "time_offset": slice(6, 7), "translation": slice(7, 10),
          "accel_bias": slice(10, 13), "gravity": slice(13, 15)}
N_FULL = 15

DRIVE = {
    ("rotation", "x"): "roll it: drive across a side slope, put one side over a kerb",
    ("rotation", "y"): "pitch it: drive up and down a slope, over a kerb",
    ("rotation", "z"): "turn it: turns in place both ways, figure-eights",
    ("translation", "x"): "turns in place both ways and pitching over a kerb (x needs yaw or pitch rotation)",
    ("translation", "y"): "turns in place both ways and rolling on a side slope (y needs yaw or roll rotation)",
    ("translation", "z"): "pitching over a kerb, turns on a slope (z needs roll or pitch rotation)",
    ("time_offset", "-"): "sharp starts and stops of turns (changes of turn rate)",
}


def drive_advice() -> str:
    """What to drive when nothing at all is excited, as one line."""
    return "; ".join(DRIVE[("rotation", a)] for a in ("z", "y", "x"))


REASON = {
    ("rotation", "x"): "too little rotation about the other axes to fix it (the gyro sees the turns, the accelerometer too few accelerations)",
    ("rotation", "y"): "too little rotation about the other axes to fix it (the gyro sees the turns, the accelerometer too few accelerations)",
    ("rotation", "z"): "the motion turns about one axis only and accelerates too little to fix the rotation about it",
    ("translation", "x"): "too little rotation about y and z: the lever arm along x leaves no trace",
    ("translation", "y"): "too little rotation about x and z: the lever arm along y leaves no trace",
    ("translation", "z"): "planar motion (rotation about the vertical only) leaves the vertical lever arm without effect",
    ("time_offset", "-"): "the turn rate hardly changes, so a shift in time changes nothing",
}
# an axis the parts' disagreement (translation.block_disagreement) widens beyond the limit
REASON_SPREAD = ("a few turns decide it, and the parts of the drive disagree on it beyond their noise "
                 "({sigma_cm:.1f} cm 1-sigma with their disagreement)")


@dataclass(frozen=True)
class Block:
    """One vector quantity: sigma per axis (nan where unobservable), unobservable axes, the
    unobservable eigen-directions (3, m) and the marginal information's eigenvalues (3,)."""

    sigma: np.ndarray
    unobservable_axes: tuple[str, ...]
    unobservable_dirs: np.ndarray
    eigenvalues: np.ndarray


def covariance(H: np.ndarray) -> np.ndarray:
    """Pseudo-inverse of a symmetric information matrix (directions without information -> huge)."""
    w, V = np.linalg.eigh(0.5 * (H + H.T))
    floor = max(w.max(), 1.0) * 1e-14
    return (V / np.maximum(w, floor)) @ V.T


def block(cov3: np.ndarray, limit: float) -> Block:
    w, V = np.linalg.eigh(0.5 * (cov3 + cov3.T))
    weak = np.sqrt(np.maximum(w, 0)) > limit
    dirs = V[:, weak]
    share = (dirs**2).sum(axis=1) if dirs.size else np.zeros(3)
    unobs = tuple(a for a, s in zip(AXES, share) if s > 0.5)
    sigma = np.sqrt(np.maximum(np.diag(cov3), 0))
    if dirs.size:  # the observable part's sigma, once the weak directions are held at the prior
        P = np.eye(3) - dirs @ dirs.T
        sigma = np.sqrt(np.maximum(np.diag(P @ cov3 @ P), 0))
    sigma = np.array([np.nan if a in unobs else s for a, s in zip(AXES, sigma)])
    return Block(sigma, unobs, dirs, np.sort(1.0 / np.maximum(w, 1e-300)))


@dataclass
class Observability:
    rotation: Block           # LiDAR frame, radians
    translation: Block        # LiDAR frame, metres
    time_offset_sigma_s: float
    time_offset_observable: bool
    cov: np.ndarray           # (15, 15)
    rotation_cov: np.ndarray  # (3, 3) LiDAR frame, rad^2
    translation_spread_m: np.ndarray | None = None  # (3,) 1-sigma widened by the parts' disagreement (nan: not)

    def sigma_yaml(self) -> dict:
        def fmt(values, scale, digits):
            return [("unobservable" if not np.isfinite(v) else round(float(v) * scale, digits)) for v in values]

        return {"rotation_deg": fmt(self.rotation.sigma, 180 / np.pi, 4),
                "translation_m": fmt(self.translation.sigma, 1.0, 4),
                "time_offset_s": round(self.time_offset_sigma_s, 6) if self.time_offset_observable else "unobservable"}

    def missing(self) -> list[tuple[str, str]]:
        out = [("rotation", a) for a in self.rotation.unobservable_axes]
        out += [("translation", a) for a in self.translation.unobservable_axes]
        if not self.time_offset_observable:
            out.append(("time_offset", "-"))
        return out

    def reasons(self) -> dict:
        return {f"{q}_{a}" if a != "-" else q: self._reason(q, a) for q, a in self.missing()}

    def _reason(self, quantity: str, axis: str) -> str:
        spread = self.translation_spread_m
        if quantity == "translation" and spread is not None and np.isfinite(spread[AXES.index(axis)]):
            return REASON_SPREAD.format(sigma_cm=100 * spread[AXES.index(axis)])
        return REASON[(quantity, axis)]

    def checklist(self) -> list[str]:
        return list(dict.fromkeys(DRIVE[m] for m in self.missing()))

    def excitation(self, config: CalibrationConfig) -> dict:
        """Per axis: information (1/sigma^2 in deg or m), sigma, status, and what to drive when low."""
        out: dict = {}
        for name, blk, scale, limit in (("rotation", self.rotation, 180 / np.pi, config.rotation_unobservable_deg),
                                        ("translation", self.translation, 1.0, config.translation_unobservable_m)):
            cov3 = self.rotation_cov if name == "rotation" else self.cov[SLICES[name], SLICES[name]]
            sig_all = np.sqrt(np.maximum(np.diag(cov3), 0)) * scale
            axes = {}
            for i, a in enumerate(AXES):
                low = a in blk.unobservable_axes
                entry = {"information": float(1.0 / max(sig_all[i], 1e-12) ** 2), "sigma": float(sig_all[i]),
                         "status": "low" if low else "ok"}
                if low:
                    entry["drive"] = DRIVE[(name, a)]
                axes[a] = entry
            axes["eigenvalues"] = [float(v / scale**2) for v in blk.eigenvalues]
            axes["unit"] = "deg" if name == "rotation" else "m"
            out[name] = axes
        entry = {"sigma_s": self.time_offset_sigma_s, "status": "ok" if self.time_offset_observable else "low"}
        if not self.time_offset_observable:
            entry["drive"] = DRIVE[("time_offset", "-")]
        out["time_offset"] = entry
        return out


def analyse(H: np.ndarray, R_lidar_imu: np.ndarray, config: CalibrationConfig) -> Observability:
    """H (15, 15) information in (phi_imu, b_g, d, p, b_a, gravity); rotation reported in the LiDAR frame."""
    cov = covariance(H)
    # the gyro's axes against the IMU's frame: no recording shows it, so it adds to every axis
    cov[SLICES["rotation"], SLICES["rotation"]] += np.radians(config.gyro_alignment_sigma_deg) ** 2 * np.eye(3)
    rot_imu = cov[SLICES["rotation"], SLICES["rotation"]]
    rot = R_lidar_imu @ rot_imu @ R_lidar_imu.T
    obs = Observability(block(rot, np.radians(config.rotation_unobservable_deg)),
                        block(cov[SLICES["translation"], SLICES["translation"]], config.translation_unobservable_m),
                        float(np.sqrt(max(cov[6, 6], 0))), bool(np.sqrt(max(cov[6, 6], 0)) <= config.time_offset_unobservable_s),
                        cov, rot)
    return obs


def cover_translation(obs: Observability, birge2: float | None, config: CalibrationConfig) -> Observability:
    """The lever arm's covariance on its observable directions scaled by birge2, the squared Birge
    ratio of the parts of the drive (translation.block_disagreement), where they disagree beyond
    their noise: as the time offset's sigma is scaled where the halves disagree. Axes that end
    beyond the limit become unobservable, with that reason."""
    if birge2 is None or birge2 <= 1.0:
        return obs
    cov3 = obs.cov[SLICES["translation"], SLICES["translation"]]
    U = complement(obs.translation.unobservable_dirs)
    P = U @ U.T
    wide = birge2 * P @ cov3 @ P
    cov = obs.cov.copy()
    cov[SLICES["translation"], SLICES["translation"]] = wide + (np.eye(3) - P) @ cov3 @ (np.eye(3) - P)
    trans = block(cov[SLICES["translation"], SLICES["translation"]], config.translation_unobservable_m)
    was = set(obs.translation.unobservable_axes)
    spread = np.array([np.nan if a in was else v for a, v in zip(AXES, np.sqrt(np.maximum(np.diag(wide), 0)))])
    return Observability(obs.rotation, trans, obs.time_offset_sigma_s, obs.time_offset_observable, cov, obs.rotation_cov, spread)


def complement(dirs: np.ndarray) -> np.ndarray:
    """An orthonormal basis (3, 3 - m) of the directions orthogonal to dirs (3, m)."""
    if not dirs.size:
        return np.eye(3)
    u, _, _ = np.linalg.svd(dirs, full_matrices=True)
    return u[:, dirs.shape[1]:]


def offset_bound_s(t_s: np.ndarray, R_world_imu: np.ndarray, gyro_noise_density: float) -> float:
    """Cramer-Rao bound (1-sigma, s) of the time offset from a gyro with white noise of this density
    (rad/s/sqrt(Hz)) sampled at t_s (N,) along a motion known exactly (R_world_imu (N, 3, 3)): each
    sample sees the offset through the angular acceleration, projected out against the rotation
    and a constant bias (dw/dphi = [w]x, dw/db = I, dw/dd = dw/dt). No estimator from that gyro
    does better, whatever the other sensor's poses."""
    from calibration.streams import log_so3

    dt = np.diff(t_s)
    w = log_so3(np.einsum("kji,kjl->kil", R_world_imu[:-1], R_world_imu[1:])) / dt[:, None]  # interval midpoints
    w_dot = np.gradient(w, 0.5 * (t_s[1:] + t_s[:-1]), axis=0)
    skew = np.zeros((len(w), 3, 3))
    skew[:, [2, 0, 1], [1, 2, 0]] = w
    skew -= np.swapaxes(skew, 1, 2)
    J = np.concatenate([skew, np.broadcast_to(np.eye(3), skew.shape), w_dot[:, :, None]], axis=2).reshape(-1, 7)
    sigma_sample = gyro_noise_density / np.sqrt(float(np.median(dt)))
    # pinv: a rotation the motion leaves free (turns about one axis) says nothing about the offset
    return sigma_sample * float(np.sqrt(np.linalg.pinv(J.T @ J)[6, 6]))


def lever_arm_bound_m(t_s: np.ndarray, R_world_imu: np.ndarray, R_lidar_imu: np.ndarray, accel_noise_density: float,
                      gravity_mps2: float = 9.80665) -> np.ndarray:
    """Cramer-Rao bound (1-sigma per LiDAR axis, m) of the lever arm from an accelerometer with white
    noise of this density (m/s^2/sqrt(Hz)) sampled at t_s (N,) along a motion known exactly
    (R_world_imu (N, 3, 3)), the rotation R_lidar_imu known: each sample sees the lever arm p through
    the rigid body's angular acceleration and centripetal terms, d f / d p = ([alpha]x + [w]x^2) R_IL,
    projected out against a constant bias and the direction of gravity (two angles). No estimator from
    that accelerometer does better, whatever the other sensor's poses."""
    from calibration.streams import log_so3

    dt = np.diff(t_s)
    w = log_so3(np.einsum("kji,kjl->kil", R_world_imu[:-1], R_world_imu[1:])) / dt[:, None]  # interval midpoints
    alpha = np.gradient(w, 0.5 * (t_s[1:] + t_s[:-1]), axis=0)

    def skew(v):
        S = np.zeros(v.shape[:-1] + (3, 3))
        S[..., [2, 0, 1], [1, 2, 0]] = v
        return S - np.swapaxes(S, -1, -2)

    W = skew(w)
    J_p = (skew(alpha) + W @ W) @ R_lidar_imu.T
    g = np.array([0.0, 0.0, -gravity_mps2])
    J_g = np.stack([np.einsum("kji,j->ki", R_world_imu[:-1], np.cross(e, g)) for e in np.eye(3)[:2]], axis=2)
    J = np.concatenate([J_p, np.broadcast_to(np.eye(3), J_p.shape), J_g], axis=2).reshape(-1, 8)
    sigma_sample = accel_noise_density / np.sqrt(float(np.median(dt)))
    # a direction the motion leaves free (the vertical arm of a planar drive) comes out unbounded
    return sigma_sample * np.sqrt(np.diag(covariance(J.T @ J))[:3])


def rotation_bound_rad(t_s: np.ndarray, R_world_imu: np.ndarray, p_world_imu: np.ndarray, R_lidar_imu: np.ndarray,
                       gyro_noise_density: float, accel_noise_density: float, gravity_mps2: float = 9.80665) -> np.ndarray:
    """Cramer-Rao bound (1-sigma per LiDAR axis, rad) of the rotation from a gyro and an accelerometer
    with white noise of these densities sampled at t_s (N,) along a motion known exactly (the IMU's
    R_world_imu (N, 3, 3), p_world_imu (N, 3)): the gyro sees it through the rate, dw/dphi = [w]x,
    against its bias and the offset; the accelerometer through the specific force, df/dphi = [f]x,
    against its bias, the lever arm and the direction of gravity (two angles); phi in the IMU frame,
    as the fits perturb it. No estimator from that IMU does better, whatever the other sensor's poses;
    the error's norm spreads about the root of the sum of the three squares."""
    from calibration.streams import log_so3

    dt = np.diff(t_s)
    w = log_so3(np.einsum("kji,kjl->kil", R_world_imu[:-1], R_world_imu[1:])) / dt[:, None]  # interval midpoints
    alpha = np.gradient(w, 0.5 * (t_s[1:] + t_s[:-1]), axis=0)
    a_world = np.gradient(np.gradient(p_world_imu, t_s, axis=0), t_s, axis=0)
    g = np.array([0.0, 0.0, -gravity_mps2])
    R = R_world_imu[:-1]
    f = np.einsum("kji,kj->ki", R, 0.5 * (a_world[1:] + a_world[:-1]) - g)  # specific force, IMU frame
    eye, none = np.broadcast_to(np.eye(3), (len(w), 3, 3)), np.zeros((len(w), 3, 4))
    W = _skew(w)
    J_p = (_skew(alpha) + W @ W) @ R_lidar_imu.T
    J_g = np.stack([np.einsum("kji,j->ki", R, np.cross(e, g)) for e in np.eye(3)[:2]], axis=2)
    # columns (phi 3, b_g 3, d 1 | p 3, b_a 3, gravity 2), each sensor's rows whitened by its per-sample sigma
    root_dt = np.sqrt(float(np.median(dt)))
    J_gyro = np.concatenate([W, eye, alpha[:, :, None], none, none], axis=2) * (root_dt / gyro_noise_density)
    J_accel = np.concatenate([_skew(f), none, J_p, eye, J_g], axis=2) * (root_dt / accel_noise_density)
    J = np.concatenate([J_gyro.reshape(-1, 15), J_accel.reshape(-1, 15)])
    cov_phi = covariance(J.T @ J)[:3, :3]
    return np.sqrt(np.maximum(np.diag(R_lidar_imu @ cov_phi @ R_lidar_imu.T), 0.0))


def _skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) vectors -> (..., 3, 3) cross-product matrices."""
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., [2, 0, 1], [1, 2, 0]] = v
    return S - np.swapaxes(S, -1, -2)
