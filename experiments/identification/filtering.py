"""Velocity and acceleration from noisy encoder positions by a zero-phase filter.

Positions (and, in parallel, torques) are low-passed forwards and backwards
(``scipy.signal.filtfilt``) by a 4th-order Butterworth filter; the derivatives
are central differences of the filtered positions. The cut-off defaults to
``CUTOFF_HZ`` = 8 Hz: 16 times the highest harmonic of the shipped
excitation (0.1 Hz x 5 harmonics = 0.5 Hz), far below the 500 Hz Nyquist
frequency of 1 kHz encoder samples (the quantisation noise is white).
Filtering the torques with the same filter keeps both sides of tau = Y theta
consistent. ``EDGE_S`` of each end are dropped (filter start-up).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import butter, filtfilt

CUTOFF_HZ = 8.0
ORDER = 4
EDGE_S = 0.5


def lowpass(x: np.ndarray, dt: float, cutoff_hz: float = CUTOFF_HZ) -> np.ndarray:
    """Zero-phase low-pass of the columns of ``x`` (samples along axis 0)."""
    nyq = 0.5 / dt
    if not 0.0 < cutoff_hz < nyq:
        raise ValueError(f"cutoff_hz: {cutoff_hz:g} Hz must lie between 0 and the Nyquist frequency {nyq:g} Hz")
    b, a = butter(ORDER, cutoff_hz / nyq)
    return filtfilt(b, a, x, axis=0)


def derivatives(q: np.ndarray, dt: float, cutoff_hz: float = CUTOFF_HZ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(filtered positions, velocities, accelerations) of positions ``q`` (N, n) sampled every ``dt`` s."""
    qf = lowpass(q, dt, cutoff_hz)
    qd = np.gradient(qf, dt, axis=0)
    qdd = np.gradient(qd, dt, axis=0)
    return qf, qd, qdd


def edge_mask(n: int, dt: float, edge_s: float = EDGE_S) -> np.ndarray:
    """Boolean mask that drops ``edge_s`` seconds at both ends of ``n`` samples."""
    k = int(round(edge_s / dt))
    mask = np.zeros(n, dtype=bool)
    mask[k : n - k] = True
    return mask
