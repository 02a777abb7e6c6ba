"""The sessions of the server process, seen from the console process.

:class:`SessionBridge` (server process) answers the console's calls on the real
:class:`~app.lab.session.SessionManager` and its sessions, and keeps the sessions the console
created until the console deletes them (an expired session is still drawn, marked ended, as
in one process). :class:`RemoteManager` and :class:`RemoteSession` (console process) stand
in for them with the part of their interface the console uses; each read or action is one
call over the link, and the frames of all tabs (snapshot, plot window, whether the session is
still managed) are one call per publishing period, each with only what changed since the
tab's frame before (:mod:`app.console.frame_delta`). What may cross the link is the session
interface :class:`~app.lab.protocol.LabSession` (its methods and attributes), nothing else.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from app.console.frame_delta import FrameReceiver, FrameSender
from app.console.link import LinkClient
from app.lab.labs import Lab, LabBook
from app.lab.protocol import SESSION_ACTIONS, SESSION_VALUES, SessionError
from app.lab.session import LiveSession
from app.lab.session_manager import SessionManager

INLINE_CALLS = frozenset({"frames", "get", "snapshot", "plot_window", *SESSION_VALUES})
"""Quick reads, answered in the link's receiver thread."""
MANAGER = "manager"
STORE = "store"
FRAMES = "frames"
LABS = "labs"
LAB_CALLS = frozenset({"labs", "record_step", "class_state", "set_name"})
"""What the console may ask of the lab book (:class:`~app.lab.labs.LabBook`)."""


class SessionBridge:
    """Server side: the console's calls on the manager, its sessions and the run store."""

    def __init__(self, manager: SessionManager) -> None:
        self.manager = manager
        self._lock = threading.Lock()
        self._sessions: dict[str, LiveSession] = {}
        self._senders: dict[str, FrameSender] = {}
        self._labs: LabBook | None = None

    def lab_book(self) -> LabBook:
        """The labs and finished steps, in the run store's file (made on first use)."""
        if self._labs is None:
            store = self.manager.store
            self._labs = LabBook(None if store is None else store.path)
        return self._labs

    def session_ids(self) -> list[str]:
        """Ids of the sessions the console holds (one per tab)."""
        with self._lock:
            return list(self._sessions)

    def _session(self, session_id: str) -> LiveSession:
        with self._lock:
            session = self._sessions.get(session_id)
        if session is None:
            raise SessionError(f"session '{session_id}' is not the console's; reload the page")
        return session

    def handle(self, target: str, name: str, args: tuple[Any, ...], kwargs: dict[str, Any]) -> Any:
        if target == MANAGER:
            return self._manager_call(name, *args, **kwargs)
        if target == STORE:
            if name != "trace" or self.manager.store is None:
                raise AttributeError(f"the run store has no '{name}' for the console")
            return self.manager.store.trace(*args)
        if target == FRAMES:
            return self._frames(*args)
        if target == LABS:
            if name not in LAB_CALLS:
                raise AttributeError(f"the lab book has no '{name}' for the console")
            return getattr(self.lab_book(), name)(*args, **kwargs)
        session = self._session(target)
        if name in SESSION_ACTIONS:
            return getattr(session, name)(*args, **kwargs)
        if name in SESSION_VALUES:
            return getattr(session, name)
        raise AttributeError(f"a session has no '{name}' for the console")

    def _frames(self, wanted: list[tuple[str, bool, int]]) -> list[tuple[Any, ...] | None]:
        """Per (session id, plots, last frame the tab applied): the manager's frame as a delta on that one
        (serial, still managed, snapshot, window part) and the session's count of results (None: not the
        console's)."""
        with self._lock:
            found = [(self._sessions.get(sid), plots, seen) for sid, plots, seen in wanted]
            senders = [None if s is None else self._senders.setdefault(s.id, FrameSender()) for s, _, _ in found]
        known = [(s, plots) for s, plots, _ in found if s is not None]
        frames = iter(self.manager.frames(known))
        out: list[tuple[Any, ...] | None] = []
        for (session, _, seen), sender in zip(found, senders, strict=True):
            if session is None or sender is None:
                out.append(None)
                continue
            alive, snap, window = next(frames)
            serial, snap, part = sender.encode(seen, snap, window)
            out.append((serial, alive, snap, part, len(session.results)))
        return out

    def _manager_call(self, name: str, *args: Any, **kwargs: Any) -> Any:
        if name == "create":
            session = self.manager.create(**kwargs)
            with self._lock:
                self._sessions[session.id] = session
            return session.id
        if name == "get":
            return self.manager.get(*args) is not None
        if name == "delete":
            (session_id,) = args
            with self._lock:
                self._sessions.pop(session_id, None)
                self._senders.pop(session_id, None)
            return self.manager.delete(session_id)
        raise AttributeError(f"the session manager has no '{name}' for the console")

    def release_all(self) -> int:
        """Delete every session the console still holds (it stopped or died); how many."""
        with self._lock:
            ids, self._sessions, self._senders = list(self._sessions), {}, {}
        return sum(self.manager.delete(sid) for sid in ids)


class RemoteStore:
    """The run store's ``trace(run_id)``, over the link."""

    def __init__(self, link: LinkClient) -> None:
        self._link = link

    def trace(self, run_id: str) -> Any:
        return self._link.call(STORE, "trace", run_id)


class RemoteSession:
    """A session of the server process: its actions and values over the link (``id`` is local).

    ``results`` is fetched again only when the last frame counted a different number of them."""

    def __init__(self, link: LinkClient, session_id: str) -> None:
        self._link = link
        self.id = session_id
        self.store = RemoteStore(link)
        self._results: list[dict[str, Any]] | None = None
        self._results_seen = -1
        self.frames = FrameReceiver()
        """What the tab holds of the session's frames (the next one comes as a change on it)."""

    def saw_results(self, count: int) -> None:
        """A frame counted ``count`` results: :attr:`results` is fetched again if its copy has another count."""
        self._results_seen = count

    @property
    def results(self) -> list[dict[str, Any]]:
        cached = self._results
        if cached is None or len(cached) != self._results_seen:
            cached = self._results = self._link.call(self.id, "results")
            self._results_seen = len(cached)
        return cached

    def __getattr__(self, name: str) -> Any:
        if name in SESSION_ACTIONS:
            def action(*args: Any, **kwargs: Any) -> Any:
                return self._link.call(self.id, name, *args, **kwargs)

            action.__name__ = name
            return action
        if name in SESSION_VALUES:
            return self._link.call(self.id, name)
        raise AttributeError(f"a console session has no '{name}'")


class RemoteLabs:
    """The server process's lab book, as the console's Lab folder uses it."""

    def __init__(self, link: LinkClient) -> None:
        self._link = link

    def labs(self) -> dict[str, Lab]:
        return self._link.call(LABS, "labs")

    def record_step(self, session_id: str, lab: str, step: int, run_id: str | None, detail: str) -> None:
        self._link.call(LABS, "record_step", session_id, lab, step, run_id, detail)

    def class_state(self) -> dict[str, Any]:
        return self._link.call(LABS, "class_state")

    def set_name(self, session_id: str, name: str) -> str:
        return self._link.call(LABS, "set_name", session_id, name)


class RemoteManager:
    """The session manager of the server process, as the console uses it."""

    def __init__(self, link: LinkClient) -> None:
        self._link = link
        self.labs = RemoteLabs(link)
        """The lab book of the server process."""

    def create(self, owner: str = "student") -> RemoteSession:
        return RemoteSession(self._link, self._link.call(MANAGER, "create", owner=owner))

    def get(self, session_id: str) -> RemoteSession | None:
        return RemoteSession(self._link, session_id) if self._link.call(MANAGER, "get", session_id) else None

    def delete(self, session_id: str) -> bool:
        return bool(self._link.call(MANAGER, "delete", session_id))

    def frames(self, wanted: list[tuple[RemoteSession, bool]]) -> list[tuple[bool, dict[str, Any], np.ndarray | None] | None]:
        """For each (session, plots): (still managed, snapshot, plot window when ``plots``), all in one call."""
        replies = self._link.call(FRAMES, FRAMES, [(s.id, plots, s.frames.serial) for s, plots in wanted])
        out: list[tuple[bool, dict[str, Any], np.ndarray | None] | None] = []
        for (session, _), reply in zip(wanted, replies, strict=True):
            if reply is None:
                out.append(None)
                continue
            serial, alive, snap, part, n_results = reply
            session.saw_results(n_results)
            snap, window = session.frames.decode(serial, snap, part)
            out.append((alive, snap, window))
        return out
