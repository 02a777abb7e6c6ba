"""Identification as a job: what one asks for (:class:`IdentifyRequest`, bounded), the logs it names checked up
front (:func:`gather_logs`), and the job's work (:func:`identify_job`), which calls
:mod:`experiments.identification` and keeps its report as the job's result (journaled, so it outlives a
restart). Shared by the REST routes (:mod:`app.api.identify`) and the console's "Identify model" panel."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Any, Protocol

import yaml
from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.lab.jobs import Job, JobCancelledError
from app.lab.store import RunStore
from sim.strict_numbers import StrictNumbers
from sim.trace import Trace

if TYPE_CHECKING:
    from experiments.identification.logs import Log

# experiments.identification (scipy, pinocchio's regressor) is imported when an identification is asked for:
# the server starts without scipy, whose own BLAS must be limited before it loads (app.server).

MAX_LOGS = 20
"""Most logs (runs and CSVs together) one identification takes."""
MAX_SAMPLES = 600_000
"""Most samples of all its logs together (10 min at 1 kHz): the solve is one call that cannot stop midway,
so its size is bounded up front (a few CPU s at this size)."""
MAX_SAMPLES_COM = 120_000
"""... and with the COMs identified (``com``), whose search solves the fit again about a hundred times
(about 20 CPU s for 30,000 samples)."""
KIND = "identify"
"""The jobs' kind in the queue and the journal."""


class CsvLog(BaseModel):
    """An uploaded log: the text of a CSV with ``t``, positions and torques (see ``mmlab identify``)."""

    model_config = ConfigDict(extra="forbid")

    name: Annotated[str, Field(min_length=1, max_length=100)] = "upload.csv"
    text: Annotated[str, Field(min_length=1, description="CSV text: a header line, then one row per sample")]


class IdentifyRequest(StrictNumbers):
    """Stored runs of a session (``runs``, with ``session_id``) and/or uploaded CSVs to identify from."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"allOf": [
        {"anyOf": [{"required": ["runs"], "properties": {"runs": {"minItems": 1}}},
                   {"required": ["csv"], "properties": {"csv": {"minItems": 1}}}]},
        {"if": {"required": ["runs"], "properties": {"runs": {"minItems": 1}}},
         "then": {"required": ["session_id"], "properties": {"session_id": {"type": "string"}}}}]})

    session_id: Annotated[str | None, Field(max_length=64, description="The session whose runs are named")] = None
    runs: Annotated[list[Annotated[str, Field(min_length=1, max_length=64)]], Field(
        max_length=MAX_LOGS, description="Run ids of the session's stored runs (GET /runs?session_id=...)")] = Field(
        default_factory=list)
    csv: Annotated[list[CsvLog], Field(max_length=MAX_LOGS)] = Field(default_factory=list)
    coulomb: bool = Field(default=False, description="Also identify Coulomb friction")
    com: bool = Field(default=False, description="Also identify where the shoulder's and elbow's COM lie along "
                                                 "their links (slower: a few tens of CPU s)")
    cutoff_hz: Annotated[float | None, Field(gt=0.1, le=200.0, allow_inf_nan=False)] = Field(
        default=None, description="Cut-off of the zero-phase low-pass filter (Hz); null: the identification's (8 Hz)")
    robot_log: bool = Field(default=False, description=(
        "The runs were on the real or emulated robots: their torques were never applied (only the servo lag "
        "is identified)"))

    @model_validator(mode="after")
    def _some_logs(self) -> IdentifyRequest:
        if not self.runs and not self.csv:
            raise ValueError("runs: name at least one stored run (or upload a log in csv)")
        if len(self.runs) + len(self.csv) > MAX_LOGS:
            raise ValueError(f"runs: at most {MAX_LOGS} logs (runs and csv together)")
        if self.runs and self.session_id is None:
            raise ValueError("session_id: needed to name stored runs (they must be that session's)")
        return self


class IdentifyInputError(ValueError):
    """A request that names logs which cannot be used; ``status`` is the HTTP status to answer with."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


@dataclass
class Gathered:
    """The checked logs of a request, and the truth when every log is a simulated run of one robot."""

    logs: list[Log]
    truth: dict[str, Any] | None


def gather_logs(body: IdentifyRequest, store: RunStore, owner: str | None) -> Gathered:
    """Read and check every log of ``body``: the runs from ``store`` (each must belong to session ``owner``;
    ``None``: any session, for the instructor) and the CSVs. Raises :class:`IdentifyInputError` naming the
    field and what is wrong."""
    from experiments.identification.logs import LogError, parse_log_csv

    logs: list[Log] = []
    truths: list[str] = []
    for i, run_id in enumerate(body.runs):
        summary = store.get(run_id)
        if summary is None:
            raise IdentifyInputError(404, f"runs.{i}: no stored run {run_id!r}")
        if owner is not None and summary.session_id != owner:
            raise IdentifyInputError(403, f"runs.{i}: run {run_id} is not a run of session {owner}")
        log, params = run_log(store, run_id, f"runs.{i}")
        logs.append(log)
        truths.append(yaml.safe_dump(params, sort_keys=True))
    for i, up in enumerate(body.csv):
        try:
            logs.append(parse_log_csv(up.text, f"csv.{i} ({up.name})"))
        except LogError as exc:
            raise IdentifyInputError(422, str(exc)) from None
    check_size(logs, body.com)
    known = not body.csv and not body.robot_log and len(set(truths)) == 1
    return Gathered(logs, yaml.safe_load(truths[0]) if known else None)


def check_size(logs: list[Log], com: bool) -> None:
    """Bound one identification's work: :class:`IdentifyInputError` (422) over the server's sample limits."""
    samples = sum(lg.t.size for lg in logs)
    if samples > MAX_SAMPLES:
        raise IdentifyInputError(422, f"runs: {samples} samples in all, more than the server's limit of {MAX_SAMPLES}; "
                                      "name fewer or shorter logs (or run 'mmlab identify' locally)")
    if com and samples > MAX_SAMPLES_COM:
        raise IdentifyInputError(422, f"com: {samples} samples in all, more than the server's limit of {MAX_SAMPLES_COM} "
                                      "with the COMs identified; name fewer or shorter logs (or run 'mmlab identify --com')")


class TraceSource(Protocol):
    """Where stored traces are read: the run store, or the console process's stand-in for it."""

    def trace(self, run_id: str) -> Trace | None: ...


def run_log(store: TraceSource, run_id: str, where: str) -> tuple[Log, dict[str, Any]]:
    """A stored run as a checked log, with the robot parameters it was simulated with; raises
    :class:`IdentifyInputError` naming ``where``."""
    from experiments.identification.logs import LogError, log_from_trace

    trace = store.trace(run_id)
    if trace is None:
        raise IdentifyInputError(404, f"{where}: no stored run {run_id!r}")
    try:
        return log_from_trace(trace, f"{where} (run {run_id})"), dict(trace.scenario.params)
    except LogError as exc:
        raise IdentifyInputError(422, str(exc)) from None


def identify(gathered: Gathered, coulomb: bool = False, cutoff_hz: float | None = None,
             robot_log: bool = False, com: bool = False) -> dict[str, Any]:
    """Identify from checked logs: the report (JSON-ready: ``identification``, ``report_md``,
    ``condition_number``, ``not_identifiable``); ``cutoff_hz`` None: the identification's default.
    A failure is a ``ValueError`` saying why."""
    from experiments.identification import identify_logs
    from experiments.identification.filtering import CUTOFF_HZ
    from experiments.identification.logs import LogError
    from experiments.identification.report import report_markdown

    try:
        res = identify_logs(gathered.logs, truth_overrides=gathered.truth, coulomb=coulomb,
                            cutoff_hz=CUTOFF_HZ if cutoff_hz is None else cutoff_hz,
                            torques_applied=not robot_log, com=com)
    except (LogError, KeyError) as exc:  # e.g. a cut-off above the logs' Nyquist frequency
        raise ValueError(str(exc.args[0]) if exc.args else str(exc)) from None
    report = _finite(res.as_dict())
    return {"identification": report, "report_md": report_markdown(res),
            "condition_number": report.get("arm", {}).get("condition_number"),
            "not_identifiable": [p["name"] for p in report["parameters"] if not p["identifiable"]]}


def _finite(value: Any) -> Any:
    """``value`` with every non-finite float (an infinite condition number, say) as None: JSON-ready."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def identify_job(body: IdentifyRequest, gathered: Gathered) -> Callable[[Job], dict[str, Any]]:
    """The job's work: identify, and return the report (JSON-ready) as its result, with its URLs."""

    def work(job: Job) -> dict[str, Any]:
        if job.cancel.is_set():
            raise JobCancelledError("cancelled")
        out = identify(gathered, body.coulomb, body.cutoff_hz, body.robot_log, body.com)
        return {"result_url": f"/identify/{job.id}", "params_url": f"/identify/{job.id}/params.yaml", **out}

    return work


def overlay_yaml(result: dict[str, Any]) -> str:
    """The params overlay of a finished identification's result, as the YAML ``mmlab identify`` writes."""
    return ("# Identified parameters (dotted keys into robot/params/mobile_manipulator.yaml)\n"
            + yaml.safe_dump(result["identification"]["overlay"], sort_keys=True))


def model_overlay(result: dict[str, Any]) -> dict[str, Any]:
    """The overlay of a finished identification's result (dotted keys), for ``controller.model_params``."""
    return dict(result["identification"]["overlay"])
