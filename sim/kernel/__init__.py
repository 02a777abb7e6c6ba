"""Compiled (numba) simulation kernel.

The kernel mirrors a :class:`robot.model.DynamicsModel` — its kinematic tree,
inertias, armature and friction are read from the pinocchio model, never
typed in again — and runs whole closed-loop simulations without returning to
Python. Tests check it against pinocchio to round-off.

Compiled code is cached on disk in a folder named after a hash of this
package's sources, so an edit to any kernel module recompiles everything
that inlines it (numba's own cache only watches each function's file).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path


def _configure_cache() -> None:
    here = Path(__file__).parent
    digest = hashlib.sha256()
    for path in sorted(here.glob("*.py")):
        digest.update(path.read_bytes())
    root = Path(os.environ.get("MMLAB_CACHE_DIR", Path.home() / ".cache" / "mmlab" / "numba"))
    folder = root / digest.hexdigest()[:16]
    import numba.core.config as numba_config

    if not os.environ.get("NUMBA_CACHE_DIR"):
        numba_config.CACHE_DIR = str(folder)


_configure_cache()

from sim.kernel.tree import CompiledTree, compile_tree  # noqa: E402

__all__ = ["CompiledTree", "compile_tree"]
