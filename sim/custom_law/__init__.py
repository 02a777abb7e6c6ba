"""Control laws written by students: a small checked language compiled into the kernel's loop."""

from sim.custom_law.language import FUNCTIONS, INPUTS, MATRICES, MODEL, SCALARS, CheckedLaw, LawError, check_law

__all__ = ["FUNCTIONS", "INPUTS", "MATRICES", "MODEL", "SCALARS", "CheckedLaw", "LawError", "check_law"]
