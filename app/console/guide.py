"""What the console tells a student before and while they act: where to start, why PD leaves an offset,
and for each of the thesis's checks what it should show and the number it is held to (the checks
themselves are :mod:`experiments.validation`; these are their words for a student)."""

from __future__ import annotations

START_HERE = """**Start here.** The robot on the right is yours alone (one per browser tab).

1. Press **Run**: PD steps every axis; the **Live plots** tab shows position (solid) against the
   reference (dashed), in rad (m for base linear) over run time in s.
2. Change a gain (slider in decades, exact value in the box under it) and watch the error and the
   ITAE (∫ t·|error| dt, lower is better) change; **Reset** starts over with your settings.
3. **Thesis model checks** each load their own open-loop scenario and say what they should show;
   Reset brings your controller and gains back.
4. **Torques** shows what each motor is asked for; the **Results** tab compares finished runs.
5. Scripts: the REST API (docs at `/docs` on the API port) drives this same session."""

PD_NOTE = ("*PD has no gravity term: a joint that carries weight settles where Kp × error balances the gravity "
           "torque, so the shoulder and elbow stop short of their steps by about (gravity torque) / Kp rad. "
           "That offset is correct physics, not a bug: raise Kp to shrink it, or choose CTP, whose model "
           "cancels gravity.*")

OPEN_LOOP_CHECK = "No controller runs in this check: the motors get the scenario's fixed torques."

CHECK_GUIDE: dict[str, str] = {
    "v1_arm_vertical": ("The arm starts exactly upright with no torque: it should stay up (within 1e-6 rad for "
                        "1 s) until round-off tips it, then fall, swing and come to rest hanging "
                        "(shoulder at −π/2 and elbow straight, within 5e-3 rad); the waist never moves."),
    "v2_arm_horizontal": ("Released horizontal, the arm swings down past hanging, swings at least twice (a period "
                          "is found) and friction brings it to rest hanging within 5e-3 rad."),
    "v3_arm_elbow_pulse": ("At rest until the torque pulse on the elbow (still within 1e-9 rad); then both the "
                           "elbow and, through the coupling, the shoulder deflect by more than 1e-3 rad."),
    "v4_base_forward": ("+1 N·m on both wheels: the base drives straight along its heading (sideways drift under "
                        "1e-9 m, heading unchanged) and its speed rises as a first-order lag to the terminal speed "
                        "(τr/2Rr + τl/2Rl)/Cv, held to 0.1 %; the path length follows the exponential within 1e-6 m."),
    "v5_base_backward": ("Both wheels backward with the base at 45°: the same first-order drive, backwards along "
                         "the 45° heading, terminal speed (τr/2Rr + τl/2Rl)/Cv within 0.1 %."),
    "v6_base_turn": ("Opposite wheel torques: the base turns in place (its centre moves under 1e-9 m), "
                     "counter-clockwise by more than 1 rad, at the terminal rate L(τr/2Rr − τl/2Rl)/Cω within 0.1 %."),
    "v7_mm_arm_falls": ("The arm falls from horizontal on the free base: its reaction pushes the base back and forth "
                        "(> 1e-4 m). No outside force acts, so the base ends where impulse / Cv = 0 puts it (within "
                        "2e-4 m), at rest, heading unchanged, the arm hanging within 5e-3 rad."),
    "v8_mm_push_arm": ("3 N on link 3 from 3.0 to 3.1 s (0.3 N·s): at rest before it (1e-9 rad), then shoulder and "
                       "elbow are disturbed (> 1e-4 rad) and return; the base ends displaced by impulse / Cv "
                       "(within 2e-4 m + 0.1 %), at rest."),
    "v9_mm_push_base": ("1 N along the heading from 3.0 to 3.1 s (0.1 N·s): the base slides by impulse / Cv (within "
                        "2e-4 m + 0.1 %) and stops; shoulder and elbow are disturbed briefly (> 1e-4 rad)."),
    "v10_slip_turn": ("On the slipping base, ±4 N·m on the wheels, 1.24 × the breakaway torque μ m g (wheelbase/2) "
                      "R/L: the base breaks away and turns in place at the rate where the drive moment equals the "
                      "four wheels' Coulomb moment plus Cω ω (within 0.1 %); at 0.9 of the breakaway torque it only "
                      "creeps."),
}


def check_guide(name: str | None) -> str:
    """Markdown for a loaded check (empty when none is loaded)."""
    if not name:
        return ""
    what = CHECK_GUIDE.get(name, "")
    return f"**Expect:** {what}  \n{OPEN_LOOP_CHECK}" if what else OPEN_LOOP_CHECK
