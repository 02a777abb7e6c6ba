"""Every CSV the project writes reads back as numbers: each numeric cell parses with ``float()``.

NumPy 2's ``repr(np.float64(0.5))`` is ``np.float64(0.5)``; a writer that
formats NumPy scalars with ``repr`` writes text no spreadsheet reads. Each
file below is written by the project's own code path (tuning, a trace, the
robustness study, the slip study, the class results); label columns are
named and every other cell must be a float.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from app.cli import main
from experiments.slip_study import CONTROLLERS, MM_AXES, PLANTS, TIMINGS, Cell, write_report
from sim.scenario import ControllerSpec, Scenario, TimingSpec
from sim.simulation import Simulation


def numeric_columns(text: str, labels: set[str] = frozenset(), optional: set[str] = frozenset()) -> dict[str, list[float]]:
    """Columns of a CSV as floats; ``labels`` are text columns, ``optional`` cells may be empty (no value)."""
    rows = list(csv.DictReader(io.StringIO(text)))
    assert rows, "no data rows"
    assert "np." not in text
    out: dict[str, list[float]] = {}
    for name in rows[0]:
        if name in labels:
            continue
        cells = [r[name] for r in rows]
        if name in optional:
            cells = [c for c in cells if c != ""]
        out[name] = [float(c) for c in cells]  # raises on anything that is not a number
    return out


def test_the_wrong_format_is_caught() -> None:
    """The check itself: NumPy 2's repr of a float is refused."""
    with pytest.raises(ValueError):
        float(repr(np.float64(0.25)))
    with pytest.raises((AssertionError, ValueError)):
        numeric_columns(f"kp\n{np.float64(0.25)!r}\n")


def test_tune_points_csv_is_numbers(tmp_path: Path) -> None:
    out = tmp_path / "tune"
    assert main(["tune", "--axis", "shoulder", "--points", "3", "--rounds", "2", "--duration", "0.5", "--inline",
                 "--out", str(out)]) == 0
    cols = numeric_columns((out / "points_shoulder_pd.csv").read_text())
    assert set(cols) == {"round", "kp", "kd", "itae", "iae", "ise", "diverged"}
    assert 9 <= len(cols["kp"]) <= 2 * 9 and all(k >= 0.0 for k in cols["kp"]) and max(cols["kp"]) > 0.0
    assert set(cols["round"]) <= {0.0, 1.0} and set(cols["diverged"]) <= {0.0, 1.0}
    assert all(math.isfinite(x) and x >= 0.0 for x in cols["itae"])


def test_trace_csv_is_numbers() -> None:
    sc = Scenario(name="csv", model="arm", controller=ControllerSpec(kind="none"), timing=TimingSpec(duration=0.05))
    trace = Simulation(sc).run()
    cols = numeric_columns(trace.to_csv())
    assert len(cols["t"]) == trace.t.size and all(math.isfinite(x) for c in cols.values() for x in c)


def test_console_download_csv_is_numbers() -> None:
    """The console's download: the trace CSV with units in its header."""
    from app.lab.downloads import csv_with_units

    sc = Scenario(name="csv", model="mobile_manipulator", controller=ControllerSpec(kind="none"),
                  timing=TimingSpec(duration=0.02))
    trace = Simulation(sc).run()
    cols = numeric_columns(csv_with_units(trace.to_csv(), tuple(trace.axes)))
    assert len(cols) == len(trace.to_csv().splitlines()[0].split(",")) and all(len(c) == trace.t.size for c in cols.values())


def test_robustness_runs_csv_is_numbers(tmp_path: Path) -> None:
    overlay = tmp_path / "identified.yaml"
    overlay.write_text(yaml.safe_dump({"arm.m2": 0.64}))
    out = tmp_path / "rob"
    assert main(["robustness", "--samples", "1", "--levels", "20", "--identified", str(overlay), "--quiet",
                 "--out", str(out)]) == 0
    cols = numeric_columns((out / "runs.csv").read_text(), labels={"model", "controller", "manoeuvre", "status"},
                            optional={"t_fail"})
    assert set(cols["level"]) == {0.0, 20.0} and all(x > 0.0 for x in cols["itae_total"])


def test_slip_study_csv_is_numbers(tmp_path: Path) -> None:
    """NumPy scalars in, plain numbers out."""
    rng = np.random.default_rng(0)
    cells = {t: {c: {p: Cell({a: np.float64(rng.uniform(0.1, 1.0)) for a in MM_AXES}, "finished", np.float64(0.0))
                     for p in PLANTS} for c in CONTROLLERS} for t in TIMINGS}
    write_report(cells, tmp_path)
    cols = numeric_columns((tmp_path / "slip_cost.csv").read_text(), labels={"timing", "controller", "axis"})
    assert len(cols["ratio"]) == len(TIMINGS) * len(CONTROLLERS) * len(MM_AXES)
    np.testing.assert_allclose(cols["ratio"], np.array(cols["itae_slip"]) / np.array(cols["itae_no_slip"]), rtol=1e-12)
