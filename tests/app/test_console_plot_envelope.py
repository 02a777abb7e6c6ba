"""What the live plots send: every extreme kept per bucket, points in their own bucket, float32 close to the value."""

from __future__ import annotations

import numpy as np
import pytest

from app.console.plot_envelope import BUCKETS, PlotEnvelope, envelope


def _buckets(t: np.ndarray, width: float) -> np.ndarray:
    return np.floor(t / width).astype(int)


def _source_buckets(rows: np.ndarray, sent: np.ndarray, width: float) -> np.ndarray:
    """The bucket of each sent point: that of the row nearest in time (float32 may move a time onto an edge)."""
    nearest = np.abs(rows[:, 0][None, :] - sent[:, 0].astype(float)[:, None]).argmin(axis=1)
    return _buckets(rows[nearest, 0], width)


def _extremes_by_bucket(rows: np.ndarray, buckets: np.ndarray) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per bucket, each series' smallest and largest value, by a plain loop over the rows."""
    out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for row, b in zip(rows, buckets, strict=True):
        lo, hi = out.get(int(b), (np.full(row.size - 1, np.inf), np.full(row.size - 1, -np.inf)))
        out[int(b)] = (np.minimum(lo, row[1:]), np.maximum(hi, row[1:]))
    return out


def keeps_extremes(rows: np.ndarray, sent: np.ndarray, width: float) -> bool:
    """Whether ``sent`` shows, in every bucket, exactly the extremes ``rows`` has there (to float32)."""
    want = _extremes_by_bucket(rows, _buckets(rows[:, 0], width))
    got = _extremes_by_bucket(sent.astype(float), _source_buckets(rows, sent, width))
    if want.keys() != got.keys():
        return False
    return all(np.allclose(want[b][0], got[b][0], rtol=1e-6, atol=1e-30)
               and np.allclose(want[b][1], got[b][1], rtol=1e-6, atol=1e-30) for b in want)


@pytest.fixture
def run_rows() -> np.ndarray:
    """A 20 s run at 50 Hz: noisy steps on 20 series, one single-sample spike."""
    rng = np.random.default_rng(7)
    t = np.arange(1000) * 0.02
    y = np.where(t[:, None] > 1.0, 0.5, 0.0) + rng.normal(0.0, 0.01, (t.size, 20))
    y[613, 4] = 3.0  # one sample, far off: a plot must still show it
    return np.column_stack([t, y])


def test_every_bucket_keeps_each_series_extremes_and_sends_at_most_two_points(run_rows: np.ndarray) -> None:
    span = 20.0
    sent = envelope(run_rows, span)
    width = span / BUCKETS
    assert sent.dtype == np.float32 and sent.shape[1] == run_rows.shape[1]
    assert sent.shape[0] <= 2 * BUCKETS < run_rows.shape[0]
    assert np.bincount(_source_buckets(run_rows, sent, width)).max() <= 2
    assert keeps_extremes(run_rows, sent, width)
    assert sent[:, 5].max() == pytest.approx(3.0)  # the spike


def test_each_point_is_a_row_time_and_values_of_its_own_bucket(run_rows: np.ndarray) -> None:
    span = 20.0
    width = span / BUCKETS
    sent = envelope(run_rows, span).astype(float)
    row_bucket = _buckets(run_rows[:, 0], width)
    for point, b in zip(sent, _source_buckets(run_rows, sent, width), strict=True):
        mine = run_rows[row_bucket == b]
        assert np.min(np.abs(mine[:, 0] - point[0])) <= 1e-6 * max(1.0, point[0])  # the time of one of its rows
        for j in range(1, run_rows.shape[1]):  # each value is one the series took in that bucket
            assert np.min(np.abs(mine[:, j] - point[j])) <= 1e-6 * max(1.0, abs(point[j]))
    assert np.all(np.diff(sent[:, 0]) >= 0.0)  # time stays ascending (uPlot's x)


def test_sparse_rows_go_as_they_are_within_float32_rounding() -> None:
    t = np.array([0.0, 0.5, 0.51, 3.0])
    rows = np.column_stack([t, [1.0, -2.0, 1e-3, 123.456], [0.1, 0.2, 0.3, 0.4]])
    sent = envelope(rows, 20.0)  # buckets of 0.1 s: at most two rows in any
    assert sent.shape == rows.shape
    assert np.all(np.abs(sent.astype(float) - rows) <= 2.0**-24 * np.abs(rows))


def test_the_order_in_a_bucket_follows_the_data() -> None:
    t = np.linspace(0.0, 0.09, 10)  # one bucket of a 20 s plot
    rising, falling = np.linspace(0.0, 1.0, 10), np.linspace(1.0, 0.0, 10)
    sent = envelope(np.column_stack([t, rising, falling]), 20.0)
    assert sent.shape[0] == 2
    assert list(sent[:, 1]) == [0.0, 1.0] and list(sent[:, 2]) == [1.0, 0.0]
    assert sent[0, 0] == pytest.approx(0.0) and sent[1, 0] == pytest.approx(0.09)


def test_a_stride_thinning_loses_the_spike_and_the_check_says_so(run_rows: np.ndarray) -> None:
    """The extremes check must fail an answer that drops samples blindly (every 5th row)."""
    width = 20.0 / BUCKETS
    assert not keeps_extremes(run_rows, run_rows[::5].astype(np.float32), width)


def test_empty_and_unknown_spans_are_sent_unthinned() -> None:
    assert envelope(np.zeros((0, 3)), 20.0).shape == (0, 3)
    rows = np.column_stack([np.linspace(0.0, 1.0, 50), np.arange(50.0)])
    assert envelope(rows, 0.0).shape == rows.shape


def test_the_envelope_of_growing_rows_redone_at_the_end_is_the_whole_one(run_rows: np.ndarray) -> None:
    """A tab's rows grow a few at a time, are thinned when full, start again on a new run: the points sent are
    always those of the whole rows."""
    cache = PlotEnvelope()
    for n in (*range(1, 400, 3), 400, 400, 401, 650, 1000):
        assert np.array_equal(cache.update(run_rows[:n], 20.0), envelope(run_rows[:n], 20.0)), n
    thinned = run_rows[::2]
    assert np.array_equal(cache.update(thinned, 20.0), envelope(thinned, 20.0))
    rerun = run_rows[:300].copy()
    rerun[150:, 1:] += 1.0  # the same times and start, other values after: a new run
    cache.update(run_rows[:200], 20.0)
    assert np.array_equal(cache.update(rerun, 20.0), envelope(rerun, 20.0))
    assert np.array_equal(cache.update(run_rows[:300], 30.0), envelope(run_rows[:300], 30.0))  # a new span
