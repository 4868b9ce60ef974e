"""The pure measures of the smoothness gate: SPARC, LDLJ, jerk by differences, turn-backs, and the
smoothing of measured positions. Numbers in, numbers out; the checks in :mod:`.checks` compare them with bounds."""
from __future__ import annotations

import math

import numpy as np

from .errors import GateError


def differenced_jerk(q, dt: float) -> np.ndarray:
    """Jerk ``(K, n)`` by one more difference of the lab's differenced acceleration.

    ``j_k = (a_k - a_{k-1}) / dt``, the third difference of positions, from
    the samples alone (no "at rest before sample 0": a log may start in
    motion); the first three samples have none (zero).
    """
    q = np.asarray(q, dtype=float)
    jerk = np.zeros_like(q)
    jerk[3:] = (q[3:] - 3 * q[2:-1] + 3 * q[1:-2] - q[:-3]) / dt ** 3
    return jerk


def sparc(speed, fs: float, *, padlevel: int = 4, fc: float = 10.0, amp_th: float = 0.05) -> float:
    """Spectral arc length of a speed profile ``(K,)`` sampled at ``fs`` Hz.

    Balasubramanian, Melendez-Calderon, Roby-Brami and Burdet (2015), "On the
    analysis of movement smoothness", J NeuroEng Rehabil 12:112: the arc
    length of the normalised Fourier magnitude spectrum up to the adaptive
    cut-off (the last frequency below ``fc`` where the magnitude is above
    ``amp_th``). Dimensionless and negative; closer to 0 is smoother (about
    -1.4 for a minimum-jerk point-to-point move).
    """
    v = np.asarray(speed, dtype=float)
    if v.ndim != 1 or v.size < 4:
        raise GateError(f"sparc(speed): expected a 1-D profile of at least 4 samples, got shape {v.shape}")
    nfft = int(2 ** (math.ceil(math.log2(v.size)) + padlevel))
    f = np.arange(nfft) / nfft * fs
    mag = np.abs(np.fft.fft(v, nfft))
    if mag.max() <= 0:
        return 0.0
    mag = mag / mag.max()
    sel = f <= fc
    f, mag = f[sel], mag[sel]
    above = np.flatnonzero(mag >= amp_th)
    f, mag = f[above[0]:above[-1] + 1], mag[above[0]:above[-1] + 1]
    if f.size < 2:
        return 0.0
    return float(-np.sum(np.sqrt((np.diff(f) / (f[-1] - f[0])) ** 2 + np.diff(mag) ** 2)))


def ldlj(pos, dt: float) -> float:
    """Log dimensionless jerk of a path ``(K, 3)`` (or ``(K,)``) sampled every ``dt`` seconds.

    Hogan and Sternad (2009), "Sensitivity of smoothness measures to
    movement duration, amplitude, and arrests", J Motor Behavior 41(6), in the
    velocity-normalised form of Balasubramanian et al. (2015):
    ``-ln(T^3 / v_peak^2 * integral |jerk|^2 dt)``. Closer to 0 is smoother.
    """
    x = np.asarray(pos, dtype=float)
    x = x[:, None] if x.ndim == 1 else x
    v = np.gradient(x, dt, axis=0)
    j = np.gradient(np.gradient(v, dt, axis=0), dt, axis=0)
    vpeak = float(np.linalg.norm(v, axis=1).max())
    T = (x.shape[0] - 1) * dt
    integral = float(np.sum(np.sum(j ** 2, axis=1)) * dt)
    if vpeak <= 0 or T <= 0 or integral <= 0:
        return 0.0
    return float(-math.log(T ** 3 / vpeak ** 2 * integral))


def smooth(q, dt: float, sigma_s: float) -> np.ndarray:
    """Gaussian smoothing of the columns of ``q`` ``(K, n)``, sigma ``sigma_s`` seconds.

    Each end is padded by odd reflection about its end sample
    (``2 q[0] - q[r..1]``), which continues both the value and the slope: a
    log that starts at rest or is cut mid-motion gets no kink at its ends, and
    so no spurious acceleration there.
    """
    q = np.asarray(q, dtype=float)
    s = sigma_s / dt
    if s < 0.5:
        return q.copy()
    r = int(math.ceil(3 * s))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / s) ** 2)
    k /= k.sum()
    if q.shape[0] <= r:
        r = q.shape[0] - 1
        k = k[k.size // 2 - r:k.size // 2 + r + 1]
        k /= k.sum()
    before = 2 * q[0] - q[r:0:-1]
    after = 2 * q[-1] - q[-2:-r - 2:-1]
    padded = np.vstack([before, q, after])
    return np.column_stack([np.convolve(padded[:, i], k, mode="valid") for i in range(q.shape[1])])


def turn_backs(v, threshold: float) -> np.ndarray:
    """Per column of ``v`` ``(K, n)``: how often it swings from above ``+threshold`` to below
    ``-threshold`` or back (a hysteresis, so noise around 0 does not count)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[1], int)
    for j in range(v.shape[1]):
        side = np.where(v[:, j] > threshold, 1, np.where(v[:, j] < -threshold, -1, 0))
        side = side[side != 0]
        out[j] = int(np.count_nonzero(side[1:] != side[:-1]))
    return out
