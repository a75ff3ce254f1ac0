"""The host daemon: one machine's controller link bridged to eclipse-zenoh (see ZENOH keys in service).

``Daemon`` loads on first use: a client (``status``, ``where``, the web page, I++) needs only the
session helpers, not the daemon's kinematics and uncertainty stack.
"""

from .session import open_session, zenoh_config

__all__ = ["Daemon", "open_session", "zenoh_config"]


def __getattr__(name: str):
    if name == "Daemon":
        from .service import Daemon

        return Daemon
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
