"""Scenario bodies shared by the REST tests."""

from __future__ import annotations

from typing import Any

SHORT_ARM: dict[str, Any] = {
    "name": "short-arm", "model": "arm",
    "controller": {"kind": "pd", "gains": {"shoulder": {"kp": 100.0, "kd": 5.0}, "elbow": {"kp": 50.0, "kd": 2.0}}},
    "reference": {"shoulder": {"kind": "step", "target": 0.5, "t0": 0.1}},
    "timing": {"duration": 1.0, "rate_hz": 1000.0},
}
"""One simulated second of the arm, a shoulder step under PD: 1,001 samples, runs in milliseconds."""
