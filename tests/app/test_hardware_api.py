"""Sessions on the robots: take / release / takeover, PD and CTP runs, e-stop, faults, against the emulators.

The REST and console tests run a server with ``hardware=LabRobots("emulated")`` (both
emulators in a child process over pty, real baud rates, the project's dynamics), in real
time. Runs are short; the drivers get generous link timeouts (1 s), handshake replies (2 s) and the watchdog 50
periods, so that a stalled machine cannot end a run there. The last tests run the same
session stack on ``sim://`` links in simulated time, with the robots' own limits: the
session e-stopped within one period and faulted within 200 ms of a cut link, exactly.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.lab.robot_session import RobotSession
from app.lab.session import LiveSession
from app.server import create_app
from app.settings import Settings
from robot.hardware.arcos import Command
from robot.hardware.katana_protocol import MotorFlag
from robot.hardware.safety import SafetyLimits
from sim.plants.lab_robots import LabRobots
from sim.plants.robot_gains import HARDWARE_GAINS
from sim.scenario import ReferenceSpec, Scenario
from tests.app.support.fake_browser import FakeBrowser
from tests.app.support.polling import wait_for
from tests.support.servo_loop import pd_loop_itae, reference

TOKEN = "instructor-test-token-hw-0123"
INSTRUCTOR = {"Authorization": f"Bearer {TOKEN}"}
TARGETS = {"waist": 0.2, "shoulder": 0.25, "elbow": -0.2, "base_linear": 0.1, "base_angular": 0.15}


def short_run(kind: str = "pd", duration: float = 1.6) -> dict[str, Any]:
    """A small move on every axis (min-jerk over 0.9 s from t = 0.2 s), gains in hardware units."""
    table = HARDWARE_GAINS["pd" if kind == "pd" else "ctp"]
    return {
        "name": f"hw-{kind}", "model": "mobile_manipulator",
        "controller": {"kind": kind, "gains": {a: {"kp": kp, "kd": kd} for a, (kp, kd) in table.items()}},
        "reference": {a: {"kind": "min_jerk", "target": x, "t0": 0.2, "duration": 0.9} for a, x in TARGETS.items()},
        "timing": {"duration": duration, "rate_hz": 25.0},
    }


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    # watchdog 2 s > the 1 s link timeouts: a cut link is reported as such, not as a loop late while it waits
    service = LabRobots("emulated", limits=SafetyLimits(late_periods=50),
                              driver_timeouts={"reply_timeout": 0.25, "arm_link_timeout": 1.0, "base_link_timeout": 1.0,
                                               "base_sync_timeout": 2.0})
    settings = Settings(data_dir=tmp_path_factory.mktemp("hw"), viser_port=0, instructor_token=TOKEN, max_sessions_per_client=100)
    with TestClient(create_app(settings, hardware=service)) as c:
        yield c


@pytest.fixture
def robots_free(client: TestClient) -> Iterator[LabRobots]:
    """The robots free before and after the test (and their links up)."""
    service: LabRobots = client.app.state.hardware  # type: ignore[attr-defined]
    assert client.get("/hardware").json()["holder"] is None
    yield service
    service.emulators.restore_link("arm")
    service.emulators.restore_link("base")
    if service.lock.holder is not None:  # a test that failed half-way: hand the robots back
        client.app.state.hardware_sessions.claim_for("instructor", instructor=True)  # type: ignore[attr-defined]
        service.lock.release("instructor")
    if service.backend is not None:
        service.backend.stop()
    service.recover()  # reconnect what a fault left disconnected


def expected_pd_itae(axis: str, duration: float, start: float) -> float:
    """ITAE of :func:`short_run`'s PD move on ``axis`` under the ideal-servo loop (tests/support/servo_loop.py)."""
    kp, kd = HARDWARE_GAINS["pd"][axis]
    ref = reference(ReferenceSpec(kind="min_jerk", target=TARGETS[axis], t0=0.2, duration=0.9), start)
    return pd_loop_itae(ref, kp, kd, duration, 25.0, start)


def new_session(client: TestClient) -> tuple[str, dict[str, str]]:
    r = client.post("/sessions")
    assert r.status_code == 201, r.text
    return r.json()["id"], {"X-Session-Secret": r.json()["secret"]}


def take(client: TestClient, sid: str, headers: dict[str, str]) -> dict[str, Any]:
    r = client.post(f"/sessions/{sid}/hardware", headers=headers)
    assert r.status_code == 200, r.text
    return r.json()


def wait_status(client: TestClient, sid: str, headers: dict[str, str], statuses: tuple[str, ...],
                timeout: float = 15.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while True:
        view = client.get(f"/sessions/{sid}", headers=headers).json()
        if view["status"] in statuses:
            return view
        assert time.monotonic() < deadline, f"status still {view['status']!r}: {view['message']}"
        time.sleep(0.05)


def test_without_robots_the_hardware_routes_answer_404(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path, console=False, instructor_token=TOKEN)
    with TestClient(create_app(settings)) as c:
        sid, headers = new_session(c)
        assert c.get("/hardware").status_code == 404
        r = c.post(f"/sessions/{sid}/hardware", headers=headers)
        assert r.status_code == 404 and "without robots" in r.json()["detail"]


def test_take_release_and_takeover_needs_the_instructor(client: TestClient, robots_free: LabRobots) -> None:
    a, ha = new_session(client)
    b, hb = new_session(client)
    assert client.post(f"/sessions/{a}/hardware").status_code == 401
    view = take(client, a, ha)
    hw = view["snapshot"]["hardware"]
    assert hw["holds"] and hw["holder"] == f"session:{a}" and hw["gain_units"] == ["1/s", "-"]
    assert view["scenario"]["controller"]["gains"]["waist"] == {"kp": 3.0, "kd": 0.3}  # hardware units
    assert view["scenario"]["timing"]["rate_hz"] == 25.0
    assert client.get("/hardware").json()["session"] == a
    assert client.get(f"/sessions/{b}/hardware", headers=hb).json()["holds"] is False
    r = client.post(f"/sessions/{b}/hardware", headers=hb)
    assert r.status_code == 409 and "instructor token" in r.json()["detail"]
    assert client.post(f"/sessions/{b}/hardware", headers=ha).status_code == 403  # a's secret does not open b
    assert client.post(f"/hardware/claim?session_id={b}", headers=hb).status_code == 409
    view = take(client, b, {**hb, **INSTRUCTOR})  # the instructor takes them over for b
    assert view["snapshot"]["hardware"]["holds"]
    back = client.get(f"/sessions/{a}", headers=ha).json()
    assert "hardware" not in back["snapshot"] and "instructor" in back["message"]
    assert back["scenario"]["controller"]["gains"]["waist"]["kp"] == 100.0  # the simulator's gains again
    assert client.get("/hardware").json()["session"] == b
    r = client.delete(f"/sessions/{b}/hardware", headers=hb)
    assert r.status_code == 200 and "hardware" not in r.json()["snapshot"]
    assert client.get("/hardware").json()["holder"] is None


@pytest.mark.realtime  # loop rate and sample count in wall-clock time; in clock time below
def test_pd_and_ctp_runs_on_the_robots_through_the_session(client: TestClient, robots_free: LabRobots) -> None:
    sid, h = new_session(client)
    take(client, sid, h)
    r = client.put(f"/sessions/{sid}/scenario", headers=h, json=short_run("pd"))
    assert r.status_code == 200, r.text
    r = client.put(f"/sessions/{sid}/gains", headers=h, json={"waist": {"kp": 1000.0, "kd": 0.3}})
    assert r.status_code == 422 and "unstable" in r.json()["detail"]
    stab = client.get(f"/sessions/{sid}/stability", headers=h).json()
    assert stab["applicable"] and stab["stable"] and stab["rate_hz"] == 25.0 and stab["spectral_radius"] < 1.0
    refused = (("put", "speed", {"speed": 2.0}, "real time"), ("put", "controller", {"kind": "none"}, "feedback"),
               ("post", "disturbances", {"kind": "axis", "axis": "waist", "magnitude": 1.0, "t0": 0.0, "t1": 0.1}, "disturb"),
               ("post", "tests/v1_arm_vertical", None, "simulator"))
    for method, path, body, why in refused:
        r = getattr(client, method)(f"/sessions/{sid}/{path}", headers=h, **({} if body is None else {"json": body}))
        assert r.status_code == 422 and why in r.json()["detail"], (path, r.text)
    assert client.post(f"/sessions/{sid}/advance", headers=h, json={"seconds": 1.0}).status_code == 409

    results = []
    for kind in ("pd", "ctp_decoupled"):
        if kind != "pd":
            assert client.post(f"/sessions/{sid}/reset", headers=h).status_code == 200
            view = client.put(f"/sessions/{sid}/controller", headers=h, json={"kind": kind}).json()
            assert view["scenario"]["controller"]["gains"]["waist"] == {"kp": 9.0, "kd": 6.0}  # CTP's hardware gains
            assert view["snapshot"]["hardware"]["gain_units"] == ["1/s²", "1/s"]
        r = client.post(f"/sessions/{sid}/run", headers=h)
        assert r.status_code == 200 and r.json()["status"] == "running", r.text
        if kind != "pd":  # changed while it runs: reaches the loop
            r = client.put(f"/sessions/{sid}/gains", headers=h, json={"elbow": {"kp": 8.0, "kd": 5.5}})
            assert r.status_code == 200
            backend = robots_free.backend
            assert backend is not None and backend.kp[backend.axes.index("elbow")] == 8.0
        running = client.get(f"/sessions/{sid}", headers=h).json()
        assert running["snapshot"]["hardware"]["holds"]
        view = wait_status(client, sid, h, ("finished", "faulted", "stopped", "estopped"))
        assert view["status"] == "finished", view["message"]
        assert client.post(f"/sessions/{sid}/run", headers=h).status_code == 409  # reset first, as on the simulator
        result = view["results"][-1]
        results.append(result)
        assert result["hardware"] and result["controller"] == kind and result["run_id"]
        assert result["loop"]["rate_hz"] > 15.0
        snap = view["snapshot"]
        pos = dict(zip(snap["axes"], snap["position"], strict=True))
        for axis in ("waist", "shoulder", "elbow"):
            assert pos[axis] == pytest.approx(TARGETS[axis], abs=0.06), (kind, axis)
        stored = client.get(f"/runs/{result['run_id']}").json()
        assert stored["status"] == "finished" and stored["session_id"] == sid and stored["controller"] == kind
        if kind == "pd":  # the ideal-servo loop from where the run started (real time adds late periods)
            start = client.app.state.store.trace(result["run_id"]).position[0]  # type: ignore[attr-defined]
            for i, axis in enumerate(stored["metrics"]["axes"]):
                expected = expected_pd_itae(axis, 1.6, float(start[i]))
                assert stored["metrics"]["axes"][axis]["itae"] == pytest.approx(expected, rel=0.25), axis
        csv = client.get(f"/runs/{result['run_id']}/csv").text.strip().splitlines()
        assert 0.5 * 1.6 * 25 < len(csv) - 1 <= 1.6 * 25 + 2  # real time: a stalled machine skips periods
        window = view["snapshot"]
        # the live running ITAE (summed period by period) ends at the stored run's
        assert window["itae"] == pytest.approx([stored["metrics"]["axes"][a]["itae"] for a in window["axes"]], rel=0.05)
    assert [r["controller"] for r in client.get(f"/sessions/{sid}", headers=h).json()["results"]] == ["pd", "ctp_decoupled"]
    released = client.delete(f"/sessions/{sid}/hardware", headers=h).json()
    assert len(released["results"]) == 2  # the session keeps its hardware runs on the simulator


def test_a_custom_law_runs_on_the_robots_through_the_session(client: TestClient, robots_free: LabRobots) -> None:
    """The same PUT /controller as on the simulator; the law's torque reaches the Katana as position targets."""
    sid, h = new_session(client)
    take(client, sid, h)
    assert client.put(f"/sessions/{sid}/scenario", headers=h, json=short_run("pd")).status_code == 200
    law = "a = qdd_ref + kd*de + kp*e\ntau = M(q) @ a + h(q, qd) + friction*qd"
    bad = client.put(f"/sessions/{sid}/controller", headers=h, json={"kind": "custom", "law": "tau = ().__class__"})
    assert bad.status_code == 422 and "attribute access" in bad.json()["detail"]
    view = client.put(f"/sessions/{sid}/controller", headers=h, json={"kind": "custom", "law": law}).json()
    assert view["scenario"]["controller"]["gains"]["waist"] == {"kp": 9.0, "kd": 6.0}  # the CTP family's gains
    assert client.post(f"/sessions/{sid}/run", headers=h).status_code == 200
    view = wait_status(client, sid, h, ("finished", "faulted", "stopped", "estopped"))
    assert view["status"] == "finished", view["message"]
    result = view["results"][-1]
    assert result["hardware"] and result["controller"] == "custom" and result["law"] == law
    assert result["law_agreement"]["ctp_wholebody"] <= 1e-12  # the robots ran the kernel's law
    trace = client.app.state.store.trace(result["run_id"])  # type: ignore[attr-defined]
    for i, axis in enumerate(trace.axes):
        if axis in ("waist", "shoulder", "elbow"):  # moved toward the target, at least half of the way (CTP on the
            start, end = trace.position[0, i], trace.position[-1, i]  # robots overshoots the shoulder from 0, as the
            asked = TARGETS[axis] - start  # built-in's does: tests/sim/plants/test_one_control_law.py compares them)
            assert (end - start) / asked > 0.5, (axis, start, end)
    client.delete(f"/sessions/{sid}/hardware", headers=h)


@pytest.mark.realtime  # the e-stop's timing in wall-clock time; in clock time below
def test_estop_stops_the_run_at_once_and_reset_recovers(client: TestClient, robots_free: LabRobots) -> None:
    sid, h = new_session(client)
    take(client, sid, h)
    assert client.put(f"/sessions/{sid}/scenario", headers=h, json=short_run("pd", duration=4.0)).status_code == 200
    client.post(f"/sessions/{sid}/run", headers=h)
    time.sleep(0.8)
    assert client.post("/hardware/estop").status_code == 401  # anonymous
    t_call = time.monotonic()
    r = client.post(f"/sessions/{sid}/hardware/estop", headers=h)
    t_back = time.monotonic()
    assert r.status_code == 200
    view = r.json()
    assert view["status"] == "estopped" and "EMERGENCY STOP" in view["message"]
    emu = robots_free.emulators
    estops = [t for t, n, _ in emu.received("base") if n == Command.ESTOP and t >= t_call]
    assert estops and estops[0] <= t_back
    frozen = {r[1] for t, r in emu.received("arm") if t_call <= t <= t_back and r[:1] == b"C" and r[2] == MotorFlag.FREEZE}
    assert frozen == {1, 2, 3}
    result = view["results"][-1]
    assert result["status"] == "estopped" and result["fault"]["kind"] == "estop"
    assert client.get(f"/runs/{result['run_id']}").json()["status"] == "estopped"
    assert client.post(f"/sessions/{sid}/run", headers=h).status_code == 409
    assert client.post(f"/sessions/{sid}/reset", headers=h).json()["status"] == "ready"
    assert client.put(f"/sessions/{sid}/scenario", headers=h, json=short_run("pd", duration=1.0)).status_code == 200
    client.post(f"/sessions/{sid}/run", headers=h)
    assert wait_status(client, sid, h, ("finished", "faulted", "stopped", "estopped"))["status"] == "finished"
    client.delete(f"/sessions/{sid}/hardware", headers=h)


@pytest.mark.realtime  # the fault's time in wall-clock time; in clock time below
def test_a_serial_fault_marks_the_session_faulted_and_keeps_its_trace(client: TestClient,
                                                                    robots_free: LabRobots) -> None:
    sid, h = new_session(client)
    take(client, sid, h)
    assert client.put(f"/sessions/{sid}/scenario", headers=h, json=short_run("ctp_decoupled", duration=6.0)).status_code == 200
    client.post(f"/sessions/{sid}/run", headers=h)
    time.sleep(1.0)
    robots_free.emulators.drop_link("arm")
    view = wait_status(client, sid, h, ("faulted", "finished", "stopped", "estopped"), timeout=10.0)
    assert view["status"] == "faulted" and "link_lost" in view["message"]
    result = view["results"][-1]
    assert result["fault"]["kind"] == "link_lost" and result["run_id"]
    csv = client.get(f"/runs/{result['run_id']}/csv").text.strip().splitlines()
    assert 5 < len(csv) - 1 < 3.0 * 25
    t_last = float(csv[-1].split(",")[0])
    assert 0.5 < t_last < 3.0  # the trace up to the fault (cut at ~1 s, 1 s link timeout), not the 6 s run
    assert client.get(f"/runs/{result['run_id']}").json()["status"] == "faulted"
    robots_free.emulators.restore_link("arm")
    view = client.post(f"/sessions/{sid}/reset", headers=h).json()
    assert view["status"] == "ready" and "Katana" in view["message"]  # reconnected
    assert client.put(f"/sessions/{sid}/scenario", headers=h, json=short_run("pd", duration=1.0)).status_code == 200
    client.post(f"/sessions/{sid}/run", headers=h)
    assert wait_status(client, sid, h, ("finished", "faulted", "stopped", "estopped"))["status"] == "finished"
    client.delete(f"/sessions/{sid}/hardware", headers=h)


def test_closing_a_session_frees_the_robots_and_the_instructor_routes(client: TestClient,
                                                                      robots_free: LabRobots) -> None:
    sid, h = new_session(client)
    take(client, sid, h)
    assert client.delete(f"/sessions/{sid}", headers=h).status_code == 200
    status = client.get("/hardware").json()
    assert status["holder"] is None and status["session"] is None
    # the instructor, without a session
    assert client.post("/hardware/claim", headers=INSTRUCTOR).json()["holder"] == "instructor"
    other, ho = new_session(client)
    assert client.post(f"/sessions/{other}/hardware", headers=ho).status_code == 409
    r = client.post("/hardware/run", headers=INSTRUCTOR, json=short_run("pd", duration=1.0))
    assert r.status_code == 200 and r.json()["status"] == "running"
    deadline = time.monotonic() + 10.0
    while client.get("/hardware").json()["status"] == "running":
        assert time.monotonic() < deadline
        time.sleep(0.05)
    status = client.get("/hardware").json()
    assert status["status"] == "finished"
    # the run's figures are there (their match with the ideal-servo loop depends on the late periods of a
    # run in wall-clock time: checked in clock time by test_a_pd_run_on_the_robots_has_the_itae_of_the_ideal_servo_loop
    # and in real time by make test-realtime)
    trace = robots_free.backend.trace()  # type: ignore[union-attr]
    assert set(status["metrics"]) == set(trace.axes) and status["metrics"]["waist"]["itae"] > 0.0
    assert np.isfinite(status["loop"]["rate_hz"])
    assert client.post("/hardware/release", headers=INSTRUCTOR).json()["holder"] is None


# ----- the console's robot controls -------------------------------------------------------------------
def test_a_console_tab_takes_runs_estops_and_releases_the_robots(client: TestClient, robots_free: LabRobots) -> None:
    state_ = client.app.state  # type: ignore[attr-defined]
    server, console = state_.viser, state_.console
    tab = FakeBrowser(server.get_port())
    try:
        cid = max(wait_for(server.get_clients, what="client"))
        tab_state = wait_for(lambda: console.client_state(cid), what="the tab's session")
        controls = wait_for(lambda: state_.hardware_console.controls(cid), what="the robot controls")
        gui = tab_state.gui
        sid = tab_state.session.id
        assert controls.release_button.disabled and not controls.take_button.disabled
        controls.take_button.value = True  # a click
        session = tab_state.session
        assert isinstance(session, RobotSession) and state_.manager.get(sid) is session and gui.session is session
        assert gui.gain_numbers["waist"]["kp"].value == 3.0 and "1/s" in controls.units_md.content
        assert controls.take_button.disabled and not controls.release_button.disabled
        gui.gain_numbers["waist"]["kp"].value = 1000.0  # the robots' loop cannot hold it
        assert session.scenario.controller.gains["waist"].kp == 3.0 and "unstable" in gui.message_md.content
        gui.speed.value = "2x"
        assert session.speed == 1.0 and "real time" in gui.message_md.content
        h = {"X-Session-Secret": session.secret}  # the same session over REST
        assert client.put(f"/sessions/{sid}/scenario", headers=h, json=short_run("pd", duration=1.2)).status_code == 200
        gui.run_buttons.value = "Run"
        # the click started a run: running, or (a stalled test thread) already over; then its end
        wait_for(lambda: session.status in ("running", "finished"), 10.0, "the run to start")
        wait_for(lambda: session.status == "finished", 30.0, "the run's end")
        wait_for(lambda: gui.results_count == 1, 5.0, "the results table")
        assert "run finished on the robots" in session.message
        window = gui.session.plot_window()
        assert window.shape[1] == 1 + 4 * 5 and window.shape[0] > 10 and np.all(np.diff(window[:, 0]) > 0)
        gui.run_buttons.value = "Reset"
        assert client.put(f"/sessions/{sid}/scenario", headers=h, json=short_run("pd", duration=4.0)).status_code == 200
        gui.run_buttons.value = "Run"
        wait_for(lambda: session.status == "running" and session.snapshot()["t"] > 0.2, 30.0, "the 4 s run under way")
        controls.estop_button.value = True
        wait_for(lambda: session.status == "estopped", 10.0, "the e-stopped state")
        assert "EMERGENCY STOP" in gui.message_md.content
        gui.run_buttons.value = "Reset"
        wait_for(lambda: session.status == "ready", 30.0, "the reset")
        controls.release_button.value = True
        assert isinstance(tab_state.session, LiveSession) and state_.manager.get(sid) is tab_state.session
        assert gui.gain_numbers["waist"]["kp"].value == 100.0  # the simulator's gains again
        assert [r["status"] for r in tab_state.session.results] == ["finished", "estopped"]
        assert tab_state.errors == 0  # every frame of the scene and plots published
        assert client.get("/hardware").json()["holder"] is None
    finally:
        tab.close()


# ----- the same session stack in simulated time: the limits checked exactly -----------------------------
@pytest.fixture
def sim_lab(tmp_path: Path) -> Iterator[tuple[Any, Any, Any, Any]]:
    """(clock, robots, hub, manager): LabRobots on ``sim://`` links to in-process emulators, one SimClock."""
    from app.lab.robot_session import RobotAccess
    from app.lab.session_manager import SessionManager
    from app.lab.store import RunStore
    from robot.hardware.clock import SimClock
    from robot.hardware.motion_sim import EmulatedRobots

    clock = SimClock(limit=600.0, stall_timeout=60.0)
    robots = EmulatedRobots(arm=(0.0, 1.0, -1.5), transport="sim", clock=clock).start()
    service = LabRobots(f"{robots.arm_url},{robots.base_url}")  # the robots' own limits and timeouts
    service.start()
    manager = SessionManager(RunStore(tmp_path / "runs.db"))  # no tick thread: the test ticks in clock time
    hub = RobotAccess(service, manager)
    try:
        yield clock, robots, hub, manager
    finally:
        service.close()
        robots.stop()
        clock.detach()


def _run_on_robots(clock: Any, hub: Any, manager: Any, duration: float) -> Any:
    live = manager.create()
    hw = hub.take(live.id)
    hw.load(Scenario.model_validate(short_run("pd", duration)))
    hw.run()
    clock.sleep(1.0)
    hw.tick(0.0)
    assert hw.status == "running" and hw.snapshot()["t"] > 0.9
    return hw


def test_session_estop_acts_within_one_period_in_clock_time(sim_lab: tuple[Any, Any, Any, Any]) -> None:
    clock, robots, hub, manager = sim_lab
    hw = _run_on_robots(clock, hub, manager, 4.0)
    t_call = clock.now()
    hw.estop()
    assert hw.status == "estopped"
    estops = [t for t, c in list(robots.base.commands) if c.number == Command.ESTOP and t >= t_call]
    freezes = {r[1]: t for t, r in list(robots.arm.requests) if t >= t_call and r[:1] == b"C" and r[2] == MotorFlag.FREEZE}
    assert estops and estops[0] - t_call < 0.04
    assert set(freezes) == {1, 2, 3} and max(freezes.values()) - t_call < 0.04
    result = hw.results[-1]
    assert result["status"] == "estopped" and result["run_id"] and len(hw.current_trace().t) >= 24


def test_session_faults_within_200_ms_of_a_cut_link_and_keeps_its_trace(sim_lab: tuple[Any, Any, Any, Any]) -> None:
    clock, robots, hub, manager = sim_lab
    hw = _run_on_robots(clock, hub, manager, 4.0)
    backend = hub.service.backend
    t_cut = clock.now()
    robots.arm.drop_link()
    while hw.status == "running":  # the manager's tick, every 10 ms
        clock.sleep(0.01)
        hw.tick(0.01)
    assert hw.status == "faulted" and clock.now() - t_cut <= 0.2 + 0.01
    assert backend.fault.kind == "link_lost" and backend.fault.at - t_cut < 0.2
    stops = [t for t, c in list(robots.base.commands) if c.number == Command.STOP and t >= t_cut]
    assert stops and stops[0] - t_cut < 0.2
    result = hw.results[-1]
    assert result["status"] == "faulted" and result["fault"]["kind"] == "link_lost"
    stored = manager.store.trace(result["run_id"])
    assert stored.status == "faulted" and 0.9 < stored.t[-1] < 1.3  # up to the cut at 1 s, not the 4 s run
    assert "link_lost" in hw.snapshot()["message"]


def test_a_slow_action_on_the_robots_does_not_block_the_api(client: TestClient, robots_free: LabRobots,
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """Actions on the robots may wait on them (a reconnect, a loop stopping): they run in a worker thread."""
    from app.lab.robot_session import RobotSession

    sid, headers = new_session(client)
    take(client, sid, headers)
    real_reset = RobotSession.reset

    in_reset, release = threading.Event(), threading.Event()

    def slow_reset(self: RobotSession) -> None:
        in_reset.set()
        release.wait(20.0)  # as a reconnect of the robots would
        real_reset(self)

    monkeypatch.setattr(RobotSession, "reset", slow_reset)
    answers: list[Any] = []
    resetting = threading.Thread(target=lambda: answers.append(client.post(f"/sessions/{sid}/reset", headers=headers)))
    resetting.start()
    assert in_reset.wait(10.0)
    assert client.get("/health").status_code == 200
    answered_during_reset = not answers  # the reset waits for release, set only now
    release.set()
    resetting.join(20.0)
    assert answered_during_reset, "/health waited behind a reset on the robots"
    assert answers and answers[0].status_code == 200, answers
    assert client.delete(f"/sessions/{sid}/hardware", headers=headers).status_code == 200


def test_a_pd_run_on_the_robots_has_the_itae_of_the_ideal_servo_loop(sim_lab: tuple[Any, Any, Any, Any]) -> None:
    """Small moves (no servo limit reached): the ITAE per axis within 10 % of the ideal-servo loop's
    (the Katana's position servo and the Pioneer's acceleration add a little lag: 2-7 % measured)."""
    clock, robots, hub, manager = sim_lab
    robots.place((0.0, 0.0, 0.0))
    hw = hub.take(manager.create().id)
    hw.load(Scenario.model_validate(short_run("pd", 3.0)))
    hw.run()
    while hw.status == "running":
        clock.sleep(0.01)
        hw.tick(0.01)
    assert hw.status == "finished", hw.snapshot()["message"]
    result = hw.results[-1]
    start = manager.store.trace(result["run_id"]).position[0]
    for i, axis in enumerate(result["metrics"]):
        expected = expected_pd_itae(axis, 3.0, float(start[i]))
        assert result["metrics"][axis]["itae"] == pytest.approx(expected, rel=0.1), axis
