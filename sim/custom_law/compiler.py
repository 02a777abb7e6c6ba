"""Compile a checked law with numba, once per (law text, number of axes).

The generated source (:func:`sim.custom_law.language.check_law`, nothing of the student's text) is written
to a file named by its hash under the kernel's cache folder and compiled with numba's on-disk cache, so a
law compiles once per machine; the compiled laws of this process are kept by the same key.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import threading
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from numba import njit

from sim.custom_law.language import CheckedLaw, check_law
from sim.kernel.custom_control import LAW_SIGNATURE

MAX_COMPILED = 64
"""Compiled laws kept in memory (least recently used dropped)."""
_compiled: OrderedDict[str, CompiledLaw] = OrderedDict()
_lock = threading.Lock()


@dataclass(frozen=True)
class CompiledLaw:
    """A law ready for :func:`sim.kernel.law_loop.simulate_discrete_law`."""

    checked: CheckedLaw
    function: Any
    """The numba dispatcher of type :data:`sim.kernel.custom_control.LAW_TYPE`."""
    key: str

    @property
    def needs(self) -> int:
        return self.checked.needs


def law_key(text: str, n: int) -> str:
    """The cache key of a law: the hash of its text and its number of axes."""
    return hashlib.sha256(f"{n}\n{text}".encode()).hexdigest()[:24]


def _law_folder() -> Path:
    root = Path(os.environ.get("MMLAB_CACHE_DIR", Path.home() / ".cache" / "mmlab" / "numba"))
    folder = root / "laws"
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def compile_law(text: str, n: int) -> CompiledLaw:
    """Check (LawError when refused) and compile a law for ``n`` axes; cached by text and ``n``."""
    key = law_key(text, n)
    with _lock:
        if key in _compiled:
            _compiled.move_to_end(key)
            return _compiled[key]
        checked = check_law(text, n)
        path = _law_folder() / f"law_{key}.py"
        if not path.exists() or path.read_text() != checked.source:
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(checked.source)
            tmp.replace(path)
        spec = importlib.util.spec_from_file_location(f"mmlab_law_{key}", path)
        module = importlib.util.module_from_spec(spec)
        assert spec.loader is not None
        sys.modules[spec.name] = module  # numba's on-disk cache finds the law's globals by module name
        spec.loader.exec_module(module)
        function = njit(LAW_SIGNATURE, cache=True, error_model="numpy", nogil=True)(module.law)
        law = CompiledLaw(checked=checked, function=function, key=key)
        _compiled[key] = law
        while len(_compiled) > MAX_COMPILED:
            _compiled.popitem(last=False)
        return law
