"""schemathesis hooks of ``bench/schemathesis_run.py``: generated requests honour the schema's declared rules.

The server's OpenAPI schema declares, as ``x-mmlab-rules`` on a component or an operation, the rules between
fields that JSON Schema cannot state (:mod:`app.api.declared_rules`). A positive case (a request the schema
says is valid) is kept only if every rule declared on its operation and on the schemas its body passes
through holds, read from the loaded schema itself: a rule the schema does not declare is not honoured here,
so a 422 for it is still a check failure. One rule is met by construction instead (``lab-name``: a lab
body's name is its path's). Negative cases are left as generated. Loaded with
``SCHEMATHESIS_HOOKS=bench.schemathesis_hooks``.
"""

from __future__ import annotations

from typing import Any

import schemathesis

from app.api.declared_rules import request_honours


def _name_from_path(case: Any) -> None:
    """Rule ``lab-name`` (a body's name, when given, is the path's): the body takes the path's name, as a client
    writing a lab file would (else almost every generated body breaks it, and the operation is hardly tested).
    Done before the check (schemathesis runs ``filter_case`` before ``map_case``) and again just before the call
    (the stateful phase fills a body's fields from earlier responses after the filter)."""
    declared = {entry.get("id") for entry in case.operation.definition.raw.get("x-mmlab-rules", [])}
    if ("lab-name" in declared and isinstance(case.body, dict) and case.body.get("name") is not None
            and "name" in (case.path_parameters or {})):
        case.body = {**case.body, "name": case.path_parameters["name"]}


@schemathesis.hook
def filter_case(context: Any, case: Any) -> bool:
    meta = case.meta
    if meta is not None and not meta.generation.mode.is_positive:
        return True
    if not isinstance(case.body, dict | list):
        return True
    _name_from_path(case)
    schema, operation = case.operation.schema.raw_schema, case.operation
    return request_honours(schema, operation.method, operation.path, case.body, case.path_parameters or {})


@schemathesis.hook
def before_call(context: Any, case: Any, kwargs: dict[str, Any]) -> None:
    meta = case.meta
    if (meta is None or meta.generation.mode.is_positive) and isinstance(case.body, dict):
        _name_from_path(case)
