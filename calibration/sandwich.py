"""Information that holds when the residuals are neither white nor alike everywhere.

The LiDAR odometry's errors are correlated over neighbouring windows and grow in the turns, which
are also where the lever arm is seen: a noise level and a correlation length for all residuals
together then make the informative windows look cleaner than they are. The sandwich (robust)
covariance A^-1 B A^-1 of an M-estimator takes the noise where it is: A = sum w J^T J (the
bread), B = the long-run covariance of the per-window scores s = J^T w r (the meat), here with
Bartlett weights over the lags that share data (Newey-West). For white residuals B = A.
Bartlett weights taper the lags they span, so where the errors are alike everywhere the scalar
correlation length of all residuals (`rotation.correlation_length`) is the better measure: the
meat is never taken below it.
"""

from __future__ import annotations

import numpy as np


def window_scores(jacobian: np.ndarray, residuals: np.ndarray, rows_per_window: int, robust_scale: float):
    """Scores (W, p) and bread (p, p) of whitened residuals (W * rows,) with jacobian (W * rows, p),
    under the soft-L1 weights the fit used."""
    w = 1.0 / np.sqrt(1.0 + (residuals / robust_scale) ** 2)
    S = (jacobian * (w * residuals)[:, None]).reshape(-1, rows_per_window, jacobian.shape[1]).sum(axis=1)
    return S, (jacobian * w[:, None]).T @ jacobian


def bartlett_meat(scores: np.ndarray, max_lag: int) -> np.ndarray:
    """Long-run covariance (p, p) of the score rows, lags up to max_lag weighted 1 - l/(max_lag+1)
    (positive semi-definite)."""
    B = scores.T @ scores
    for lag in range(1, min(max_lag, len(scores) - 1) + 1):
        G = scores[lag:].T @ scores[:-lag]
        B += (1.0 - lag / (max_lag + 1.0)) * (G + G.T)
    return B


def sandwich_information(bread: np.ndarray, meat: np.ndarray, min_inflation: float = 1.0) -> np.ndarray:
    """A B^-1 A: the information whose inverse is the sandwich covariance, on the directions the
    bread determines (elsewhere none, as before); B relative to A at least min_inflation in every
    direction."""
    w, V = np.linalg.eigh(0.5 * (bread + bread.T))
    keep = w > max(w.max(), 0.0) * 1e-12
    if not keep.any():
        return np.zeros_like(bread)
    half = V[:, keep] * np.sqrt(w[keep])
    inv_half = V[:, keep] / np.sqrt(w[keep])
    C = inv_half.T @ meat @ inv_half  # the meat relative to the bread: I for white residuals
    c, U = np.linalg.eigh(0.5 * (C + C.T))
    return (half @ U / np.maximum(c, min_inflation)) @ (half @ U).T
