"""Physically bad input is refused with a message naming the field, over REST (422) and in the console.

NaN/inf/negative/huge gains, zero or negative rates, zero or absurd
durations and sizes, unknown bodies and axes, joint targets outside the arm's
``arm.joint_limits``, disturbance windows that end before they start or start
in the past: the session is left exactly as it was. A diverging run reports
``diverged`` with ``t_fail`` and the session stays usable. (The PUT /gains
cases of tests/app/test_api.py are not repeated here.)
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Iterator
from typing import Any

import pytest
import viser
from fastapi.testclient import TestClient

from app.console.tabs import ClientState, attach_console
from app.lab.session_manager import SessionManager
from app.lab.store import RunStore
from app.server import create_app
from app.settings import Settings
from robot.params import load_params
from sim.scenario import MAX_INTEGRATOR_STEPS, joint_limits
from tests.app.support.fake_browser import FakeBrowser
from tests.app.support.polling import wait_for

TOKEN = "instructor-bad-input-token-2207"
ARM = {"name": "bad-input-arm", "model": "arm",
       "controller": {"kind": "pd", "gains": {"shoulder": {"kp": 100.0, "kd": 5.0}, "elbow": {"kp": 50.0, "kd": 2.0}}},
       "reference": {"shoulder": {"kind": "step", "target": 0.5, "t0": 0.1}}, "timing": {"duration": 1.0}}
STIFF = {"shoulder": {"kp": 18000.0, "kd": 8000.0}}
"""The thesis's shoulder gains, which a 1 kHz discrete loop cannot hold."""


def with_(base: dict[str, Any], **changes: Any) -> dict[str, Any]:
    """``base`` with top-level keys replaced."""
    return {**base, **changes}


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    settings = Settings(data_dir=tmp_path_factory.mktemp("bad"), console=False, instructor_token=TOKEN, max_sessions=100,
                        max_sessions_per_client=100)
    with TestClient(create_app(settings)) as client:
        yield client


def new_session(client: TestClient, scenario: dict[str, Any] | None = None) -> tuple[str, dict[str, str]]:
    r = client.post("/sessions", json={"scenario": scenario} if scenario else None)
    assert r.status_code == 201, r.text
    return r.json()["id"], {"X-Session-Secret": r.json()["secret"]}


# ----- REST ------------------------------------------------------------------------------------
SESSION_CASES: list[tuple[str, str, Any, str]] = [
    # (method, path after /sessions/{id}, JSON body or raw text, field the message must name)
    ("PUT", "/scenario", with_(ARM, timing={"rate_hz": 0.0}), "timing.rate_hz"),
    ("PUT", "/scenario", with_(ARM, timing={"rate_hz": -1000.0}), "timing.rate_hz"),
    ("PUT", "/scenario", with_(ARM, timing={"duration": 0.0}), "timing.duration"),
    ("PUT", "/scenario", with_(ARM, timing={"duration": -5.0}), "timing.duration"),
    ("PUT", "/scenario", with_(ARM, timing={"duration": 1e9}), "timing.duration"),
    ("PUT", "/scenario", with_(ARM, timing={"duration": 1.0, "rate_hz": 1e-6}), "duration"),
    ("PUT", "/scenario", with_(ARM, timing={"duration": 1.0, "rate_hz": 100_000.0, "substeps": 10}), "timing.substeps"),
    ("PUT", "/scenario", with_(ARM, timing={"duration": 1.0, "control": "continuous", "integrator": "ros2"}), "timing.integrator"),
    ("PUT", "/scenario", with_(ARM, timing={"control": "continuous", "integrator": "ros2", "rtol": 1e-15}), "timing.rtol"),
    ('PUT', "/scenario", '{"model": "arm", "controller": {"kind": "pd", "gains": {"elbow": {"kp": NaN}}}}',
     "controller.gains.elbow.kp"),
    ("PUT", "/scenario", '{"model": "arm", "controller": {"kind": "pd", "gains": {"elbow": {"kd": -Infinity}}}}',
     "controller.gains.elbow.kd"),
    ("PUT", "/scenario", with_(ARM, controller={"kind": "pd", "gains": {"elbow": {"kp": -1.0}}}), "controller.gains.elbow.kp"),
    ("PUT", "/scenario", with_(ARM, controller={"kind": "pd", "gains": {"elbow": {"kp": 1e30}}}), "controller.gains.elbow.kp"),
    ("PUT", "/scenario", with_(ARM, controller={"kind": "pd", "gains": {"base_linear": {"kp": 1.0}}}), "controller.gains"),
    ("PUT", "/scenario", with_(ARM, controller={"kind": "pd", "torque_limits": {"tau2": 0.0}}), "torque_limits.tau2"),
    ("PUT", "/scenario", with_(ARM, params={"arm.a2": 1e300}), "params: arm.a2"),
    ("PUT", "/scenario", with_(ARM, params={"arm.m3": -1.0}), "params: arm.m3"),
    ("PUT", "/scenario", with_(ARM, params={"gravity": 1e4}), "params: gravity"),
    ("PUT", "/scenario", with_(ARM, controller={"kind": "ctp_decoupled", "model_params": {"arm.d1": 1e9}}),
     "controller.model_params"),
    ("PUT", "/scenario", with_(ARM, reference={"shoulder": {"kind": "step", "target": 2.5}}), "reference.shoulder.target"),
    ("PUT", "/scenario", with_(ARM, reference={"elbow": {"kind": "min_jerk", "target": -3.0}}), "reference.elbow.target"),
    ("PUT", "/scenario", with_(ARM, reference={"waist": {"kind": "waypoints", "waypoints": [[0.0, 0.0], [1.0, 4.0]]}}),
     "reference.waist.waypoints.1"),
    ("PUT", "/scenario", with_(ARM, reference={"shoulder": {"kind": "step", "t0": 1e12}}), "reference.shoulder.t0"),
    ("PUT", "/scenario", with_(ARM, reference={"shoulder": {"kind": "exponential", "tau": 0.0}}), "reference.shoulder.tau"),
    ("PUT", "/scenario", with_(ARM, reference={"shoulder": {"kind": "min_jerk", "duration": 1e9}}), "reference.shoulder.duration"),
    ("PUT", "/scenario", with_(ARM, disturbances=[{"kind": "body", "body": "gripper", "t0": 0.1, "t1": 0.2}]), "disturbances.0.body"),
    ("PUT", "/scenario", with_(ARM, disturbances=[{"kind": "axis", "axis": "base_linear", "t0": 0.1, "t1": 0.2}]),
     "disturbances.0.axis"),
    ("PUT", "/scenario", with_(ARM, disturbances=[{"kind": "axis", "axis": "elbow", "t0": 0.5, "t1": 0.5}]), "t1"),
    ("PUT", "/scenario", with_(ARM, disturbances=[{"kind": "axis", "axis": "elbow", "t0": -0.5, "t1": 0.5}]), "disturbances.0.t0"),
    ("PUT", "/scenario", with_(ARM, disturbances=[{"kind": "axis", "axis": "elbow", "t0": 5.0, "t1": 6.0}]), "disturbances.0.t0"),
    ("PUT", "/reference/shoulder", {"kind": "step", "target": 3.0}, "reference.shoulder.target"),
    ("PUT", "/reference/elbow", {"kind": "waypoints", "waypoints": [[0.0, 0.0], [1.0, -2.5]]}, "reference.elbow.waypoints.1"),
    ("PUT", "/reference/waist", {"kind": "exponential", "target": 0.2, "tau": -0.1}, "tau"),
    ("PUT", "/reference/knee", {"kind": "step", "target": 0.1}, "axis"),
    ("PUT", "/speed", {"speed": -1.0}, "speed"),
    ("PUT", "/speed", {"speed": 1e9}, "speed"),
    ("POST", "/advance", {"seconds": 0.0}, "seconds"),
    ("POST", "/advance", '{"seconds": NaN}', "seconds"),
    ("POST", "/disturbances?start_in=-1", {"kind": "axis", "axis": "elbow", "magnitude": 1.0, "t1": 0.1}, "start_in"),
    ("POST", "/disturbances?start_in=inf", {"kind": "axis", "axis": "elbow", "magnitude": 1.0, "t1": 0.1}, "start_in"),
    ("POST", "/disturbances", {"kind": "axis", "axis": "elbow", "magnitude": 1.0, "t0": 0.3, "t1": 0.3}, "t1"),
    ("POST", "/disturbances", {"kind": "axis", "axis": "elbow", "magnitude": 1.0, "t0": -0.2, "t1": 0.1}, "t0"),
    ("POST", "/disturbances", {"kind": "axis", "axis": "elbow", "magnitude": 1.0, "t0": 0.0, "t1": 3000.0}, "t1"),
    ("POST", "/disturbances", '{"kind": "axis", "axis": "elbow", "magnitude": -Infinity, "t1": 0.1}', "magnitude"),
    ("POST", "/disturbances", {"kind": "axis", "axis": "knee", "magnitude": 1.0, "t1": 0.1}, "axis"),
    ("POST", "/disturbances", {"kind": "body", "body": "gripper", "force": [1.0, 0.0, 0.0], "t1": 0.1}, "body"),
]
CONFLICT_CASES: list[tuple[str, str, Any, str]] = [
    # names of the robot that this session's model (the arm) does not have: the request is valid, the session's
    # configuration does not take it (409)
    ("POST", "/disturbances", {"kind": "axis", "axis": "base_angular", "magnitude": 1.0, "t1": 0.1}, "axis"),
    ("POST", "/disturbances", {"kind": "body", "body": "base_link", "force": [1.0, 0.0, 0.0], "t1": 0.1}, "body"),
    ("PUT", "/reference/base_linear", {"kind": "step", "target": 0.1}, "axis"),
    ("PUT", "/gains", {"base_linear": {"kp": 1.0, "kd": 1.0}}, "gains"),
]


@pytest.mark.parametrize(("status", "method", "path", "body", "field"),
                         [(422, *case) for case in SESSION_CASES] + [(409, *case) for case in CONFLICT_CASES],
                         ids=[f"{m} {p} {f}" for m, p, _, f in SESSION_CASES + CONFLICT_CASES])
def test_session_refuses_bad_physics_naming_the_field(api: TestClient, status: int, method: str, path: str, body: Any,
                                                      field: str) -> None:
    sid, h = new_session(api, ARM)
    live = api.app.state.manager.get(sid)
    before, version, disturbances = live.scenario.model_dump(), live.version, list(live.sim.disturbances)
    content = body if isinstance(body, str) else json.dumps(body)
    r = api.request(method, f"/sessions/{sid}{path}", content=content, headers={**h, "content-type": "application/json"})
    assert r.status_code == status, r.text
    detail = r.json()["detail"]
    assert field in detail and "\n" not in detail, detail
    assert live.scenario.model_dump() == before and live.version == version and live.sim.disturbances == disturbances
    assert api.get(f"/sessions/{sid}", headers=h).json()["status"] == "ready"


HEADLESS_CASES: list[tuple[str, dict[str, Any], str]] = [
    ("/scenarios/run", with_(ARM, timing={"rate_hz": 0.0}), "timing.rate_hz"),
    ("/scenarios/run", with_(ARM, timing={"duration": 0.0}), "timing.duration"),
    ("/scenarios/run", with_(ARM, timing={"duration": 3600.0, "rate_hz": 1000.0}), "timing"),
    ("/scenarios/run", with_(ARM, timing={"duration": 60.0, "substeps": 1000}), "substeps"),
    ("/scenarios/run", with_(ARM, timing={"control": "continuous", "integrator": "ros2", "atol": 0.0}), "timing.atol"),
    ("/scenarios/run", with_(ARM, reference={"shoulder": {"kind": "exponential", "target": -1.0}}), "reference.shoulder.target"),
    ("/sweeps", {"axis": "shoulder", "points": 100, "rounds": 5, "duration": 60.0}, "points"),
    ("/sweeps", {"axis": "shoulder", "points": 0}, "points"),
    ("/sweeps", {"axis": "shoulder", "duration": 0.0}, "duration"),
    ("/sweeps", {"axis": "shoulder", "kp_min": 5.0, "kp_max": 1.0}, "kp_max"),
    ("/sweeps", {"axis": "wrist"}, "axis"),
]


@pytest.mark.parametrize(("path", "body", "field"), HEADLESS_CASES, ids=[f"{p} {f}" for p, _, f in HEADLESS_CASES])
def test_headless_runs_refuse_bad_or_absurd_sizes(api: TestClient, path: str, body: dict[str, Any], field: str) -> None:
    pending = api.app.state.jobs.pending()
    r = api.post(path, json=body)
    assert r.status_code == 422, r.text
    assert field in r.json()["detail"], r.json()["detail"]
    assert api.app.state.jobs.pending() == pending  # nothing queued


def test_largest_allowed_sizes_are_accepted() -> None:
    """The refusals above are limits, not a ban: the biggest allowed runs validate."""
    from sim.scenario import Scenario

    steps = Scenario.model_validate(with_(ARM, timing={"duration": 20.0, "substeps": 1000})).timing
    assert steps.n_steps * steps.substeps == MAX_INTEGRATOR_STEPS
    Scenario.model_validate(with_(ARM, reference={"shoulder": {"kind": "step", "target": joint_limits()["shoulder"][1]}}))


def test_joint_limits_are_the_arm_configuration() -> None:
    """arm.joint_limits in the params file are the Katana configuration's ranges, rounded inwards."""
    from robot.hardware.katana import arm_joint_limits

    params = load_params().arm.joint_limits
    for (lo, hi), (cfg_lo, cfg_hi) in zip(params, arm_joint_limits(), strict=True):
        assert cfg_lo <= lo < cfg_lo + 1e-5 and cfg_hi - 1e-5 < hi <= cfg_hi
    overridden = joint_limits({"arm.joint_limits.1": [-1.0, 3.0]})
    assert overridden["shoulder"] == (-1.0, 3.0) and overridden["elbow"] == tuple(params[2])


EXTREME_PARAMS = ["arm.d1", "arm.a2", "arm.a3", "arm.mount.2", "arm.visual_radius", "base.track", "base.wheel_radius_left",
                  "base.length", "base.width", "base.chassis_height", "base.wheelbase", "arm.m2", "base.mass", "base.yaw_inertia"]


@pytest.mark.parametrize("key", EXTREME_PARAMS)
def test_the_largest_allowed_parameters_still_simulate(key: str) -> None:
    """At its upper bound every size builds a model that runs (or diverges); a bigger one is refused by name."""
    from pydantic import ValidationError

    from robot.params import MAX_LENGTH, MAX_MASS
    from sim.scenario import Scenario
    from sim.simulation import Simulation

    top = MAX_MASS if key.split(".")[-1] in ("m2", "mass", "yaw_inertia") else MAX_LENGTH
    spec = {"model": "mobile_manipulator", "controller": {"kind": "ctp_wholebody", "gains": {"elbow": {"kp": 10.0, "kd": 5.0}}},
            "timing": {"duration": 0.02}}
    sim = Simulation(Scenario.model_validate({**spec, "params": {key: top}}))
    sim.advance(20)
    assert sim.status in ("running", "diverged")
    with pytest.raises(ValidationError, match=re.escape(key)):
        Scenario.model_validate({**spec, "params": {key: top * 1e3}})


def test_a_diverging_run_reports_it_and_the_session_stays_usable(api: TestClient) -> None:
    sid, h = new_session(api, ARM)
    assert api.put(f"/sessions/{sid}/gains", json=STIFF, headers=h).status_code == 200
    view = api.post(f"/sessions/{sid}/advance", json={"seconds": 1.0}, headers=h).json()
    assert view["status"] == "diverged"
    result = view["results"][-1]
    assert result["status"] == "diverged" and 0.0 < result["t_fail"] < 1.0
    assert f"{result['t_fail']:.3f}" in view["message"]
    stored = api.get(f"/runs/{result['run_id']}").json()
    assert stored["status"] == "diverged" and stored["metrics"]["t_fail"] == pytest.approx(result["t_fail"])
    for action in ("run", "advance"):
        r = api.post(f"/sessions/{sid}/{action}", json={"seconds": 0.1}, headers=h)
        assert r.status_code == 409 and "reset" in r.json()["detail"]
    assert api.get(f"/sessions/{sid}/stability", headers=h).json()["stable"] is False
    assert api.post(f"/sessions/{sid}/reset", headers=h).json()["status"] == "ready"
    assert api.put(f"/sessions/{sid}/gains", json={"shoulder": {"kp": 100.0, "kd": 5.0}}, headers=h).status_code == 200
    view = api.post(f"/sessions/{sid}/advance", json={"seconds": 2.0}, headers=h).json()
    assert view["status"] == "finished" and view["t"] == pytest.approx(1.0)
    assert [r["status"] for r in view["results"]] == ["diverged", "finished"]
    assert math.isfinite(view["results"][-1]["metrics"]["shoulder"]["itae"])
    r = api.post("/scenarios/run", json=with_(ARM, controller={"kind": "pd", "gains": STIFF}))
    assert r.status_code == 200 and r.json()["status"] == "diverged" and r.json()["t_fail"] is not None


# ----- the console --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ClientState]:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    manager = SessionManager(RunStore(tmp_path_factory.mktemp("console") / "runs.db"), max_sessions=2)
    manager.start()
    console = attach_console(server, manager, publish_hz=10.0, plot_hz=2.0)
    browser = FakeBrowser(server.get_port())
    try:
        client_id = next(iter(wait_for(server.get_clients)))
        yield wait_for(lambda: console.client_state(client_id))
    finally:
        console.stop()
        browser.close()
        manager.stop()
        server.stop()


def click(button: Any) -> None:
    button.value = True


def _state(tab: ClientState) -> tuple[Any, ...]:
    """What a refusal must leave untouched."""
    s = tab.session
    return s.scenario.model_dump(), s.speed, list(s.sim.disturbances), s.status


CONSOLE_CASES: list[tuple[str, Callable[[Any], None], str]] = [
    ("Kp NaN", lambda g: setattr(g.gain_numbers["waist"]["kp"], "value", math.nan), "Kp of waist"),
    ("Kd inf", lambda g: setattr(g.gain_numbers["elbow"]["kd"], "value", math.inf), "Kd of elbow"),
    ("Kp negative", lambda g: setattr(g.gain_numbers["shoulder"]["kp"], "value", -3.0), "Kp of shoulder"),
    ("Kd huge", lambda g: setattr(g.gain_numbers["base_linear"]["kd"], "value", 1e12), "Kd of base linear"),
    ("slider below", lambda g: setattr(g.gain_sliders["waist"]["kd"], "value", -5.0), "Kd slider of waist"),
    ("speed", lambda g: setattr(g.speed, "value", "0x"), "speed"),
    ("noise negative", lambda g: setattr(g.noise_counts, "value", -1.0), "noise"),
    ("noise huge", lambda g: setattr(g.noise_counts, "value", 1e9), "noise"),
    ("pulse zero", lambda g: (setattr(g.dist_duration, "value", 0.0), click(g.dist_apply)), "disturbance duration"),
    ("pulse negative", lambda g: (setattr(g.dist_duration, "value", -1.0), click(g.dist_apply)), "disturbance duration"),
    ("pulse absurd", lambda g: (setattr(g.dist_duration, "value", 1e6), click(g.dist_apply)), "disturbance duration"),
    ("magnitude NaN", lambda g: (setattr(g.dist_duration, "value", 0.1), setattr(g.dist_magnitude, "value", math.nan),
                                 click(g.dist_apply)), "disturbance magnitude"),
]


@pytest.mark.parametrize(("what", "act", "field"), CONSOLE_CASES, ids=[c[0] for c in CONSOLE_CASES])
def test_console_refuses_bad_values_and_leaves_the_session(tab: ClientState, what: str, act: Callable[[Any], None],
                                                           field: str) -> None:
    gui = tab.gui
    gui.say("")
    before = _state(tab)
    act(gui)
    assert gui.message_md.visible and "Refused" in gui.message_md.content and field in gui.message_md.content, \
        gui.message_md.content
    assert _state(tab) == before
    gui.dist_magnitude.value, gui.dist_duration.value = 3.0, 0.1


REFERENCE_CASES: list[tuple[str, str, dict[str, float], dict[str, Any], str]] = [
    # (shape, axis whose field is bad, targets, other fields, what the message names)
    ("step", "shoulder", {"shoulder": 2.5}, {}, "target of shoulder"),
    ("exponential", "elbow", {"elbow": -2.9}, {}, "target of elbow"),
    ("min-jerk", "waist", {"waist": 3.5}, {}, "target of waist"),
    ("step", "shoulder", {"shoulder": math.nan}, {}, "target of shoulder"),
    ("step", "waist", {"waist": 0.2}, {"ref_delay": -1.0}, "starts in"),
    ("exponential", "waist", {"waist": 0.2}, {"ref_tau": 0.0}, "time constant"),
    ("min-jerk", "waist", {"waist": 0.2}, {"ref_move": 0.0}, "move time"),
    ("waypoints", "elbow", {}, {"ref_waypoints": "elbow: 1 0, 2 -3"}, "waypoint of elbow"),
    ("waypoints", "waist", {}, {"ref_waypoints": "waist: -1 0, 2 0.3"}, "waypoint time of waist"),
]


@pytest.mark.parametrize(("shape", "axis", "targets", "fields", "field"), REFERENCE_CASES,
                         ids=[f"{c[0]} {c[4]} {i}" for i, c in enumerate(REFERENCE_CASES)])
def test_console_refuses_a_bad_reference_for_every_axis_at_once(tab: ClientState, shape: str, axis: str,
                                                                targets: dict[str, float], fields: dict[str, Any],
                                                                field: str) -> None:
    """Axes listed before the bad one keep their old reference too: nothing is half-applied."""
    gui = tab.gui
    gui.say("")
    before = _state(tab)
    gui.ref_shape.value = shape
    defaults = {"ref_delay": 1.0, "ref_tau": 0.1, "ref_move": 2.0}
    for name, value in {**defaults, **fields}.items():
        getattr(gui, name).value = value
    for a, x in targets.items():
        gui.ref_targets[a].value = x
    click(gui.ref_apply)
    assert "Refused" in gui.message_md.content and field in gui.message_md.content, gui.message_md.content
    assert _state(tab) == before
    gui.refresh()


def test_console_applies_good_values_after_refusals(tab: ClientState) -> None:
    gui, session = tab.gui, tab.session
    gui.ref_shape.value = "step"
    gui.ref_delay.value = 1.0
    gui.ref_targets["shoulder"].value = 1.2
    click(gui.ref_apply)
    assert session.scenario.reference["shoulder"].target == 1.2, gui.message_md.content
    gui.gain_numbers["elbow"]["kp"].value = 75.0
    assert session.scenario.controller.gains["elbow"].kp == 75.0
    gui.dist_target.value = "axis: elbow"
    gui.dist_duration.value = 0.2
    gui.dist_magnitude.value = 1.5
    click(gui.dist_apply)
    assert session.sim.disturbances[-1].magnitude == 1.5 and "Refused" not in gui.message_md.content


def test_forms_check_joint_limits_with_overrides() -> None:
    from app.console import forms

    wide = {**joint_limits(), "shoulder": (-1.0, 3.0)}
    specs = forms.reference_specs("step", ("shoulder",), {"shoulder": 2.5}, 0.0, 0.5, 0.1, 1.0, "", {}, limits=wide)
    assert specs["shoulder"].target == 2.5
    with pytest.raises(forms.InputError, match="target of shoulder"):
        forms.reference_specs("step", ("shoulder",), {"shoulder": 2.5}, 0.0, 0.5, 0.1, 1.0, "", {})
    base = forms.reference_specs("step", ("base_linear",), {"base_linear": 50.0}, 0.0, 0.5, 0.1, 1.0, "", {})
    assert base["base_linear"].target == 50.0  # the base has no joint limits
