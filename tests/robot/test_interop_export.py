"""Exports for other tools: the interop URDF and the MJCF.

Checked against independent numbers: the inertias against the closed forms
of a rod (m l^2/12 across, m r^2/2 along) from the parameter file, the files
against other parsers (yourdfpy, urdfdom's check_urdf, MuJoCo), and the
MJCF's dynamics against the model mmlab builds with pinocchio (MuJoCo as a
second implementation of M, B, friction and C v + G).
"""

from __future__ import annotations

import io
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yourdfpy

from app.cli import main
from robot.description import build_mjcf, build_urdf, interop_params
from robot.model import load_model
from robot.params import load_params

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
def test_interop_inertias_are_physical_and_change_only_the_axial_term(variant: str) -> None:
    p = load_params()
    q = interop_params(p)
    r = p.arm.interop_rod_radius
    assert q.arm.rod_radius == r and 0.0 < r <= 0.002
    text = build_urdf(p, variant, interop=True)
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


@pytest.mark.parametrize("variant", VARIANTS)
def test_interop_urdf_loads_in_yourdfpy_and_urdfdom(variant: str, tmp_path: Path) -> None:
    path = tmp_path / f"{variant}.urdf"
    path.write_text(build_urdf(variant=variant, interop=True))
    robot = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    assert set(robot.actuated_joint_names) == (set() if variant == "base" else {"waist", "shoulder", "elbow"})
    if shutil.which("check_urdf") is None:
        pytest.skip("urdfdom's check_urdf not installed (apt liburdfdom-tools)")
    out = subprocess.run(["check_urdf", str(path)], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0 and "Successfully Parsed" in out.stdout


@pytest.mark.parametrize("variant", VARIANTS)
def test_mujoco_loads_the_interop_urdf_and_the_mjcf(variant: str, tmp_path: Path) -> None:
    mujoco = pytest.importorskip("mujoco")
    p = interop_params()
    urdf = tmp_path / f"{variant}.urdf"
    urdf.write_text(build_urdf(variant=variant, interop=True))
    from_urdf = mujoco.MjModel.from_xml_path(str(urdf))
    mjcf = mujoco.MjModel.from_xml_string(build_mjcf(variant=variant))
    masses = {"arm": [p.arm.m1, p.arm.m2, p.arm.m3], "base": [p.base.mass],
              "mobile_manipulator": [p.base.mass, p.arm.m1, p.arm.m2, p.arm.m3]}[variant]
    assert sorted(m for m in mjcf.body_mass if m > 0) == pytest.approx(sorted(masses), rel=1e-12)
    # URDF has no joint for the planar base: MuJoCo welds the root link to the world and fuses it there.
    moving = [p.arm.m1, p.arm.m2, p.arm.m3] if variant != "base" else []
    assert sorted(m for m in from_urdf.body_mass[1:] if m > 0) == pytest.approx(sorted(moving), rel=1e-12)
    if variant != "base":
        with pytest.raises(ValueError, match="inertia must have positive eigenvalues"):
            mujoco.MjModel.from_xml_string(build_urdf(variant=variant))
        arm = slice(0, 3) if variant == "arm" else slice(3, 6)
        np.testing.assert_array_equal(mjcf.dof_damping[arm], p.arm.friction)
        np.testing.assert_array_equal(mjcf.dof_armature[arm], p.arm.armature)
    if variant != "arm":
        b = p.base
        np.testing.assert_array_equal(mjcf.dof_damping[:3], [b.linear_friction, b.linear_friction, b.angular_friction])


@pytest.mark.parametrize("variant", VARIANTS)
def test_mjcf_dynamics_equal_the_reduced_model(variant: str) -> None:
    """MuJoCo's M, actuator map, damping and bias on the planar base, reduced by T(phi) onto (v, omega, arm)
    with the no-side-slip term M Tdot v, equal mmlab's model (pinocchio) at random states."""
    mujoco = pytest.importorskip("mujoco")
    p = interop_params()
    ours = load_model(variant, p)
    model = mujoco.MjModel.from_xml_string(build_mjcf(p, variant))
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
    assert main(["export", "--format", "urdf", "--variant", "mobile_manipulator", "--interop", "--out", str(urdf)]) == 0
    inertia = _urdf_inertia(urdf.read_text(), "waist_link")
    assert np.linalg.eigvalsh(inertia).min() > 0.0
    assert main(["export", "--format", "urdf", "--variant", "arm", "--out", str(tmp_path / "thesis.urdf")]) == 0
    assert np.linalg.eigvalsh(_urdf_inertia((tmp_path / "thesis.urdf").read_text(), "waist_link")).min() == 0.0
    mjcf = tmp_path / "arm.xml"
    assert main(["export", "--format", "mjcf", "--variant", "arm", "--out", str(mjcf)]) == 0
    assert "wrote" in capsys.readouterr().out
    mujoco = pytest.importorskip("mujoco")
    assert mujoco.MjModel.from_xml_path(str(mjcf)).nv == 3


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
