"""The KLD histogram's cells of particles (x, y, yaw bins), and a small open-addressing table of
cell keys: the compiled kernels of resampling and clustering share them."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def yaw_bin(yaw, bin_rad, n_yaw):
    """The yaw bin of one angle: wrapped into [-pi, pi) first (motion_model.wrap_angle, the same
    operations), then counted from -pi."""
    return np.int64(np.floor(((yaw + np.pi) % (2.0 * np.pi) - np.pi + np.pi) / bin_rad)) % n_yaw


@njit(cache=True)
def table_bits(n):
    """log2 of a table size for n keys: at least twice as many slots."""
    bits = 1
    while (1 << bits) < 2 * n:
        bits += 1
    return bits


@njit(cache=True)
def lookup(table_key, table_cell, key, bits):
    """Slot of key in the table (Fibonacci hashing, linear probing; table_cell < 0: empty): the
    slot holding it, or the empty one where it would go."""
    mask = (1 << bits) - 1
    slot = np.int64((np.uint64(key) * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(64 - bits))
    while table_cell[slot] >= 0 and table_key[slot] != key:
        slot = (slot + 1) & mask
    return slot
