"""A boolean field takes a boolean only (0, 1 and "true" are refused, naming the field); numbers refuse booleans."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from app.lab.labs import StepCheck
from sim.scenario import ControllerSpec


@pytest.mark.parametrize("value", [0, 1, "true", 1.0])
def test_a_boolean_field_refuses_what_is_not_a_boolean(value: object) -> None:
    with pytest.raises(ValidationError, match="robot_torque_limits"):
        ControllerSpec.model_validate({"robot_torque_limits": value})


def test_a_boolean_field_takes_a_boolean() -> None:
    assert ControllerSpec.model_validate({"robot_torque_limits": True}).robot_torque_limits is True


def test_a_number_field_of_a_lab_check_refuses_a_boolean() -> None:
    with pytest.raises(ValidationError, match="tolerance"):
        StepCheck.model_validate({"kind": "finished", "tolerance": False})
    assert StepCheck.model_validate({"kind": "finished", "tolerance": 0}).tolerance == 0.0
