"""The console's stand-ins for the sessions, over a real pipe: what they may reach, and how refusals cross."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from app.console.link import LinkClosedError
from app.console.remote import RemoteManager, SessionBridge
from app.lab.protocol import SessionError, SessionLimitError
from app.lab.session_manager import SessionManager
from tests.app.support.bridged import bridged


@pytest.fixture
def remote() -> Iterator[tuple[RemoteManager, SessionBridge, SessionManager]]:
    manager = SessionManager(max_sessions=2)
    with bridged(manager) as (source, bridge):
        yield source, bridge, manager


def test_a_console_session_is_the_managers_and_only_its_interface_crosses(
        remote: tuple[RemoteManager, SessionBridge, SessionManager]) -> None:
    source, bridge, manager = remote
    tab = source.create(owner="browser-1")
    real = manager.get(tab.id)
    assert real is not None and real.owner == "browser-1" and bridge.session_ids() == [tab.id]
    tab.set_speed(2.0)
    assert real.speed == 2.0 and tab.speed == 2.0 and tab.version == real.version
    with pytest.raises(AttributeError):
        _ = tab.secret  # not part of what the console may read
    with pytest.raises(AttributeError):
        bridge.handle(tab.id, "secret", (), {})
    with pytest.raises(AttributeError):
        bridge.handle(tab.id, "__class__", (), {})
    other = manager.create()  # a session made over REST: the console cannot reach it
    with pytest.raises(SessionError, match="not the console's"):
        bridge.handle(other.id, "snapshot", (), {})
    assert source.delete(tab.id) and manager.get(tab.id) is None and manager.get(other.id) is other


def test_refusals_cross_as_their_own_type_and_message(remote: tuple[RemoteManager, SessionBridge, SessionManager]) -> None:
    source, _, manager = remote
    tab = source.create(owner="browser-1")
    with pytest.raises(SessionError, match=r"speed: must be between 0\.25 and 4"):
        tab.set_speed(10.0)
    with pytest.raises(ValueError, match="kp"):  # pydantic's refusal, named by field
        tab.set_gains({"waist": {"kp": -1.0, "kd": 1.0}})
    with pytest.raises(SessionError, match="unknown axis"):
        tab.set_gains({"wrist": {"kp": 1.0, "kd": 1.0}})
    source.create(owner="browser-2")
    with pytest.raises(SessionLimitError, match="the lab is full"):
        source.create(owner="browser-3")
    assert len(manager.list()) == 2


def test_frames_come_in_one_call_and_mark_sessions_gone(remote: tuple[RemoteManager, SessionBridge, SessionManager]) -> None:
    source, _, manager = remote
    a, b = source.create(owner="a"), source.create(owner="b")
    manager.delete(b.id)  # expired on the server: still drawn, marked gone
    (alive_a, snap_a, window_a), (alive_b, snap_b, window_b) = source.frames([(a, True), (b, False)])  # type: ignore[misc]
    assert alive_a and not alive_b and snap_a["id"] == a.id and snap_b["id"] == b.id
    assert window_a is not None and window_a.ndim == 2 and window_b is None
    source.delete(b.id)
    assert source.frames([(b, False)]) == [None]  # no longer the console's


def test_a_closed_link_refuses_calls_with_a_message() -> None:
    manager = SessionManager()
    with bridged(manager) as (source, _):
        tab = source.create()
        source._link.close()
        with pytest.raises(LinkClosedError, match="reload the page"):
            tab.run()
