"""The whole-body coupling study's manoeuvres and the coupling torque they produce.

**Coupling torque.** For a manoeuvre's reference (positions r, velocities r', accelerations r'' of all
five axes, sampled at 1 kHz) the part of each arm joint's torque due to the base's motion is

    c_j(t) = ID(q, v, a)_j - ID(q, v_arm, a_arm)_j,

``ID`` the inverse dynamics ``M(q) a + C(q, v) v + G(q) + F v`` of the mobile-manipulator model
(:meth:`robot.model.DynamicsModel.inverse_dynamics`, pinocchio), ``q, v, a`` the reference's, and
``v_arm, a_arm`` the same with the base's two entries (forward and yaw) set to zero: the inverse
dynamics with the base held. Gravity, friction and the arm's own inertial terms cancel; what remains
is ``M_ab a_b`` plus every velocity product that involves the base. ``coupling_torque_fraction``
of joint j is ``max_t |c_j(t)|`` over its torque limit (``sim.build.robot_torque_limits`` of the
params file, read at run time).

**Manoeuvres** (:func:`manoeuvres`), chosen by that fraction and sized for the limits the params file
gives at run time: the base turning at the traction limit (the wheels' feed-forward peak at their
limit, the min-jerk's duration found through the model's inverse dynamics) in the middle of a shoulder
swing, payload aboard (large); the base accelerating at the traction limit with the arm out sideways,
raised until the waist's coupling is a tenth of its limit (moderate); the base asked to turn 1.5 times
faster than its wheels give (large, wheels saturated, the arm within its limits); a gentle drive with the
arm in its plane of motion (small).
The payload is a params overlay (:func:`payload_overlay`: the params file has no payload field).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from scipy.optimize import brentq

from robot.model import load_model
from robot.model.axes import ACTUATORS, ARM_AXES, AXES
from robot.params import load_params
from sim.build import encode_references, robot_torque_limits
from sim.kernel.signals import reference_axis
from sim.scenario import Scenario

MODEL = "mobile_manipulator"
RATE_HZ = 1000.0
"""The control (and reference sampling) rate (Hz)."""
PAYLOAD_KG = 0.2
"""Tip payload of the large-coupling manoeuvres (kg): a small tool or part, under the Katana 6M's rated
0.5 kg; with more the arm could not hold its outstretched pose within the shoulder's limit."""
CTP_POLES = (400.0, 40.0)
"""CTP gains Kp, Kd of every axis: e'' + 40 e' + 400 e = 0, a double pole at -20 1/s."""


# ----- the robot with a payload ------------------------------------------------------------------
def payload_overlay(mass: float) -> dict[str, Any]:
    """Params overrides for a point ``mass`` (kg) at the tool tip, folded into the elbow link.

    The link's mass becomes ``m3 + mass`` and its COM fraction ``(m3 c3 + mass) / (m3 + mass)``, so mass
    and first moment are exact: gravity and every force of the base's translation on the arm are those
    of a point payload. The link's second moment about its COM stays the model's ``m l^2 / 12`` of the
    new mass: for 0.2 kg 0.0134 instead of a point mass's 0.0162 kg*m^2 (the yaw and swing inertias
    of the outstretched arm are about 1.5 % low).
    """
    if mass < 0.0:
        raise ValueError("payload: the mass must be >= 0 kg")
    if mass == 0.0:
        return {}
    arm = load_params().arm
    m3, com = arm.m3, list(arm.com_fraction)
    com[2] = (m3 * com[2] + mass) / (m3 + mass)
    return {"arm.m3": m3 + mass, "arm.com_fraction": com}


def torque_limits() -> dict[str, float]:
    """Every actuator's limit (N*m), from the params file through :func:`sim.build.robot_torque_limits`."""
    return robot_torque_limits(MODEL, load_params())


# ----- manoeuvres ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Manoeuvre:
    """A designed manoeuvre: references (min-jerk), initial pose, payload, duration (s)."""

    name: str
    description: str
    references: dict[str, dict[str, Any]]
    initial: dict[str, float]
    payload_kg: float
    duration: float
    expected: str
    """``large``, ``moderate`` or ``small``: the coupling it was designed for (checked against the measured
    fraction: above 0.2 of some joint's limit, 0.05-0.2, below 0.01). A forward acceleration a with the arm
    sideways loads the waist a S cos(e) (S the arm's first moment, e its elevation): a/g of the shoulder's
    gravity load g S cos(e), so how much it couples at the traction limit depends on the wheels' limit
    (the larger it is, the larger a); the moderate drive raises the arm (shortening the lever) until the
    waist's coupling is :data:`MODERATE_COUPLING` of its limit."""

    @property
    def params(self) -> dict[str, Any]:
        """The plant's params overrides (the payload)."""
        return payload_overlay(self.payload_kg)


TRACTION = 1.0
"""Wheel feed-forward peak over the wheels' limit of a manoeuvre "at the traction limit"."""
BEYOND_TRACTION = 1.5
"""The same of the turn asked "beyond traction": half as much again as the wheels give."""
MODERATE_COUPLING = 0.1
"""Waist coupling over its limit the moderate drive's arm elevation is sized for (mid-class, 0.05-0.2)."""
SWING = (1.5, 0.8, 0.9)
"""The large turn's shoulder swing: from, to (rad), duration (s); sized for the arm's limits (its feed-forward
stays under the shoulder's), not the wheels'."""
T0 = 0.3
"""s: when the first motion starts."""
SIZING_RATE_HZ = 250.0
"""Reference sampling rate (Hz) of the sizing searches (the summary's peaks are then taken at 1 kHz)."""


def _mj(target: float, t0: float, duration: float) -> dict[str, Any]:
    return {"kind": "min_jerk", "target": target, "t0": t0, "duration": duration}


def _turn_with_swing(duration: float) -> Manoeuvre:
    """The base turns 1.2 rad in ``duration`` (s), centred on the shoulder's :data:`SWING`."""
    start, end, swing = SWING
    t0 = T0 + max(0.0, (swing - duration) / 2)
    return Manoeuvre("turn_traction_arm_swing", f"the base turns at the traction limit (min-jerk 1.2 rad in "
                     f"{duration:.3f} s) in the middle of the shoulder's swing from {start:g} to {end:g} rad in "
                     f"{swing:g} s, arm straight, tip payload",
                     {"base_angular": _mj(1.2, t0, duration), "shoulder": _mj(end, T0, swing)},
                     {"waist": 0.0, "shoulder": start, "elbow": 0.0}, PAYLOAD_KG, 3.0, "large")


def _drive_arm_out(duration: float, elevation: float) -> Manoeuvre:
    """The base drives 0.37 m in ``duration`` (s), arm stretched out to the left at ``elevation`` (rad)."""
    return Manoeuvre("drive_traction_arm_out", f"the base accelerates at the traction limit (min-jerk 0.37 m in "
                     f"{duration:.3f} s) with the arm stretched out sideways at {math.degrees(elevation):.0f} deg "
                     "and a tip payload", {"base_linear": _mj(0.37, T0, duration)},
                     {"waist": math.pi / 2, "shoulder": elevation, "elbow": 0.0}, PAYLOAD_KG, 3.0, "moderate")


def _turn_beyond(duration: float) -> Manoeuvre:
    """The base asked to turn 1.2 rad in ``duration`` (s), arm forward at 69 deg."""
    return Manoeuvre("turn_beyond_traction_arm_out", f"the base is asked to turn 1.2 rad in {duration:.3f} s, "
                     f"{BEYOND_TRACTION:g} times what the wheels can give (their limit saturates), arm stretched "
                     "forward at 69 deg with a tip payload", {"base_angular": _mj(1.2, T0, duration)},
                     {"waist": 0.0, "shoulder": 1.2, "elbow": 0.0}, PAYLOAD_KG, 3.0, "large")


def _gentle_drive() -> Manoeuvre:
    return Manoeuvre("gentle_drive_arm_forward", "the base drives 0.2 m in 4 s straight ahead, the arm held forward in "
                     "its plane of motion at 52 deg, no payload", {"base_linear": _mj(0.2, T0, 4.0)},
                     {"waist": 0.0, "shoulder": 0.9, "elbow": 0.0}, 0.0, 5.0, "small")


def _root(f: Callable[[float], float], lo: float, hi: float, what: str) -> float:
    """x in [lo, hi] with f(x) = 0 (Brent), or ValueError naming ``what`` if f does not change sign there."""
    f_lo, f_hi = f(lo), f(hi)
    if f_lo * f_hi > 0.0:
        raise ValueError(f"{what}: no solution between {lo:g} and {hi:g}")
    return float(brentq(f, lo, hi, xtol=1e-4))


def duration_for_wheel_fraction(build: Callable[[float], Manoeuvre], target: float) -> float:
    """Duration (s) of ``build``'s base motion whose wheel feed-forward peak is ``target`` times the wheels'
    limit (read now from the params file), through the model's inverse dynamics: a shorter min-jerk asks
    more torque, the search is over 0.1-10 s."""
    lim = torque_limits()
    wheel_lim = np.array([lim[a] for a in ACTUATORS[MODEL][:2]])

    def excess(duration: float) -> float:
        wheels = wheel_torques(build(duration), SIZING_RATE_HZ)
        return float(np.max(np.abs(wheels) / wheel_lim)) - target

    return _root(excess, 0.1, 10.0, f"wheel feed-forward {target:g} of the limit")


def _drive_sized() -> Manoeuvre:
    """The moderate drive: at each elevation its duration puts the wheels at :data:`TRACTION`; the elevation
    (0.9-1.5 rad, the higher the shorter the waist's lever) puts the waist's coupling at
    :data:`MODERATE_COUPLING` of its limit (0.9 rad if even there it is below)."""
    waist_lim = torque_limits()[ACTUATORS[MODEL][2]]

    def at(elevation: float) -> Manoeuvre:
        return _drive_arm_out(duration_for_wheel_fraction(lambda d: _drive_arm_out(d, elevation), TRACTION), elevation)

    def excess(elevation: float) -> float:
        c = coupling_torques(at(elevation), SIZING_RATE_HZ)["coupling"][:, 0]
        return float(np.max(np.abs(c))) / waist_lim - MODERATE_COUPLING

    lo, hi = 0.9, 1.5
    return at(lo if excess(lo) <= 0.0 else _root(excess, lo, hi, "drive's waist coupling"))


@lru_cache(maxsize=4)
def _sized(limits: tuple[tuple[str, float], ...], params_json: str) -> tuple[Manoeuvre, ...]:
    """The manoeuvres sized for ``limits`` (with ``params_json``, the params file's contents, the cache key:
    resized when the file changes)."""
    return (
        _turn_with_swing(duration_for_wheel_fraction(_turn_with_swing, TRACTION)),
        _drive_sized(),
        _turn_beyond(duration_for_wheel_fraction(_turn_beyond, BEYOND_TRACTION)),
        _gentle_drive(),
    )


def manoeuvres() -> dict[str, Manoeuvre]:
    """The designed manoeuvres, large coupling first, sized for the torque limits the params file gives now:
    the base's min-jerk durations through the model so the wheels' feed-forward peaks at :data:`TRACTION`
    (:data:`BEYOND_TRACTION` for the turn asked beyond it) of their limit, and the moderate drive's arm
    elevation for :data:`MODERATE_COUPLING` of the waist's."""
    key = json.dumps(load_params().model_dump(), sort_keys=True)
    return {m.name: m for m in _sized(tuple(sorted(torque_limits().items())), key)}


def reference_samples(man: Manoeuvre, rate_hz: float = RATE_HZ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, r, r', r'') of every axis at ``rate_hz`` (the control rate unless told; the kernel's own reference code)."""
    axes = AXES[MODEL]
    p0 = np.array([man.initial.get(a, 0.0) for a in axes])
    sc = Scenario.model_validate({"model": MODEL, "params": man.params, "reference": man.references,
                                  "initial": {"positions": man.initial}, "timing": {"duration": man.duration}})
    kinds, params = encode_references(sc, p0)
    t = np.arange(int(round(man.duration * rate_hz)) + 1) / rate_hz
    r, rd, rdd = (np.zeros((t.size, len(axes))) for _ in range(3))
    for k, tk in enumerate(t):
        for i in range(len(axes)):
            r[k, i], rd[k, i], rdd[k, i] = reference_axis(int(kinds[i]), params[i], float(tk))
    return t, r, rd, rdd


def wheel_torques(man: Manoeuvre, rate_hz: float = RATE_HZ) -> np.ndarray:
    """(N, 2) wheel torques ``B^-1 ID`` (N*m) the whole-body feed-forward asks for along the reference."""
    model = load_model(MODEL, load_params(man.params))
    _, r, rd, rdd = reference_samples(man, rate_hz)
    b_inv = np.linalg.inv(model.input_matrix())
    return np.array([(b_inv @ model.inverse_dynamics(np.array([0.0, 0.0, r[k, 1], *r[k, 2:]]), rd[k], rdd[k]))[:2]
                     for k in range(r.shape[0])])


BASE_HELD = np.array([0.0, 0.0, 1.0, 1.0, 1.0])
"""Multiplies v or a: the base's entries (forward, yaw) zero, the arm's kept."""


def coupling_at(model: Any, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Arm torques due to the base's motion at one state (N*m): ``ID(q, v, a) - ID(q, v_arm, a_arm)`` on the
    arm's three rows (``model`` the mobile manipulator's; ``q = [x, y, phi, th1, th2, th3]``, ``v`` and ``a``
    quasi-velocities and their rates)."""
    full = model.inverse_dynamics(q, v, a)
    still = model.inverse_dynamics(q, v * BASE_HELD, a * BASE_HELD)
    return full[2:] - still[2:]


def coupling_torques(man: Manoeuvre, rate_hz: float = RATE_HZ) -> dict[str, np.ndarray]:
    """Along the reference (sampled at ``rate_hz``): ``t``, ``coupling`` (N, 3) arm torques due to the base's motion (module
    docstring), ``acceleration`` (N, 3) what that torque would do to the arm alone, ``M_aa^-1 c`` (rad/s^2),
    ``arm`` (N, 3) the arm's full inverse-dynamics torques, ``wheels`` (N, 2) the wheel torques ``B^-1 ID``
    the whole-body feed-forward asks for."""
    model = load_model(MODEL, load_params(man.params))
    t, r, rd, rdd = reference_samples(man, rate_hz)
    b_inv = np.linalg.inv(model.input_matrix())
    coupling, arm, wheels, accel = (np.zeros((t.size, n)) for n in (3, 3, 2, 3))
    for k in range(t.size):
        q = np.array([0.0, 0.0, r[k, 1], *r[k, 2:]])
        full = model.inverse_dynamics(q, rd[k], rdd[k])
        coupling[k] = coupling_at(model, q, rd[k], rdd[k])
        accel[k] = np.linalg.solve(model.mass_matrix(q)[2:, 2:], coupling[k])
        arm[k] = full[2:]
        wheels[k] = (b_inv @ full)[:2]
    return {"t": t, "coupling": coupling, "arm": arm, "wheels": wheels, "acceleration": accel}


def coupling_summary(man: Manoeuvre) -> dict[str, Any]:
    """Peak coupling torque (N*m) and its fraction of each arm joint's limit; the peak coupling acceleration
    ``M_aa^-1 c`` (rad/s^2) and the error it would leave a CTP that ignores it, ``|M_aa^-1 c| / Kp`` (rad, the
    static error of e'' + Kd e' + Kp e = d); the whole-body feed-forward's peak wheel and arm torques as
    fractions of their limits."""
    tq = coupling_torques(man)
    lim = torque_limits()
    arm_lim = np.array([lim[a] for a in ACTUATORS[MODEL][2:]])
    wheel_lim = np.array([lim[a] for a in ACTUATORS[MODEL][:2]])
    peak = np.max(np.abs(tq["coupling"]), axis=0)
    acc = np.max(np.abs(tq["acceleration"]), axis=0)
    return {
        "coupling_acceleration_peak": dict(zip(ARM_AXES, acc.tolist(), strict=True)),
        "decoupled_error_estimate": dict(zip(ARM_AXES, (acc / CTP_POLES[0]).tolist(), strict=True)),
        "coupling_torque_peak": dict(zip(ARM_AXES, peak.tolist(), strict=True)),
        "coupling_torque_fraction": dict(zip(ARM_AXES, (peak / arm_lim).tolist(), strict=True)),
        "feedforward_arm_fraction": dict(zip(ARM_AXES, (np.max(np.abs(tq["arm"]), axis=0) / arm_lim).tolist(),
                                             strict=True)),
        "feedforward_wheel_fraction": float(np.max(np.abs(tq["wheels"]) / wheel_lim)),
    }
