"""The rules the server enforces that JSON Schema cannot state, declared in the OpenAPI schema.

Everything JSON Schema can say is in the schemas themselves (bounds, patterns, enums, and the ``if``/``then``
blocks of :mod:`sim.scenario_schema`). What is left relates numbers across fields (a window's ``t1 > t0``, a
sample cap that is a product of fields), needs a grammar (a custom law, a CSV log) or the robot's parameter
file (joint ranges, the params' own checks). Each such rule is a :class:`Rule`: it is written into the schema
it belongs to (a component, or one operation) as ``x-mmlab-rules`` entries ``{id, fields, rule}`` and in
that schema's description, so a client reads it; :meth:`Rule.holds` is the same rule as code, for a
generator of requests (``bench/schemathesis_hooks.py`` keeps only requests for which every declared rule
holds). A request that breaks one is answered 422 naming one of the rule's ``fields``
(``tests/app/test_declared_rules.py`` checks each).

``holds`` takes the JSON instance of its schema (a dict) and answers True when the rule is met or does not
apply (a missing field takes its default; a value of the wrong type is the schema's business, not the rule's).
"""

from __future__ import annotations

import copy
import functools
import itertools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from app.lab.identification import MAX_LOGS
from app.lab.protocol import MAX_RUN_S
from app.lab.sweeps import MAX_LAW_SWEEP_SIMULATED_S, MAX_SWEEP_SIMULATED_S
from robot.model.axes import ARM_AXES, AXES
from sim.scenario import MAX_INTEGRATOR_STEPS, MAX_SAMPLES

Instance = dict[str, Any]


@dataclass(frozen=True)
class Rule:
    """One rule between fields: where it is declared, the fields a 422 names, its text and its check."""

    id: str
    schema: str
    """A component's name (``Scenario``), or an operation (``POST /scenarios/run``: the rule is on its body)."""
    fields: tuple[str, ...]
    text: str
    check: Callable[[Instance, dict[str, Any]], bool]
    """``check(instance, settings)``: ``settings`` the numbers the declaration carries (``x-mmlab-rules`` entry)."""

    def holds(self, instance: Any, declared: dict[str, Any] | None = None) -> bool:
        if not isinstance(instance, dict):
            return True
        try:
            return bool(self.check(instance, declared or {}))
        except (TypeError, ValueError, KeyError, AttributeError, IndexError, OverflowError):
            return True  # a shape the schema refuses: not this rule's to judge

    def declaration(self, settings: dict[str, Any] | None = None) -> dict[str, Any]:
        return {"id": self.id, "fields": list(self.fields), "rule": self.text, **(settings or {})}


def _num(instance: Instance, key: str, default: float) -> float:
    value = instance.get(key, default)
    return default if value is None else float(value)


# ----- the checks -------------------------------------------------------------------------------
def _window(d: Instance, _: dict[str, Any]) -> bool:
    return _num(d, "t1", 0.0) > _num(d, "t0", 0.0)


def _pulse_width(d: Instance, _: dict[str, Any]) -> bool:
    from app.api.sessions import MIN_PULSE_S

    return MIN_PULSE_S <= _num(d, "t1", 0.0) - _num(d, "t0", 0.0) <= MAX_RUN_S


def _ramp(r: Instance, _: dict[str, Any]) -> bool:
    return r.get("kind", "step") != "ramp" or r.get("t1") is None or _num(r, "t1", 0.0) >= _num(r, "t0", 1.0)


def _waypoint_times(r: Instance, _: dict[str, Any]) -> bool:
    if r.get("kind", "step") != "waypoints":
        return True
    times = [float(w[0]) for w in r.get("waypoints", [])]
    return all(b > a for a, b in itertools.pairwise(times))


def _fourier_pairs(r: Instance, _: dict[str, Any]) -> bool:
    return r.get("kind", "step") != "fourier" or len(r.get("sine", [])) == len(r.get("cosine", []))


def _periods(t: Instance) -> int:
    return round(_num(t, "duration", 20.0) * _num(t, "rate_hz", 1000.0))


def _timing(t: Instance, _: dict[str, Any]) -> bool:
    n = _periods(t)
    return n >= 1 and n + 1 <= MAX_SAMPLES and n * int(t.get("substeps", 1)) <= MAX_INTEGRATOR_STEPS


def _in_run(s: Instance, _: dict[str, Any]) -> bool:
    duration = _num(s.get("timing") or {}, "duration", 20.0)
    return all(_num(d, "t0", 0.0) < duration for d in s.get("disturbances", []))


def _locked_at_rest(s: Instance, _: dict[str, Any]) -> bool:
    velocities = (s.get("initial") or {}).get("velocities", {})
    return all(float(velocities.get(a, 0.0)) == 0.0 for a in s.get("locked", []))


def _within_range(r: Instance, lo: float, hi: float, initial: float) -> bool:
    """One arm reference's aim inside [lo, hi] (rad); ``initial`` the axis's initial position."""
    from sim.scenario import fourier_extremes

    kind = r.get("kind", "step")
    if kind in ("step", "exponential", "min_jerk"):
        reach = [_num(r, "target", 1.0)]
    elif kind == "waypoints":
        reach = [float(w[1]) for w in r.get("waypoints", [])]
    elif kind == "fourier":
        start = initial if r.get("start") is None else float(r["start"])
        reach = list(fourier_extremes(start, _num(r, "period", 10.0), r.get("sine", []), r.get("cosine", [])))
    else:
        return True
    return all(lo <= q <= hi for q in reach)


def _joint_targets(s: Instance, _: dict[str, Any]) -> bool:
    from sim.scenario import joint_limits

    if s.get("model", "mobile_manipulator") == "base" or not any(a in s.get("reference", {}) for a in ARM_AXES):
        return True
    limits = joint_limits(s.get("params") or {})
    positions = (s.get("initial") or {}).get("positions", {})
    return all(_within_range(s["reference"][a], *limits[a], float(positions.get(a, 0.0)))
               for a in ARM_AXES if a in s["reference"])


def _live_joint_target(r: Instance, declared: dict[str, Any]) -> bool:
    axis = declared.get("path", {}).get("axis")
    if axis not in declared["joint_limits"]:
        return True
    return _within_range(r, *declared["joint_limits"][axis], 0.0)


def _law_valid(law: str, axes: int) -> bool:
    from sim.custom_law.language import LawError, check_law

    try:
        check_law(law, axes)
    except LawError:
        return False
    return True


def _scenario_law(s: Instance, _: dict[str, Any]) -> bool:
    c = s.get("controller") or {}
    if c.get("kind", "none") != "custom" or not isinstance(c.get("law"), str):
        return True
    return _law_valid(c["law"], len(AXES[s.get("model", "mobile_manipulator")]))


def _live_law(c: Instance, _: dict[str, Any]) -> bool:
    """The session's model is not in the request: a law valid for every model's axes."""
    law = c.get("law")
    return not isinstance(law, str) or all(_law_valid(law, len(axes)) for axes in AXES.values())


def _params_valid(s: Instance, _: dict[str, Any]) -> bool:
    from pydantic import ValidationError

    from robot.params import load_params

    params = s.get("params") or {}
    model_params = (s.get("controller") or {}).get("model_params") or {}
    try:
        load_params(params)
        load_params({**params, **model_params})
    except (KeyError, ValueError, TypeError, ValidationError):  # an index that is not a number, a node replaced
        return False
    return True


def _live_timing(body: Instance, _: dict[str, Any]) -> bool:
    scenario = body.get("scenario", body) if "scenario" in body or "test" in body else body
    if not isinstance(scenario, dict):
        return True
    t = scenario.get("timing") or {}
    if t.get("control", "discrete") == "continuous" and t.get("integrator", "radau") == "ros2":
        return False
    from app.api.dependencies import LIVE_MAX_STEPS_PER_S

    return (_num(t, "rate_hz", 1000.0) * int(t.get("substeps", 1)) <= LIVE_MAX_STEPS_PER_S
            and _num(t, "duration", 20.0) <= MAX_RUN_S)


def _lab_name(body: Instance, declared: dict[str, Any]) -> bool:
    return body.get("name") is None or body["name"] == declared.get("path", {}).get("name")


def _cpu_budget(s: Instance, declared: dict[str, Any]) -> bool:
    from pydantic import ValidationError

    from app.lab.budget import estimate_cpu_s
    from sim.scenario import Scenario

    try:
        scenario = Scenario.model_validate(s)
    except ValidationError:
        return True  # another rule's (or the schema's) refusal
    return estimate_cpu_s(scenario) <= float(declared["limit_s"])


def _sweep_ranges(w: Instance, _: dict[str, Any]) -> bool:
    return (_num(w, "kp_max", 10_000.0) > _num(w, "kp_min", 0.0)
            and _num(w, "kd_max", 10_000.0) > _num(w, "kd_min", 0.0))


def _sweep_size(w: Instance, _: dict[str, Any]) -> bool:
    points = int(w.get("points", 20))
    limit = MAX_LAW_SWEEP_SIMULATED_S if w.get("controller") == "custom" else MAX_SWEEP_SIMULATED_S
    return int(w.get("rounds", 2)) * points**2 * _num(w, "duration", 20.0) <= limit


def _sweep_law(w: Instance, _: dict[str, Any]) -> bool:
    from experiments.tuning import law_problem

    law, axis = w.get("law"), w.get("axis")
    if w.get("controller") != "custom" or not isinstance(law, str) or not isinstance(axis, str):
        return True
    return law_problem(axis, "custom", law) is None


def _log_count(b: Instance, _: dict[str, Any]) -> bool:
    return len(b.get("runs", [])) + len(b.get("csv", [])) <= MAX_LOGS


def _csv_log(c: Instance, _: dict[str, Any]) -> bool:
    from experiments.identification.logs import LogError, parse_log_csv

    if not isinstance(c.get("text"), str):
        return True
    try:
        parse_log_csv(c["text"], "csv")
    except LogError:
        return False
    return True


def _display_name(n: Instance, _: dict[str, Any]) -> bool:
    from app.lab.labs import MAX_NAME

    name = n.get("name")
    if not isinstance(name, str):
        return True
    clean = " ".join(name.split())
    return 0 < len(clean) <= MAX_NAME and clean.isprintable()


RULES: tuple[Rule, ...] = (
    Rule("disturbance-window", "DisturbanceSpec", ("t1",), "t1 > t0 (s)", _window),
    Rule("reference-ramp-window", "ReferenceSpec", ("t1",), "kind 'ramp' with a t1: t1 >= t0 (s)", _ramp),
    Rule("reference-waypoint-times", "ReferenceSpec", ("waypoints",),
         "kind 'waypoints': the times (first of each pair) strictly increasing", _waypoint_times),
    Rule("reference-fourier-pairs", "ReferenceSpec", ("sine", "cosine"),
         "kind 'fourier': as many cosine amplitudes as sine amplitudes", _fourier_pairs),
    Rule("timing-periods", "TimingSpec", ("duration", "substeps"),
         f"n = round(duration x rate_hz) periods: 1 <= n, n + 1 <= {MAX_SAMPLES} samples, n x substeps <= "
         f"{MAX_INTEGRATOR_STEPS} integrator steps", _timing),
    Rule("scenario-disturbances-in-run", "Scenario", ("disturbances",),
         "every disturbance's t0 < timing.duration", _in_run),
    Rule("scenario-locked-at-rest", "Scenario", ("initial.velocities",),
         "every axis in locked has initial.velocities 0 (or none)", _locked_at_rest),
    Rule("scenario-joint-targets", "Scenario", ("reference",),
         "arm references aim inside arm.joint_limits of the params file with the scenario's params: a step's, "
         "exponential's or min-jerk's target, every waypoint's position, a Fourier series' reach over one period "
         "(from start, or the initial position)", _joint_targets),
    Rule("scenario-law", "Scenario", ("controller.law",),
         "controller.kind 'custom': the law passes the checks of docs/custom_law.md for the model's axes", _scenario_law),
    Rule("scenario-params", "Scenario", ("params", "controller.model_params"),
         "params, and params with controller.model_params over them, give a parameter file that passes the "
         "params' checks (robot/params: each value's type, bound and rule)", _params_valid),
    Rule("controller-law", "ControllerChange", ("law",),
         "kind 'custom': the law passes the checks of docs/custom_law.md for the session's axes", _live_law),
    Rule("lab-step-law", "StepSetup", ("law",),
         "controller 'custom': the law passes the checks of docs/custom_law.md for every model's axes (a step is "
         "put on a session of any model)", _live_law),
    Rule("sweep-ranges", "SweepRequest", ("kp_max", "kd_max"), "kp_max > kp_min and kd_max > kd_min", _sweep_ranges),
    Rule("sweep-size", "SweepRequest", ("points",),
         f"rounds x points^2 x duration <= {MAX_SWEEP_SIMULATED_S:g} simulated seconds ({MAX_LAW_SWEEP_SIMULATED_S:g} "
         "with controller 'custom': each candidate a whole-model run)", _sweep_size),
    Rule("sweep-law", "SweepRequest", ("law",),
         "controller 'custom': the law passes the checks of docs/custom_law.md for the axis's model and reads kp "
         "or kd (a gain to tune)", _sweep_law),
    Rule("identify-log-count", "IdentifyRequest", ("runs",), f"len(runs) + len(csv) <= {MAX_LOGS}", _log_count),
    Rule("identify-csv-log", "CsvLog", ("csv",),
         "text: a CSV log with a header line naming t and each axis's position and torque columns, then one row "
         "of finite numbers per sample (see mmlab identify)", _csv_log),
    Rule("display-name", "DisplayName", ("name",),
         "1 to 60 printable characters once runs of white space are one space", _display_name),
    Rule("live-pulse-width", "POST /sessions/{session_id}/disturbances", ("t1",),
         f"1e-06 s <= t1 - t0 <= {MAX_RUN_S:g} s (a live run's length)", _pulse_width),
    Rule("live-timing", "POST /sessions", ("timing.integrator", "timing.substeps", "timing.duration"),
         "a live session's scenario: not timing.integrator 'ros2' with control 'continuous', rate_hz x "
         f"substeps <= 10000 integrator steps per simulated second, timing.duration <= {MAX_RUN_S:g} s", _live_timing),
    Rule("live-timing-scenario", "PUT /sessions/{session_id}/scenario", ("timing.integrator", "timing.substeps",
                                                                          "timing.duration"),
         f"as for POST /sessions: not the adaptive 'ros2' integrator, rate_hz x substeps <= 10000, timing.duration <= "
         f"{MAX_RUN_S:g} s", _live_timing),
    Rule("live-reference-joint-range", "PUT /sessions/{session_id}/reference/{axis}", ("target", "waypoints", "sine"),
         "an arm axis's reference aims inside the joint's range (joint_limits: the params file's, or the session's "
         "arm.joint_limits override), as in scenario-joint-targets; a Fourier series from start or the session's "
         "initial position (0 unless its scenario sets one)", _live_joint_target),
    Rule("lab-name", "PUT /labs/{name}", ("name",), "name, when the body gives one, is the path's name", _lab_name),
    Rule("run-cpu-budget", "POST /scenarios/run", ("timing.duration",),
         "the run's lower-bound CPU estimate (app/lab/budget.py: integrator steps x the cost of one) <= limit_s, "
         "the server's MMLAB_JOB_CPU_S", _cpu_budget),
)
"""Every declared rule."""

RULES_BY_ID = {rule.id: rule for rule in RULES}


def _operation_settings(rule: Rule, settings: Any) -> dict[str, Any]:
    """The numbers an operation's rule carries: the server's CPU limit, the default joint ranges (rad)."""
    if rule.id == "run-cpu-budget":
        return {"limit_s": float(settings.job_cpu_s)}
    if rule.id == "live-reference-joint-range":
        from sim.scenario import joint_limits

        return {"joint_limits": {a: list(r) for a, r in joint_limits().items()}}
    return {}


def _describe(schema: dict[str, Any], rules: list[Rule]) -> None:
    lines = "; ".join(f"{r.text} [{r.id}]" for r in rules)
    text = schema.get("description", "")
    schema["description"] = f"{text}\n\nRules between fields (x-mmlab-rules): {lines}".strip()


@functools.lru_cache(maxsize=1)
def params_keys() -> tuple[str, ...]:
    """Every dotted key of the parameter file a scenario's ``params`` may override (nodes and leaves)."""
    from robot.params import raw_params

    keys: list[str] = []

    def walk(node: Any, prefix: str) -> None:
        items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
        for key, value in items:
            name = f"{prefix}{key}"
            keys.append(name)
            walk(value, name + ".")

    walk(raw_params(), "")
    return tuple(keys)


def declare(openapi: dict[str, Any], settings: Any) -> dict[str, Any]:
    """``openapi`` with every rule declared where it belongs, and ``params`` keys listed (a copy)."""
    out = copy.deepcopy(openapi)
    components = out.get("components", {}).get("schemas", {})
    keys = {"enum": list(params_keys())}
    if "Scenario" in components:
        components["Scenario"]["properties"]["params"]["propertyNames"] = keys
    if "ControllerSpec" in components:
        components["ControllerSpec"]["properties"]["model_params"]["propertyNames"] = keys
    by_schema: dict[str, list[Rule]] = {}
    for rule in RULES:
        by_schema.setdefault(rule.schema, []).append(rule)
    for where, rules in by_schema.items():
        if " " in where:
            method, path = where.split(" ", 1)
            target = out["paths"][path][method.lower()]
        else:
            target = components[where]
        target["x-mmlab-rules"] = [r.declaration(_operation_settings(r, settings)) for r in rules]
        _describe(target, rules)
    return out


MAX_DEPTH = 40


def _resolve(root: dict[str, Any], ref: str) -> dict[str, Any]:
    node: Any = root
    for part in ref.removeprefix("#/").split("/"):
        node = node[part]
    return node


def _meets(node: dict[str, Any], instance: Any, path_parameters: dict[str, Any] | None = None) -> bool:
    for entry in node.get("x-mmlab-rules", []):
        rule = RULES_BY_ID.get(entry.get("id"))
        if rule is not None and not rule.holds(instance, {**entry, "path": path_parameters or {}}):
            return False
    return True


def honours(node: Any, instance: Any, root: dict[str, Any], depth: int = 0) -> bool:
    """Whether ``instance`` meets every rule declared on ``node`` (a schema of ``root``) and the schemas under
    it (through ``$ref``, ``allOf``/``anyOf``/``oneOf``, properties and items)."""
    if not isinstance(node, dict) or depth > MAX_DEPTH:
        return True
    if "$ref" in node:
        target = _resolve(root, node["$ref"])
        return _meets(target, instance) and honours(target, instance, root, depth + 1)
    if not _meets(node, instance):
        return False
    for key in ("allOf", "anyOf", "oneOf"):
        if not all(honours(sub, instance, root, depth + 1) for sub in node.get(key, [])):
            return False
    if isinstance(instance, dict):
        properties = node.get("properties", {})
        for key, value in instance.items():
            if not honours(properties.get(key, node.get("additionalProperties")), value, root, depth + 1):
                return False
    if isinstance(instance, list) and isinstance(node.get("items"), dict):
        return all(honours(node["items"], value, root, depth + 1) for value in instance)
    return True


def request_honours(openapi: dict[str, Any], method: str, path: str, body: Any,
                    path_parameters: dict[str, Any] | None = None) -> bool:
    """Whether a JSON ``body`` sent to ``method path`` (a path template, with ``path_parameters``) meets every
    rule ``openapi`` declares on that operation and on the schemas its body passes through."""
    operation = openapi["paths"][path][method.lower()]
    if not _meets(operation, body, path_parameters):
        return False
    content = operation.get("requestBody", {}).get("content", {}).get("application/json", {})
    return honours(content.get("schema"), body, openapi)


def install(app: Any, settings: Any) -> None:
    """Serve ``app``'s OpenAPI schema with the rules declared (built once, on the first request for it)."""
    plain = app.openapi
    built: list[dict[str, Any]] = []

    def openapi() -> dict[str, Any]:
        if not built:
            built.append(declare(plain(), settings))
            app.openapi_schema = built[0]
        return built[0]

    app.openapi = openapi
