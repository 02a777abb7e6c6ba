"""What a Scenario's JSON schema states beyond each field's own type and bounds (JSON Schema 2020-12).

The rules between fields that JSON Schema can say, written as ``if``/``then`` blocks that the pydantic
models add to their schemas (``json_schema_extra``): the names each ``model`` has (axes, actuators, bodies),
a ``custom`` law and nothing else takes ``law``, a disturbance names its axis or body, the options that need
discrete control or a base. Rules JSON Schema cannot say (a window's ``t1 > t0``, a sample cap that is a
product of fields, a law's grammar...) are declared beside the API's schema
(:mod:`app.api.declared_rules`). Each block here mirrors a check of :mod:`sim.scenario`; none adds one.
"""

from __future__ import annotations

from typing import Any

from robot.model.axes import ACTUATORS, AXES, BODIES

DEFAULT_MODEL = "mobile_manipulator"


def _names(values: tuple[str, ...]) -> dict[str, Any]:
    return {"enum": list(values)}


def _when(prop: str, value: str, default: str | None = None) -> dict[str, Any]:
    """``if`` of a block: ``prop`` is ``value`` (or is absent and defaults to it)."""
    given = {"required": [prop], "properties": {prop: {"const": value}}}
    return {"anyOf": [given, {"not": {"required": [prop]}}]} if value == default else given


def controller_extra(schema: dict[str, Any]) -> None:
    """``law`` is a string with kind ``custom`` and absent or null with any other kind."""
    schema.setdefault("allOf", []).append({
        "if": _when("kind", "custom"),
        "then": {"required": ["law"], "properties": {"law": {"type": "string"}}},
        "else": {"properties": {"law": {"type": "null"}}},
    })


def disturbance_extra(schema: dict[str, Any]) -> None:
    """An ``axis`` pulse names its axis, a ``body`` pulse its body (a non-empty name of the whole robot)."""
    schema.setdefault("allOf", []).append({
        "if": _when("kind", "body"),
        "then": {"required": ["body"], "properties": {"body": _names(BODIES[DEFAULT_MODEL])}},
        "else": {"required": ["axis"], "properties": {"axis": _names(AXES[DEFAULT_MODEL])}},
    })


def reference_extra(schema: dict[str, Any]) -> None:
    """``waypoints`` takes at least two pairs, ``fourier`` at least one sine (and cosine) amplitude."""
    schema.setdefault("allOf", []).extend([
        {"if": _when("kind", "waypoints"), "then": {"required": ["waypoints"], "properties": {"waypoints": {"minItems": 2}}}},
        {"if": _when("kind", "fourier"), "then": {"required": ["sine", "cosine"],
                                                  "properties": {"sine": {"minItems": 1}, "cosine": {"minItems": 1}}}},
    ])


def _model_names(model: str) -> dict[str, Any]:
    """What a scenario of ``model`` may name: its axes, actuators and bodies."""
    axes, actuators, bodies = _names(AXES[model]), _names(ACTUATORS[model]), _names(BODIES[model])
    then: dict[str, Any] = {"properties": {
        "controller": {"properties": {"gains": {"propertyNames": axes}, "torque_limits": {"propertyNames": actuators},
                                      "open_loop_torques": {"propertyNames": actuators}}},
        "reference": {"propertyNames": axes},
        "initial": {"properties": {"positions": {"propertyNames": axes}, "velocities": {"propertyNames": axes}}},
        "locked": {"items": axes},
        "disturbances": {"items": {"if": _when("kind", "body"), "then": {"properties": {"body": bodies}},
                                   "else": {"properties": {"axis": axes}}}},
    }}
    if model != "mobile_manipulator":  # the wheels' saturation reallocated to the arm needs both
        then["properties"]["controller"]["properties"]["kind"] = {"not": {"const": "ctp_wholebody_saturation"}}
    if model == "arm":
        then["properties"]["base_model"] = {"not": {"const": "slip"}}
    return {"if": _when("model", model, DEFAULT_MODEL), "then": then}


_DISCRETE = {"properties": {"timing": {"properties": {"control": {"const": "discrete"}}}}}


def scenario_extra(schema: dict[str, Any]) -> None:
    """The names of each model; the options that need ``timing.control`` ``discrete`` (a custom law, a sensor
    sampled at its own rate, the velocity filter)."""
    blocks = [_model_names(model) for model in AXES]
    blocks.append({"if": {"required": ["controller"], "properties": {"controller": _when("kind", "custom")}},
                   "then": _DISCRETE})
    blocks.append({"if": {"required": ["sensor"], "properties": {"sensor": {
        "required": ["kind", "reading"], "properties": {"kind": {"const": "encoder"}, "reading": {"enum": ["sampled", "robot"]}}}}},
        "then": _DISCRETE})
    blocks.append({"if": {"required": ["sensor"], "properties": {"sensor": {
        "required": ["velocity_filter_hz"], "properties": {"velocity_filter_hz": {"type": "number"}}}}},
        "then": _DISCRETE})
    schema.setdefault("allOf", []).extend(blocks)
