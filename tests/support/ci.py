"""Whether the suite runs in CI, where every optional tool must be there (.ci/run installs them)."""

from __future__ import annotations

import os


def in_ci() -> bool:
    """True when ``CI`` is set to true (as CI services set it; ``1`` and ``yes`` count too)."""
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")
