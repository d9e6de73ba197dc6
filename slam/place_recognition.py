"""Place recognition: which keyframe pairs may show the same place.

Two sources of candidates, measured against each other in `benchmarks/loop_closure.py`:
- radius search on the odometry estimate: pairs of one session whose positions lie within a
  radius that grows with the distance travelled between them (drift grows with travel);
- a scan-context descriptor (Kim and Kim, IROS 2018): the highest point per ring x sector bin
  of the local cloud; compared over every sector shift, which also gives the relative yaw.
Orchard alleys look alike, so within a session the radius search proposes and the descriptor
ranks; across sessions (no shared start) the descriptor alone proposes. Geometric verification
(`slam.loop_closure`) has the last word.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class PlaceRecognitionConfig:
    rings: int = 20
    sectors: int = 60
    max_range_m: float = 40.0
    min_separation_m: float = 20.0   # pairs of one session closer along the path are not loops
    radius_m: float = 3.0            # radius search: the radius at zero travel...
    drift_fraction: float = 0.03     # ...grown by this share of the travel between the two
    max_radius_m: float = 12.0
    max_descriptor_distance: float = 0.35   # scan-context distance (0 same, 1 unrelated) across sessions
    max_descriptor_distance_within: float = 0.7  # within a session (the odometry already says "near";
                                                 # scan context is not translation invariant)
    per_keyframe: int = 2            # candidates kept per query keyframe (best descriptor first)
    cross_session_neighbours: int = 10      # ring-key neighbours compared per keyframe across sessions

    def __post_init__(self):
        if self.rings < 2 or self.sectors < 4:
            raise ValueError("scan context needs at least 2 rings and 4 sectors")
        if min(self.max_range_m, self.radius_m, self.max_radius_m) <= 0 or self.drift_fraction < 0:
            raise ValueError("place recognition ranges must be positive")
        if not (0 < self.max_descriptor_distance <= 1 and 0 < self.max_descriptor_distance_within <= 1):
            raise ValueError("max_descriptor_distance(_within) must be in (0, 1]")
        if self.per_keyframe < 1 or self.cross_session_neighbours < 1:
            raise ValueError("per_keyframe and cross_session_neighbours must be >= 1")


def scan_context(cloud: np.ndarray, config: PlaceRecognitionConfig) -> np.ndarray:
    """(rings, sectors) float32: the highest z (>= 0, base frame) in each polar bin of `cloud` (N, 3)."""
    x, y, z = cloud[:, 0].astype(np.float64), cloud[:, 1].astype(np.float64), cloud[:, 2].astype(np.float64)
    r = np.hypot(x, y)
    ok = (r < config.max_range_m) & (r > 0.5)
    ring = np.minimum((r[ok] / config.max_range_m * config.rings).astype(np.int64), config.rings - 1)
    sector = ((np.arctan2(y[ok], x[ok]) + np.pi) / (2 * np.pi) * config.sectors).astype(np.int64) % config.sectors
    desc = np.zeros(config.rings * config.sectors)
    np.maximum.at(desc, ring * config.sectors + sector, np.clip(z[ok], 0.0, None) + 1e-3)
    return desc.reshape(config.rings, config.sectors).astype(np.float32)


def ring_key(desc: np.ndarray) -> np.ndarray:
    """(rings,) rotation-invariant summary: the share of occupied sectors per ring."""
    return (desc > 0).mean(axis=-1)


def descriptor_distance(a: np.ndarray, b: np.ndarray) -> tuple[float, int]:
    """Scan-context distance of (R, S) descriptors over every sector shift -> (distance in [0, 1],
    shift): `b` rolled by `shift` sectors matches `a`, i.e. yaw of b's frame in a's = shift * 2 pi / S."""
    S = a.shape[1]
    shifts = (np.arange(S)[None, :] - np.arange(S)[:, None]) % S        # (shift, column)
    B = b[:, shifts]                                                     # (R, shift, column)
    dots = np.einsum("rc,rsc->sc", a, B)
    na = np.linalg.norm(a, axis=0)[None, :]
    nb = np.linalg.norm(B, axis=0)
    valid = (na > 0) & (nb > 0)
    cos = np.divide(dots, na * nb, out=np.zeros_like(dots), where=valid)
    count = valid.sum(axis=1)
    score = np.divide(cos.sum(axis=1), count, out=np.zeros(S), where=count > 0)
    best = int(np.argmax(score))
    return float(1.0 - score[best]), best


def shift_to_yaw_rad(shift: int, sectors: int) -> float:
    """Yaw (rad) of the matched keyframe in the query's frame from a descriptor shift."""
    return float(2 * np.pi * shift / sectors)


def radius_candidates(positions_xyz: np.ndarray, travelled: np.ndarray, session: np.ndarray,
                      config: PlaceRecognitionConfig) -> np.ndarray:
    """(P, 2) index pairs (i, j), j < i, one session, far apart along the path, near in the
    odometry: |p_i - p_j| <= min(radius + drift_fraction * (s_i - s_j), max_radius)."""
    from scipy.spatial import cKDTree

    pairs = cKDTree(positions_xyz[:, :2]).query_pairs(config.max_radius_m, output_type="ndarray")
    if not len(pairs):
        return np.zeros((0, 2), np.int64)
    j, i = np.sort(pairs, axis=1).T
    gap = travelled[i] - travelled[j]
    dist = np.linalg.norm(positions_xyz[i, :2] - positions_xyz[j, :2], axis=1)
    keep = (session[i] == session[j]) & (gap >= config.min_separation_m) & \
        (dist <= np.minimum(config.radius_m + config.drift_fraction * gap, config.max_radius_m))
    out = np.column_stack([i, j])[keep]
    return out[np.lexsort((out[:, 1], out[:, 0]))]


def descriptor_candidates(descs: np.ndarray, travelled: np.ndarray, session: np.ndarray,
                          config: PlaceRecognitionConfig, cross_session_only: bool = False) -> np.ndarray:
    """(P, 2) pairs (i, j), j < i, whose ring keys are among each other's nearest
    `cross_session_neighbours` (the candidates the descriptor alone would propose)."""
    from scipy.spatial import cKDTree

    keys = ring_key(descs)
    k = min(config.cross_session_neighbours + 1, len(keys))
    _, nn = cKDTree(keys).query(keys, k=k)
    i = np.repeat(np.arange(len(keys)), k)
    j = nn.reshape(-1)
    a, b = np.maximum(i, j), np.minimum(i, j)
    cross = session[a] != session[b]
    far = (session[a] == session[b]) & (travelled[a] - travelled[b] >= config.min_separation_m)
    keep = (a != b) & (cross if cross_session_only else (cross | far))
    return np.unique(np.column_stack([a, b])[keep], axis=0)


def rank_by_descriptor(pairs: np.ndarray, descs: np.ndarray, config: PlaceRecognitionConfig, max_distance: float):
    """Keep per query keyframe the `per_keyframe` pairs of lowest scan-context distance below
    `max_distance` -> (pairs (Q, 2), distances (Q,), shifts (Q,))."""
    if not len(pairs):
        return np.zeros((0, 2), np.int64), np.zeros(0), np.zeros(0, np.int64)
    scored = np.array([descriptor_distance(descs[i], descs[j]) for i, j in pairs])  # one per pair, not per point
    dist, shift = scored[:, 0], scored[:, 1].astype(np.int64)
    order = np.lexsort((dist, pairs[:, 0]))
    pairs, dist, shift = pairs[order], dist[order], shift[order]
    first = np.r_[0, np.flatnonzero(np.diff(pairs[:, 0])) + 1]
    rank = np.arange(len(pairs)) - np.repeat(first, np.diff(np.r_[first, len(pairs)]))
    keep = (rank < config.per_keyframe) & (dist <= max_distance)
    return pairs[keep], dist[keep], shift[keep]
