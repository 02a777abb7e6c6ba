"""The simulated sensors: discrete readings (quantised encoders with noise, sampled at their own rates,
velocity by difference quotient, low-pass or as the robot reports it) and the continuous-mode readings.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sim.kernel.dynamics import (
    INLINE,
)
from sim.kernel.signal_rows import S_PM, S_ROWS, S_VM

SENSOR_IDEAL, SENSOR_ENCODER, SENSOR_POSITION_ONLY, SENSOR_SAMPLED, SENSOR_ROBOT = 0, 1, 2, 3, 4
"""Sensor readings (see :class:`sim.scenario.SensorSpec`): exact; encoder with the difference quotient
over one period in the velocity; encoder position with the true velocity; encoder sampled at its own
rate with the derivative over that rate; as on the robots (arm sampled, base velocity as reported)."""
# discrete sensor memory: have_previous, pm held (nv), vm held (nv), then the reading's settings
M_HAVE, M_PM = 0, 1
M_SETTINGS = 5
"""Settings after the 1 + 2 nv state entries: arm period (steps), base period (steps),
base linear velocity quantum (m/s), base angular velocity quantum (rad/s), cutoff of the velocity
filter (Hz; 0 = the raw difference quotient)."""


@njit(**INLINE)
def measure_discrete(mode: int, quantum: np.ndarray, noise: np.ndarray, k: int, step: float, dt: float,
                      y: np.ndarray, has_base: int, memory: np.ndarray, commit: bool, sig: np.ndarray) -> None:
    """Sample ``k`` (global period index ``step``) of the discrete sensor into rows S_PM, S_VM.

    Encoder readings quantise the position and add ``noise[k]`` counts. A
    sensor with its own period (``memory`` settings, in control periods) takes
    a new sample only on multiples of it and holds it in between; its velocity
    is the difference quotient over that period, or (base, robot reading) the
    true velocity rounded to the robot's reported resolution; with a velocity
    filter (the last setting, cutoff f_c Hz > 0) the difference quotient goes
    through a first-order low-pass, v_k = a v_k-1 + (1 - a) dq_k with
    a = exp(-2 pi f_c T) over the sample period T. ``commit``: keep
    this sample in ``memory`` (False for the last row of a chunk, which the
    next chunk repeats).
    """
    nv = quantum.shape[0]
    have = memory[M_HAVE] > 0.5
    o_set = 1 + 2 * nv
    for i in range(nv):
        if mode == SENSOR_IDEAL:
            sig[S_PM, i] = y[i]
            sig[S_VM, i] = y[nv + i]
            continue
        base_axis = has_base == 1 and i < 2
        period = 1.0
        if mode == SENSOR_SAMPLED or (mode == SENSOR_ROBOT and not base_axis):
            period = memory[o_set]
        elif mode == SENSOR_ROBOT:
            period = memory[o_set + 1]
        if have and period != 1.0 and step % period != 0.0:  # (step is a whole number: every period-1 step samples)
            pm = memory[M_PM + i]
            vm = memory[M_PM + nv + i]
        else:
            pm = quantum[i] * (np.round(y[i] / quantum[i]) + noise[k, i])
            if mode == SENSOR_POSITION_ONLY:
                vm = y[nv + i]
            elif mode == SENSOR_ROBOT and base_axis:
                vq = memory[o_set + 2 + i]
                vm = vq * np.round(y[nv + i] / vq) if vq > 0.0 else y[nv + i]
            else:
                vm = (pm - memory[M_PM + i]) / (period * dt) if have else 0.0
                cutoff = memory[o_set + 4]
                if cutoff > 0.0 and have:  # first-order low-pass of the difference quotient
                    a = np.exp(-2.0 * np.pi * cutoff * period * dt)
                    vm = a * memory[M_PM + nv + i] + (1.0 - a) * vm
        sig[S_PM, i] = pm
        sig[S_VM, i] = vm
        if commit:
            memory[M_PM + i] = pm
            memory[M_PM + nv + i] = vm
    if commit and mode != SENSOR_IDEAL:
        memory[M_HAVE] = 1.0


@njit(**INLINE)
def measure_continuous(mode: int, quantum: np.ndarray, noise: np.ndarray, k: int, dt: float, y: np.ndarray,
                        sig: np.ndarray) -> None:
    nv = quantum.shape[0]
    for i in range(nv):
        pm = y[i]
        vm = y[nv + i]
        if mode != SENSOR_IDEAL:  # SENSOR_ENCODER or SENSOR_POSITION_ONLY (the others need discrete control)
            pm += quantum[i] * noise[k + 1, i]
            if mode == SENSOR_ENCODER:
                vm += quantum[i] * (noise[k + 1, i] - noise[k, i]) / dt
        sig[S_PM, i] = pm
        sig[S_VM, i] = vm


@njit(cache=True)
def measure_series(mode: int, quantum: np.ndarray, noise: np.ndarray, dt: float, has_base: int, memory: np.ndarray,
                   Y: np.ndarray, PM: np.ndarray, VM: np.ndarray) -> None:
    """The discrete sensor's readings (rows PM, VM) of a state series ``Y`` (rows ``[p, v, ...]``, one per
    control period from sample 0): the loop's own :func:`measure_discrete`, for checks of an estimator."""
    nv = quantum.shape[0]
    sig = np.zeros((S_ROWS, max(nv, 1)))
    for k in range(Y.shape[0]):
        measure_discrete(mode, quantum, noise, k, float(k), dt, Y[k], has_base, memory, True, sig)
        for i in range(nv):
            PM[k, i] = sig[S_PM, i]
            VM[k, i] = sig[S_VM, i]
