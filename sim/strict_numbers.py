"""No silent coercion into numbers: a field typed ``float`` or ``int`` takes numbers only (and ``bool`` booleans only).

pydantic's lax mode turns ``"12"`` into 12.0 and ``true`` into 1; :func:`coercion_problem` spots a string
or a boolean where the annotation wants a number (inside optionals, lists, tuples and dicts too), and
:class:`StrictNumbers` refuses it, naming the field, before pydantic converts it. The rest of lax mode
stays (a JSON array for a tuple, an int for a float).
"""

from __future__ import annotations

import types
import typing
from typing import Any

from pydantic import BaseModel, ValidationInfo, field_validator

_NUMBERS = (float, int)


def _strip(annotation: Any) -> Any:
    while typing.get_origin(annotation) is typing.Annotated:
        annotation = typing.get_args(annotation)[0]
    return annotation


def coercion_problem(annotation: Any, value: Any, where: str = "") -> str | None:
    """Why ``value`` would only pass ``annotation`` by coercion into a number (``where``: its place), or None."""
    annotation = _strip(annotation)
    origin = typing.get_origin(annotation)
    if annotation in _NUMBERS:
        if isinstance(value, bool | str):
            kind = "a boolean" if isinstance(value, bool) else "a string"
            return f"{where}must be a number, not {kind}"
        return None
    if annotation is bool:
        return None if isinstance(value, bool) else f"{where}must be true or false, not {type(value).__name__}"
    if origin in (typing.Union, types.UnionType):
        members = [_strip(a) for a in typing.get_args(annotation) if a is not type(None)]
        if value is None:
            return None
        if members == [bool]:
            return coercion_problem(bool, value, where)
        if any(m in (str, bool) for m in members):
            return None
        problems = [coercion_problem(m, value, where) for m in members]
        return problems[0] if problems and all(p is not None for p in problems) else None
    if origin in (list, tuple, set, frozenset) and isinstance(value, list | tuple):
        args = typing.get_args(annotation)
        for i, item in enumerate(value):
            item_type = args[0] if origin is not tuple or (len(args) == 2 and args[1] is Ellipsis) else (
                args[i] if i < len(args) else None)
            if item_type is not None and (problem := coercion_problem(item_type, item, f"{where}item {i}: ")):
                return problem
        return None
    if origin is dict and isinstance(value, dict):
        item_type = typing.get_args(annotation)[1]
        for key, item in value.items():
            if problem := coercion_problem(item_type, item, f"{where}{key}: "):
                return problem
    return None


class StrictNumbers(BaseModel):
    """Base model whose number fields refuse strings and booleans, and whose boolean fields refuse anything
    but a boolean (422 naming the field)."""

    @field_validator("*", mode="before")
    @classmethod
    def _numbers_only(cls, value: Any, info: ValidationInfo) -> Any:
        field = cls.model_fields.get(info.field_name or "")
        if field is not None and (problem := coercion_problem(field.annotation, value)) is not None:
            raise ValueError(problem)
        return value
