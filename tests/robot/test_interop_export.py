"""Exports for other tools: the interop URDF and the MJCF.

Checked against independent numbers: the inertias against the closed forms
of a rod (m l^2/12 across, m r^2/2 along) from the parameter file, the files
against other parsers (yourdfpy, urdfdom's check_urdf, MuJoCo), and the
MJCF's dynamics against the model mmlab builds with pinocchio (MuJoCo as a
second implementation of M, B, friction and C v + G).
"""

from __future__ import annotations

import copy
import io
import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yourdfpy

from app.cli import main
from robot.description import ARM_JOINTS, WHEELS, build_mjcf, build_urdf, export_urdf, interop_params
from robot.model import load_model
from robot.params import load_params, raw_params

VARIANTS = ("arm", "base", "mobile_manipulator")
LINKS = ("waist_link", "shoulder_link", "elbow_link")


def _rod(p, link: str) -> tuple[float, float, np.ndarray]:
    """(mass, length, principal inertias in link axes) of a rod of radius ``arm.rod_radius`` (closed forms)."""
    a = p.arm
    m, length, along = {"waist_link": (a.m1, a.d1, 2), "shoulder_link": (a.m2, a.a2, 0), "elbow_link": (a.m3, a.a3, 0)}[link]
    diag = np.full(3, m * length**2 / 12.0)
    diag[along] = m * a.rod_radius**2 / 2.0
    return m, length, diag


def _urdf_inertia(text: str, link: str) -> np.ndarray:
    robot = yourdfpy.URDF.load(io.BytesIO(text.encode()), build_scene_graph=False, load_meshes=False)
    return np.array(robot.link_map[link].inertial.inertia)


def test_thesis_urdf_keeps_the_thin_rods() -> None:
    p = load_params()
    assert p.arm.rod_radius == 0.0
    for link in LINKS:
        _, _, diag = _rod(p, link)
        np.testing.assert_allclose(_urdf_inertia(build_urdf(p, "arm"), link), np.diag(diag), rtol=0, atol=0)
        assert np.sort(diag)[0] == 0.0  # the singular rod other engines refuse


@pytest.mark.parametrize("variant", ["arm", "mobile_manipulator"])
def test_export_inertias_are_physical_and_change_only_the_axial_term(variant: str) -> None:
    p = load_params()
    q = interop_params(p)
    r = p.arm.interop_rod_radius
    assert q.arm.rod_radius == r and 0.0 < r <= 0.002
    text = export_urdf(p, variant)
    for link in LINKS:
        m, _, diag = _rod(q, link)
        inertia = _urdf_inertia(text, link)
        np.testing.assert_allclose(inertia, np.diag(diag), rtol=1e-15, atol=0)
        eig = np.linalg.eigvalsh(inertia)
        assert eig.min() > 0.0
        assert eig[0] + eig[1] >= eig[2] and eig[0] + eig[2] >= eig[1]  # triangle inequality
        thesis = _urdf_inertia(build_urdf(p, variant), link)
        change = inertia - thesis
        assert np.count_nonzero(change) == 1 and change.max() == pytest.approx(m * r**2 / 2.0, rel=1e-12)


def _load(text: str) -> yourdfpy.URDF:
    return yourdfpy.URDF.load(io.BytesIO(text.encode()), build_scene_graph=True, load_meshes=False)


@pytest.mark.parametrize("variant", VARIANTS)
def test_export_limits_and_damping_are_the_params_files(variant: str) -> None:
    """Read back by yourdfpy, compared with the YAML file's own numbers (not the code's models)."""
    raw = raw_params()
    arm, base = raw["arm"], raw["base"]
    robot = _load(export_urdf(variant=variant))
    joints = robot.joint_map
    if variant != "base":
        for i, name in enumerate(ARM_JOINTS):
            j = joints[name]
            assert j.type == "revolute"
            assert (j.limit.lower, j.limit.upper) == tuple(arm["joint_limits"][i])
            assert j.limit.effort == arm["torque_limits"][i] and j.limit.velocity == arm["velocity_limits"][i]
            assert float(j.dynamics.damping) == arm["friction"][i]  # yourdfpy keeps this attribute as text
    wheels = [n for n, j in joints.items() if j.type == "continuous"]
    assert sorted(wheels) == ([] if variant == "arm" else sorted(WHEELS))
    for name in wheels:
        j = joints[name]
        assert j.parent == "base_link" and list(j.axis) == [0.0, 1.0, 0.0]
        assert j.limit.effort == base["torque_limit"] / 2.0 and j.limit.velocity == base["wheel_velocity_limit"]
        assert robot.link_map[j.child].inertial.mass == base["wheel_mass"]
        side = "left" if name.endswith("left") else "right"
        assert j.origin[2, 3] == base[f"wheel_radius_{side}"] and abs(j.origin[1, 3]) == base["track"] / 2.0
    for link in robot.link_map.values():
        if link.inertial is not None and link.inertial.mass > 0.0:
            assert link.collisions, f"{link.name} has no collision shape"


def test_export_base_with_its_wheels_is_the_simulators_base() -> None:
    """base_link plus the four wheel links, summed by the parallel-axis theorem: the simulator's base."""
    robot = _load(export_urdf(variant="base"))
    total_m, first = 0.0, np.zeros(3)
    parts = []
    for link in robot.link_map.values():
        m = link.inertial.mass
        joint = next((j for j in robot.joint_map.values() if j.child == link.name), None)
        at = (joint.origin[:3, 3] if joint is not None else np.zeros(3)) + link.inertial.origin[:3, 3]
        parts.append((m, at, np.array(link.inertial.inertia)))
        total_m += m
        first += m * at
    com = first / total_m
    inertia = sum(I + m * (np.dot(at - com, at - com) * np.eye(3) - np.outer(at - com, at - com)) for m, at, I in parts)
    b = load_params().base
    assert total_m == pytest.approx(b.mass, rel=1e-12)
    np.testing.assert_allclose(com, [0.0, 0.0, b.chassis_bottom + b.chassis_height / 2.0], atol=1e-12)
    box = np.diag([b.mass * (b.width**2 + b.chassis_height**2) / 12.0, b.mass * (b.length**2 + b.chassis_height**2) / 12.0,
                   b.yaw_inertia])
    np.testing.assert_allclose(inertia, box, rtol=0, atol=1e-12)
    chassis = np.array(robot.link_map["base_link"].inertial.inertia)
    eig = np.linalg.eigvalsh(chassis)
    assert eig.min() > 0.0 and eig[0] + eig[1] >= eig[2]


@pytest.mark.parametrize("variant", VARIANTS)
def test_export_transmissions_and_ros2_control(variant: str) -> None:
    root = ET.fromstring(export_urdf(variant=variant))
    arm = raw_params()["arm"]
    drake = "{http://drake.mit.edu}"
    trans = {t.find("joint").get("name"): t for t in root.findall("transmission")}
    assert set(trans) == (set() if variant == "base" else set(ARM_JOINTS))
    for i, name in enumerate(trans):
        t = trans[ARM_JOINTS[i]]
        n = arm["encoder_counts"][i] / arm["motor_encoder_counts"]
        actuator = t.find("actuator")
        assert t.find("type").text.endswith("SimpleTransmission")
        assert float(actuator.find("mechanicalReduction").text) == n == float(actuator.find(f"{drake}gear_ratio").get("value"))
        reflected = float(actuator.find(f"{drake}rotor_inertia").get("value")) * n**2
        assert reflected == pytest.approx(arm["armature"][i], rel=1e-12, abs=0.0)
        assert name in ARM_JOINTS
    (block,) = root.findall("ros2_control")
    assert block.get("type") == "system" and block.find("hardware/plugin").text
    joints = {j.get("name"): j for j in block.findall("joint")}
    urdf_joints = {j.get("name"): j for j in root.findall("joint") if j.get("type") != "fixed"}
    assert set(joints) == set(urdf_joints)
    for name, j in joints.items():
        (cmd,) = j.findall("command_interface")
        limit = float(urdf_joints[name].find("limit").get("effort"))
        params = {p.get("name"): float(p.text) for p in cmd.findall("param")}
        assert cmd.get("name") == "effort" and params == {"min": -limit, "max": limit}
        assert [s.get("name") for s in j.findall("state_interface")] == ["position", "velocity", "effort"]


@pytest.mark.parametrize("variant", VARIANTS)
def test_export_loads_in_yourdfpy_and_urdfdom(variant: str, tmp_path: Path) -> None:
    path = tmp_path / f"{variant}.urdf"
    path.write_text(export_urdf(variant=variant))
    robot = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    arm = set() if variant == "base" else set(ARM_JOINTS)
    assert set(robot.actuated_joint_names) == arm | (set() if variant == "arm" else set(WHEELS))
    if shutil.which("check_urdf") is None:
        pytest.skip("urdfdom's check_urdf not installed (apt liburdfdom-tools)")
    simulator = tmp_path / f"{variant}_simulator.urdf"
    simulator.write_text(build_urdf(variant=variant))
    for urdf in (path, simulator):
        out = subprocess.run(["check_urdf", str(urdf)], capture_output=True, text=True, timeout=30)
        assert out.returncode == 0 and "Successfully Parsed" in out.stdout, out.stderr
    broken = tmp_path / "broken.urdf"  # the check can fail: a joint naming a missing link
    broken.write_text(path.read_text().replace('<child link="waist_link"/>', '<child link="no_such_link"/>')
                      .replace('<child link="wheel_front_left_link"/>', '<child link="no_such_link"/>'))
    assert subprocess.run(["check_urdf", str(broken)], capture_output=True, text=True, timeout=30).returncode != 0


def _principal(model, body: int) -> np.ndarray:
    return np.sort(model.body_inertia[body])


@pytest.mark.parametrize("variant", VARIANTS)
def test_mujoco_loads_the_export_and_the_mjcf_with_the_params_files_numbers(variant: str, tmp_path: Path) -> None:
    mujoco = pytest.importorskip("mujoco")
    p = interop_params()
    raw = raw_params()["arm"]
    urdf = tmp_path / f"{variant}.urdf"
    urdf.write_text(export_urdf(variant=variant))
    from_urdf = mujoco.MjModel.from_xml_path(str(urdf))
    mjcf = mujoco.MjModel.from_xml_string(build_mjcf(variant=variant))
    masses = {"arm": [p.arm.m1, p.arm.m2, p.arm.m3], "base": [p.base.mass],
              "mobile_manipulator": [p.base.mass, p.arm.m1, p.arm.m2, p.arm.m3]}[variant]
    assert sorted(m for m in mjcf.body_mass if m > 0) == pytest.approx(sorted(masses), rel=1e-12)
    # URDF has no joint for the planar base: MuJoCo welds the root link to the world and fuses it there.
    moving = ([p.arm.m1, p.arm.m2, p.arm.m3] if variant != "base" else []) + ([p.base.wheel_mass] * 4 if variant != "arm" else [])
    assert sorted(m for m in from_urdf.body_mass[1:] if m > 0) == pytest.approx(sorted(moving), rel=1e-12)
    with pytest.raises(ValueError, match="inertia must have positive eigenvalues"):
        mujoco.MjModel.from_xml_string(build_urdf(variant="arm"))  # the simulator's own thin rods
    if variant != "base":
        names = [mujoco.mj_id2name(from_urdf, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(from_urdf.njnt)]
        idx = [names.index(j) for j in ARM_JOINTS]
        np.testing.assert_array_equal(from_urdf.jnt_range[idx], raw["joint_limits"])
        np.testing.assert_array_equal(from_urdf.dof_damping[idx], raw["friction"])
        for link in LINKS:
            body = mujoco.mj_name2id(from_urdf, mujoco.mjtObj.mjOBJ_BODY, link)
            np.testing.assert_allclose(_principal(from_urdf, body), np.sort(_rod(p, link)[2]), rtol=1e-12)
        arm = slice(0, 3) if variant == "arm" else slice(3, 6)
        np.testing.assert_array_equal(mjcf.dof_damping[arm], raw["friction"])
        np.testing.assert_array_equal(mjcf.dof_armature[arm], raw["armature"])
        np.testing.assert_array_equal(mjcf.jnt_range[arm], raw["joint_limits"])
        motors = mjcf.actuator_forcerange[-3:]
        np.testing.assert_array_equal(motors, [[-t, t] for t in raw["torque_limits"]])
    if variant != "arm":
        b = raw_params()["base"]
        np.testing.assert_array_equal(mjcf.dof_damping[:3], [b["linear_friction"], b["linear_friction"], b["angular_friction"]])
        np.testing.assert_array_equal(mjcf.actuator_forcerange[:2], [[-b["torque_limit"], b["torque_limit"]]] * 2)


def test_drake_parses_every_export() -> None:
    pytest.importorskip("pydrake")
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    for variant in VARIANTS:
        plant = MultibodyPlant(0.0)
        Parser(plant).AddModelsFromString(export_urdf(variant=variant), "urdf")
        plant.Finalize()
        assert plant.num_actuators() == (0 if variant == "base" else 3)
        arm = [plant.GetJointByName(j) for j in ARM_JOINTS] if variant != "base" else []
        a = load_params().arm
        for i, joint in enumerate(arm):
            assert joint.default_damping() == a.friction[i] and tuple(joint.position_lower_limits()) == (a.joint_limits[i][0],)
            actuator = plant.GetJointActuatorByName(f"{ARM_JOINTS[i]}_motor")
            assert actuator.effort_limit() == a.torque_limits[i]
            assert actuator.default_reflected_inertia() == pytest.approx(a.armature[i], rel=1e-12, abs=0.0)


@pytest.mark.parametrize("variant", VARIANTS)
def test_mjcf_dynamics_equal_the_reduced_model(variant: str) -> None:
    """MuJoCo's M, actuator map, damping and bias on the planar base, reduced by T(phi) onto (v, omega, arm)
    with the no-side-slip term M Tdot v, equal mmlab's model (pinocchio) at random states."""
    mujoco = pytest.importorskip("mujoco")
    p = interop_params()
    ours = load_model(variant, p)
    model = mujoco.MjModel.from_xml_string(build_mjcf(p, variant, limits=False))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = rng.uniform(-2.0, 2.0, ours.nq)
        v = rng.normal(size=ours.nv)
        u = rng.normal(size=len(ours.actuator_names))
        T = np.eye(model.nv)[:, : ours.nv] if variant == "arm" else np.zeros((model.nv, ours.nv))
        Tdv = np.zeros(model.nv)
        if variant != "arm":
            phi = q[2]
            T[0, 0], T[1, 0], T[2, 1] = np.cos(phi), np.sin(phi), 1.0
            T[3:, 2:] = np.eye(model.nv - 3)
            Tdv[0], Tdv[1] = -v[0] * v[1] * np.sin(phi), v[0] * v[1] * np.cos(phi)
        data.qpos[:], data.qvel[:], data.ctrl[:] = q, T @ v, u
        mujoco.mj_forward(model, data)
        M = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, M)
        np.testing.assert_allclose(T.T @ M @ T, ours.mass_matrix(q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(T.T @ data.qfrc_actuator, ours.input_matrix() @ u, rtol=0, atol=1e-12)
        np.testing.assert_allclose(-T.T @ data.qfrc_passive, ours.friction(v), rtol=0, atol=1e-12)
        np.testing.assert_allclose(T.T @ (M @ Tdv + data.qfrc_bias), ours.bias(q, v), rtol=0, atol=1e-11)


def test_cli_export_writes_files_other_tools_load(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    urdf = tmp_path / "mm.urdf"
    assert main(["export", "--format", "urdf", "--variant", "mobile_manipulator", "--out", str(urdf)]) == 0
    assert urdf.read_text() == export_urdf(variant="mobile_manipulator")
    assert np.linalg.eigvalsh(_urdf_inertia(urdf.read_text(), "waist_link")).min() > 0.0
    thesis = tmp_path / "thesis.urdf"
    assert main(["export", "--format", "urdf", "--variant", "arm", "--simulator-model", "--out", str(thesis)]) == 0
    assert np.linalg.eigvalsh(_urdf_inertia(thesis.read_text(), "waist_link")).min() == 0.0
    mjcf = tmp_path / "arm.xml"
    assert main(["export", "--format", "mjcf", "--variant", "arm", "--out", str(mjcf)]) == 0
    assert "wrote" in capsys.readouterr().out
    assert main(["export", "--format", "mjcf", "--simulator-model", "--out", str(tmp_path / "x.xml")]) == 2
    assert "--simulator-model" in capsys.readouterr().err
    mujoco = pytest.importorskip("mujoco")
    assert mujoco.MjModel.from_xml_path(str(mjcf)).nv == 3
    assert mujoco.MjModel.from_xml_path(str(urdf)).nv == 4 + 3  # wheels and arm; the root welded


@pytest.mark.parametrize(
    ("argv", "names"),
    [
        (["--format", "sdf", "--variant", "arm"], ["--format", "'urdf'", "'mjcf'"]),
        (["--format", "urdf", "--variant", "humanoid"], ["--variant", "'arm'", "'mobile_manipulator'"]),
    ],
)
def test_cli_export_refuses_unknown_choices(argv: list[str], names: list[str], tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "x"
    with pytest.raises(SystemExit) as exc:
        main(["export", *argv, "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and all(n in err for n in names)
    assert not out.exists()


def test_cli_export_unwritable_path_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["export", "--format", "mjcf", "--out", str(tmp_path / "no" / "such" / "dir.xml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out" in err


def test_a_rod_radius_breaking_the_triangle_inequality_is_refused_by_name() -> None:
    from pydantic import ValidationError

    shortest = load_params().arm.d1
    load_params({"arm.rod_radius": 0.99 * shortest / np.sqrt(3.0)})
    with pytest.raises(ValidationError, match="rod_radius"):
        load_params({"arm.rod_radius": 1.01 * shortest / np.sqrt(3.0)})
    with pytest.raises(ValidationError, match="rod_radius"):
        interop_params(load_params({"arm.interop_rod_radius": 0.05}))


def test_export_only_numbers_reach_no_simulation(monkeypatch: pytest.MonkeyPatch) -> None:
    """The params file's export-only keys are read by the export alone, and left out of the tuning cache's fingerprint."""
    import robot.params as params_module
    from experiments.fair_protocol import params_fingerprint
    from robot.params import EXPORT_ONLY, simulation_params

    root = Path(__file__).resolve().parents[2]
    raw = raw_params()
    readers = set()
    for key in EXPORT_ONLY:
        section, leaf = key.split(".")
        assert leaf in raw[section] and leaf not in simulation_params()[section]
        attr = "gear_ratios" if leaf == "motor_encoder_counts" else leaf
        for path in [*root.glob("robot/**/*.py"), *root.glob("sim/**/*.py"), *root.glob("experiments/**/*.py"),
                     *root.glob("app/**/*.py")]:
            if f".{attr}" in path.read_text() and path.parent.name != "params":  # robot/params defines them
                readers.add(path.relative_to(root).as_posix())
    assert readers == {"robot/description/urdf_export.py"}
    before = params_fingerprint()

    def edited(change: dict[str, dict[str, float]]) -> dict:
        tree = copy.deepcopy(raw)
        for section, values in change.items():
            tree[section].update(values)
        return tree

    monkeypatch.setattr(params_module, "raw_params", lambda: edited({"base": {"wheel_mass": 0.7}}))
    assert params_fingerprint() == before  # an export-only number: the cached tuning stays valid
    monkeypatch.setattr(params_module, "raw_params", lambda: edited({"arm": {"m3": 1.301}}))
    assert params_fingerprint() != before  # a simulation number: stale (the check can fail)
