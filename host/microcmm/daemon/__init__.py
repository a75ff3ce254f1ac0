"""The host daemon: one machine's controller link bridged to eclipse-zenoh (see ZENOH keys in service)."""

from .service import Daemon, open_session, zenoh_config

__all__ = ["Daemon", "open_session", "zenoh_config"]
