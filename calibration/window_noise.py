"""How the lever-arm windows' errors are correlated, and the weighting that undoes it.

Neighbouring windows (`translation.LeverArmWindows`: hat kernels of half-width n poses, one
centred on every pose) share most of their accelerometer samples and some of their poses, so
their errors are far from independent. Two sources, each white in its own domain, and a third:

- the accelerometer's white noise (density q, m/s^2/sqrt(Hz)) enters a window through its kernel:
  cov = q^2 int K_i(s) K_j(s) ds, the hats' overlap (isotropic noise stays isotropic when the
  IMU's orientation turns it into the world frame);
- the poses' position jitter (sigma_p, m) enters through the second difference's stencil
  (1, -2, 1) / T over poses n apart: 6, -4, 1 sigma_p^2 / T^2 at centre lags 0, n, 2n;
- whatever each window has of its own (lag 0 only).

Weighted by the inverse of their sum (generalised least squares) instead of alike, the windows of
exact poses give the lever arm closer to the accelerometer's Cramer-Rao bound
(observability.lever_arm_bound_m; 145 s calibration drive, 10 noise realisations: 1.13 / 0.86 ->
0.79 / 0.94 cm RMS, bound 0.65), and the rotation the accelerations fix on a planar drive better
(12 realisations of the orchard rows: 0.464 -> 0.426 deg RMS). The three variances come from the
residuals' own autocovariance at the centre lags (method of moments: the shapes differ), so
nothing about the sensors is assumed; the fit is the same for any common scale of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cholesky_banded, solve_banded
from scipy.optimize import nnls


def hat_overlap(n: int, lags: np.ndarray, period_s: float) -> np.ndarray:
    """int K(s) K(s - lag period) ds (s) of unit hats of half-width n periods, per centre lag (L,)."""
    u = np.abs(np.asarray(lags, dtype=np.float64)) / n     # lag in half-widths
    # the autocorrelation of a unit triangle of half-width 1: piecewise cubic in u on [0, 2]
    inner = 2 / 3 - u**2 + u**3 / 2
    outer = (2 - u) ** 3 / 6
    return n * period_s * np.where(u <= 1, inner, np.where(u <= 2, outer, 0.0))


def stencil_overlap(n: int, lags: np.ndarray, period_s: float) -> np.ndarray:
    """Covariance (s^-2 per m^2 of jitter) of two second differences (1, -2, 1) / T, T = n periods,
    of white positions, per centre lag (L,)."""
    lags = np.abs(np.asarray(lags))
    T = n * period_s
    return np.select([lags == 0, lags == n, lags == 2 * n], [6.0, -4.0, 1.0], 0.0) / T**2


# Both shapes vanish at the frequencies whose period divides the windows' half-width (a second
# difference over T of a signal with period T is 0), so their sum alone would be nearly singular and
# its inverse would magnify whatever else lies there (model errors, the rotations' jitter through the
# lever arm) without bound: errors of each window of their own (the third shape, lag 0 only) are
# taken at least this share of a lone window's variance
MIN_OWN_SHARE = 0.01


@dataclass(frozen=True)
class WindowNoise:
    """accel_density (m/s^2/sqrt(Hz)), position_jitter_m and own_sigma_mps (each window's own
    error) of the windows' residuals."""

    accel_density: float
    position_jitter_m: float
    n: int
    period_s: float
    own_sigma_mps: float = 0.0

    def covariance_band(self, centres: np.ndarray) -> np.ndarray:
        """Lower band (2n + 1, W) of the covariance of windows centred on poses `centres` (W,)
        (increasing pose indices), scaled to 1 on a lone window (cholesky_banded's layout)."""
        W, width = len(centres), 2 * self.n
        band = np.zeros((width + 1, W))
        for u in range(min(width, W - 1) + 1):
            lag = centres[u:] - centres[:W - u]
            band[u, :W - u] = self._cov(lag)
        return band / self._cov(np.zeros(1))[0]

    def _cov(self, lag: np.ndarray) -> np.ndarray:
        shared = (self.accel_density**2 * hat_overlap(self.n, lag, self.period_s)
                  + self.position_jitter_m**2 * stencil_overlap(self.n, lag, self.period_s))
        lone = (self.accel_density**2 * hat_overlap(self.n, np.zeros(1), self.period_s)
                + self.position_jitter_m**2 * stencil_overlap(self.n, np.zeros(1), self.period_s))[0]
        own = max(self.own_sigma_mps**2, MIN_OWN_SHARE * lone)
        return shared + own * (np.asarray(lag) == 0)

    def whitener(self, centres: np.ndarray):
        """A function taking (W, ...) arrays of these windows' residuals (or their columns) to
        uncorrelated ones with a lone window's scale: L^-1 x, C = L L^T."""
        L = cholesky_banded(self.covariance_band(centres), lower=True)
        width = L.shape[0] - 1

        def whiten(x: np.ndarray) -> np.ndarray:
            flat = x.reshape(len(centres), -1)
            return solve_banded((width, 0), L, flat).reshape(x.shape)

        return whiten


def estimate_noise(residuals: np.ndarray, centres: np.ndarray, n: int, period_s: float) -> WindowNoise | None:
    """The three variances from the residuals (W, 3) of a plain least-squares fit: their
    autocovariance at centre lags 0..3n (pairs exactly that far apart) against the three shapes,
    non-negative least squares. None when the accelerometer's share comes out 0 (too few windows,
    or residuals that fit neither shape): then the windows stay unweighted."""
    r = residuals - residuals.mean(axis=0)
    where = np.full(int(centres.max()) + 3 * n + 2, -1)
    where[centres] = np.arange(len(centres))
    lags = np.arange(3 * n + 1)
    gamma, used = [], []
    for lag in lags:
        j = where[centres + lag]
        ok = j >= 0
        if ok.sum() >= 10:
            gamma.append(float(np.mean(np.sum(r[ok] * r[j[ok]], axis=1))) / 3)
            used.append(lag)
    if len(used) < 2 * n + 1:
        return None
    used = np.array(used)
    A = np.column_stack([hat_overlap(n, used, period_s), stencil_overlap(n, used, period_s), used == 0])
    (var_a, var_p, var_own), _ = nnls(A, np.array(gamma))
    if not var_a > 0:
        return None
    return WindowNoise(float(np.sqrt(var_a)), float(np.sqrt(var_p)), n, period_s, float(np.sqrt(var_own)))
