"""Axis, actuator and body names of each model (the state layout, in one place; everything else imports them)."""

from __future__ import annotations

AXES: dict[str, tuple[str, ...]] = {
    "arm": ("waist", "shoulder", "elbow"),
    "base": ("base_linear", "base_angular"),
    "mobile_manipulator": ("base_linear", "base_angular", "waist", "shoulder", "elbow"),
}
"""Control axes in velocity order; positions are s (m), phi, th1, th2, th3 (rad)."""

ACTUATORS: dict[str, tuple[str, ...]] = {
    "arm": ("tau1", "tau2", "tau3"),
    "base": ("tau_r", "tau_l"),
    "mobile_manipulator": ("tau_r", "tau_l", "tau1", "tau2", "tau3"),
}

BODIES: dict[str, tuple[str, ...]] = {
    "arm": ("waist_link", "shoulder_link", "elbow_link"),
    "base": ("base_link",),
    "mobile_manipulator": ("base_link", "waist_link", "shoulder_link", "elbow_link"),
}

AXIS_UNITS = {
    "base_linear": "m",
    "base_angular": "rad",
    "waist": "rad",
    "shoulder": "rad",
    "elbow": "rad",
}

MODELS = tuple(AXES)

ARM_AXES = AXES["arm"]
"""waist, shoulder, elbow"""
BASE_AXES = AXES["base"]
"""base_linear (path length s, m), base_angular (heading phi, rad)"""
