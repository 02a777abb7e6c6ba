"""Gains the robots' 25 Hz loop holds, and the check that a pair of gains settles on it."""

from __future__ import annotations

import numpy as np

from robot.model.axes import AXES
from sim.scenario import ControllerSpec

HARDWARE_GAINS: dict[str, dict[str, tuple[float, float]]] = {
    "pd": {"base_linear": (1.5, 0.3), "base_angular": (2.5, 0.2),
           "waist": (3.0, 0.3), "shoulder": (3.0, 0.3), "elbow": (3.0, 0.3)},
    "ctp": {"base_linear": (4.0, 4.0), "base_angular": (9.0, 6.0),
            "waist": (9.0, 6.0), "shoulder": (9.0, 6.0), "elbow": (9.0, 6.0)},
}
"""(Kp, Kd) a 25 Hz loop holds on the robots. PD: velocity setpoint gains (1/s, -);
CTP: e'' + Kd e' + Kp e = 0 (1/s^2, 1/s), double poles at -2 or -3 1/s."""


def hardware_controller(kind: str, model: str = "mobile_manipulator") -> ControllerSpec:
    """A ControllerSpec with :data:`HARDWARE_GAINS` for ``kind`` (pd, ctp_decoupled, ctp_wholebody)."""
    table = HARDWARE_GAINS["pd" if kind == "pd" else "ctp"]
    gains = {a: {"kp": kp, "kd": kd} for a, (kp, kd) in table.items() if a in AXES[model]}
    return ControllerSpec.model_validate({"kind": kind, "gains": gains})


def hardware_loop_radius(kind: str, kp: float, kd: float, rate_hz: float = 25.0) -> float:
    """Spectral radius of one axis's loop on the robots, linearised, the servo one period behind.

    PD (a velocity setpoint, integrated into the position target): ``q' = q + dt (Kp e + Kd de)``;
    CTP (an acceleration, integrated twice): ``v' = v + dt (Kp e + Kd de)``, ``q' = q + dt v'``;
    in both the measured position is the previous target and the rate the backward difference of
    the measured positions. Below 1 the loop settles; Kp in 1/s (PD) or 1/s^2 (CTP), Kd in - or 1/s.
    """
    dt = 1.0 / rate_hz
    if kind == "pd":  # x = [q_target, p, p_prev]
        A = np.array([[1.0, -dt * kp - kd, kd], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    else:  # x = [q_target, v_target, p, p_prev]
        acc = np.array([0.0, 0.0, -kp - kd / dt, kd / dt])
        vel = np.array([0.0, 1.0, 0.0, 0.0]) + dt * acc
        A = np.array([np.array([1.0, 0.0, 0.0, 0.0]) + dt * vel, vel, [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    return float(np.max(np.abs(np.linalg.eigvals(A))))
