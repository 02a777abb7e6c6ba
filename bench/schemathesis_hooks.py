"""schemathesis hooks of ``bench/schemathesis_run.py``: generated requests honour the schema's declared rules.

The server's OpenAPI schema declares, as ``x-mmlab-rules`` on a component or an operation, the rules between
fields that JSON Schema cannot state (:mod:`app.api.declared_rules`). A positive case (a request the schema
says is valid) is kept only if every rule declared on its operation and on the schemas its body passes
through holds, read from the loaded schema itself: a rule the schema does not declare is not honoured here,
so a 422 for it is still a check failure. Negative cases are left as generated. Loaded with
``SCHEMATHESIS_HOOKS=bench.schemathesis_hooks``.
"""

from __future__ import annotations

from typing import Any

import schemathesis

from app.api.declared_rules import request_honours


@schemathesis.hook
def filter_case(context: Any, case: Any) -> bool:
    meta = case.meta
    if meta is not None and not meta.generation.mode.is_positive:
        return True
    if not isinstance(case.body, dict | list):
        return True
    schema, operation = case.operation.schema.raw_schema, case.operation
    return request_honours(schema, operation.method, operation.path, case.body, case.path_parameters or {})
