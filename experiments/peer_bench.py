"""mmlab beside its strongest peers on one closed loop: the arm under computed-torque control at 1 kHz.

Each engine runs the same scenario (:func:`peer_scenario`: the cross-check's CTP arm, min-jerk moves of all
three joints, ideal sensors, the exports' rod radius, 20 s) from the same initial state with the same law,
``tau = M(q)(r_dd + Kd (r_d - q_d) + Kp (r - q)) + C(q, q_d) q_d + G(q) + F q_d``, and records its state at
every control period:

* **mmlab**: :func:`sim.simulation.run_scenario` (discrete loop, RK4 plant steps, torque held per period).
* **MuJoCo, the best Python loop** (:func:`mujoco_ctp`): per period one ``mj_inverse`` for the whole CTP
  torque (``qacc`` set to the law's acceleration; ``qfrc_inverse`` carries the armature, bias and damping
  terms), then one ``mj_step`` with the MJCF's RK4 at the control period, torque held.
* **Drake's C++ closed loop** (:func:`drake_ctp`): a ``MultibodyPlant`` of the exported URDF, an
  ``InverseDynamicsController`` on a second plant of the same file (reference acceleration in), the reference
  as ``TrajectorySource``s (cubic Hermite through mmlab's reference at every period, the acceleration linear
  between them) and a state logger at the control period, all in one ``Diagram`` advanced by its
  ``Simulator`` with Drake's third-order Runge-Kutta in fixed steps of the control period. The law is
  evaluated at the integrator's stages (Drake's controller is continuous), not held per period.

Timed in interleaved rounds (each engine once per round, best round of each), wall and CPU time of this
process; the model builds are outside the timing. The final states (positions and velocities) are compared
with mmlab's.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from typing import Any

import numpy as np

from sim.scenario import Scenario

PEER_SECONDS = 20.0
"""Simulated seconds of the peers' run (s)."""
FINAL_STATE_ATOL = 1e-6
"""Largest difference of a final position (rad) or velocity (rad/s) from mmlab's that counts as agreement: the
cross-check's closed-loop tolerance (:data:`experiments.crosscheck_mujoco.CLOSED_LOOP_ATOL`)."""


@dataclass
class PeerRun:
    """One engine's timed run: wall and CPU seconds of the loop, and the final state [q, q_d]."""

    wall_s: float
    cpu_s: float
    final_state: np.ndarray


def peer_scenario(duration: float = PEER_SECONDS) -> Scenario:
    """The cross-check's CTP arm (:func:`experiments.crosscheck_mujoco.closed_loop_scenario`) run for ``duration`` s."""
    from experiments.crosscheck_mujoco import closed_loop_scenario

    sc = closed_loop_scenario()
    return sc.model_copy(update={"name": "peers_ctp_arm", "timing": sc.timing.model_copy(update={"duration": duration})})


def _gains(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    axes = scenario.axes()
    return (np.array([scenario.controller.gains[a].kp for a in axes]),
            np.array([scenario.controller.gains[a].kd for a in axes]))


def _references(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """mmlab's encoded references (kinds, parameters) from the scenario's initial positions."""
    from sim.build import encode_references

    p0 = np.array([scenario.initial.positions.get(a, 0.0) for a in scenario.axes()])
    return encode_references(scenario, p0)


def _timed(run: Callable[[], np.ndarray]) -> PeerRun:
    start, cpu = time.perf_counter(), time.process_time()
    final = run()
    return PeerRun(time.perf_counter() - start, time.process_time() - cpu, final)


def mmlab_ctp(scenario: Scenario) -> Callable[[], PeerRun]:
    """A timed mmlab run of ``scenario`` (the kernel compiled and warmed first)."""
    from sim.simulation import run_scenario

    run_scenario(scenario.model_copy(update={"timing": scenario.timing.model_copy(update={"duration": 0.1})}))

    def once() -> np.ndarray:
        trace = run_scenario(scenario)
        return np.concatenate((trace.position[-1], trace.velocity[-1]))

    return lambda: _timed(once)


def mujoco_ctp(scenario: Scenario) -> Callable[[], PeerRun]:
    """A timed MuJoCo run: one ``mj_inverse`` (the whole CTP torque) and one RK4 ``mj_step`` per period."""
    from experiments.mujoco_plant import MujocoPlant
    from sim.kernel.signals import reference

    plant = MujocoPlant(scenario)
    mj, model, data = plant.mj, plant.model, plant.data
    kp, kd = _gains(scenario)
    kinds, prm = _references(scenario)
    dt, n = scenario.timing.dt, scenario.timing.n_steps
    nv = model.nv

    def once() -> np.ndarray:
        plant.set_initial()
        r, rd, rdd = np.zeros(nv), np.zeros(nv), np.zeros(nv)
        log = np.empty((n + 1, 2 * nv))
        qpos, qvel, qacc = data.qpos, data.qvel, data.qacc
        for k in range(n):
            log[k, :nv], log[k, nv:] = qpos, qvel
            reference(kinds, prm, k * dt, r, rd, rdd)
            qacc[:] = rdd + kd * (rd - qvel) + kp * (r - qpos)
            mj.mj_inverse(model, data)
            data.ctrl[:] = data.qfrc_inverse
            mj.mj_step(model, data)
        log[n, :nv], log[n, nv:] = qpos, qvel
        return log[n].copy()

    return lambda: _timed(once)


def drake_ctp(scenario: Scenario) -> Callable[[], PeerRun]:
    """A timed Drake run: plant, ``InverseDynamicsController``, reference sources and a state logger in one
    Diagram, advanced by its Simulator (third-order Runge-Kutta, fixed steps of the control period)."""
    from experiments.drake_plant import import_drake, multibody_plant
    from robot.description import ARM_JOINTS
    from robot.params import load_params
    from sim.kernel.signals import reference

    dk = import_drake()
    params = load_params(scenario.params)
    kp, kd = _gains(scenario)
    kinds, prm = _references(scenario)
    dt, n, nv = scenario.timing.dt, scenario.timing.n_steps, len(scenario.axes())
    times = np.arange(n + 1) * dt
    ref = np.zeros((3, nv, n + 1))
    r, rd, rdd = np.zeros(nv), np.zeros(nv), np.zeros(nv)
    for k, t in enumerate(times):
        reference(kinds, prm, float(t), r, rd, rdd)
        ref[0, :, k], ref[1, :, k], ref[2, :, k] = r, rd, rdd
    position = dk.PiecewisePolynomial.CubicHermite(times, ref[0], ref[1])
    acceleration = dk.PiecewisePolynomial.FirstOrderHold(times, ref[2])

    builder = dk.DiagramBuilder()
    plant = builder.AddSystem(multibody_plant(scenario.model, params))
    controller_model = multibody_plant(scenario.model, params)  # the controller's own model (kept alive below)
    order = [plant.GetJointByName(j).velocity_start() for j in ARM_JOINTS]
    if order != list(range(nv)):
        raise ValueError(f"Drake's velocity order {order} is not mmlab's arm order")
    controller = builder.AddSystem(dk.InverseDynamicsController(controller_model, kp, np.zeros(nv), kd, True))
    desired = builder.AddSystem(dk.TrajectorySource(position, output_derivative_order=1))
    desired_acc = builder.AddSystem(dk.TrajectorySource(acceleration))
    builder.Connect(plant.get_state_output_port(), controller.get_input_port_estimated_state())
    builder.Connect(desired.get_output_port(), controller.get_input_port_desired_state())
    builder.Connect(desired_acc.get_output_port(), controller.get_input_port_desired_acceleration())
    hold = builder.AddSystem(dk.ZeroOrderHold(dt, nv))  # the law sampled at each period and held, as mmlab's loop
    builder.Connect(controller.get_output_port_control(), hold.get_input_port())
    builder.Connect(hold.get_output_port(), plant.get_applied_generalized_force_input_port())
    logger = dk.LogVectorOutput(plant.get_state_output_port(), builder, dt)
    diagram = builder.Build()
    simulator = dk.Simulator(diagram)
    integrator = dk.ResetIntegratorFromFlags(simulator, "runge_kutta3", dt)
    integrator.set_fixed_step_mode(True)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.get_actuation_input_port().FixValue(plant_context, np.zeros(plant.num_actuators()))
    q0 = np.array([scenario.initial.positions.get(a, 0.0) for a in scenario.axes()])
    v0 = np.array([scenario.initial.velocities.get(a, 0.0) for a in scenario.axes()])

    def once() -> np.ndarray:
        context.SetTime(0.0)
        plant.SetPositions(plant_context, q0)
        plant.SetVelocities(plant_context, v0)
        logger.FindMutableLog(context).Clear()
        simulator.Initialize()
        simulator.AdvanceTo(n * dt)
        _ = controller_model
        return np.concatenate((plant.GetPositions(plant_context), plant.GetVelocities(plant_context)))

    return lambda: _timed(once)


PEERS: dict[str, tuple[str, str, Callable[[Scenario], Callable[[], PeerRun]]]] = {
    "mujoco": ("mujoco", "MuJoCo {version}, Python loop: one mj_inverse (the whole CTP torque) + mj_step RK4 per step",
               mujoco_ctp),
    "drake": ("drake", "Drake {version}, C++ InverseDynamicsController in its Simulator (RK3, fixed 1/rate steps)",
              drake_ctp),
}
"""Each peer: (its distribution, its description, its timed run)."""


def peer_version(name: str) -> str | None:
    """The installed version of a peer's distribution, None when it is not installed."""
    try:
        return metadata.version(PEERS[name][0])
    except metadata.PackageNotFoundError:
        return None


def run_peers(duration: float = PEER_SECONDS, rounds: int = 5, only: tuple[str, ...] = tuple(PEERS)) -> dict[str, Any]:
    """mmlab and each installed peer on :func:`peer_scenario` in ``rounds`` interleaved rounds (best of each).

    Per engine: real-time factors per wall and per CPU second; per peer: its final state's largest difference
    from mmlab's, ``agree`` (within :data:`FINAL_STATE_ATOL`) and mmlab's ratio to it per CPU second (the wall
    ratio beside it); a peer not installed is named with the way to install it."""
    scenario = peer_scenario(duration)
    runners: dict[str, Callable[[], PeerRun]] = {"mmlab": mmlab_ctp(scenario)}
    result: dict[str, Any] = {"scenario": scenario.name, "simulated_seconds": duration, "rate_hz": scenario.timing.rate_hz,
                              "rounds": rounds, "final_state_atol": FINAL_STATE_ATOL}
    for name in only:
        version = peer_version(name)
        if version is None:
            result[name] = {"installed": False, "note": f"not installed (pip install -e '.[test]' brings {PEERS[name][0]})"}
            continue
        runners[name] = PEERS[name][2](scenario)
        result[name] = {"installed": True, "version": version, "loop": PEERS[name][1].format(version=version)}
    best: dict[str, PeerRun] = {}
    for _ in range(max(1, rounds)):
        for name, once in runners.items():
            run = once()
            if name not in best or run.cpu_s < best[name].cpu_s:
                best[name] = PeerRun(min(run.wall_s, best[name].wall_s) if name in best else run.wall_s, run.cpu_s,
                                     run.final_state)
    for name, run in best.items():
        entry = result.setdefault(name, {})
        entry["realtime_factor"] = duration / run.wall_s
        entry["cpu_realtime_factor"] = duration / max(run.cpu_s, 1e-9)
    ours = best["mmlab"]
    for name in runners:
        if name == "mmlab":
            continue
        entry, run = result[name], best[name]
        difference = float(np.max(np.abs(run.final_state - ours.final_state)))
        entry["max_final_state_difference"] = difference
        entry["agree"] = bool(math.isfinite(difference) and difference <= FINAL_STATE_ATOL)
        entry["mmlab_ratio_cpu"] = result["mmlab"]["cpu_realtime_factor"] / entry["cpu_realtime_factor"]
        entry["mmlab_ratio_wall"] = result["mmlab"]["realtime_factor"] / entry["realtime_factor"]
    return result


def peer_lines(peers: dict[str, Any]) -> list[str]:
    """The bench's lines for :func:`run_peers`'s result."""
    mm = peers["mmlab"]
    lines = [f"peers: the arm under CTP at {peers['rate_hz']:.0f} Hz, {peers['simulated_seconds']:g} s, ideal sensors, "
             f"same law and reference, best of {peers['rounds']} interleaved rounds",
             f"  mmlab (discrete loop, RK4):  {mm['realtime_factor']:9.1f} x real time, "
             f"{mm['cpu_realtime_factor']:9.1f} x per CPU second"]
    for name in PEERS:
        entry = peers.get(name)
        if entry is None:
            continue
        if not entry.get("installed"):
            lines.append(f"  {name}: {entry['note']}")
            continue
        verdict = "agree" if entry["agree"] else "DISAGREE"
        lines.append(f"  {entry['loop']}: {entry['realtime_factor']:.1f} x real time ({entry['cpu_realtime_factor']:.1f} x "
                     f"per CPU second); mmlab {entry['mmlab_ratio_cpu']:.1f} x faster per CPU second "
                     f"({entry['mmlab_ratio_wall']:.1f} x wall); final states differ by "
                     f"{entry['max_final_state_difference']:.1e} ({verdict}, tolerance {peers['final_state_atol']:.0e})")
    return lines
