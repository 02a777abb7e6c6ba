"""The base's trail in the scene, drawn as two line sets so that a moving base sends a few segments a frame.

The session keeps the last points of the base's path (one per cm moved, at most 400). Sent whole, a full
trail is 400 segments (9.6 kB) every frame the base moves. Here the older part (*history*) is drawn once,
and only the points added since (*recent*, at most :data:`RECENT_POINTS`) go each frame. When recent is
full, or the trail is not the one before plus new points (a new run), the whole trail becomes the
history again. Meanwhile the history may still show up to :data:`RECENT_POINTS` of the oldest points the
session has since dropped: the drawn trail is then at most that much longer, at its far end.
"""

from __future__ import annotations

from typing import Any

import numpy as np

RECENT_POINTS = 40
"""Points added since the history was drawn that go as the recent part (40 cm of path)."""
TRAIL_Z = 0.005
"""Height (m) of the trail above the floor."""
LOOK_BACK = 64
"""How far from the end of a new trail the last point drawn is looked for (points added in one frame)."""


def segments(points: list[tuple[float, float]]) -> np.ndarray:
    """Line segments (n - 1, 2, 3) joining the points (x, y in m) at :data:`TRAIL_Z`."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    seg = np.zeros((max(0, len(pts) - 1), 2, 3))
    seg[:, 0, :2], seg[:, 1, :2] = pts[:-1], pts[1:]
    seg[:, :, 2] = TRAIL_Z
    return seg


class TrailDrawing:
    """Draws successive trails (lists of (x, y)) on a ``history`` and a ``recent`` line-segment handle."""

    def __init__(self, history: Any, recent: Any) -> None:
        self.history = history
        self.recent = recent
        self._prev: list[tuple[float, float]] = []
        self._split = 0
        """Index in the last trail of the history's last point (where recent begins)."""

    def update(self, trail: list[tuple[float, float]]) -> None:
        if trail and not isinstance(trail[0], tuple):
            trail = [(float(p[0]), float(p[1])) for p in trail]
        if trail == self._prev:
            return
        added = self._added(trail)
        if added is None or len(trail) - 1 - self._split_in(trail, added) > RECENT_POINTS:
            self._draw_history(trail)
        else:
            self._split = self._split_in(trail, added)
            self._show(self.recent, trail[self._split:])
        self._prev = trail

    def _added(self, trail: list[tuple[float, float]]) -> int | None:
        """How many points ``trail`` adds to the last one, or None if it is not the last one (less points dropped
        at its start) plus new points."""
        prev = self._prev
        if not prev or not trail:
            return None
        last = prev[-1]
        for j in range(len(trail) - 1, max(-1, len(trail) - 1 - LOOK_BACK), -1):
            if trail[j] == last:
                dropped = len(prev) - (j + 1)
                if dropped >= 0 and trail[: j + 1] == prev[dropped:]:
                    return len(trail) - 1 - j
                return None
        return None

    def _split_in(self, trail: list[tuple[float, float]], added: int) -> int:
        """Where the history ends in ``trail``: the same point as in the last trail, moved by what was dropped."""
        dropped = len(self._prev) + added - len(trail)
        return max(0, self._split - dropped)

    def _draw_history(self, trail: list[tuple[float, float]]) -> None:
        self._show(self.history, trail)
        self._show(self.recent, [])
        self._split = max(0, len(trail) - 1)

    @staticmethod
    def _show(handle: Any, points: list[tuple[float, float]]) -> None:
        if len(points) < 2:
            if handle.visible:
                handle.visible = False
            return
        handle.points = segments(points)
        handle.visible = True
