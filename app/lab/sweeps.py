"""ITAE grid sweeps: what one asks for (:class:`SweepRequest`, bounded), and :func:`run_sweep`, which runs it
in this thread in short chunks and returns the best gains with the last round's heat map. Shared by the
REST routes (:mod:`app.api.sweeps`) and the console's tuning folder."""

from __future__ import annotations

import math
import tempfile
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import Annotated, Any, Literal

from pydantic import ConfigDict, Field, ValidationInfo, field_validator, model_validator

from app.lab.jobs import JobCancelledError
from experiments.executors import InlineExecutor
from experiments.sweep_store import SweepStore
from experiments.tuning import (
    CONTROLLER_LABEL,
    NOISE_COUNTS,
    Gain,
    TuningResult,
    TuningSpec,
    law_problem,
    tune_axis,
)
from sim.scenario import MAX_LAW_TEXT
from sim.strict_numbers import StrictNumbers

MAX_SWEEP_POINTS = 100
"""Largest grid side (points x points per round) the server runs."""
MAX_SWEEP_ROUNDS = 5
MAX_SWEEP_DURATION_S = 60.0
MAX_SWEEP_SIMULATED_S = 200_000.0
"""Largest sweep the server runs: rounds x points^2 x duration simulated seconds (about a minute on two cores)."""
SIMULATED_S_PER_CHUNK = 640.0
"""Simulated seconds per chunk (about 30 ms of compute at 1 kHz): the GIL is free between chunks."""
LAW_COST = 20.0
"""A custom law's candidate (a whole-model run, :mod:`sim.law_tuning`) costs about this many batch candidates."""
MAX_LAW_SWEEP_SIMULATED_S = MAX_SWEEP_SIMULATED_S / LAW_COST
"""Largest sweep of a custom law's gains (simulated seconds, as above: about the same compute)."""
KEEP_OUTCOMES = 200
SWEEP_DB = "sweeps.db"
"""File of the sweeps' points in the data folder."""
RESUMABLE = ("interrupted", "cancelled", "failed")
"""Sweep statuses POST /sweeps/{id}/resume accepts."""
AUTO_RESUME = ("interrupted", "cancelled")
"""... and those resumed at start-up (a crash, a shutdown), when ``Settings.resume_sweeps``."""

TuningAxis = TuningSpec.model_fields["axis"].annotation


def _sweep_schema(schema: dict[str, Any]) -> None:
    """The schema states :meth:`SweepRequest._law_tunable`'s first check: a law exactly with 'custom'."""
    schema.setdefault("allOf", []).append({
        "if": {"required": ["controller"], "properties": {"controller": {"const": "custom"}}},
        "then": {"required": ["law"], "properties": {"law": {"type": "string"}}},
        "else": {"properties": {"law": {"type": "null"}}}})


class SweepRequest(StrictNumbers):
    """One axis's ITAE grid: ``points`` x ``points`` gains over the ranges, narrowed ``rounds - 1`` times."""

    model_config = ConfigDict(extra="forbid", json_schema_extra=_sweep_schema)

    axis: TuningAxis  # type: ignore[valid-type]
    controller: Literal["pd", "ctp", "custom"] = "pd"
    law: str | None = Field(default=None, max_length=MAX_LAW_TEXT, validate_default=True, exclude_if=lambda v: v is None,
                            description="controller 'custom': the law whose kp, kd are tuned (docs/custom_law.md)")
    noise: bool = Field(default=False, description=f"Encoder noise of {NOISE_COUNTS} counts (thesis 3.4)")
    kp_min: Gain = 0.0
    kp_max: Gain = 10_000.0
    kd_min: Gain = 0.0
    kd_max: Gain = 10_000.0
    points: Annotated[int, Field(ge=2, le=MAX_SWEEP_POINTS)] = 20
    rounds: Annotated[int, Field(ge=1, le=MAX_SWEEP_ROUNDS)] = 2
    duration: Annotated[float, Field(gt=0.0005, le=MAX_SWEEP_DURATION_S, allow_inf_nan=False)] = Field(
        default=20.0, description="Simulated seconds per candidate (1 kHz; more than half a period, so at least one)")

    @model_validator(mode="after")
    def _bounded(self) -> SweepRequest:
        total = self.rounds * self.points**2 * self.duration
        limit = MAX_LAW_SWEEP_SIMULATED_S if self.controller == "custom" else MAX_SWEEP_SIMULATED_S
        if total > limit:
            what = " for a custom law (each candidate a whole-model run)" if self.controller == "custom" else ""
            raise ValueError(f"points: rounds x points^2 x duration = {self.rounds} x {self.points}^2 x {self.duration:g} s = "
                             f"{total:.3g} simulated seconds, more than the server's limit of {limit:.3g}{what}; "
                             "lower points, rounds or duration (or run 'mmlab tune' locally)")
        return self

    @field_validator("law")
    @classmethod
    def _law_tunable(cls, law: str | None, info: ValidationInfo) -> str | None:
        if "axis" in info.data and "controller" in info.data:
            problem = law_problem(info.data["axis"], info.data["controller"], law)
            if problem is not None:
                raise ValueError(problem)
        return law

    def spec(self) -> TuningSpec:
        """The tuning spec; raises ``ValidationError`` naming the field (e.g. an empty range)."""
        return TuningSpec(axis=self.axis, controller=self.controller, kp_min=self.kp_min, kp_max=self.kp_max,
                          kd_min=self.kd_min, kd_max=self.kd_max, kp_points=self.points, kd_points=self.points,
                          rounds=self.rounds, duration=self.duration, noise_counts=NOISE_COUNTS if self.noise else 0,
                          law=self.law, control="discrete" if self.controller == "custom" else "continuous")


@dataclass
class SweepOutcome:
    """Best point over every round and the last round's heat map."""

    result: TuningResult
    png: bytes

    @property
    def found(self) -> bool:
        """Whether some candidate did not diverge."""
        return math.isfinite(self.result.best_itae)

    def best(self) -> dict[str, Any]:
        r = self.result
        return {"axis": r.spec.axis, "controller": r.spec.controller, "noise_counts": r.spec.noise_counts,
                "kp": r.best_kp if self.found else None, "kd": r.best_kd if self.found else None,
                "itae": r.best_itae if self.found else None, "at_edge": r.at_edge if self.found else [],
                "rounds_done": len(r.rounds), "wall_s": r.wall_s, "computed": r.computed, "reused": r.reused}


def chunk_size(spec: TuningSpec) -> int:
    """Candidates per chunk: about ``SIMULATED_S_PER_CHUNK`` simulated seconds, 4 to 256 (a custom law's:
    that compute, :data:`LAW_COST` times fewer seconds, 1 to 16)."""
    if spec.controller == "custom":
        return max(1, min(16, round(SIMULATED_S_PER_CHUNK / LAW_COST / spec.duration * 1000.0 / spec.rate_hz)))
    return max(4, min(256, round(SIMULATED_S_PER_CHUNK / spec.duration * 1000.0 / spec.rate_hz)))


def heatmap_png(result: TuningResult) -> bytes:
    """PNG of the last round's ITAE surface with the best point marked."""
    from experiments.heatmaps import itae_heatmap

    s, last = result.spec, result.rounds[-1]
    label = CONTROLLER_LABEL[s.controller]
    noise = f", noise {s.noise_counts} counts" if s.noise_counts else ""
    best = (result.best_kp, result.best_kd, result.best_itae) if math.isfinite(result.best_itae) else None
    with tempfile.TemporaryDirectory(prefix="mmlab-heatmap-") as tmp:
        path = itae_heatmap(last.kp, last.kd, last.itae, FilePath(tmp) / "heatmap.png", best=best,
                            title=f"ITAE, {label}, {s.axis}{noise}: round {last.index + 1} of {len(result.rounds)}",
                            units="m*s" if s.axis == "base_linear" else "rad*s")
        return path.read_bytes()


def run_sweep(spec: TuningSpec, progress: Callable[[float], None] | None = None,
              cancel: threading.Event | None = None, store: SweepStore | None = None) -> SweepOutcome:
    """Tune in this thread, ``progress(fraction)`` after every chunk; ``cancel`` raises ``JobCancelledError``.

    ``store``: save every chunk as it finishes and reuse the points it already holds for this spec."""
    total = spec.rounds * spec.kp_points * spec.kd_points
    done = 0

    def on_points(n: int) -> None:
        nonlocal done
        if cancel is not None and cancel.is_set():
            raise JobCancelledError("cancelled")
        done += n
        if progress is not None:
            progress(min(1.0, done / total))

    result = tune_axis(spec, InlineExecutor(), store, chunk_size=chunk_size(spec), on_points=on_points)
    outcome = SweepOutcome(result, heatmap_png(result))
    if progress is not None:
        progress(1.0)
    return outcome
