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
from pydantic import ConfigDict, Field, ValidationError, model_validator

from experiments.store_errors import store_error
from robot.model.axes import AXES
from sim.scenario import MAX_LAW_TEXT, Gains, ReferenceSpec, SensorSpec
from sim.strict_numbers import StrictNumbers

LAB_DIR = Path(__file__).resolve().parents[2] / "experiments" / "labs"
Name = Annotated[str, Field(pattern=r"^[a-z0-9][a-z0-9_-]{0,63}$", description="lower-case letters, digits, - and _")]
METRICS = ("itae", "iae", "ise", "settling_time", "overshoot_percent")
ControllerKind = Literal["none", "pd", "ctp_decoupled", "ctp_wholebody", "custom"]


class _Strict(StrictNumbers):
    model_config = ConfigDict(extra="forbid")


def _setup_schema(schema: dict[str, Any]) -> None:
    """The schema states the checks of :meth:`StepSetup._known`: a known test, a law exactly with 'custom'."""
    from experiments.validation import ALL_TESTS  # when the schema is made: the module is not light

    schema["properties"]["test"] = {"anyOf": [{"enum": [t.name for t in ALL_TESTS]}, {"type": "null"}], "default": None}
    axes = {"enum": list(AXES["mobile_manipulator"])}
    schema["properties"]["gains"]["propertyNames"] = axes
    schema["properties"]["reference"]["propertyNames"] = axes
    schema.setdefault("allOf", []).append({
        "if": {"required": ["controller"], "properties": {"controller": {"const": "custom"}}},
        "then": {"required": ["law"], "properties": {"law": {"type": "string"}}},
        "else": {"properties": {"law": {"type": "null"}}}})
    schema["allOf"].append({  # a manoeuvre sets the references itself
        "if": {"required": ["manoeuvre"], "properties": {"manoeuvre": {"type": "string"}}},
        "then": {"properties": {"test": {"type": "null"}, "reference": {"maxProperties": 0}}}})


def _check_schema(schema: dict[str, Any]) -> None:
    """The schema states :meth:`StepCheck._complete`: a metric check names an axis, a metric and a bound."""
    schema.setdefault("allOf", []).append({
        "if": {"required": ["kind"], "properties": {"kind": {"const": "metric"}}},
        "then": {"required": ["axis", "metric"],
                 "properties": {"axis": {"enum": list(AXES["mobile_manipulator"])}, "metric": {"type": "string"}},
                 "anyOf": [{"required": ["at_most"], "properties": {"at_most": {"type": "number"}}},
                           {"required": ["at_least"], "properties": {"at_least": {"type": "number"}}}]}})
    metric_then = schema["allOf"][-1]["then"]
    schema["allOf"] += [
        {"if": {"required": ["kind"], "properties": {"kind": {"const": "law_matches"}},  # and the metric, if named
                "anyOf": [{"required": ["axis"], "properties": {"axis": {"type": "string"}}},
                          {"required": ["metric"], "properties": {"metric": {"type": "string"}}}]},
         "then": metric_then},
        {"if": {"required": ["kind"], "properties": {"kind": {"const": "law_matches"}}},
         "then": {"required": ["matches"], "properties": {"matches": {"type": "string"}}}},
        {"if": {"required": ["kind"], "properties": {"kind": {"const": "beats"}}},
         "then": {"required": ["than"], "properties": {"than": {"type": "string"}}}}]


def _step_schema(schema: dict[str, Any]) -> None:
    """The schema states :meth:`LabStep._beats_on_a_manoeuvre`: a beats check names the step's manoeuvre."""
    schema.setdefault("allOf", []).append({
        "if": {"required": ["check"], "properties": {"check": {"required": ["kind"], "properties": {"kind": {"const": "beats"}}}}},
        "then": {"required": ["setup"],
                 "properties": {"setup": {"required": ["manoeuvre"], "properties": {"manoeuvre": {"type": "string"}}}}}})


class StepSetup(_Strict):
    """What a step applies to the student's session before they start (every part optional)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra=_setup_schema)

    test: str | None = Field(default=None, description="a validation test to load and run (its own scenario)")
    controller: ControllerKind | None = None
    law: str | None = Field(default=None, max_length=MAX_LAW_TEXT,
                            description="controller 'custom': the law the step starts from (docs/custom_law.md)")
    gains: dict[str, Gains] = Field(default_factory=dict)
    reference: dict[str, ReferenceSpec] = Field(default_factory=dict)
    sensor: SensorSpec | None = None
    robot_torque_limits: bool | None = Field(
        default=None, description="saturate every actuator at the robot's own peak torque (params file) or not")
    model_scale: float | None = Field(default=None, gt=0.0, le=10.0, allow_inf_nan=False,
                                      description="the CTP model's inertial and friction numbers times this (1: exact)")
    manoeuvre: str | None = Field(default=None, pattern=r"^[a-z0-9_]{1,64}$",
                                  description="a coupling manoeuvre (experiments/coupling_manoeuvres.py) loaded as the "
                                              "coupling study runs it: references, pose, payload, limits, 1 kHz")

    @model_validator(mode="after")
    def _known(self) -> StepSetup:
        from experiments.validation import ALL_TESTS

        if self.test is not None and self.test not in {t.name for t in ALL_TESTS}:
            raise ValueError(f"test: no validation test '{self.test}'")
        if (self.controller == "custom") != (self.law is not None):
            raise ValueError("law: give a law exactly when the controller is 'custom'")
        if self.law is not None:  # checked (never compiled) here: a lab's law is refused when it is written
            from sim.custom_law.language import LawError, check_law

            for model, names in AXES.items():  # a step's law is put on a session of any model
                try:
                    check_law(self.law, len(names))
                except LawError as exc:
                    raise ValueError(f"law: for model '{model}': {exc}") from None
        if self.manoeuvre is not None and (self.test is not None or self.reference):
            raise ValueError("manoeuvre: a manoeuvre sets the references itself (no test, no reference with it)")
        axes = AXES["mobile_manipulator"]
        for field, names in (("gains", self.gains), ("reference", self.reference)):
            unknown = [a for a in names if a not in axes]
            if unknown:
                raise ValueError(f"{field}: unknown axis '{unknown[0]}'; choose from {', '.join(axes)}")
        return self


BuiltIn = Literal["pd", "ctp_decoupled", "ctp_wholebody"]


class StepCheck(_Strict):
    """What the latest finished run must show. ``check_passed``: the validation test loaded passed;
    ``metric``: the axis's metric within [at_least - tolerance, at_most + tolerance]; ``finished``: a run
    ran to its end (with ``controller``, under that controller); ``law_matches``: the run's custom law
    commands the built-in ``matches``'s torques on the run's states within ``within`` (relative,
    :mod:`sim.custom_law.agreement`), and the metric too when an axis and a metric are given; ``beats``: the
    run's ITAE summed over the axes is below ``1 - margin`` times the built-in ``than``'s on the step's
    manoeuvre (:func:`experiments.law_manoeuvre.pd_baseline`)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra=_check_schema)

    kind: Literal["check_passed", "metric", "finished", "law_matches", "beats"]
    axis: str | None = None
    metric: Literal["itae", "iae", "ise", "settling_time", "overshoot_percent"] | None = None
    at_most: float | None = Field(default=None, allow_inf_nan=False)
    at_least: float | None = Field(default=None, allow_inf_nan=False)
    tolerance: float = Field(default=0.0, ge=0.0, allow_inf_nan=False)
    controller: ControllerKind | None = None
    matches: BuiltIn | None = None
    within: float = Field(default=1e-9, gt=0.0, le=1.0, allow_inf_nan=False)
    than: Literal["pd"] | None = None
    margin: float = Field(default=0.01, ge=0.0, lt=1.0, allow_inf_nan=False)

    @model_validator(mode="after")
    def _complete(self) -> StepCheck:
        if self.kind == "metric" or (self.kind == "law_matches" and (self.axis or self.metric)):
            if self.axis not in AXES["mobile_manipulator"]:
                raise ValueError(f"axis: a metric check needs an axis of the robot, got {self.axis!r}")
            if self.metric is None:
                raise ValueError(f"metric: a metric check names one of {', '.join(METRICS)}")
            if self.at_most is None and self.at_least is None:
                raise ValueError("at_most: a metric check needs at_most or at_least")
        if self.kind == "law_matches" and self.matches is None:
            raise ValueError("matches: a law_matches check names the built-in law (pd, ctp_decoupled, ctp_wholebody)")
        if self.kind == "beats" and self.than is None:
            raise ValueError("than: a beats check names the built-in law to beat (pd)")
        return self


class LabStep(_Strict):
    model_config = ConfigDict(extra="forbid", json_schema_extra=_step_schema)

    title: str = Field(min_length=1, max_length=120)
    text: str = Field(min_length=1, max_length=4000, description="what the student reads (markdown)")
    setup: StepSetup = Field(default_factory=StepSetup)
    change: str = Field(default="", max_length=1000, description="what the student changes before running")
    check: StepCheck

    @model_validator(mode="after")
    def _beats_on_a_manoeuvre(self) -> LabStep:
        if self.check.kind == "beats" and self.setup.manoeuvre is None:
            raise ValueError("setup.manoeuvre: a beats check compares runs of a manoeuvre; name one")
        return self


class Lab(_Strict):
    name: Name
    title: str = Field(min_length=1, max_length=120)
    summary: str = Field(default="", max_length=2000)
    steps: list[LabStep] = Field(min_length=1, max_length=50)


class LabBody(_Strict):
    """A lab file's content as the body of ``PUT /labs/{name}``: its name is the path's (``name`` may be left out)."""

    name: Name | None = None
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


def run_config(scenario: Any, test_name: str | None) -> dict[str, Any]:
    """What of a run's configuration a step's setup can set (kept with the run's result: ``setup``)."""
    c = scenario.controller
    return {"test": test_name, "controller": c.kind,
            "gains": {a: g.model_dump(mode="json") for a, g in c.gains.items()},
            "reference": {a: r.model_dump(mode="json") for a, r in scenario.reference.items()},
            "sensor": scenario.sensor.model_dump(mode="json"), "robot_torque_limits": bool(c.robot_torque_limits),
            "model_scale": float(c.model_scale), "params": dict(scenario.params),
            "initial": dict(scenario.initial.positions), "duration": float(scenario.timing.duration)}


def _sensor_words(spec: dict[str, Any]) -> str:
    return "ideal" if spec.get("kind") == "ideal" else f"encoder noise of {spec.get('noise_counts', 0):g} counts"


def setup_changes(setup: StepSetup, config: dict[str, Any]) -> list[str]:
    """What of ``setup`` a run did not have (``config``: its :func:`run_config`), one phrase each."""
    from experiments.validation import ALL_TESTS

    titles = {t.name: t.title for t in ALL_TESTS}
    if setup.test is not None:
        if config.get("test") != setup.test:
            ran = config.get("test")
            return [f"the run was {'the check ' + repr(titles.get(ran, ran)) if ran else 'not a check'}, "
                    f"this step runs the check {titles[setup.test]!r}"]
        return []
    out = []
    if config.get("test"):
        out.append(f"the run was the check {titles.get(config['test'], config['test'])!r} (Reset unloads it)")
    if setup.manoeuvre is not None:
        out += _manoeuvre_changes(setup.manoeuvre, config)
    if setup.controller is not None and config.get("controller") != setup.controller:
        out.append(f"controller is {config.get('controller')}, the step sets {setup.controller}")
    for axis, g in setup.gains.items():
        had = config.get("gains", {}).get(axis)
        if had is None or abs(float(had["kp"]) - g.kp) > 1e-9 * max(1.0, g.kp) \
                or abs(float(had["kd"]) - g.kd) > 1e-9 * max(1.0, g.kd):
            now = "none" if had is None else f"Kp {float(had['kp']):g}, Kd {float(had['kd']):g}"
            out.append(f"{axis} gains are {now}, the step sets Kp {g.kp:g}, Kd {g.kd:g}")
    for axis, spec in setup.reference.items():
        if config.get("reference", {}).get(axis) != spec.model_dump(mode="json"):
            out.append(f"{axis} reference changed from the step's {spec.kind} to {spec.target:g}")
    if setup.sensor is not None and config.get("sensor") != setup.sensor.model_dump(mode="json"):
        out.append(f"sensor is {_sensor_words(config.get('sensor', {}))}, the step sets "
                   f"{_sensor_words(setup.sensor.model_dump())}")
    if setup.robot_torque_limits is not None and config.get("robot_torque_limits") != setup.robot_torque_limits:
        out.append(f"the robot's torque limits are {'on' if config.get('robot_torque_limits') else 'off'}, the step "
                   f"turns them {'on' if setup.robot_torque_limits else 'off'}")
    if setup.model_scale is not None and abs(float(config.get("model_scale", 1.0)) - setup.model_scale) > 1e-12:
        out.append(f"model scale is {float(config.get('model_scale', 1.0)):g}, the step sets {setup.model_scale:g}")
    return out


def _manoeuvre_changes(name: str, config: dict[str, Any]) -> list[str]:
    """What of manoeuvre ``name``'s run (references, pose, payload, duration, limits) a run did not have."""
    from experiments.law_manoeuvre import manoeuvre_scenario

    sc = manoeuvre_scenario(name)
    want = {"reference": {a: r.model_dump(mode="json") for a, r in sc.reference.items()},
            "initial": dict(sc.initial.positions), "params": json.loads(json.dumps(sc.params)),
            "duration": float(sc.timing.duration), "robot_torque_limits": True}
    words = {"reference": "references", "initial": "initial pose", "params": "payload", "duration": "duration",
             "robot_torque_limits": "torque limits"}
    return [f"the {words[k]} differ from the manoeuvre {name!r}'s" for k, v in want.items() if config.get(k) != v]


def judge(lab: Lab, index: int, result: dict[str, Any] | None) -> tuple[bool, str]:
    """(passed, why) of step ``index`` (from 1) of ``lab`` on the latest run's result: only a run of that step
    counts (started after the step was loaded, ``lab_step``, with its setup still in force); then its check."""
    step = lab.steps[index - 1]
    todo = (f"run the check {_test_title(step.setup.test)!r} first: press \"Load this step\""
            if step.setup.test else f"press \"Load this step\", then {step.change or 'Run'}")
    if result is None:
        return False, f"no finished run of this step yet: {todo}"
    mark = result.get("lab_step") or {}
    if mark.get("lab") != lab.name or mark.get("step") != index:
        where = (f"it was step {mark['step']}'s" + ("" if mark.get("lab") == lab.name else f" of {mark.get('lab')}")
                 if mark else "it was not started from a lab step")
        return False, f"the latest run is not this step's ({where}): {todo}"
    changed = setup_changes(step.setup, result.get("setup") or {})
    if changed:
        return False, f"the step's setup changed ({'; '.join(changed)}): press \"Load this step\" again"
    return evaluate(step.check, result, step.setup)


def _test_title(name: str | None) -> str:
    from experiments.validation import ALL_TESTS

    return next((t.title for t in ALL_TESTS if t.name == name), str(name))


def check_lines(result: dict[str, Any] | None) -> list[str]:
    """A check's measured numbers against what it expects, one ``what value (expected ...) ✓`` each."""
    test = (result or {}).get("test") or {}
    parts = []
    for c in test.get("checks", []):
        bound = {"max": "at most", "min": "at least"}.get(c["kind"])
        want = f"{bound} {c['expected']:.6g}" if bound else f"{c['expected']:.6g} ± {c['tolerance']:.2g}"
        parts.append(f"{c['what']} {c['value']:.6g} ({want}) {'✓' if c['passed'] else '✗'}")
    return parts


def measured(result: dict[str, Any] | None) -> str:
    """:func:`check_lines` on one line."""
    return "; ".join(check_lines(result))


def evaluate(check: StepCheck, result: dict[str, Any] | None, setup: StepSetup | None = None) -> tuple[bool, str]:
    """(passed, why) of a step's check on one run's result (a session's ``results`` entry); ``setup``: the
    step's (a ``beats`` check reads its manoeuvre)."""
    if result is None:
        return False, "no finished run yet: run the step first"
    if result.get("status") == "diverged":
        at = result.get("t_fail")
        when = f" at t = {at:.3g} s" if isinstance(at, int | float) else ""
        return False, f"the latest run diverged{when}: the loop is unstable with this law or these gains; change them, Reset and run again"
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
        numbers = measured(result)
        return bool(test["passed"]), ("the check passed" if test["passed"] else "the check failed") + (
            f": {numbers}" if numbers else "")
    if check.kind == "law_matches":
        matched = _law_matches(check, result)
        if not matched[0] or check.metric is None:
            return matched
        passed, why = _metric(check, result)
        return passed, f"{matched[1]}; {why}"
    if check.kind == "beats":
        return _beats(check, result, setup)
    return _metric(check, result)


def _law_matches(check: StepCheck, result: dict[str, Any]) -> tuple[bool, str]:
    agreement = result.get("law_agreement") or {}
    gap = agreement.get(check.matches or "")
    if result.get("controller") != "custom" or check.matches not in agreement:
        return False, f"the latest run was not a custom law's: write the law and run it (it is compared with {check.matches})"
    if gap is None:
        return False, "the law's torque was not finite on the run's states: nothing to compare; it needs a finite torque"
    gap = float(gap)
    if not gap <= check.within:
        return False, (f"the law's torque is off {check.matches}'s by {gap:.3g} (relative) on the run's states; "
                       f"it needs to match within {check.within:g}")
    return True, f"the law's torque matches {check.matches}'s within {gap:.2g} on the run's states"


def _beats(check: StepCheck, result: dict[str, Any], setup: StepSetup | None) -> tuple[bool, str]:
    from experiments.law_manoeuvre import pd_baseline, total_itae

    if setup is None or setup.manoeuvre is None:
        return False, "this check compares runs of a manoeuvre, and the step names none"
    metrics = result.get("metrics") or {}
    if not metrics:
        return False, "the latest run has no ITAE"
    mine = total_itae(metrics)
    theirs = pd_baseline(setup.manoeuvre)["best"]
    bar = (1.0 - check.margin) * theirs
    if mine < bar:
        return True, f"ITAE over the axes {mine:.4g} beats {check.than}'s {theirs:.4g} (ratio {mine / theirs:.3g})"
    return False, (f"ITAE over the axes {mine:.4g}, {check.than}'s is {theirs:.4g} (ratio {mine / theirs:.3g}): "
                   f"needs below {bar:.4g}")


def _metric(check: StepCheck, result: dict[str, Any]) -> tuple[bool, str]:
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
    CREATE TABLE IF NOT EXISTS students (session_id TEXT PRIMARY KEY, name TEXT NOT NULL, updated REAL NOT NULL);
    """

    def __init__(self, path: Path | str | None, folder: Path = LAB_DIR) -> None:
        self.path = None if path is None else str(path)
        self._lock = threading.Lock()
        self._shipped = shipped_labs(folder)
        self._edited: dict[str, Lab] = {}
        self._steps: list[dict[str, Any]] = []
        self._class: dict[str, Any] = {"frozen": False, "lab": None, "lab_push": 0}
        self._names: dict[str, str] = {}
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

    def find(self, key: str) -> Lab | None:
        """A lab by its name, its title or the title's lead ("Lab 3"), case and spaces aside."""
        labs = self.labs()
        if key in labs:
            return labs[key]
        want = " ".join(key.split()).casefold()
        for lab in labs.values():
            if want in (lab.name.casefold(), " ".join(lab.title.split()).casefold(),
                        lab.title.split(" · ")[0].strip().casefold()):
                return lab
        return None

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

    def set_name(self, session_id: str, name: str) -> str:
        """A student's display name for a session (kept after the session closes); the cleaned name, or
        :class:`LabError` naming the field."""
        clean = student_name(name)
        if self.path is None:
            self._names[session_id] = clean
        else:
            with self._lock, self._db() as db:
                db.execute("INSERT OR REPLACE INTO students VALUES (?, ?, ?)", (session_id, clean, time.time()))
        return clean

    def names(self) -> dict[str, str]:
        """Every session's display name that was given, by session id."""
        if self.path is None:
            return dict(self._names)
        with self._db() as db:
            return dict(db.execute("SELECT session_id, name FROM students").fetchall())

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


MAX_NAME = 60


def student_name(name: Any) -> str:
    """A display name, spaces tidied: 1 to 60 printable characters, or :class:`LabError` naming the field."""
    if not isinstance(name, str):
        raise LabError("name: a display name is text")
    clean = " ".join(name.split())
    if not clean:
        raise LabError("name: type a name (1 to 60 characters)")
    if len(clean) > MAX_NAME or not clean.isprintable():
        raise LabError(f"name: at most {MAX_NAME} printable characters")
    return clean


def apply_setup(session: Any, setup: StepSetup, step: tuple[str, int] | None = None) -> None:
    """Put a step's setup on a session through its ordinary actions (works over the console's pipe too);
    ``step`` (lab name, step from 1) marks the session's runs from now on as that step's."""
    if step is not None:
        session.mark_lab_step(*step)
    if setup.test is not None:
        session.start_test(setup.test)
        return
    if session.test_name is not None:
        session.reset()  # unload a check first: the student's own setup comes back, then the step's goes on it
    if setup.manoeuvre is not None:
        from app.lab.protocol import SessionError
        from experiments.law_manoeuvre import manoeuvre_scenario

        try:
            scenario = manoeuvre_scenario(setup.manoeuvre, setup.controller or "pd", setup.law)
        except ValueError as exc:  # a lab naming a manoeuvre that does not exist: the step cannot load
            raise SessionError(str(exc)) from None
        session.load(scenario)
    if setup.controller is not None:
        session.set_controller(setup.controller, setup.law)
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
