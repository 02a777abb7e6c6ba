"""The built-in control laws (open loop, PD, computed torque: per-axis models or whole-body, and the
saturation-aware whole-body CTP) and the custom-law hook, on the signal matrix (:mod:`sim.kernel.signal_rows`).

:func:`control` reads the reference and the measurement from the signal matrix and writes the commanded
(row S_UC), applied (saturated, S_U) actuator torques and the applied generalized forces (S_TAU). Its
controller comes packed in one vector (:func:`pack_controller`); CTP's model trees run the closed forms of
:mod:`sim.kernel.closed_form_generated` where their structure has one.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sim.kernel.closed_form_generated import (
    arm_inverse_dynamics,
    arm_sparse_inverse_dynamics,
    is_arm,
    is_arm_sparse,
    is_mm,
    is_mm_sparse,
    mm_inverse_dynamics,
    mm_sparse_inverse_dynamics,
)
from sim.kernel.custom_control import (
    MAT_B,
    MAT_BINV,
    R_DE,
    R_E,
    R_KD,
    R_KP,
    R_Q,
    R_QD,
    R_QDDREF,
    R_QDREF,
    R_QREF,
    R_TAU,
    R_UMAX,
    model_terms,
)
from sim.kernel.dynamics import (
    BODY,
    G_A,
    G_Q,
    G_TAU,
    G_V,
    H_HAS_BASE,
    H_NB,
    H_NV,
    HEADER,
    INLINE,
    INNER,
    kinematics_n,
    rnea_n,
    shape_of,
    ws_layout,
)
from sim.kernel.signal_rows import S_PM, S_R, S_RD, S_RDD, S_TAU, S_U, S_UC, S_VM

CTRL_OPEN, CTRL_PD, CTRL_CTP, CTRL_CTP_SATURATION = 0, 1, 2, 3
"""``CTRL_CTP_SATURATION``: whole-body CTP that keeps the arm's task when the wheels saturate
(:func:`_keep_arm_task`)."""
# packed controller vector: header, then Kp (nv), Kd (nv), u_open (nu), u_max (nu), B (nv x nu), Binv (nu x nv)
C_KIND, C_OFF1, C_N1, C_OFF2, C_N2, C_NV, C_NU, C_MODELS = range(8)
"""``C_MODELS``: the closed forms of the controller's model trees, ``kind1 + 8 kind2`` (:func:`_model_kind`)."""
C_HEADER = 8


@njit(**INNER)
def _model_kind(tree: np.ndarray) -> int:
    """The closed form of :mod:`sim.kernel.closed_form_generated` a controller model tree has: 1 the arm's, 2 the mobile
    manipulator's, 3 and 4 their sparse variants, 0 none (the general code)."""
    if is_mm_sparse(tree):
        return 4
    if is_mm(tree):
        return 2
    if is_arm_sparse(tree):
        return 3
    if is_arm(tree):
        return 1
    return 0


@njit(**INNER)
def pack_controller(ctrl: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(packed controller vector, tree1, tree2) from the controller tuple of :mod:`sim.build`."""
    kind, Kp, Kd, B, Binv, u_open, u_max, tree1, off1, n1, tree2, off2, n2 = ctrl
    nv, nu = B.shape[0], B.shape[1]
    cfg = np.zeros(C_HEADER + 2 * nv + 2 * nu + 2 * nv * nu)
    cfg[C_KIND], cfg[C_OFF1], cfg[C_N1], cfg[C_OFF2], cfg[C_N2], cfg[C_NV], cfg[C_NU] = kind, off1, n1, off2, n2, nv, nu
    cfg[C_MODELS] = _model_kind(tree1) + 8 * _model_kind(tree2)
    o = C_HEADER
    for i in range(nv):
        cfg[o + i] = Kp[i]
        cfg[o + nv + i] = Kd[i]
    o += 2 * nv
    for i in range(nu):
        cfg[o + i] = u_open[i]
        cfg[o + nu + i] = u_max[i]
    o += 2 * nu
    for i in range(nv):
        for j in range(nu):
            cfg[o + i * nu + j] = B[i, j]
    o += nv * nu
    for i in range(nu):
        for j in range(nv):
            cfg[o + i * nv + j] = Binv[i, j]
    return cfg, tree1, tree2


@njit(**INLINE)
def _ctp_inputs(tree: np.ndarray, ws: np.ndarray, off: int, n: int, cfg: np.ndarray, sig: np.ndarray, nb: int,
                nv_t: int, has_base: int) -> None:
    """Measured angles, velocities and the CTP's desired accelerations (rdd + Kd de + Kp e) into the workspace."""
    _, _, _, o_fext, _, _, _, o_gen, _, _, _, _ = ws_layout(nb, nv_t)
    nv = int(cfg[C_NV])
    o_kp = C_HEADER
    o_kd = C_HEADER + nv
    base_off = 2 if has_base == 1 else 0
    o_q = o_gen + G_Q * nv_t
    for i in range(nb):
        ws[o_q + i] = sig[S_PM, off + base_off + i]
    for i in range(6 * (nb + 1)):
        ws[o_fext + i] = 0.0
    o_v = o_gen + G_V * nv_t
    o_a = o_gen + G_A * nv_t
    for i in range(n):
        j = off + i
        vm = sig[S_VM, j]
        ws[o_v + i] = vm
        ws[o_a + i] = sig[S_RDD, j] + cfg[o_kd + j] * (sig[S_RD, j] - vm) + cfg[o_kp + j] * (sig[S_R, j] - sig[S_PM, j])


@njit(**INLINE)
def _ctp_outputs(tree: np.ndarray, ws: np.ndarray, off: int, n: int, sig: np.ndarray, nb: int, nv_t: int) -> None:
    """tau[off:off+n] = RNEA result + F v (the tree's own friction)."""
    o_gen = ws_layout(nb, nv_t)[7]
    o_fric = HEADER + BODY * (nb + 1) + nv_t
    o_v = o_gen + G_V * nv_t
    o_t = o_gen + G_TAU * nv_t
    for i in range(n):
        sig[S_TAU, off + i] = ws[o_t + i] + tree[o_fric + i] * ws[o_v + i]


@njit(**INLINE)
def _ctp_model_n(tree: np.ndarray, ws: np.ndarray, off: int, n: int, cfg: np.ndarray, sig: np.ndarray, nb: int,
                 nv: int, has_base: int, chain: bool) -> None:
    _ctp_inputs(tree, ws, off, n, cfg, sig, nb, nv, has_base)
    kinematics_n(tree, ws, nb, nv)
    rnea_n(tree, ws, 1.0, nb, nv, has_base, chain)
    _ctp_outputs(tree, ws, off, n, sig, nb, nv)


@njit(**INLINE)
def closed_inverse_dynamics(tree: np.ndarray, ws: np.ndarray, nv: int, has_base: int, sparse: bool) -> None:
    """Row G_TAU = M a + C v + G from rows G_Q, G_V, G_A by the closed form (``has_base``, ``sparse``: which)."""
    o_gen = ws_layout(3, nv)[7]
    o_q, o_v, o_a, o_t = o_gen + G_Q * nv, o_gen + G_V * nv, o_gen + G_A * nv, o_gen + G_TAU * nv
    if has_base == 1 and sparse:
        mm_sparse_inverse_dynamics(tree, ws, o_q, o_v, o_a, o_t)
    elif has_base == 1:
        mm_inverse_dynamics(tree, ws, o_q, o_v, o_a, o_t)
    elif sparse:
        arm_sparse_inverse_dynamics(tree, ws, o_q, o_v, o_a, o_t)
    else:
        arm_inverse_dynamics(tree, ws, o_q, o_v, o_a, o_t)


@njit(**INLINE)
def _ctp_model_closed(tree: np.ndarray, ws: np.ndarray, off: int, n: int, cfg: np.ndarray, sig: np.ndarray, nb: int,
                      nv: int, has_base: int, sparse: bool) -> None:
    """:func:`_ctp_model_n` with the closed-form inverse dynamics of :mod:`sim.kernel.closed_form_generated`."""
    _ctp_inputs(tree, ws, off, n, cfg, sig, nb, nv, has_base)
    closed_inverse_dynamics(tree, ws, nv, has_base, sparse)
    _ctp_outputs(tree, ws, off, n, sig, nb, nv)


@njit(**INLINE)
def _ctp_model(tree: np.ndarray, ws: np.ndarray, off: int, n: int, cfg: np.ndarray, sig: np.ndarray,
               closed: int) -> None:
    """One CTP model's share of the torque: tau[off:off+n] = M(q) (rdd + Kd de + Kp e) + C v + G + F v.

    Trees of this robot's structures run the closed form (:mod:`sim.kernel.closed_form_generated`; ``closed``, from
    :func:`_model_kind`), other trees of the sizes in :data:`sim.kernel.dynamics.SHAPES` code compiled for them."""
    if closed == 4:
        _ctp_model_closed(tree, ws, off, n, cfg, sig, 3, 5, 1, True)
        return
    if closed == 2:
        _ctp_model_closed(tree, ws, off, n, cfg, sig, 3, 5, 1, False)
        return
    if closed == 3:
        _ctp_model_closed(tree, ws, off, n, cfg, sig, 3, 3, 0, True)
        return
    if closed == 1:
        _ctp_model_closed(tree, ws, off, n, cfg, sig, 3, 3, 0, False)
        return
    shape = shape_of(tree)
    if shape == 2:
        _ctp_model_n(tree, ws, off, n, cfg, sig, np.int64(3), np.int64(5), np.int64(1), np.bool_(True))
    elif shape == 1:
        _ctp_model_n(tree, ws, off, n, cfg, sig, np.int64(3), np.int64(3), np.int64(0), np.bool_(True))
    elif shape == 3:
        _ctp_model_n(tree, ws, off, n, cfg, sig, np.int64(0), np.int64(2), np.int64(1), np.bool_(True))
    else:
        _ctp_model_n(tree, ws, off, n, cfg, sig, int(tree[H_NB]), int(tree[H_NV]), int(tree[H_HAS_BASE]), np.bool_(False))


@njit(**INNER)
def _model_rnea(tree: np.ndarray, ws: np.ndarray, closed: int) -> None:
    """Row G_TAU = M a + C v + G of a whole-robot controller tree from rows G_Q, G_V, G_A (kinematics done)."""
    if closed == 4:
        closed_inverse_dynamics(tree, ws, 5, 1, True)
    elif closed == 2:
        closed_inverse_dynamics(tree, ws, 5, 1, False)
    elif shape_of(tree) == 2:
        rnea_n(tree, ws, 1.0, np.int64(3), np.int64(5), np.int64(1), np.bool_(True))
    else:
        rnea_n(tree, ws, 1.0, int(tree[H_NB]), int(tree[H_NV]), int(tree[H_HAS_BASE]), np.bool_(False))


@njit(**INNER)
def _keep_arm_task(cfg: np.ndarray, tree: np.ndarray, ws: np.ndarray, sig: np.ndarray, closed: int) -> None:
    """Saturation-aware whole-body CTP: when a wheel torque was clipped, the arm's torques for the base
    acceleration the clipped wheels give, so the arm keeps its desired acceleration.

    The whole-body law asked ``tau = M a_d + h``. With the wheels clipped by ``du`` (actuators 0, 1) the
    base's generalized force changes by ``df = B_bb du``; with the arm's acceleration kept at its desired
    value the base's acceleration changes by ``da_b = M_bb^-1 df`` and the arm's torque by
    ``dtau_a = M_ab da_b`` (``M``'s base columns by two more inverse-dynamics calls:
    ``ID(a_d + e_j) - ID(a_d)``). Nothing changes when no wheel is clipped, so the law is then the plain
    whole-body one bit for bit. The arm's new commands (row S_UC) are clipped at their limits again; the
    wheels' S_UC keeps the whole-body law's request. Needs the mobile manipulator's layout (base axes 0, 1,
    wheel actuators 0, 1, arm axes and actuators 2..4).
    """
    nv, nu = int(cfg[C_NV]), int(cfg[C_NU])
    o_max = C_HEADER + 2 * nv + nu
    o_B = o_max + nu
    o_Binv = o_B + nv * nu
    du0 = sig[S_U, 0] - sig[S_UC, 0]
    du1 = sig[S_U, 1] - sig[S_UC, 1]
    if du0 == 0.0 and du1 == 0.0:
        return
    df0 = cfg[o_B + 0] * du0 + cfg[o_B + 1] * du1
    df1 = cfg[o_B + nu] * du0 + cfg[o_B + nu + 1] * du1
    nvt = int(tree[H_NV])
    o_gen = ws_layout(int(tree[H_NB]), nvt)[7]
    o_a, o_t = o_gen + G_A * nvt, o_gen + G_TAU * nvt
    tau0 = np.empty(5)
    cols = np.empty((2, 5))
    for i in range(5):
        tau0[i] = ws[o_t + i]
    for j in range(2):
        a_j = ws[o_a + j]
        ws[o_a + j] = a_j + 1.0
        _model_rnea(tree, ws, closed)
        for i in range(5):
            cols[j, i] = ws[o_t + i] - tau0[i]
        ws[o_a + j] = a_j
    det = cols[0, 0] * cols[1, 1] - cols[1, 0] * cols[0, 1]
    da0 = (cols[1, 1] * df0 - cols[1, 0] * df1) / det
    da1 = (cols[0, 0] * df1 - cols[0, 1] * df0) / det
    for i in range(2, nu):
        s = sig[S_UC, i]
        for j in range(2, nv):
            s += cfg[o_Binv + i * nv + j] * (cols[0, j] * da0 + cols[1, j] * da1)
        sig[S_UC, i] = s
        sig[S_U, i] = _saturate(s, cfg[o_max + i])


@njit(**INLINE)
def control(cfg: np.ndarray, tree1: np.ndarray, ws1: np.ndarray, tree2: np.ndarray, ws2: np.ndarray,
            sig: np.ndarray) -> None:
    """Controller law -> commanded actuator torques (row S_UC) -> applied, saturated at ``u_max``
    (row S_U) -> applied generalized forces (row S_TAU).

    Reads the reference and the measurement from the other rows of ``sig``.
    CTP: tau = M(q) (rdd + Kd de + Kp e) + C v + G + F v with the controller's
    own model(s) (tree1 for axes off1.., tree2 for off2.. when n2 > 0).
    """
    kind = int(cfg[C_KIND])
    nv = int(cfg[C_NV])
    o_kp = C_HEADER
    o_kd = o_kp + nv
    for i in range(nv):
        sig[S_TAU, i] = 0.0
    if kind == CTRL_PD:
        for i in range(nv):
            sig[S_TAU, i] = cfg[o_kp + i] * (sig[S_R, i] - sig[S_PM, i]) + cfg[o_kd + i] * (sig[S_RD, i] - sig[S_VM, i])
    elif kind >= CTRL_CTP:  # CTRL_CTP or CTRL_CTP_SATURATION
        models = int(cfg[C_MODELS])
        _ctp_model(tree1, ws1, int(cfg[C_OFF1]), int(cfg[C_N1]), cfg, sig, models % 8)
        off2, n2 = int(cfg[C_OFF2]), int(cfg[C_N2])
        if n2 > 0:
            _ctp_model(tree2, ws2, off2, n2, cfg, sig, models // 8)
    _command(cfg, sig)
    if kind == CTRL_CTP_SATURATION:
        _keep_arm_task(cfg, tree1, ws1, sig, int(cfg[C_MODELS]) % 8)
    _apply(cfg, sig)


@njit(**INLINE)
def _saturate(s: float, u_max: float) -> float:
    """``s`` clipped to [-u_max, u_max] (an actuator's torque at its limit, N*m)."""
    if s > u_max:
        return u_max
    if s < -u_max:
        return -u_max
    return s


@njit(**INLINE)
def _command(cfg: np.ndarray, sig: np.ndarray) -> None:
    """Generalized forces (row S_TAU) -> commanded actuator torques u = u_open + B^-1 tau (row S_UC) ->
    saturated at ``u_max`` (row S_U)."""
    nv, nu = int(cfg[C_NV]), int(cfg[C_NU])
    o_open = C_HEADER + 2 * nv
    o_max = o_open + nu
    o_Binv = o_max + nu + nv * nu
    for i in range(nu):
        s = cfg[o_open + i]
        for j in range(nv):
            s += cfg[o_Binv + i * nv + j] * sig[S_TAU, j]
        sig[S_UC, i] = s
        sig[S_U, i] = _saturate(s, cfg[o_max + i])


@njit(**INLINE)
def _apply(cfg: np.ndarray, sig: np.ndarray) -> None:
    """Applied generalized forces tau_app = B u (row S_TAU) from the saturated torques (row S_U)."""
    nv, nu = int(cfg[C_NV]), int(cfg[C_NU])
    o_B = C_HEADER + 2 * nv + 2 * nu
    for i in range(nv):
        s = 0.0
        for j in range(nu):
            s += cfg[o_B + i * nu + j] * sig[S_U, j]
        sig[S_TAU, i] = s


@njit(**INLINE)
def _law_control(law, needs: int, cfg: np.ndarray, tree: np.ndarray, ws: np.ndarray, sig: np.ndarray, t: float,
                 rows: np.ndarray, mats: np.ndarray) -> bool:
    """A custom law (:mod:`sim.kernel.custom_control`) in place of :func:`control`: fills its rows from the
    measurement, reference, gains and model, runs it, then the same actuator mapping and saturation.
    False when the law's torque is not finite (rows S_UC, S_U, S_TAU then hold what it gave)."""
    nv, nu = int(cfg[C_NV]), int(cfg[C_NU])
    o_kp = C_HEADER
    o_kd = o_kp + nv
    o_max = o_kd + nv + nu
    o_B = o_max + nu
    o_Binv = o_B + nv * nu
    for i in range(nv):
        q, qd, r, rd = sig[S_PM, i], sig[S_VM, i], sig[S_R, i], sig[S_RD, i]
        rows[R_Q, i] = q
        rows[R_QD, i] = qd
        rows[R_QREF, i] = r
        rows[R_QDREF, i] = rd
        rows[R_QDDREF, i] = sig[S_RDD, i]
        rows[R_E, i] = r - q
        rows[R_DE, i] = rd - qd
        rows[R_KP, i] = cfg[o_kp + i]
        rows[R_KD, i] = cfg[o_kd + i]
        rows[R_TAU, i] = 0.0
    for i in range(nu):
        rows[R_UMAX, i] = cfg[o_max + i]
    for i in range(nv):
        for j in range(nu):
            mats[MAT_B, i, j] = cfg[o_B + i * nu + j]
            mats[MAT_BINV, j, i] = cfg[o_Binv + j * nv + i]
    model_terms(tree, ws, int(cfg[C_MODELS]) % 8, needs, rows, mats)
    law(t, rows, mats)
    ok = True
    for i in range(nv):
        tau = rows[R_TAU, i]
        if not np.isfinite(tau):
            ok = False
        sig[S_TAU, i] = tau
    _command(cfg, sig)
    _apply(cfg, sig)
    return ok


@njit(**INLINE)
def control_step(law, needs: int, cfg: np.ndarray, tree1: np.ndarray, ws1: np.ndarray, tree2: np.ndarray,
                  ws2: np.ndarray, sig: np.ndarray, t: float, rows: np.ndarray, mats: np.ndarray) -> bool:
    """The built-in :func:`control` when ``law`` is None (compiled away), else :func:`_law_control`."""
    if law is None:
        control(cfg, tree1, ws1, tree2, ws2, sig)
        return True
    return _law_control(law, needs, cfg, tree1, ws1, sig, t, rows, mats)
