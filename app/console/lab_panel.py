"""The console's "Lab" folder: pick a guided lab, read a step, load its setup, check the result.

Progress lives in the tab (the step shown, the steps passed); a passed step is recorded with the
session through the lab book (:class:`~app.lab.labs.LabBook`, or its stand-in over the console
process's link). Nothing runs per frame: the folder changes only on a click.
"""

from __future__ import annotations

from typing import Any, Protocol

from app.lab.labs import Lab, apply_setup, judge

NO_LAB = "— choose a lab —"


class LabSource(Protocol):
    def labs(self) -> dict[str, Lab]: ...

    def class_state(self) -> dict[str, Any]: ...

    def record_step(self, session_id: str, lab: str, step: int, run_id: str | None, detail: str) -> None: ...

    def set_name(self, session_id: str, name: str) -> str: ...


class LabPanel:
    """One tab's lab: which lab, which step (from 1), which steps passed."""

    def __init__(self, owner: Any, gui: Any, book: LabSource) -> None:
        self.owner = owner
        self.book = book
        self.labs = book.labs()
        self.lab: Lab | None = None
        self.step = 1
        self.passed: set[int] = set()
        titles = {lab.title: name for name, lab in self.labs.items()}
        self._by_title = titles
        with gui.add_folder("Lab (guided)"):
            self.choice = gui.add_dropdown("Lab", (NO_LAB, *titles), initial_value=NO_LAB)
            self.progress = gui.add_progress_bar(0.0, visible=False)
            self.text = gui.add_markdown("Four labs walk through the thesis: pick one to start.")
            self.verdict = gui.add_markdown("", visible=False)
            self.actions = gui.add_button_group("Step", ("Load this step", "Check my result"), visible=False)
            self.moves = gui.add_button_group("Go to", ("Previous", "Next"), visible=False)
        self.choice.on_update(owner._handler(self._on_choice, guarded=False))
        self.actions.on_click(owner._choice_handler(self._on_action, guarded=False))
        self.moves.on_click(owner._choice_handler(self._on_move, guarded=False))

    def state(self) -> dict[str, Any]:
        """What the tab shows: lab name, step, steps, passed steps."""
        return {"lab": None if self.lab is None else self.lab.name, "step": self.step,
                "steps": 0 if self.lab is None else len(self.lab.steps), "passed": sorted(self.passed)}

    def open(self, name: str) -> None:
        """Show lab ``name`` from its first step (the class view pushes labs so)."""
        lab = self.labs.get(name) or self.book.labs().get(name)
        if lab is None:
            raise ValueError(f"lab: no lab '{name}'")
        self.labs[name] = lab
        self._by_title[lab.title] = name
        self.lab, self.step, self.passed = lab, 1, set()
        with self.owner.quietly():
            if lab.title not in self.choice.options:
                self.choice.options = (*self.choice.options, lab.title)
            self.choice.value = lab.title
        self._show()

    def _on_choice(self) -> None:
        title = self.choice.value
        if title == NO_LAB:
            self.lab = None
            self._show()
            return
        if title not in self._by_title:
            raise ValueError(f"lab: unknown choice '{title}'")
        self.open(self._by_title[title])

    def _on_action(self, choice: str) -> None:
        if self.lab is None:
            return
        step = self.lab.steps[self.step - 1]
        if choice == "Load this step":
            apply_setup(self.owner.session, step.setup, (self.lab.name, self.step))
            self.owner.refresh()
            self.owner.say(f"Step {self.step} loaded: {step.change or 'run it'}.")
            self._verdict("")
            return
        results = self.owner.session.results
        result = results[-1] if results else None
        passed, why = judge(self.lab, self.step, result)
        if passed:
            self.book.record_step(self.owner.session.id, self.lab.name, self.step, result.get("run_id") if result else None, why)
            self.passed.add(self.step)
        self._verdict(("✅ Step passed: " if passed else "✖ Not yet: ") + why)
        if passed and self.step < len(self.lab.steps):
            self.step += 1
            self._show(keep_verdict=True)
        else:
            self._show(keep_verdict=True)

    def _on_move(self, choice: str) -> None:
        if self.lab is None:
            return
        self.step = max(1, self.step - 1) if choice == "Previous" else min(len(self.lab.steps), self.step + 1)
        self._show()

    def _verdict(self, text: str) -> None:
        self.verdict.content = text
        self.verdict.visible = bool(text)

    def _show(self, keep_verdict: bool = False) -> None:
        lab = self.lab
        on = lab is not None
        self.progress.visible = self.actions.visible = self.moves.visible = on
        if not keep_verdict:
            self._verdict("")
        if lab is None:
            self.text.content = "Four labs walk through the thesis: pick one to start."
            return
        step = lab.steps[self.step - 1]
        self.progress.value = 100.0 * len(self.passed) / len(lab.steps)
        done = " ✅" if self.step in self.passed else ""
        change = f"  \n**You change:** {step.change}" if step.change else ""
        complete = f"  \n**Lab complete: all {len(lab.steps)} steps passed.**" if len(self.passed) == len(lab.steps) else ""
        self.text.content = (f"**Step {self.step} of {len(lab.steps)} · {step.title}**{done}  \n{step.text}{change}  \n"
                             f"*Passed {len(self.passed)} of {len(lab.steps)} steps.*{complete}")
