"""Compiled closed-loop simulation: discrete (zero-order hold) and continuous control.

State ``y = [p (nv), v (nv), x, y]``: axis positions (for a base ``p`` starts
with the path length ``s`` and heading ``phi``), quasi-velocities, and the
base's world position when there is a base.

* **Discrete**: the controller runs every ``dt`` on sampled, quantised, noisy
  measurements; its torque is held while the plant is integrated by classic
  RK4 in ``n_sub`` sub-steps (the plant alone is not stiff).
* **Continuous** (see also :mod:`sim.kernel.radau_loop`, the default): the
  controller is part of the ODE, as in the thesis's simulations. The closed
  loop can have poles near -5e5 1/s; here it is integrated by the L-stable
  two-stage Rosenbrock method ROS2
  (Verwer et al. 1999, gamma = 1 + 1/sqrt(2)) with a finite-difference
  Jacobian of the whole closed loop, an embedded first-order error estimate
  and adaptive steps that land on every output time (references and pulses
  change only there).

Hot functions take flat arrays (a packed tree, its workspace vector, one
packed controller vector, one signal matrix), never tuples, so each call is
cheap and nothing has to be inlined at compile time.

Status codes: 0 finished, 1 diverged (non-finite or runaway state, or the
mass matrix lost positive definiteness), 2 step size underflow.
"""

from __future__ import annotations

from types import FunctionType

import numpy as np
from numba import njit

from sim.kernel.closed_form import (
    arm_bias_and_mass,
    arm_inverse_dynamics,
    arm_sparse_bias_and_mass,
    arm_sparse_inverse_dynamics,
    is_arm,
    is_arm_sparse,
    is_mm,
    is_mm_sparse,
    mm_bias_and_mass,
    mm_inverse_dynamics,
    mm_sparse_bias_and_mass,
    mm_sparse_inverse_dynamics,
)
from sim.kernel.custom_control import (
    LAW_MATRICES,
    LAW_ROWS,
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
    G_RHS,
    G_TAU,
    G_TD,
    G_U,
    G_V,
    G_X,
    H_HAS_BASE,
    H_NB,
    H_NV,
    HEADER,
    INLINE,
    INNER,
    held_accelerations_n,
    kinematics,
    kinematics_n,
    ldlt_solve_n,
    rnea_n,
    set_angles,
    shape_of,
    ws_layout,
)
from sim.kernel.signals import clear_disturbances, disturbance_forces, reference_rows
from sim.kernel.slip import slip_plant_rate

STATUS_OK, STATUS_DIVERGED, STATUS_UNDERFLOW, STATUS_STEP_CAP, STATUS_LAW = 0, 1, 2, 3, 4
"""``STATUS_STEP_CAP``: the adaptive loop took ``max_steps`` steps in this call and stopped at the last whole
output sample (its row is the new state: the caller resumes from it, the same run as one call).
``STATUS_LAW``: a custom control law gave a non-finite torque (the run stops at that sample)."""
CTRL_OPEN, CTRL_PD, CTRL_CTP, CTRL_CTP_SATURATION = 0, 1, 2, 3
"""``CTRL_CTP_SATURATION``: whole-body CTP that keeps the arm's task when the wheels saturate
(:func:`_keep_arm_task`)."""
SENSOR_IDEAL, SENSOR_ENCODER, SENSOR_POSITION_ONLY, SENSOR_SAMPLED, SENSOR_ROBOT = 0, 1, 2, 3, 4
"""Sensor readings (see :class:`sim.scenario.SensorSpec`): exact; encoder with the difference quotient
over one period in the velocity; encoder position with the true velocity; encoder sampled at its own
rate with the derivative over that rate; as on the robots (arm sampled, base velocity as reported)."""
# discrete sensor memory: have_previous, pm held (nv), vm held (nv), then the reading's settings
M_HAVE, M_PM = 0, 1
M_SETTINGS = 5
"""Settings after the 1 + 2 nv state entries: arm period (steps), base period (steps),
base linear velocity quantum (m/s), base angular velocity quantum (rad/s), cutoff of the velocity
filter (Hz; 0 = the raw difference quotient)."""
ROS2_GAMMA = 1.0 + 1.0 / np.sqrt(2.0)

# packed controller vector: header, then Kp (nv), Kd (nv), u_open (nu), u_max (nu), B (nv x nu), Binv (nu x nv)
C_KIND, C_OFF1, C_N1, C_OFF2, C_N2, C_NV, C_NU, C_MODELS = range(8)
"""``C_MODELS``: the closed forms of the controller's model trees, ``kind1 + 8 kind2`` (:func:`_model_kind`)."""
C_HEADER = 8
# rows of the signal matrix (each max(nv, nu) wide)
S_R, S_RD, S_RDD, S_PM, S_VM, S_TAU, S_U, S_UC = range(8)
S_ROWS = 8


@njit(**INNER)
def _model_kind(tree: np.ndarray) -> int:
    """The closed form of :mod:`sim.kernel.closed_form` a controller model tree has: 1 the arm's, 2 the mobile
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
def _closed_inverse_dynamics(tree: np.ndarray, ws: np.ndarray, nv: int, has_base: int, sparse: bool) -> None:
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
    """:func:`_ctp_model_n` with the closed-form inverse dynamics of :mod:`sim.kernel.closed_form`."""
    _ctp_inputs(tree, ws, off, n, cfg, sig, nb, nv, has_base)
    _closed_inverse_dynamics(tree, ws, nv, has_base, sparse)
    _ctp_outputs(tree, ws, off, n, sig, nb, nv)


@njit(**INLINE)
def _ctp_model(tree: np.ndarray, ws: np.ndarray, off: int, n: int, cfg: np.ndarray, sig: np.ndarray,
               closed: int) -> None:
    """One CTP model's share of the torque: tau[off:off+n] = M(q) (rdd + Kd de + Kp e) + C v + G + F v.

    Trees of this robot's structures run the closed form (:mod:`sim.kernel.closed_form`; ``closed``, from
    :func:`_model_kind`), other trees of the sizes in :data:`sim.kernel.dynamics.SHAPES` code compiled for them."""
    if closed == 4:
        _ctp_model_closed(tree, ws, off, n, cfg, sig, np.int64(3), np.int64(5), np.int64(1), np.bool_(True))
        return
    if closed == 2:
        _ctp_model_closed(tree, ws, off, n, cfg, sig, np.int64(3), np.int64(5), np.int64(1), np.bool_(False))
        return
    if closed == 3:
        _ctp_model_closed(tree, ws, off, n, cfg, sig, np.int64(3), np.int64(3), np.int64(0), np.bool_(True))
        return
    if closed == 1:
        _ctp_model_closed(tree, ws, off, n, cfg, sig, np.int64(3), np.int64(3), np.int64(0), np.bool_(False))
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
        _closed_inverse_dynamics(tree, ws, np.int64(5), np.int64(1), np.bool_(True))
    elif closed == 2:
        _closed_inverse_dynamics(tree, ws, np.int64(5), np.int64(1), np.bool_(False))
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


@njit(**INNER)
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
def _control_step(law, needs: int, cfg: np.ndarray, tree1: np.ndarray, ws1: np.ndarray, tree2: np.ndarray,
                  ws2: np.ndarray, sig: np.ndarray, t: float, rows: np.ndarray, mats: np.ndarray) -> bool:
    """The built-in :func:`control` when ``law`` is None (compiled away), else :func:`_law_control`."""
    if law is None:
        control(cfg, tree1, ws1, tree2, ws2, sig)
        return True
    return _law_control(law, needs, cfg, tree1, ws1, sig, t, rows, mats)


@njit(**INNER)
def plant_disturbances(tree: np.ndarray, ws: np.ndarray, dist: np.ndarray, t: float) -> None:
    """Disturbance inputs at time ``t`` (s) for the plant state in the workspace (see :func:`plant_rate`)."""
    nb, nv, has_base = int(tree[H_NB]), int(tree[H_NV]), int(tree[H_HAS_BASE])
    o_y = ws_layout(nb, nv)[9]
    set_angles(tree, ws, ws[o_y:], 2 if has_base >= 1 else 0)
    kinematics(tree, ws)
    disturbance_forces(dist, t, tree, ws, ws[o_y + 1] if has_base >= 1 else 0.0)


@njit(**INNER)
def plant_rate(tree: np.ndarray, ws: np.ndarray) -> bool:
    """Plant state rate: workspace y block -> dy block (False if M is not SPD).

    Applied generalized forces are read from row G_U, disturbances from the
    fext block and row G_TD (kept zero, or set by :func:`plant_disturbances`).
    """
    nb, nv, has_base = int(tree[H_NB]), int(tree[H_NV]), int(tree[H_HAS_BASE])
    if has_base == 2:  # skid-steer base with lateral slip
        return slip_plant_rate(tree, ws)
    closed = _closed_form_kind(tree, ws)
    if closed > 0:
        return _plant_rate_closed_kind(tree, ws, closed)
    shape = shape_of(tree)  # the trees of sim.kernel.dynamics.SHAPES: code of their own
    if shape == 2:
        return _plant_rate_n(tree, ws, np.int64(3), np.int64(5), np.int64(1), np.bool_(True))
    if shape == 1:
        return _plant_rate_n(tree, ws, np.int64(3), np.int64(3), np.int64(0), np.bool_(True))
    if shape == 3:
        return _plant_rate_n(tree, ws, np.int64(0), np.int64(2), np.int64(1), np.bool_(True))
    return _plant_rate_n(tree, ws, nb, nv, has_base, np.bool_(False))


@njit(**INLINE)
def _closed_form_applies(tree: np.ndarray, ws: np.ndarray, nb: int, nv: int) -> bool:
    """No held axis and no external wrench (the closed form has neither)."""
    o_lock = HEADER + BODY * (nb + 1) + 2 * nv
    for i in range(nv):
        if tree[o_lock + i] > 0.5:
            return False
    o_fext = ws_layout(nb, nv)[3]
    for i in range(6 * (nb + 1)):
        if ws[o_fext + i] != 0.0:
            return False
    return True


@njit(**INNER)
def _closed_form_kind(tree: np.ndarray, ws: np.ndarray) -> int:
    """Which closed form applies to this plant tree with the external wrenches now in ``ws``: 1 the arm's,
    2 the mobile manipulator's, 3 and 4 their sparse variants, 0 none (the general code)."""
    if is_arm(tree) and _closed_form_applies(tree, ws, 3, 3):
        return 3 if is_arm_sparse(tree) else 1
    if is_mm(tree) and _closed_form_applies(tree, ws, 3, 5):
        return 4 if is_mm_sparse(tree) else 2
    return 0


@njit(**INLINE)
def _load_rhs(tree: np.ndarray, ws: np.ndarray, nb: int, nv: int) -> None:
    """Right-hand side of ``M v_dot = rhs``: applied + disturbance forces - bias - viscous friction (row G_RHS)."""
    o_gen = ws_layout(nb, nv)[7]
    o_fric = HEADER + BODY * (nb + 1) + nv
    o_v, o_h, o_td = o_gen + G_V * nv, o_gen + G_TAU * nv, o_gen + G_TD * nv
    o_rhs, o_u = o_gen + G_RHS * nv, o_gen + G_U * nv
    for i in range(nv):
        ws[o_rhs + i] = ws[o_u + i] + ws[o_td + i] - ws[o_h + i] - tree[o_fric + i] * ws[o_v + i]


@njit(**INLINE)
def _store_rate(ws: np.ndarray, nb: int, nv: int, has_base: int) -> None:
    """The state's derivative (dy block) from v and the solved accelerations (row G_X); the no-slip base's
    path from its speed and heading."""
    _, _, _, _, _, _, _, o_gen, _, o_y, o_dy, _ = ws_layout(nb, nv)
    o_v, o_x = o_gen + G_V * nv, o_gen + G_X * nv
    for i in range(nv):
        ws[o_dy + i] = ws[o_v + i]
        ws[o_dy + nv + i] = ws[o_x + i]
    if has_base == 1:
        ws[o_dy + 2 * nv] = ws[o_v] * np.cos(ws[o_y + 1])
        ws[o_dy + 2 * nv + 1] = ws[o_v] * np.sin(ws[o_y + 1])


@njit(**INLINE)
def _plant_rate_closed_kind(tree: np.ndarray, ws: np.ndarray, closed: int) -> bool:
    """:func:`_plant_rate_closed` for a kind of :func:`_closed_form_kind` (> 0)."""
    if closed == 1:
        return _plant_rate_closed(tree, ws, np.int64(3), np.int64(3), np.int64(0), np.bool_(False))
    if closed == 2:
        return _plant_rate_closed(tree, ws, np.int64(3), np.int64(5), np.int64(1), np.bool_(False))
    if closed == 3:
        return _plant_rate_closed(tree, ws, np.int64(3), np.int64(3), np.int64(0), np.bool_(True))
    return _plant_rate_closed(tree, ws, np.int64(3), np.int64(5), np.int64(1), np.bool_(True))


@njit(**INLINE)
def _plant_rate_closed(tree: np.ndarray, ws: np.ndarray, nb: int, nv: int, has_base: int, sparse: bool) -> bool:
    """:func:`plant_rate` by the closed form of :mod:`sim.kernel.closed_form` (same layout, same results to
    round-off)."""
    _, _, _, _, _, o_M, _, o_gen, _, o_y, _, _ = ws_layout(nb, nv)
    off = 2 if has_base == 1 else 0
    o_q = o_gen + G_Q * nv
    o_v = o_gen + G_V * nv
    for i in range(nb):
        ws[o_q + i] = ws[o_y + off + i]
    for i in range(nv):
        ws[o_v + i] = ws[o_y + nv + i]
    o_h = o_gen + G_TAU * nv
    if has_base == 1 and sparse:
        mm_sparse_bias_and_mass(tree, ws, o_q, o_v, o_h, o_M)
    elif has_base == 1:
        mm_bias_and_mass(tree, ws, o_q, o_v, o_h, o_M)
    elif sparse:
        arm_sparse_bias_and_mass(tree, ws, o_q, o_v, o_h, o_M)
    else:
        arm_bias_and_mass(tree, ws, o_q, o_v, o_h, o_M)
    _load_rhs(tree, ws, nb, nv)
    ok = ldlt_solve_n(ws, nb, nv)
    _store_rate(ws, nb, nv, has_base)
    return ok


@njit(**INLINE)
def _plant_rate_n(tree: np.ndarray, ws: np.ndarray, nb: int, nv: int, has_base: int, chain: bool) -> bool:
    """:func:`plant_rate` of a no-slip tree of the given sizes."""
    _, _, _, _, _, _, _, o_gen, _, o_y, _, _ = ws_layout(nb, nv)
    off = 2 if has_base == 1 else 0
    o_q = o_gen + G_Q * nv
    for i in range(nb):
        ws[o_q + i] = ws[o_y + off + i]
    kinematics_n(tree, ws, nb, nv)
    o_v = o_gen + G_V * nv
    o_a = o_gen + G_A * nv
    for i in range(nv):
        ws[o_v + i] = ws[o_y + nv + i]
        ws[o_a + i] = 0.0
    rnea_n(tree, ws, 1.0, nb, nv, has_base, chain)
    _load_rhs(tree, ws, nb, nv)
    ok = held_accelerations_n(tree, ws, nb, nv, has_base, chain)
    _store_rate(ws, nb, nv, has_base)
    return ok


@njit(**INNER)
def _plant_io(tree: np.ndarray) -> tuple[int, int, int]:
    """Workspace offsets of the plant's y and dy blocks and of the applied-force row."""
    nb, nv = int(tree[H_NB]), int(tree[H_NV])
    lay = ws_layout(nb, nv)
    return lay[9], lay[10], lay[7] + G_U * nv


@njit(**INLINE)
def _measure_discrete(mode: int, quantum: np.ndarray, noise: np.ndarray, k: int, step: float, dt: float,
                      y: np.ndarray, has_base: int, memory: np.ndarray, commit: bool, sig: np.ndarray) -> None:
    """Sample ``k`` (global period index ``step``) of the discrete sensor into rows S_PM, S_VM.

    Encoder readings quantise the position and add ``noise[k]`` counts. A
    sensor with its own period (``memory`` settings, in control periods) takes
    a new sample only on multiples of it and holds it in between; its velocity
    is the difference quotient over that period, or (base, robot reading) the
    true velocity rounded to the robot's reported resolution; with a velocity
    filter (the last setting, cutoff f_c Hz > 0) the difference quotient goes
    through a first-order low-pass, v_k = a v_k-1 + (1 - a) dq_k with
    a = exp(-2 pi f_c T) over the sample period T. ``commit``: keep
    this sample in ``memory`` (False for the last row of a chunk, which the
    next chunk repeats).
    """
    nv = quantum.shape[0]
    have = memory[M_HAVE] > 0.5
    o_set = 1 + 2 * nv
    for i in range(nv):
        if mode == SENSOR_IDEAL:
            sig[S_PM, i] = y[i]
            sig[S_VM, i] = y[nv + i]
            continue
        base_axis = has_base == 1 and i < 2
        period = 1.0
        if mode == SENSOR_SAMPLED or (mode == SENSOR_ROBOT and not base_axis):
            period = memory[o_set]
        elif mode == SENSOR_ROBOT:
            period = memory[o_set + 1]
        if have and period != 1.0 and step % period != 0.0:  # (step is a whole number: every period-1 step samples)
            pm = memory[M_PM + i]
            vm = memory[M_PM + nv + i]
        else:
            pm = quantum[i] * (np.round(y[i] / quantum[i]) + noise[k, i])
            if mode == SENSOR_POSITION_ONLY:
                vm = y[nv + i]
            elif mode == SENSOR_ROBOT and base_axis:
                vq = memory[o_set + 2 + i]
                vm = vq * np.round(y[nv + i] / vq) if vq > 0.0 else y[nv + i]
            else:
                vm = (pm - memory[M_PM + i]) / (period * dt) if have else 0.0
                cutoff = memory[o_set + 4]
                if cutoff > 0.0 and have:  # first-order low-pass of the difference quotient
                    a = np.exp(-2.0 * np.pi * cutoff * period * dt)
                    vm = a * memory[M_PM + nv + i] + (1.0 - a) * vm
        sig[S_PM, i] = pm
        sig[S_VM, i] = vm
        if commit:
            memory[M_PM + i] = pm
            memory[M_PM + nv + i] = vm
    if commit and mode != SENSOR_IDEAL:
        memory[M_HAVE] = 1.0


@njit(**INLINE)
def _measure_continuous(mode: int, quantum: np.ndarray, noise: np.ndarray, k: int, dt: float, y: np.ndarray,
                        sig: np.ndarray) -> None:
    nv = quantum.shape[0]
    for i in range(nv):
        pm = y[i]
        vm = y[nv + i]
        if mode != SENSOR_IDEAL:  # SENSOR_ENCODER or SENSOR_POSITION_ONLY (the others need discrete control)
            pm += quantum[i] * noise[k + 1, i]
            if mode == SENSOR_ENCODER:
                vm += quantum[i] * (noise[k + 1, i] - noise[k, i]) / dt
        sig[S_PM, i] = pm
        sig[S_VM, i] = vm


@njit(**INLINE)
def _diverged(y: np.ndarray, nv: int, p_max: float, v_max: float) -> bool:
    for i in range(y.shape[0]):
        if not np.isfinite(y[i]):
            return True
    for i in range(nv):
        if abs(y[i]) > p_max or abs(y[nv + i]) > v_max:
            return True
    return False


@njit(**INLINE)
def _record(k: int, t: float, y: np.ndarray, sig: np.ndarray, T: np.ndarray, Y: np.ndarray, Rr: np.ndarray,
            Rd: np.ndarray, PM: np.ndarray, TAU: np.ndarray, U: np.ndarray, UC: np.ndarray) -> None:
    T[k] = t
    for i in range(y.shape[0]):
        Y[k, i] = y[i]
    for i in range(Rr.shape[1]):
        Rr[k, i] = sig[S_R, i]
        Rd[k, i] = sig[S_RD, i]
        PM[k, i] = sig[S_PM, i]
        TAU[k, i] = sig[S_TAU, i]
    for i in range(U.shape[1]):
        U[k, i] = sig[S_U, i]
        UC[k, i] = sig[S_UC, i]


def _discrete_loop(law, needs: int, plant: np.ndarray, wsp: np.ndarray, ctrl: tuple, ws1: np.ndarray,
                  ws2: np.ndarray, ref_kinds: np.ndarray, ref_params: np.ndarray, sensor_mode: int,
                  quantum: np.ndarray, noise: np.ndarray, dist: np.ndarray, y0: np.ndarray, t0: float, dt: float,
                  n_steps: int, n_sub: int, p_max: float, v_max: float, memory: np.ndarray, T: np.ndarray,
                  Y: np.ndarray, Rr: np.ndarray, Rd: np.ndarray, PM: np.ndarray, TAU: np.ndarray,
                  U: np.ndarray, UC: np.ndarray) -> tuple[int, float, int]:
    """Controller at 1/dt Hz with zero-order hold from ``t0``; returns (status, t_fail, samples written).

    ``plant``, ``ctrl``'s trees: packed trees; ``wsp``, ``ws1``, ``ws2``: their
    workspaces. Writes samples 0..n_steps (n_steps + 1 rows; the last one is
    the state at ``t0 + n_steps dt`` and its control). ``noise`` row k belongs
    to sample k. ``memory = [have_previous, pm held (nv), vm held (nv), settings]``
    carries the last measurement across calls (see :func:`_measure_discrete`);
    it is updated in place, and the state at the end is left in ``Y[n_steps]``.
    ``U`` gets the applied (saturated) actuator torques, ``UC`` the commanded. ``law``: None for the
    built-in laws of ``ctrl``, else a custom law (:mod:`sim.kernel.custom_control`, reading the model terms
    in the mask ``needs``) that replaces them; a law's non-finite torque ends the run with ``STATUS_LAW``
    at that sample (recorded).
    """
    cfg, tree1, tree2 = pack_controller(ctrl)
    rows = np.zeros((len(LAW_ROWS), max(int(cfg[C_NV]), int(cfg[C_NU]))))
    mats = np.zeros((len(LAW_MATRICES), int(cfg[C_NV]), int(cfg[C_NV])))
    clear_disturbances(plant, wsp)
    k0 = np.round(t0 / dt)  # times from the global sample index: chunked runs equal one run bit for bit
    nv = quantum.shape[0]
    ny = y0.shape[0]
    nu = U.shape[1]
    y = y0.copy()
    sig = np.zeros((S_ROWS, max(nv, nu)))
    kk = np.empty(4 * ny)
    o_y, o_dy, o_u = _plant_io(plant)
    n_dist = dist.shape[0]
    h = dt / n_sub
    has_base = int(plant[H_HAS_BASE])
    closed = _closed_form_kind(plant, wsp)
    for k in range(n_steps + 1):
        t = (k0 + k) * dt
        t_left = np.nextafter((k0 + k + 1) * dt, -np.inf)
        _measure_discrete(sensor_mode, quantum, noise, k, k0 + k, dt, y, has_base, memory, k < n_steps, sig)
        reference_rows(ref_kinds, ref_params, t, sig, S_R)
        law_ok = _control_step(law, needs, cfg, tree1, ws1, tree2, ws2, sig, t, rows, mats)
        _record(k, t, y, sig, T, Y, Rr, Rd, PM, TAU, U, UC)
        if not law_ok:
            return STATUS_LAW, t, k + 1
        if k == n_steps:
            break
        for i in range(nv):
            wsp[o_u + i] = sig[S_TAU, i]
        for sub in range(n_sub):
            ts = t + sub * h
            ok = True
            for stage in range(4):  # classic RK4
                c = 0.0 if stage == 0 else (1.0 if stage == 3 else 0.5)
                for i in range(ny):
                    wsp[o_y + i] = y[i] if stage == 0 else y[i] + c * h * kk[(stage - 1) * ny + i]
                if n_dist > 0:  # pulses switch at sample times only: never past this period's end
                    plant_disturbances(plant, wsp, dist, min(ts + c * h, t_left))
                    ok &= plant_rate(plant, wsp)
                elif closed > 0:  # no disturbance: the fext block stays zero, the closed form applies
                    ok &= _plant_rate_closed_kind(plant, wsp, closed)
                else:
                    ok &= plant_rate(plant, wsp)
                for i in range(ny):
                    kk[stage * ny + i] = wsp[o_dy + i]
            for i in range(ny):
                y[i] += h / 6.0 * (kk[i] + 2.0 * kk[ny + i] + 2.0 * kk[2 * ny + i] + kk[3 * ny + i])
            if not ok or _diverged(y, nv, p_max, v_max):
                return STATUS_DIVERGED, ts + h, k + 1
    return STATUS_OK, 0.0, n_steps + 1


def _named_copy(fn: FunctionType, name: str) -> FunctionType:
    """``fn`` as a function of another name: a numba dispatcher (and disk-cache file) of its own."""
    copy = FunctionType(fn.__code__, fn.__globals__, name, fn.__defaults__, fn.__closure__)
    copy.__qualname__ = name
    copy.__doc__ = fn.__doc__
    return copy


discrete_loop = njit(**INNER)(_discrete_loop)
"""The discrete loop inside other compiled code (:mod:`sim.kernel.law_loop`'s loop of custom laws)."""
simulate_discrete = njit(cache=True, nogil=True)(_named_copy(_discrete_loop, "simulate_discrete"))
"""The discrete loop called from Python: ``simulate_discrete(None, 0, plant, ...)`` runs the built-in laws
of ``ctrl``. The same body as :data:`discrete_loop`, compiled as the entry point itself rather than as a
wrapper that calls it, which would optimise the whole loop once more (about a fifth of its compile)."""


@njit(**INNER)
def _closed_loop_rate(plant: np.ndarray, wsp: np.ndarray, cfg: np.ndarray, tree1: np.ndarray, ws1: np.ndarray,
                      tree2: np.ndarray, ws2: np.ndarray, ref_kinds: np.ndarray, ref_params: np.ndarray,
                      sensor_mode: int, quantum: np.ndarray, noise: np.ndarray, k: int, dt: float, dist: np.ndarray,
                      t: float, y: np.ndarray, sig: np.ndarray, dy: np.ndarray) -> bool:
    """dy = dy/dt of the closed loop (sensor, reference and controller inside the ODE)."""
    _measure_continuous(sensor_mode, quantum, noise, k, dt, y, sig)
    reference_rows(ref_kinds, ref_params, t, sig, S_R)
    control(cfg, tree1, ws1, tree2, ws2, sig)
    o_y, o_dy, o_u = _plant_io(plant)
    for i in range(quantum.shape[0]):
        wsp[o_u + i] = sig[S_TAU, i]
    ny = y.shape[0]
    for i in range(ny):
        wsp[o_y + i] = y[i]
    if dist.shape[0] > 0:
        plant_disturbances(plant, wsp, dist, t)
    ok = plant_rate(plant, wsp)
    for i in range(ny):
        dy[i] = wsp[o_dy + i]
    return ok


@njit(**INNER)
def _lu_factor(A: np.ndarray, piv: np.ndarray) -> bool:
    n = A.shape[0]
    for c in range(n):
        best = c
        for r in range(c + 1, n):
            if abs(A[r, c]) > abs(A[best, c]):
                best = r
        piv[c] = best
        if A[best, c] == 0.0:
            return False
        if best != c:
            for j in range(n):
                tmp = A[c, j]
                A[c, j] = A[best, j]
                A[best, j] = tmp
        for r in range(c + 1, n):
            A[r, c] /= A[c, c]
            f = A[r, c]
            for j in range(c + 1, n):
                A[r, j] -= f * A[c, j]
    return True


@njit(**INNER)
def _lu_solve(A: np.ndarray, piv: np.ndarray, b: np.ndarray) -> None:
    n = A.shape[0]
    for c in range(n):
        p = piv[c]
        if p != c:
            tmp = b[c]
            b[c] = b[p]
            b[p] = tmp
    for r in range(n):
        s = b[r]
        for j in range(r):
            s -= A[r, j] * b[j]
        b[r] = s
    for r in range(n - 1, -1, -1):
        s = b[r]
        for j in range(r + 1, n):
            s -= A[r, j] * b[j]
        b[r] = s / A[r, r]


@njit(**INNER)
def _finish(stats: np.ndarray, h: float, accepted: int, rejected: int) -> None:
    stats[0] = h
    stats[1] += accepted
    stats[2] += rejected


@njit(cache=True, nogil=True)
def simulate_continuous(plant: np.ndarray, wsp: np.ndarray, ctrl: tuple, ws1: np.ndarray, ws2: np.ndarray,
                        ref_kinds: np.ndarray, ref_params: np.ndarray, sensor_mode: int, quantum: np.ndarray,
                        noise: np.ndarray, dist: np.ndarray, y0: np.ndarray, t0: float, dt: float, n_steps: int,
                        rtol: float, atol: float, h_min: float, max_steps: int, p_max: float, v_max: float,
                        T: np.ndarray, Y: np.ndarray, Rr: np.ndarray, Rd: np.ndarray, PM: np.ndarray,
                        TAU: np.ndarray, U: np.ndarray, UC: np.ndarray, stats: np.ndarray) -> tuple[int, float, int]:
    """Controller inside the ODE (ROS2, adaptive) from ``t0``; output every ``dt``.

    ``noise`` has n_steps + 2 rows: row k + 1 is the noise of sensor sample k,
    held over [t_k, t_k+1); row 0 is the sample before ``t0``. ``stats[0]``
    is the proposed step size (in: initial, out: last), ``stats[1:3]`` get
    the accepted and rejected step counts. ``max_steps`` (> 0) bounds the steps (accepted + rejected) of
    this call: once reached, the call ends at the last output sample it recorded with
    ``STATUS_STEP_CAP`` (rows 0..k written; the step size proposed at that sample is in ``stats[0]``),
    so the caller can check a deadline and resume from row k; 0 means no bound.
    """
    cfg, tree1, tree2 = pack_controller(ctrl)
    clear_disturbances(plant, wsp)
    k0 = np.round(t0 / dt)
    nv = quantum.shape[0]
    ny = y0.shape[0]
    nu = U.shape[1]
    nz = 2 * nv if ny <= 2 * nv + 2 else ny  # implicit part: positions and velocities (x, y never feed back; a slipping base's v_lat does)
    y = y0.copy()
    sig = np.zeros((S_ROWS, max(nv, nu)))
    f0 = np.empty(ny)
    fj = np.empty(ny)
    ft = np.empty(ny)
    f1 = np.empty(ny)
    yj = np.empty(ny)
    y1 = np.empty(ny)
    k1 = np.empty(ny)
    k2 = np.empty(ny)
    J = np.empty((nz, nz))
    W = np.empty((nz, nz))
    piv = np.empty(nz, dtype=np.int64)
    g = ROS2_GAMMA
    h_prop = stats[0] if stats[0] > 0.0 else dt
    accepted = 0
    rejected = 0
    t = 0.0
    for k in range(n_steps + 1):
        t_k = (k0 + k) * dt
        # output sample at t_k (sensor sample k, reference just at t_k)
        _measure_continuous(sensor_mode, quantum, noise, k, dt, y, sig)
        reference_rows(ref_kinds, ref_params, t_k, sig, S_R)
        control(cfg, tree1, ws1, tree2, ws2, sig)
        _record(k, t_k, y, sig, T, Y, Rr, Rd, PM, TAU, U, UC)
        if k == n_steps:
            break
        t = t_k
        t_end = (k0 + k + 1) * dt
        t_left = np.nextafter(t_end, -np.inf)
        h_start = h_prop
        while t < t_end:
            if max_steps > 0 and accepted + rejected >= max_steps:
                _finish(stats, h_start, accepted, rejected)
                return STATUS_STEP_CAP, t_k, k + 1
            h = min(h_prop, t_end - t)
            ok = _closed_loop_rate(plant, wsp, cfg, tree1, ws1, tree2, ws2, ref_kinds, ref_params, sensor_mode,
                                   quantum, noise, k, dt, dist, min(t, t_left), y, sig, f0)
            for j in range(nz):
                for i in range(ny):
                    yj[i] = y[i]
                eps = 1e-7 * max(1.0, abs(y[j]))
                yj[j] += eps
                ok &= _closed_loop_rate(plant, wsp, cfg, tree1, ws1, tree2, ws2, ref_kinds, ref_params,
                                        sensor_mode, quantum, noise, k, dt, dist, min(t, t_left), yj, sig, fj)
                for i in range(nz):
                    J[i, j] = (fj[i] - f0[i]) / eps
            # time derivative of the closed loop (references enter through gains up to ~5e5): the
            # non-autonomous terms of the Rosenbrock stages, +g h f_t for k1 and -g h f_t for k2
            te = t + 1e-7 * max(1.0, abs(t))
            if te > t_left:
                te = t - 1e-7 * max(1.0, abs(t))
            ok &= _closed_loop_rate(plant, wsp, cfg, tree1, ws1, tree2, ws2, ref_kinds, ref_params,
                                    sensor_mode, quantum, noise, k, dt, dist, te, y, sig, fj)
            for i in range(ny):
                ft[i] = (fj[i] - f0[i]) / (te - t)
            if not ok:
                _finish(stats, h_prop, accepted, rejected)
                return STATUS_DIVERGED, t, k + 1
            while True:
                for i in range(nz):
                    for j in range(nz):
                        W[i, j] = -g * h * J[i, j]
                    W[i, i] += 1.0
                if not _lu_factor(W, piv):
                    _finish(stats, h_prop, accepted, rejected)
                    return STATUS_DIVERGED, t, k + 1
                for i in range(ny):
                    k1[i] = f0[i] + g * h * ft[i]
                _lu_solve(W, piv, k1[:nz])
                for i in range(ny):
                    y1[i] = y[i] + h * k1[i]
                ok = _closed_loop_rate(plant, wsp, cfg, tree1, ws1, tree2, ws2, ref_kinds, ref_params,
                                       sensor_mode, quantum, noise, k, dt, dist, min(t + h, t_left), y1, sig, f1)
                for i in range(ny):
                    k2[i] = f1[i] - 2.0 * k1[i] - g * h * ft[i]
                _lu_solve(W, piv, k2[:nz])
                # error estimate filtered through W^-1 (Shampine), so stiff components that the
                # L-stable step damps anyway do not force tiny steps
                for i in range(ny):
                    yj[i] = 0.5 * h * (k1[i] + k2[i])
                _lu_solve(W, piv, yj[:nz])
                err = 0.0
                for i in range(ny):
                    y_new = y[i] + 1.5 * h * k1[i] + 0.5 * h * k2[i]
                    scale = atol + rtol * max(abs(y[i]), abs(y_new))
                    e = yj[i] / scale
                    err += e * e
                err = np.sqrt(err / ny)
                if not ok or not np.isfinite(err):
                    err = 1e10
                factor = 0.9 / np.sqrt(max(err, 1e-10))
                factor = min(4.0, max(0.2, factor))
                if err <= 1.0:
                    for i in range(ny):
                        y[i] += 1.5 * h * k1[i] + 0.5 * h * k2[i]
                    clipped = h < h_prop
                    t = t + h if t + h < t_end else t_end
                    accepted += 1
                    h_prop = max(h_prop, h * factor) if clipped else h * factor
                    h_prop = min(h_prop, dt)
                    break
                rejected += 1
                h = h * factor
                h_prop = h
                if h < h_min:
                    _finish(stats, h_prop, accepted, rejected)
                    return STATUS_UNDERFLOW, t, k + 1
            if _diverged(y, nv, p_max, v_max):
                _finish(stats, h_prop, accepted, rejected)
                return STATUS_DIVERGED, t, k + 1
    _finish(stats, h_prop, accepted, rejected)
    return STATUS_OK, 0.0, n_steps + 1


@njit(cache=True)
def closed_form_rate(tree: np.ndarray, ws: np.ndarray, y: np.ndarray, u: np.ndarray, dy: np.ndarray) -> int:
    """Plant state rate ``dy`` for state ``y`` and applied generalized forces ``u`` (for tests); returns the
    closed form that ran (:func:`_closed_form_kind`; 0: the general code), -1 when M is not SPD."""
    nb, nv = int(tree[H_NB]), int(tree[H_NV])
    _, _, _, o_fext, _, _, _, o_gen, _, o_y, o_dy, _ = ws_layout(nb, nv)
    for i in range(6 * (nb + 1)):
        ws[o_fext + i] = 0.0
    for i in range(nv):
        ws[o_gen + G_U * nv + i] = u[i]
        ws[o_gen + G_TD * nv + i] = 0.0
    for i in range(y.shape[0]):
        ws[o_y + i] = y[i]
    used = _closed_form_kind(tree, ws)
    ok = plant_rate(tree, ws)
    for i in range(dy.shape[0]):
        dy[i] = ws[o_dy + i]
    return used if ok else -1


@njit(cache=True)
def closed_form_inverse_dynamics(tree: np.ndarray, ws: np.ndarray, q_arm: np.ndarray, v: np.ndarray,
                                 a: np.ndarray, tau: np.ndarray) -> bool:
    """``tau = M a + C v + G`` by the CTP's closed form (for tests); False when the tree has no closed form."""
    nb, nv = int(tree[H_NB]), int(tree[H_NV])
    o_gen = ws_layout(nb, nv)[7]
    o_q, o_v, o_a, o_t = o_gen + G_Q * nv, o_gen + G_V * nv, o_gen + G_A * nv, o_gen + G_TAU * nv
    for i in range(nb):
        ws[o_q + i] = q_arm[i]
    for i in range(nv):
        ws[o_v + i] = v[i]
        ws[o_a + i] = a[i]
    if is_mm_sparse(tree):
        _closed_inverse_dynamics(tree, ws, np.int64(5), np.int64(1), np.bool_(True))
    elif is_mm(tree):
        _closed_inverse_dynamics(tree, ws, np.int64(5), np.int64(1), np.bool_(False))
    elif is_arm_sparse(tree):
        _closed_inverse_dynamics(tree, ws, np.int64(3), np.int64(0), np.bool_(True))
    elif is_arm(tree):
        _closed_inverse_dynamics(tree, ws, np.int64(3), np.int64(0), np.bool_(False))
    else:
        return False
    for i in range(nv):
        tau[i] = ws[o_t + i]
    return True


@njit(cache=True)
def measure_series(mode: int, quantum: np.ndarray, noise: np.ndarray, dt: float, has_base: int, memory: np.ndarray,
                   Y: np.ndarray, PM: np.ndarray, VM: np.ndarray) -> None:
    """The discrete sensor's readings (rows PM, VM) of a state series ``Y`` (rows ``[p, v, ...]``, one per
    control period from sample 0): the loop's own :func:`_measure_discrete`, for checks of an estimator."""
    nv = quantum.shape[0]
    sig = np.zeros((S_ROWS, max(nv, 1)))
    for k in range(Y.shape[0]):
        _measure_discrete(mode, quantum, noise, k, float(k), dt, Y[k], has_base, memory, True, sig)
        for i in range(nv):
            PM[k, i] = sig[S_PM, i]
            VM[k, i] = sig[S_VM, i]
