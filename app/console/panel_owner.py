"""What a console panel needs of the tab that holds it: :class:`PanelOwner`.

The panels (tuning, model and limits, identification, "My controller") are typed against this protocol, not
against :class:`app.console.gui.SessionGui`, which builds them; so the tab imports its panels and no panel
imports the tab.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager
from typing import Any, Protocol

from app.lab.session import LiveSession


class PanelOwner(Protocol):
    """One client's tab as its panels use it: the session, its lock, the message line and the widget callbacks."""

    session: LiveSession
    """The tab's live session."""
    lock: AbstractContextManager[Any]
    """Held while a panel reads or changes the session and the tab's widgets (re-entrant)."""

    def _handler(self, action: Callable[[], None], guarded: bool = True, what: str | None = None) -> Callable[[Any], None]:
        """A widget's callback running ``action`` (silent while values are set from Python, refused while frozen)."""
        ...

    def say(self, text: str, error: bool = False) -> None:
        """Show ``text`` in the tab's message line (``error``: also as a notification)."""
        ...

    def refresh(self) -> None:
        """Show the session's configuration in every widget of the tab."""
        ...

    def quietly(self) -> AbstractContextManager[None]:
        """Set widget values from Python without running their callbacks."""
        ...
