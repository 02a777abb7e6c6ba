"""Guided labs: the thesis as steps a student works through, each with a check on the run's result.

A :class:`Lab` is data (YAML, validated here): steps with the text a student reads, what the step
sets up (a validation test to load, or a controller, gains, references and sensor to apply), what
the student changes, and a :class:`StepCheck` on the result of the student's latest finished run
with its tolerance. The shipped labs are ``experiments/labs/*.yaml``; instructors add or replace
labs over REST, kept in the run store's SQLite file (table ``labs``) next to the finished steps
(table ``lab_steps``: session, lab, step, run id). Checking compares numbers the run already
reports (its metrics, a check's verdict): nothing here computes physics.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from experiments.store_errors import store_error
from sim.axes import AXES
from sim.scenario import Gains, ReferenceSpec, SensorSpec

LAB_DIR = Path(__file__).resolve().parents[2] / "experiments" / "labs"
Name = Annotated[str, Field(pattern=r"^[a-z0-9][a-z0-9_-]{0,63}$", description="lower-case letters, digits, - and _")]
METRICS = ("itae", "iae", "ise", "settling_time", "overshoot_percent")
ControllerKind = Literal["none", "pd", "ctp_decoupled", "ctp_wholebody"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class StepSetup(_Strict):
    """What a step applies to the student's session before they start (every part optional)."""

    test: str | None = Field(default=None, description="a validation test to load and run (its own scenario)")
    controller: ControllerKind | None = None
    gains: dict[str, Gains] = Field(default_factory=dict)
    reference: dict[str, ReferenceSpec] = Field(default_factory=dict)
    sensor: SensorSpec | None = None
    robot_torque_limits: bool | None = Field(
        default=None, description="saturate every actuator at the robot's own peak torque (params file) or not")
    model_scale: float | None = Field(default=None, gt=0.0, le=10.0, allow_inf_nan=False,
                                      description="the CTP model's inertial and friction numbers times this (1: exact)")

    @model_validator(mode="after")
    def _known(self) -> StepSetup:
        from experiments.validation import ALL_TESTS

        if self.test is not None and self.test not in {t.name for t in ALL_TESTS}:
            raise ValueError(f"test: no validation test '{self.test}'")
        axes = AXES["mobile_manipulator"]
        for field, names in (("gains", self.gains), ("reference", self.reference)):
            unknown = [a for a in names if a not in axes]
            if unknown:
                raise ValueError(f"{field}: unknown axis '{unknown[0]}'; choose from {', '.join(axes)}")
        return self


class StepCheck(_Strict):
    """What the latest finished run must show. ``check_passed``: the validation test loaded passed;
    ``metric``: the axis's metric within [at_least - tolerance, at_most + tolerance]; ``finished``: a run
    ran to its end (with ``controller``, under that controller)."""

    kind: Literal["check_passed", "metric", "finished"]
    axis: str | None = None
    metric: Literal["itae", "iae", "ise", "settling_time", "overshoot_percent"] | None = None
    at_most: float | None = Field(default=None, allow_inf_nan=False)
    at_least: float | None = Field(default=None, allow_inf_nan=False)
    tolerance: float = Field(default=0.0, ge=0.0, allow_inf_nan=False)
    controller: ControllerKind | None = None

    @model_validator(mode="after")
    def _complete(self) -> StepCheck:
        if self.kind == "metric":
            if self.axis not in AXES["mobile_manipulator"]:
                raise ValueError(f"axis: a metric check needs an axis of the robot, got {self.axis!r}")
            if self.metric is None:
                raise ValueError(f"metric: a metric check names one of {', '.join(METRICS)}")
            if self.at_most is None and self.at_least is None:
                raise ValueError("at_most: a metric check needs at_most or at_least")
        return self


class LabStep(_Strict):
    title: str = Field(min_length=1, max_length=120)
    text: str = Field(min_length=1, max_length=4000, description="what the student reads (markdown)")
    setup: StepSetup = Field(default_factory=StepSetup)
    change: str = Field(default="", max_length=1000, description="what the student changes before running")
    check: StepCheck


class Lab(_Strict):
    name: Name
    title: str = Field(min_length=1, max_length=120)
    summary: str = Field(default="", max_length=2000)
    steps: list[LabStep] = Field(min_length=1, max_length=50)


class LabError(ValueError):
    """A lab that does not validate; the message names the field (``steps.2.check.axis: ...``)."""


def describe(exc: ValidationError) -> str:
    """``field.path: message; ...`` of a pydantic error."""
    parts = []
    for e in exc.errors():
        where = ".".join(str(p) for p in e["loc"]) or "lab"
        parts.append(f"{where}: {str(e['msg']).removeprefix('Value error, ')}")
    return "; ".join(parts)


def parse_lab(data: Any) -> Lab:
    """A validated Lab from a mapping (or YAML text), or :class:`LabError` naming the field."""
    if isinstance(data, str):
        try:
            data = yaml.safe_load(data)
        except yaml.YAMLError as exc:
            raise LabError(f"lab: not valid YAML ({exc.__class__.__name__})") from None
    try:
        return Lab.model_validate(data)
    except ValidationError as exc:
        raise LabError(describe(exc)) from None


def shipped_labs(folder: Path = LAB_DIR) -> dict[str, Lab]:
    """The labs in ``folder`` (``*.yaml``), by name; a bad file raises LabError naming it and the field."""
    out: dict[str, Lab] = {}
    for path in sorted(folder.glob("*.yaml")):
        try:
            lab = parse_lab(path.read_text())
        except LabError as exc:
            raise LabError(f"{path.name}: {exc}") from None
        out[lab.name] = lab
    return out


def evaluate(check: StepCheck, result: dict[str, Any] | None) -> tuple[bool, str]:
    """(passed, why) of a step's check on one run's result (a session's ``results`` entry)."""
    if result is None:
        return False, "no finished run yet: run the step first"
    if result.get("status") != "finished":
        return False, f"the latest run {result.get('status')}: run it to its end"
    if check.controller is not None and result.get("controller") != check.controller:
        return False, f"the latest run used {result.get('controller')}, this step asks for {check.controller}"
    if check.kind == "finished":
        return True, "the run finished"
    if check.kind == "check_passed":
        test = result.get("test")
        if not test:
            return False, "the latest run was not a validation check: load the step's check"
        return bool(test["passed"]), "the check passed" if test["passed"] else "the check failed: see Results"
    metrics = result.get("metrics", {}).get(check.axis or "")
    value = None if metrics is None else metrics.get(check.metric or "")
    if value is None:
        return False, f"{check.axis} {check.metric}: not available for the latest run (never settled?)"
    v = float(value)
    if check.at_most is not None and v > check.at_most + check.tolerance:
        return False, f"{check.axis} {check.metric} = {v:.4g}, needs at most {check.at_most:g} (± {check.tolerance:g})"
    if check.at_least is not None and v < check.at_least - check.tolerance:
        return False, f"{check.axis} {check.metric} = {v:.4g}, needs at least {check.at_least:g} (± {check.tolerance:g})"
    return True, f"{check.axis} {check.metric} = {v:.4g}: within the target"


class LabBook:
    """Labs (shipped, then instructors' edits, which replace a shipped lab of the same name) and the
    finished steps, in the run store's SQLite file (``None``: in memory only)."""

    SCHEMA = """
    CREATE TABLE IF NOT EXISTS labs (name TEXT PRIMARY KEY, body TEXT NOT NULL, updated REAL NOT NULL);
    CREATE TABLE IF NOT EXISTS lab_steps (session_id TEXT NOT NULL, lab TEXT NOT NULL, step INTEGER NOT NULL,
        run_id TEXT, created REAL NOT NULL, detail TEXT NOT NULL);
    CREATE TABLE IF NOT EXISTS class_state (key TEXT PRIMARY KEY, value TEXT NOT NULL);
    """

    def __init__(self, path: Path | str | None, folder: Path = LAB_DIR) -> None:
        self.path = None if path is None else str(path)
        self._lock = threading.Lock()
        self._shipped = shipped_labs(folder)
        self._edited: dict[str, Lab] = {}
        self._steps: list[dict[str, Any]] = []
        self._class: dict[str, Any] = {"frozen": False, "lab": None, "lab_push": 0}
        if self.path is not None:
            try:
                with self._db() as db:
                    db.executescript(self.SCHEMA)
                    self._class = _class_from_rows(db.execute("SELECT key, value FROM class_state").fetchall())
            except sqlite3.Error as exc:
                raise store_error(exc, "cannot open the lab book", self.path) from exc

    @contextmanager
    def _db(self) -> Iterator[sqlite3.Connection]:
        """A connection to the store's file for one transaction (committed on success), then closed."""
        assert self.path is not None
        db = sqlite3.connect(self.path, timeout=5.0)
        try:
            with db:
                yield db
        finally:
            db.close()

    def labs(self) -> dict[str, Lab]:
        """Every lab by name (an instructor's version replaces a shipped one)."""
        out = dict(self._shipped)
        if self.path is None:
            out.update(self._edited)
            return out
        with self._db() as db:
            for name, body in db.execute("SELECT name, body FROM labs ORDER BY name"):
                out[name] = Lab.model_validate_json(body)
        return out

    def get(self, name: str) -> Lab | None:
        return self.labs().get(name)

    def put(self, lab: Lab) -> bool:
        """Add or replace an instructor's lab; True if it replaced one."""
        existed = lab.name in self.labs()
        if self.path is None:
            self._edited[lab.name] = lab
        else:
            with self._lock, self._db() as db:
                db.execute("INSERT OR REPLACE INTO labs VALUES (?, ?, ?)", (lab.name, lab.model_dump_json(), time.time()))
        return existed

    def record_step(self, session_id: str, lab: str, step: int, run_id: str | None, detail: str) -> None:
        """A step the session finished (its check passed on run ``run_id``)."""
        row = {"session_id": session_id, "lab": lab, "step": int(step), "run_id": run_id, "created": time.time(),
               "detail": detail}
        if self.path is None:
            self._steps.append(row)
            return
        with self._lock, self._db() as db:
            db.execute("INSERT INTO lab_steps VALUES (?, ?, ?, ?, ?, ?)",
                       (session_id, lab, int(step), run_id, row["created"], json.dumps({"detail": detail})))

    def class_state(self) -> dict[str, Any]:
        """See :func:`class_state`."""
        return class_state(self)

    @property
    def frozen(self) -> bool:
        """Whether the instructor has frozen the class (kept in memory: read on every request that changes a
        session; this process alone writes it)."""
        return bool(self._class["frozen"])

    def finished_steps(self, session_id: str | None = None) -> list[dict[str, Any]]:
        """Finished steps, oldest first (one session's when given)."""
        if self.path is None:
            return [r for r in self._steps if session_id is None or r["session_id"] == session_id]
        sql = "SELECT session_id, lab, step, run_id, created, detail FROM lab_steps"
        args: tuple[Any, ...] = ()
        if session_id is not None:
            sql, args = sql + " WHERE session_id = ?", (session_id,)
        with self._db() as db:
            rows = db.execute(sql + " ORDER BY created", args).fetchall()
        return [{"session_id": r[0], "lab": r[1], "step": r[2], "run_id": r[3], "created": r[4],
                 "detail": json.loads(r[5])["detail"]} for r in rows]


def apply_setup(session: Any, setup: StepSetup) -> None:
    """Put a step's setup on a session through its ordinary actions (works over the console's pipe too)."""
    if setup.test is not None:
        session.start_test(setup.test)
        return
    if session.test_name is not None:
        session.reset()  # unload a check first: the student's own setup comes back, then the step's goes on it
    if setup.controller is not None:
        session.set_controller(setup.controller)
    axes = tuple(session.axes)
    gains = {a: g for a, g in setup.gains.items() if a in axes}
    if gains:
        session.set_gains(gains)
    for axis, spec in setup.reference.items():
        if axis in axes:
            session.set_reference(axis, spec)
    if setup.sensor is not None:
        session.set_sensor(setup.sensor)
    changes = {k: v for k, v in (("robot_torque_limits", setup.robot_torque_limits),
                                 ("model_scale", setup.model_scale)) if v is not None}
    if changes:
        sc = session.scenario
        session.load(sc.model_copy(update={"controller": sc.controller.model_copy(update=changes)}))


def _class_from_rows(rows: list[tuple[str, str]]) -> dict[str, Any]:
    state: dict[str, Any] = {"frozen": False, "lab": None, "lab_push": 0}
    state.update({k: json.loads(v) for k, v in rows})
    return state


def class_state(book: LabBook) -> dict[str, Any]:
    """The instructor's settings for the whole class: ``frozen`` (controls locked), the ``lab`` pushed last
    and ``lab_push`` (a counter: each push opens the lab again in every tab)."""
    if book.path is None:
        return dict(book._class)
    with book._db() as db:
        return _class_from_rows(db.execute("SELECT key, value FROM class_state").fetchall())


def set_class_state(book: LabBook, **changes: Any) -> dict[str, Any]:
    """Change the class settings (``frozen``, ``lab``; pushing a lab bumps ``lab_push``)."""
    with book._lock:
        state = class_state(book)
        if "lab" in changes:
            changes["lab_push"] = int(state["lab_push"]) + 1
        state.update(changes)
        if book.path is not None:  # written first: a write that fails (full disk) changes nothing
            with book._db() as db:
                db.executemany("INSERT OR REPLACE INTO class_state VALUES (?, ?)",
                               [(k, json.dumps(v)) for k, v in state.items()])
        book._class = state
    return state
