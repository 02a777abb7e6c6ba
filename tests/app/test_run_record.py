"""A run's record keeps every sample once, in order, across its storage blocks."""

from __future__ import annotations

import numpy as np

from app.lab.run_record import RunRecord


def chunks(sizes: list[int], width: int) -> list[dict[str, np.ndarray]]:
    """Chunks as Simulation.advance returns them: each later chunk starts with the previous chunk's last row."""
    out, start = [], 0
    for i, n in enumerate(sizes):
        first = start if i == 0 else start - 1
        idx = np.arange(first, start + n, dtype=float)
        out.append({"t": 1e-3 * idx, **{k: np.outer(idx, np.arange(1, width + 1)) for k in ("y", "r", "rd", "pm", "tau", "u")}})
        start += n
    return out


def test_samples_cross_block_boundaries_without_gaps_or_repeats() -> None:
    sizes = [1, 10, RunRecord.BLOCK_ROWS - 11, 1, 3 * RunRecord.BLOCK_ROWS + 5, 7]
    record = RunRecord()
    for c in chunks(sizes, width=4):
        record.add(c)
    total = sum(sizes)
    got = record.samples()
    assert record.n == total
    assert np.array_equal(got["t"], 1e-3 * np.arange(total))
    assert np.array_equal(got["y"], np.outer(np.arange(total), np.arange(1, 5)))
    assert got["u"].shape == (total, 4)


def test_samples_are_copies() -> None:
    record = RunRecord()
    record.add(chunks([100], width=2)[0])
    got = record.samples()
    got["t"][:] = -1.0
    assert record.samples()["t"][0] == 0.0


def test_the_plots_keep_the_whole_run_at_a_bounded_size() -> None:
    from app.lab.run_record import LiveView

    view = LiveView(("waist",), plot_rows=500, plot_rate_hz=50.0, trail_points=10)
    dt = 1e-3
    for k in range(300):  # a 30 s run in 0.1 s chunks of 1 kHz samples
        t = (k * 100 + np.arange(101)) * dt
        y = np.column_stack([np.where(t >= 1.0, 0.5, 0.0), np.zeros_like(t)])
        view.add({"t": t, "y": y, "r": np.full((t.size, 1), 0.5)})
    rows = view.plot.window()
    assert rows.shape[0] <= 500 and rows.shape[1] == 5
    assert rows[0, 0] == 0.0 and rows[-1, 0] > 29.8  # from the start to the end, not the last 10 s
    gaps = np.diff(rows[:, 0])
    assert gaps.min() > 0 and gaps.max() <= 4 * 1.0 / 50.0 + 1e-9  # evenly thinned: 50 Hz halved twice at most
    assert rows[rows[:, 0] < 1.0, 1].max() == 0.0 and rows[rows[:, 0] >= 1.0, 1].min() == 0.5  # the step at t = 1 s
