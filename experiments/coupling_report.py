"""The coupling study's report section (markdown) from :func:`experiments.coupling_study.coupling_study`'s dict."""

from __future__ import annotations

from typing import Any


def verdict(case: dict[str, Any]) -> str:
    """``wins``, ``loses`` or ``undecided``: whether the advantage's 95 % interval lies above 1, below 1,
    or straddles it."""
    ci = case.get("wholebody_advantage_ci95")
    if ci is None:
        return "undecided"
    if ci[0] > 1.0:
        return "wins"
    if ci[1] < 1.0:
        return "loses"
    return "undecided"


def _fmt(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}g}"


def _ci(ci: list[float] | None) -> str:
    return "-" if ci is None else f"{_fmt(ci[0])}-{_fmt(ci[1])}"


def _method(study: dict[str, Any]) -> list[str]:
    s = study["settings"]
    lim = ", ".join(f"{k} {v:g}" for k, v in s["torque_limits"].items())
    return [
        "Manoeuvres chosen by the coupling torque they produce: the part of each arm joint's inverse-dynamics torque "
        "due to the base's motion (full inverse dynamics minus the inverse dynamics with the base held, along the "
        f"reference), as a fraction of the joint's limit ({lim} N*m, the params file's). PD, decoupled CTP, whole-body "
        "CTP and the saturation-aware whole-body CTP on the same reference, limits, sensor and velocity estimator; "
        f"discrete {s['rate_hz']:g} Hz; CTP Kp {s['ctp_gains']['kp']:g}, Kd {s['ctp_gains']['kd']:g} on every axis; "
        f"PD {s['pd_gains']}. Encoders: {s['noise_counts']} counts, velocity through a first-order filtered derivative "
        f"at {_fmt(s['velocity_filter_hz'])} Hz for every controller. Model error: {100 * s['model_error']:g} % on "
        f"{len(s['perturbed'])} parameters (payload included), one random direction per seed. {s['seeds']} seeds, "
        f"{s['runs']} runs, {s['wall_s']:.0f} s. Advantage: {s['advantage']}; median over seeds and a "
        "distribution-free 95 % interval for the median (order statistics). A case with no random input (ideal "
        "sensors, exact model) is one run: its interval is the value itself.", ""]


def _coupling_table(study: dict[str, Any]) -> list[str]:
    lines = ["| manoeuvre | designed | coupling / limit: waist, shoulder, elbow | coupling acceleration (rad/s^2) | "
             "decoupled error estimate (mrad) | wheel feed-forward / limit |", "|---|---|---|---|---|---|"]
    for name, m in study["manoeuvres"].items():
        f, acc, err = m["coupling_torque_fraction"], m["coupling_acceleration_peak"], m["decoupled_error_estimate"]
        lines.append(f"| {name} | {m['designed_for']} | {f['waist']:.3f}, {f['shoulder']:.3f}, {f['elbow']:.3f} | "
                     + ", ".join(f"{acc[a]:.2g}" for a in ("waist", "shoulder", "elbow")) + " | "
                     + ", ".join(f"{1e3 * err[a]:.2g}" for a in ("waist", "shoulder", "elbow")) + " | "
                     f"{m['feedforward_wheel_fraction']:.2f} |")
    return [*lines, "", "Coupling acceleration: M_aa^-1 times the coupling torque; the decoupled error estimate is it "
            "over Kp, the static error it leaves e'' + Kd e' + Kp e."]


def _results_table(study: dict[str, Any]) -> tuple[list[str], dict[str, list[str]]]:
    lines = ["| manoeuvre | case | seeds | ITAE PD | decoupled | whole-body | sat.-aware | advantage (95 %) | "
             "ITAE saved (95 %) | sat.-aware / whole-body (95 %) | verdict |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    groups: dict[str, list[str]] = {"wins": [], "loses": [], "undecided": []}
    for name, m in study["manoeuvres"].items():
        for case, c in m["sensor_cases"].items():
            v = verdict(c)
            groups[v].append(f"{name} / {case} ({_fmt(c['wholebody_advantage_median'])}x, "
                             f"{_ci(c['wholebody_advantage_ci95'])})")
            lines.append(
                f"| {name} | {case} | {c['seeds']} | {_fmt(c['pd_itae_total_median'])} | "
                f"{_fmt(c['ctp_decoupled_itae_total_median'])} | {_fmt(c['ctp_wholebody_itae_total_median'])} | "
                f"{_fmt(c['ctp_wholebody_saturation_itae_total_median'])} | {_fmt(c['wholebody_advantage_median'])} "
                f"({_ci(c['wholebody_advantage_ci95'])}) | {_fmt(c.get('wholebody_itae_saving_median'))} "
                f"({_ci(c.get('wholebody_itae_saving_ci95'))}) | {_fmt(c['saturation_aware_vs_wholebody_median'])} "
                f"({_ci(c['saturation_aware_vs_wholebody_ci95'])}) | {v} |")
    return [*lines, "", "ITAE: medians of the total over the five axes (rad*s and m*s); ITAE saved: decoupled minus "
            "whole-body per seed."], groups


def _estimator(study: dict[str, Any]) -> list[str]:
    est = study["estimator"]
    lines = ["Velocity estimators, the same for every controller (3-count encoders at 1 kHz on the manoeuvres' "
             "true trajectories, the loop's own sensor code): velocity-error RMS in counts per period over every "
             "axis, manoeuvre and seed, and the whole-body advantage each gives on "
             f"{est.get('sensitivity_manoeuvre', '-')} (encoders, exact model):", "",
             "| estimator | velocity error RMS (counts/period) | advantage (95 %) | decoupled ITAE | whole-body ITAE |",
             "|---|---|---|---|---|"]
    sens = est.get("sensitivity", {})
    for label, rms in est["rms_counts_per_period"].items():
        row = sens.get(label, {})
        mark = " (chosen)" if label == est["chosen"] else ""
        lines.append(f"| {label}{mark} | {rms:.3g} | {_fmt(row.get('wholebody_advantage_median'))} "
                     f"({_ci(row.get('wholebody_advantage_ci95'))}) | {_fmt(row.get('decoupled_itae_median'))} | "
                     f"{_fmt(row.get('wholebody_itae_median'))} |")
    for label, row in sens.items():
        if label not in est["rms_counts_per_period"]:
            lines.append(f"| {label} | - | {_fmt(row['wholebody_advantage_median'])} "
                         f"({_ci(row['wholebody_advantage_ci95'])}) | {_fmt(row['decoupled_itae_median'])} | "
                         f"{_fmt(row['wholebody_itae_median'])} |")
    return lines


def _gains(study: dict[str, Any]) -> list[str]:
    g = study.get("gain_sensitivity") or {}
    if not g:
        return []
    lines = [f"CTP gains on {g['manoeuvre']} ({g['case']}, exact model):", "",
             "| gains | advantage (95 %) | decoupled ITAE | whole-body ITAE |", "|---|---|---|---|"]
    for label, row in g["by_gains"].items():
        lines.append(f"| {label} | {_fmt(row['wholebody_advantage_median'])} ({_ci(row['wholebody_advantage_ci95'])}) | "
                     f"{_fmt(row['decoupled_itae_median'])} | {_fmt(row['wholebody_itae_median'])} |")
    return [*lines, ""]


def coupling_markdown(study: dict[str, Any], heading: str = "##") -> str:
    """The report section: method, coupling per manoeuvre, advantages with intervals, estimators, verdicts."""
    results, groups = _results_table(study)
    lines = [f"{heading} Whole-body vs decoupled CTP: a designed experiment", "", *_method(study),
             *_coupling_table(study), "", *results, "", *_estimator(study), "", *_gains(study)]
    lines.append(f"**Whole-body wins** (95 % interval above 1) in: {'; '.join(groups['wins']) or 'no case'}.")
    lines.append(f"**It loses** (interval below 1) in: {'; '.join(groups['loses']) or 'no case'}.")
    lines.append(f"**Undecided** (interval straddles 1) in: {'; '.join(groups['undecided']) or 'no case'}.")
    return "\n".join(lines) + "\n"
