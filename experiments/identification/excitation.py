"""Optimal excitation trajectories: finite Fourier series per joint.

``q_j(s) = q0_j + sum_l a_jl sin(l w s) + b_jl (1 - cos(l w s))``, s = t - t0,
w = 2 pi / period (the ``fourier`` reference of :mod:`sim.scenario`). The
last harmonic's coefficients are set so that velocity and acceleration are
zero at s = 0 (sum l a_l = 0, sum l^2 b_l = 0): the series starts smoothly
from rest. The coefficients minimise the condition number of the arm's
physical regressor (identifiable columns, normalised) over one period,
within the joint limits (less a margin), the joint speed limits and the
torque limits (SLSQP, scipy.optimize).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize

from experiments.identification.estimate import condition_number
from experiments.identification.regressor import physical_map, standard_regressor
from robot.model import DynamicsModel, load_arm

ARM_AXES = ("waist", "shoulder", "elbow")
SPEED_LIMITS = (1.0, 0.8, 1.0)
"""rad/s: the hardware loop's joint speed limits (robot/hardware/safety.py)."""
LIMIT_MARGIN = 0.15
"""rad kept inside each joint limit."""
Q0 = (0.0, 0.9, -0.6)
"""rad: centre pose of the excitation (shoulder raised, elbow bent)."""


@dataclass
class Excitation:
    """One optimised excitation: coefficients (3, L) of sin and 1 - cos, its period and centre."""

    q0: np.ndarray
    period: float
    sine: np.ndarray
    cosine: np.ndarray
    condition: float
    initial_condition: float

    def sample(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qd, qdd) of shape (len(s), 3) at times s (s) since the series began."""
        return fourier_samples(self.q0, self.period, self.sine, self.cosine, s)


def fourier_samples(q0: np.ndarray, period: float, a: np.ndarray, b: np.ndarray,
                    s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions, velocities and accelerations of the series (same formula as the kernel's)."""
    w = 2.0 * np.pi / period
    lw = w * np.arange(1, a.shape[1] + 1)
    sn, cs = np.sin(np.outer(s, lw)), np.cos(np.outer(s, lw))
    q = q0 + sn @ a.T + (1.0 - cs) @ b.T
    qd = (cs * lw) @ a.T + (sn * lw) @ b.T
    qdd = (cs * lw**2) @ b.T - (sn * lw**2) @ a.T
    return q, qd, qdd


def _complete(x: np.ndarray, harmonics: int) -> tuple[np.ndarray, np.ndarray]:
    """(a, b) of shape (3, L) from the free coefficients: the last harmonic gives rest at s = 0."""
    free = x.reshape(2, 3, harmonics - 1)
    l_idx = np.arange(1, harmonics)
    a = np.concatenate([free[0], -(free[0] @ l_idx)[:, None] / harmonics], axis=1)
    b = np.concatenate([free[1], -(free[1] @ l_idx**2)[:, None] / harmonics**2], axis=1)
    return a, b


def torque_limits(model: DynamicsModel) -> np.ndarray:
    """Joint torque limits (N*m): the params file's ``arm.torque_limits`` (no other source)."""
    return np.asarray(model.params.arm.torque_limits, dtype=float)


def optimise_excitation(model: DynamicsModel | None = None, harmonics: int = 5, period: float = 10.0,
                        samples: int = 200, seed: int = 0, maxiter: int = 150) -> Excitation:
    """Coefficients minimising the regressor's condition number within joint, speed and torque limits."""
    model = model or load_arm()
    if harmonics < 2:
        raise ValueError("harmonics: at least 2 (the last one makes the start smooth)")
    q0 = np.array(Q0)
    lims = np.array(model.params.arm.joint_limits, dtype=float)
    lo, hi = lims[:, 0] + LIMIT_MARGIN, lims[:, 1] - LIMIT_MARGIN
    vmax = np.array(SPEED_LIMITS)
    tmax = torque_limits(model)
    s = np.linspace(0.0, period, samples, endpoint=False)
    G = physical_map(model)[:, 1:]  # m1 changes no joint torque: left out of the design
    theta = _true_physical(model)[1:]

    def design(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        a, b = _complete(x, harmonics)
        q, qd, qdd = fourier_samples(q0, period, a, b, s)
        A = standard_regressor(model, q, qd, qdd) @ G
        return q, qd, A, A @ theta

    def cost(x: np.ndarray) -> float:
        return float(np.log(condition_number(design(x)[2].reshape(-1, G.shape[1]))))

    def limits(x: np.ndarray) -> np.ndarray:
        q, qd, _, tau = design(x)
        return np.concatenate([(q - lo).ravel(), (hi - q).ravel(), (1.0 - (qd / vmax) ** 2).ravel(),
                               (1.0 - (tau / tmax) ** 2).ravel()])

    rng = np.random.default_rng(seed)
    x0 = rng.uniform(-1.0, 1.0, 2 * 3 * (harmonics - 1)) * 0.5 * (vmax.mean() * period / (2 * np.pi)) / harmonics
    # shrink the start until it is feasible
    while np.min(limits(x0)) < 0:
        x0 *= 0.7
    c0 = float(np.exp(cost(x0)))
    sol = minimize(cost, x0, method="SLSQP", constraints=[{"type": "ineq", "fun": limits}],
                   options={"maxiter": maxiter, "ftol": 1e-6})
    x = sol.x if np.min(limits(sol.x)) >= -1e-6 else x0
    a, b = _complete(x, harmonics)
    return Excitation(q0, period, a, b, float(np.exp(cost(x))), c0)


def _true_physical(model: DynamicsModel) -> np.ndarray:
    a = model.params.arm
    return np.array([a.m1, a.m2, a.m3, *model.pin_model.armature, *model.friction_coefficients()[-3:]], dtype=float)


def excitation_scenario(exc: Excitation, duration: float = 30.0, t0: float = 1.0, noise_counts: int = 3) -> dict[str, Any]:
    """A Scenario mapping: arm CTP tracking the excitation at 1 kHz with encoder noise."""
    gains = {a: {"kp": 100.0, "kd": 20.0} for a in ARM_AXES}
    return {
        "name": "identify_arm_excitation",
        "description": ("Optimal excitation for identification (experiments/identification/excitation.py): a "
                        f"{exc.sine.shape[1]}-harmonic Fourier series per joint, period {exc.period:g} s, regressor "
                        f"condition number {exc.condition:.3g}; arm CTP tracks it at 1 kHz with 3-count encoders."),
        "model": "arm",
        "controller": {"kind": "ctp_decoupled", "gains": gains},
        "initial": {"positions": dict(zip(ARM_AXES, map(float, exc.q0), strict=True))},
        "reference": {axis: {"kind": "fourier", "t0": t0, "period": exc.period,
                             "sine": [round(float(v), 6) for v in exc.sine[j]],
                             "cosine": [round(float(v), 6) for v in exc.cosine[j]]}
                      for j, axis in enumerate(ARM_AXES)},
        "sensor": {"kind": "encoder", "noise_counts": noise_counts, "seed": 7},
        "timing": {"duration": duration, "control": "discrete", "rate_hz": 1000.0},
    }
