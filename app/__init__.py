"""The lab's server side: the REST API, the browser console, the live sessions and the command line.

The public surface (``from app import create_app, SessionManager``) is :data:`__all__`; each name is
imported from its home module on first use (:mod:`robot.lazy_exports`). Everything else is internal.
"""

from typing import TYPE_CHECKING

from robot.lazy_exports import lazy_exports

if TYPE_CHECKING:
    from app.cli.entry import main
    from app.lab.session import LiveSession
    from app.lab.session_manager import SessionManager
    from app.server import create_app

__all__ = ["LiveSession", "SessionManager", "create_app", "main"]

__getattr__, __dir__ = lazy_exports(__name__, {
    "app.server": ("create_app",),
    "app.lab.session_manager": ("SessionManager",),
    "app.lab.session": ("LiveSession",),
    "app.cli.entry": ("main",),
}, __all__)
