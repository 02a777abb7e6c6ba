"""Frames over the console's link as changes: the console always rebuilds exactly the server's frame."""

from __future__ import annotations

import pickle
from typing import Any

import numpy as np

from app.console.frame_delta import FrameReceiver, FrameSender


def _rows(n: int, offset: float = 0.0) -> np.ndarray:
    t = np.arange(n) * 0.02
    return np.column_stack([t, np.sin(t) + offset, np.cos(t)])


def _snap(trail: list[tuple[float, float]]) -> dict[str, Any]:
    return {"t": 1.0, "trail": list(trail)}


def _send(sender: FrameSender, receiver: FrameReceiver, snap: dict[str, Any], window: np.ndarray | None) -> tuple[Any, ...]:
    """One frame over a pipe's worth of pickling; (part sent, snapshot rebuilt, window rebuilt)."""
    serial, sent_snap, part = pickle.loads(pickle.dumps(sender.encode(receiver.serial, snap, window)))
    got_snap, got_window = receiver.decode(serial, sent_snap, part)
    return part, got_snap, got_window


def test_growing_rows_go_as_the_new_rows_only_and_rebuild_exactly() -> None:
    sender, receiver = FrameSender(), FrameReceiver()
    part, _, got = _send(sender, receiver, _snap([]), _rows(10))
    assert part[0] == "all" and np.array_equal(got, _rows(10))
    for n in (13, 13, 40):
        part, _, got = _send(sender, receiver, _snap([]), _rows(n))
        assert part[0] == "more" and part[2].shape[0] <= n - 10
        assert np.array_equal(got, _rows(n))
    part, _, got = _send(sender, receiver, _snap([]), None)  # a frame without plots: nothing of them
    assert part is None and got is None
    part, _, got = _send(sender, receiver, _snap([]), _rows(41))
    assert part[0] == "more" and part[2].shape[0] == 1 and np.array_equal(got, _rows(41))


def test_thinned_rows_and_a_new_run_at_the_same_times_go_whole() -> None:
    sender, receiver = FrameSender(), FrameReceiver()
    _send(sender, receiver, _snap([]), _rows(40))
    thinned = _rows(40)[::2]
    part, _, got = _send(sender, receiver, _snap([]), thinned)
    assert part[0] == "all" and np.array_equal(got, thinned)
    _send(sender, receiver, _snap([]), _rows(30))
    rerun = _rows(35, offset=1.0)  # same times, other values: not a continuation
    part, _, got = _send(sender, receiver, _snap([]), rerun)
    assert part[0] == "all" and np.array_equal(got, rerun)


def test_an_unchanged_trail_is_left_out_and_filled_in() -> None:
    sender, receiver = FrameSender(), FrameReceiver()
    trail = [(0.0, 0.0), (0.01, 0.0)]
    serial, snap, _ = sender.encode(receiver.serial, _snap(trail), None)
    assert snap["trail"] == trail
    assert receiver.decode(serial, snap, None)[0]["trail"] == trail
    serial, snap, _ = sender.encode(receiver.serial, _snap(trail), None)
    assert snap["trail"] is None
    assert receiver.decode(serial, snap, None)[0]["trail"] == trail
    moved = [*trail, (0.02, 0.0)]
    _, got, _ = _send(sender, receiver, _snap(moved), None)
    assert got["trail"] == moved


def test_a_frame_the_console_missed_makes_the_next_one_whole() -> None:
    sender, receiver = FrameSender(), FrameReceiver()
    trail = [(0.0, 0.0), (0.5, 0.1)]
    _send(sender, receiver, _snap(trail), _rows(10))
    sender.encode(receiver.serial, _snap(trail), _rows(20))  # its reply lost on the way (a timeout)
    serial, snap, part = sender.encode(receiver.serial, _snap(trail), _rows(25))
    assert part is not None and part[0] == "all" and snap["trail"] == trail
    got_snap, got = receiver.decode(serial, snap, part)
    assert np.array_equal(got, _rows(25)) and got_snap["trail"] == trail


def test_a_part_that_does_not_fit_is_refused_not_drawn() -> None:
    """A "more" part on rows the receiver does not hold (it cannot happen while serials match) draws nothing and
    asks for everything again."""
    receiver = FrameReceiver()
    receiver.decode(0, _snap([]), ("all", _rows(10), None))
    _, window = receiver.decode(1, _snap([]), ("more", 7, _rows(3)))
    assert window is None and receiver.serial == -1
