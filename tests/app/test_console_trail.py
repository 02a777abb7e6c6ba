"""The base's trail drawn as history + recent: what shows is the session's trail (at most RECENT_POINTS older
points beyond it), and a base driving on sends a few segments a frame, not the whole trail."""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from app.console.trail import RECENT_POINTS, TrailDrawing, segments


class LineHandle:
    """Stands in for viser's line-segment handle: keeps what was sent."""

    def __init__(self) -> None:
        self.points = np.zeros((1, 2, 3))
        self.visible = False
        self.sent: list[int] = []

    def __setattr__(self, name: str, value: Any) -> None:
        if name == "points" and hasattr(self, "sent"):
            self.sent.append(len(value))
        object.__setattr__(self, name, value)


def drawn_points(history: LineHandle, recent: LineHandle) -> list[tuple[float, float]]:
    """The points the two handles draw, in order, history first (recent starts at history's last point)."""
    out: list[tuple[float, float]] = []
    for handle in (history, recent):
        if not handle.visible:
            continue
        pts = [tuple(map(float, s[0, :2])) for s in handle.points] + [tuple(map(float, handle.points[-1, 1, :2]))]
        out += pts if not out else pts[1:]
    return out


def drive(n: int, start: int = 0) -> list[tuple[float, float]]:
    """Points 1 cm apart along a curve (distinct, as the session records them)."""
    k = np.arange(start, start + n)
    return [(0.01 * float(i), 0.2 * float(np.sin(0.01 * i))) for i in k]


def test_a_driving_base_shows_its_trail_and_sends_only_the_recent_points() -> None:
    history, recent = LineHandle(), LineHandle()
    drawing = TrailDrawing(history, recent)
    kept: deque[tuple[float, float]] = deque(maxlen=400)
    sent = 0
    frames = 0
    for i in range(1500):  # 15 m of path, 2 points a frame: the session's trail is full after 200 frames
        kept.append(drive(1, i)[0])
        if i % 2:
            continue
        trail = list(kept)
        drawing.update(trail)
        frames += 1
        shown = drawn_points(history, recent)
        if len(trail) < 2:  # one point is no line: nothing drawn yet
            assert shown == []
            continue
        assert shown[-len(trail):] == trail  # the whole trail, up to the base
        assert len(shown) - len(trail) <= RECENT_POINTS  # and at most that many older points beyond
        sent = sum(history.sent) + sum(recent.sent)
    assert sent / frames < 0.25 * 399  # whole trails each frame would be 399 segments a frame


def test_a_new_run_redraws_the_trail_whole() -> None:
    history, recent = LineHandle(), LineHandle()
    drawing = TrailDrawing(history, recent)
    drawing.update(drive(50))
    drawing.update(drive(55))
    assert drawn_points(history, recent) == drive(55)
    drawing.update([])  # reset: no trail
    assert not history.visible and not recent.visible
    again = drive(3)  # the same start as the run before
    drawing.update(again)
    assert drawn_points(history, recent) == again
    other = drive(10, 500)  # not a continuation of what was drawn
    drawing.update(other)
    assert drawn_points(history, recent) == other


def test_segments_join_the_points_on_the_floor() -> None:
    seg = segments([(0.0, 0.0), (1.0, 0.0), (1.0, 2.0)])
    assert seg.shape == (2, 2, 3)
    assert np.array_equal(seg[:, :, :2], [[[0.0, 0.0], [1.0, 0.0]], [[1.0, 0.0], [1.0, 2.0]]])
    assert np.all(seg[:, :, 2] > 0.0)
