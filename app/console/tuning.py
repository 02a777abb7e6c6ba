"""The console's "Tuning (ITAE grid)" folder: sweep one axis's (Kp, Kd) and apply the best gains.

The sweep is :func:`app.api.sweeps.run_sweep` on a background thread of its
own (never viser's event loop), one per tab at a time; the progress bar
moves as chunks finish, and when it is done the last round's heat map, the
best gains and their ITAE are shown. Values are checked as in the other
folders (:mod:`app.console.forms`), refusals go to the tab's message line.
"""

from __future__ import annotations

import io
import logging
import math
from typing import Any

import numpy as np
import viser
from PIL import Image

from app.console import forms
from app.console.background import BackgroundWork
from app.console.forms import AXIS_LABEL, InputError
from app.console.panel_owner import PanelOwner
from app.lab.sweeps import MAX_SWEEP_DURATION_S, MAX_SWEEP_POINTS, MAX_SWEEP_ROUNDS, SweepOutcome, SweepRequest, run_sweep
from experiments.tuning import GAIN_LIMIT, NOISE_COUNTS, TUNING_AXES, TuningSpec

log = logging.getLogger(__name__)

FOLDER_TITLE = "Tuning (ITAE grid)"
AXIS_CHOICES: dict[str, str] = {AXIS_LABEL[a]: a for a in TUNING_AXES}
CONTROLLER_CHOICES: dict[str, str] = {"PD": "pd", "CTP": "ctp", "My law": "custom"}
"""``My law``: the kp, kd of the custom law the session runs (the "My controller" panel)."""
CONTROLLER_FAMILY = {"pd": "pd", "ctp_decoupled": "ctp", "ctp_wholebody": "ctp", "ctp_wholebody_saturation": "ctp",
                     "none": "none", "custom": "custom"}


def png_to_array(png: bytes) -> np.ndarray:
    """RGB uint8 pixels of a PNG (what ``add_image`` shows)."""
    with Image.open(io.BytesIO(png)) as img:
        return np.asarray(img.convert("RGB"))


def best_markdown(outcome: SweepOutcome) -> str:
    """The best point in words, with a hint when it sits on the range's edge."""
    r = outcome.result
    points = sum(rr.kp.size * rr.kd.size for rr in r.rounds)
    if not outcome.found:
        return f"❗ Every one of the {points} candidates diverged: lower Kp max / Kd max."
    units = "m·s" if r.spec.axis == "base_linear" else "rad·s"
    text = (f"**Best of {points} points** ({len(r.rounds)} round{'s' if len(r.rounds) > 1 else ''}, "
            f"{r.wall_s:.1f} s): Kp = {r.best_kp:.6g}, Kd = {r.best_kd:.6g}, ITAE = {r.best_itae:.4g} {units}")
    if r.at_edge:
        text += f"\n\n⚠️ On the upper edge ({', '.join(r.at_edge)}): the optimum may lie beyond; widen the range."
    return text


class TuningFolder(BackgroundWork):
    """Widgets and background sweep of one tab; ``owner`` is the tab (:class:`~app.console.panel_owner.PanelOwner`)."""

    def __init__(self, owner: PanelOwner, gui: Any) -> None:
        self.owner = owner
        self.session = owner.session
        self.outcome: SweepOutcome | None = None
        self._shown_percent = -1.0
        with gui.add_folder(FOLDER_TITLE, expand_by_default=False) as self.folder:
            self.axis = gui.add_dropdown("Axis", tuple(AXIS_CHOICES), initial_value=AXIS_LABEL["shoulder"],
                                         hint="tuned alone, the other axes held (arm stretched out, base at the origin)")
            self.controller = gui.add_dropdown("Controller", tuple(CONTROLLER_CHOICES), initial_value="PD",
                                               hint="PD on a step at 1 s; CTP and my law on an exponential (τ = 0.1 s) "
                                                    "from 1 s; my law: the session's custom law, discrete 1 kHz")
            self.noise = gui.add_checkbox(f"Encoder noise ({NOISE_COUNTS} counts)", False)
            self.points = gui.add_number("Grid points per gain", 20.0, min=2.0, max=MAX_SWEEP_POINTS, step=1.0,
                                         hint="points x points candidates per round")
            self.rounds = gui.add_number("Rounds", 2.0, min=1.0, max=MAX_SWEEP_ROUNDS, step=1.0,
                                         hint="each round after the first narrows around the best point")
            self.kp_max = gui.add_number("Kp max", 10_000.0, min=0.0, max=GAIN_LIMIT, step=1.0)
            self.kd_max = gui.add_number("Kd max", 10_000.0, min=0.0, max=GAIN_LIMIT, step=1.0)
            self.duration = gui.add_number("Run length (s)", 20.0, min=0.1, max=MAX_SWEEP_DURATION_S, step=0.1)
            self.start = gui.add_button("Start sweep", icon=viser.Icon.PLAYER_PLAY)
            self.start.on_click(owner._handler(self._on_start, guarded=False))
            self.progress = gui.add_progress_bar(0.0, animated=False)
            self.best_md = gui.add_markdown("", visible=False)
            self.heatmap = gui.add_image(np.zeros((1, 1, 3), dtype=np.uint8), label="ITAE, last round", visible=False)
            self.apply = gui.add_button("Apply best gains", disabled=True)
            self.apply.on_click(owner._handler(self._on_apply, guarded=False))

    # ----- reading the widgets ---------------------------------------------------
    def request(self) -> SweepRequest:
        """The sweep the widgets describe (InputError for a bad value)."""
        if self.axis.value not in AXIS_CHOICES:
            raise InputError(f"axis: unknown choice '{self.axis.value}'")
        if self.controller.value not in CONTROLLER_CHOICES:
            raise InputError(f"controller: unknown choice '{self.controller.value}'")
        controller = CONTROLLER_CHOICES[self.controller.value]
        law = None
        if controller == "custom":
            spec = self.session.scenario.controller
            if spec.kind != "custom":
                raise InputError("controller: My law tunes the session's custom law; run one from My controller first")
            law = spec.law
        gains = {}
        for name, handle in (("Kp max", self.kp_max), ("Kd max", self.kd_max)):
            gains[name] = forms.finite(handle.value, name, 0.0, GAIN_LIMIT)
            if gains[name] <= 0.0:
                raise InputError(f"{name}: must be above 0 (the grid starts at 0)")
        return SweepRequest(axis=AXIS_CHOICES[self.axis.value], controller=controller, law=law,
                            noise=bool(self.noise.value), kp_max=gains["Kp max"], kd_max=gains["Kd max"],
                            points=forms.whole(self.points.value, "Grid points per gain", 2, MAX_SWEEP_POINTS),
                            rounds=forms.whole(self.rounds.value, "Rounds", 1, MAX_SWEEP_ROUNDS),
                            duration=forms.finite(self.duration.value, "Run length (s)", 0.1, MAX_SWEEP_DURATION_S))

    # ----- actions -------------------------------------------------------------------
    def _on_start(self) -> None:
        if self.running:
            raise InputError("a sweep is already running in this tab; wait for it to finish")
        spec = self.request().spec()
        self.outcome = None
        self.apply.disabled = True
        self.heatmap.visible = False
        self._show_progress(0.0)
        n = spec.kp_points * spec.kd_points
        self.best_md.content = f"Sweeping {AXIS_LABEL[spec.axis]}: {spec.rounds} x {n} candidates…"
        self.best_md.visible = True
        self._start(self._sweep, (spec,), f"mmlab-sweep-{self.session.id}")
        self.owner.say(f"Sweep started on {AXIS_LABEL[spec.axis]} ({spec.controller.upper()}).")

    def _show_progress(self, fraction: float) -> None:
        percent = round(100.0 * fraction, 1)
        if percent != self._shown_percent:
            self.progress.value = percent
            self._shown_percent = percent

    def _sweep(self, spec: TuningSpec) -> None:
        """Background thread: run the sweep, then show its outcome."""
        try:
            outcome = run_sweep(spec, self._show_progress)
            image = png_to_array(outcome.png)
        except Exception as exc:
            log.exception("sweep failed")
            with self.owner.lock:
                self.best_md.content = f"❗ The sweep failed ({type(exc).__name__}: {exc})."
                self.owner.say(f"Sweep failed: {exc}", error=True)
            return
        with self.owner.lock:
            self._show_progress(1.0)
            self.heatmap.image = image
            self.heatmap.visible = True
            self.best_md.content = best_markdown(outcome)
            self.outcome = outcome
            self.apply.disabled = not outcome.found
            self.owner.say("Sweep done." if outcome.found else "Sweep done: no stable gains found.")

    def _on_apply(self) -> None:
        outcome = self.outcome
        if outcome is None:
            raise InputError("no sweep result yet: start a sweep and wait for it to finish")
        if not outcome.found:
            raise InputError("the last sweep found no stable gains: lower Kp max / Kd max and sweep again")
        r = outcome.result
        axis = r.spec.axis
        if axis not in self.session.axes:
            raise InputError(f"the '{self.session.scenario.model}' model has no {AXIS_LABEL[axis]} axis")
        if not (math.isfinite(r.best_kp) and math.isfinite(r.best_kd)):
            raise InputError("the sweep's best gains are not finite")
        self.session.set_gains({axis: {"kp": r.best_kp, "kd": r.best_kd}})
        self.owner.refresh()
        text = f"Applied Kp = {r.best_kp:.6g}, Kd = {r.best_kd:.6g} to {AXIS_LABEL[axis]}."
        kind = self.session.scenario.controller.kind
        if CONTROLLER_FAMILY.get(kind) != r.spec.controller:
            text += f" They were tuned for {r.spec.controller.upper()}; the session runs {forms.CONTROLLER_LABEL.get(kind, kind)}."
        self.owner.say(text)


def add_tuning_folder(owner: PanelOwner, gui: Any) -> TuningFolder:
    """Build the tuning folder into ``gui`` (inside the tab's main panel)."""
    return TuningFolder(owner, gui)
