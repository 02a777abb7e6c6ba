"""The kernel's control law called from Python: one period of the 1 kHz loop's law, on given signals.

The simulator's loops call :func:`sim.kernel.control_law.control_step` inside compiled code; the hardware loop
(:mod:`sim.plants.robot_loop`) calls it through :func:`control_once` with the measured state, so the
robots and the simulator run one law (built-in or custom), not two copies of it. The entry point is
compiled once per argument types (a custom law's type is :data:`sim.kernel.custom_control.LAW_TYPE`, so
a new law compiles only itself) and cached on disk.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from numba import njit

from sim.kernel import readiness
from sim.kernel.control_law import control_step, pack_controller
from sim.kernel.custom_control import LAW_MATRICES, LAW_ROWS, LAW_TYPE
from sim.kernel.signal_rows import S_PM, S_R, S_RD, S_RDD, S_ROWS, S_TAU, S_U, S_UC, S_VM

_COMPILED: dict[tuple, Any] = {}


def _control_once(law, needs, ctrl, ws1, ws2, sig, t, rows, mats):
    cfg, tree1, tree2 = pack_controller(ctrl)
    return control_step(law, needs, cfg, tree1, ws1, tree2, ws2, sig, t, rows, mats)


class ControlSignals:
    """The signal and law buffers of one controller of ``nv`` axes and ``nu`` actuators (reused every call)."""

    def __init__(self, nv: int, nu: int) -> None:
        width = max(nv, nu)
        self.nv, self.nu = nv, nu
        self.sig = np.zeros((S_ROWS, width))
        self.rows = np.zeros((len(LAW_ROWS), width))
        self.mats = np.zeros((len(LAW_MATRICES), nv, nv))


def control_once(ctrl: tuple, ws: tuple[np.ndarray, np.ndarray], buffers: ControlSignals, t: float,
                 q: np.ndarray, qd: np.ndarray, r: np.ndarray, rd: np.ndarray, rdd: np.ndarray,
                 law: Any = None, needs: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """One period of the kernel's law at time ``t`` (s) for the measured ``q``, ``qd`` and the reference
    ``r``, ``rd``, ``rdd`` (per axis, SI). ``ctrl``: :meth:`sim.build.ControllerArrays.as_tuple`; ``ws``:
    its two workspaces; ``law``: None for the built-in law of ``ctrl``, else a compiled custom law
    (:attr:`sim.custom_law.compiler.CompiledLaw.function`) reading the model terms ``needs``.

    Returns (applied generalized forces ``B sat(u)`` per axis, saturated actuator torques, commanded
    actuator torques, whether the law's torque was finite) as new arrays.
    """
    b = buffers
    sig = b.sig
    sig[S_PM, :b.nv], sig[S_VM, :b.nv] = q, qd
    sig[S_R, :b.nv], sig[S_RD, :b.nv], sig[S_RDD, :b.nv] = r, rd, rdd
    args = (ctrl, ws[0], ws[1], sig, float(t), b.rows, b.mats)
    arg_types = (law is None, *(numba.typeof(a) for a in args))
    entry = _COMPILED.get(arg_types)
    if entry is None:
        readiness.wait_until_ready(readiness.CONTROL_FROM_PYTHON)  # the warm-up may be compiling it now
        first = numba.types.none if law is None else LAW_TYPE
        signature = (first, numba.types.int64, *arg_types[1:])
        entry = njit(signature, cache=True, nogil=True)(_control_once)
        _COMPILED[arg_types] = entry
    ok = bool(entry(law, int(needs), *args))
    return sig[S_TAU, :b.nv].copy(), sig[S_U, :b.nu].copy(), sig[S_UC, :b.nu].copy(), ok
