"""The scene sends a base frame's position and heading each only when it changed by more than DRAW_TOL."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
import viser

from app.console.scene import DRAW_TOL, RobotScene

AXES = ["base_linear", "base_angular", "waist", "shoulder", "elbow"]


class Recorder:
    """Stands in for a scene frame: records which properties were set."""

    def __init__(self) -> None:
        object.__setattr__(self, "sets", [])

    def __setattr__(self, name: str, value: Any) -> None:
        self.sets.append(name)


def _snap(x: float, y: float, phi: float) -> dict[str, Any]:
    return {"axes": AXES, "position": [0.0, phi, 0.1, 0.2, -0.3], "reference": [0.0, phi, 0.1, 0.2, -0.3],
            "base_xy": [x, y], "model": "mobile_manipulator", "controller": "pd", "trail": [],
            "active_disturbances": []}


@pytest.fixture
def scene() -> Iterator[RobotScene]:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield RobotScene(server, target_xy=None)
    server.stop()


def test_a_base_that_only_moves_or_only_turns_sends_only_that(scene: RobotScene) -> None:
    base = scene.base = Recorder()  # type: ignore[assignment]
    scene.update(_snap(0.0, 0.0, 0.0))
    assert sorted(base.sets) == ["position", "wxyz"]
    base.sets.clear()
    scene.update(_snap(0.5, 0.0, 0.0))  # drives straight on
    assert base.sets == ["position"]
    base.sets.clear()
    scene.update(_snap(0.5, 0.0, 0.3))  # turns on the spot
    assert base.sets == ["wxyz"]
    base.sets.clear()
    scene.update(_snap(0.5 + 0.5 * DRAW_TOL, 0.0, 0.3 + 0.5 * DRAW_TOL))  # under a pixel: nothing
    assert base.sets == []
    scene.update(_snap(0.5 + 2.0 * DRAW_TOL, 0.0, 0.3))
    assert base.sets == ["position"]
