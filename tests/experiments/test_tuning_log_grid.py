"""The tuner's geometric grid (the fair protocol's boxes span decades)."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from experiments.fair_protocol import gain_box, interior, tuning_spec
from experiments.tuning import TuningSpec, grid_axes, narrowed


def test_log_grid_and_its_narrowing_are_geometric() -> None:
    kp, kd = grid_axes(1.0, 1.0e4, 5, 0.1, 10.0, 3, log=True)
    assert np.allclose(kp, [1.0, 10.0, 100.0, 1000.0, 1.0e4]) and np.allclose(kd, [0.1, 1.0, 10.0])
    assert narrowed(100.0, 1.0, 1.0e4, 5, 1.0, (1.0, 1.0e4), log=True) == pytest.approx((10.0, 1000.0))
    assert narrowed(1.0e4, 1.0, 1.0e4, 5, 2.0, (1.0, 1.0e4), log=True) == pytest.approx((100.0, 1.0e4))


def test_log_grid_needs_positive_lower_bounds() -> None:
    with pytest.raises(ValidationError, match="spacing"):
        TuningSpec(axis="waist", spacing="log")


def test_fair_box_stays_inside_the_discrete_stability_edge() -> None:
    """Kd dt / I < 2 (PD) and Kv dt < 2 (CTP) at 1 kHz; the box ends at 0.9 of it."""
    _, kd_ctp = gain_box("waist", "ctp")
    assert kd_ctp * 1e-3 == pytest.approx(0.9 * 2.0)
    kp_pd, kd_pd = gain_box("base_linear", "pd")
    assert kd_pd * 1e-3 / 12.0 == pytest.approx(0.9 * 2.0)  # the base's 12 kg
    assert kp_pd == pytest.approx(min(1.0e6, kd_pd**2 / (4 * 12.0)))  # capped at the tuner's largest gain


def test_interior_names_the_edge_an_optimum_sits_on() -> None:
    spec = tuning_spec("waist", "ctp", "exponential", False)
    grid = np.geomspace(spec.kd_max / 4, spec.kd_max, 5)
    assert interior(1.0e3, grid[2], spec, np.geomspace(1e2, 1e4, 5), grid) == "interior"
    assert "kd at the box's top" in interior(1.0e3, spec.kd_max, spec, np.geomspace(1e2, 1e4, 5), grid)
