"""The signal matrix one control step passes between its parts: one row per signal, each max(nv, nu)
wide (reference p, v, a; measured p, v; generalized forces; applied and commanded actuator torques).
"""

from __future__ import annotations

# rows of the signal matrix (each max(nv, nu) wide)
S_R, S_RD, S_RDD, S_PM, S_VM, S_TAU, S_U, S_UC = range(8)
S_ROWS = 8
