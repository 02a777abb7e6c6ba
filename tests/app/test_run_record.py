"""A run's record keeps every sample once, in order, across its storage blocks."""

from __future__ import annotations

import numpy as np

from app.lab.session import RunRecord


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
