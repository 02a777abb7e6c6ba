"""Command-line option types of the benches: positive, finite and bounded, refused by argparse with the option's name."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def positive(kind: type[int] | type[float], upper: float) -> Callable[[str], float]:
    """An argparse ``type``: a number of ``kind`` in (0, upper]; anything else is refused with a message."""

    def parse(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'a whole number' if kind is int else 'a number'}, got {text!r}") from None
        if not (math.isfinite(value) and 0 < value <= upper):
            raise argparse.ArgumentTypeError(f"must be positive and at most {upper:g}, got {text!r}")
        return value

    return parse


def counts(upper: int) -> Callable[[str], list[int]]:
    """An argparse ``type``: comma-separated whole numbers, each in [1, upper]."""
    one = positive(int, upper)

    def parse(text: str) -> list[int]:
        return [int(one(part.strip())) for part in text.split(",")]

    return parse
