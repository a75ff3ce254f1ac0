"""A zenoh session as the daemon and its clients open it, and the machine id as a key chunk.

Kept apart from the daemon (``service``) so that a client command (``status``, ``where``,
``move``) loads zenoh and this, not the daemon's kinematics and uncertainty stack: it answers in
a fraction of a second rather than seven.
"""

from __future__ import annotations

import json
import re
import threading
import time

import zenoh

from ..errors import MicroCMMError, UnknownNameError


def machine_key(name: str) -> str:
    """A machine id safe as one zenoh key chunk (no '/', '*', '$', '?', '#', spaces)."""
    key = re.sub(r"[^A-Za-z0-9_.-]+", "-", name).strip("-")
    if not key:
        raise UnknownNameError(f"machine id {name!r} has no usable characters")
    return key


def zenoh_config(listen=None, connect=None, config_file=None, mode: str | None = None) -> zenoh.Config:
    """Safe defaults: multicast scouting and gossip off, explicit endpoints only; a session that
    only connects is a client (through a router it then sees every machine's liveliness and
    queryables: a peer behind a router does not get other peers' liveliness), one that listens a
    peer, and a router when asked. A file or an endpoint zenoh refuses raises :class:`NoZenoh`."""
    try:
        cfg = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    except zenoh.ZError as exc:
        raise NoZenoh(f"{config_file}: not a zenoh configuration: {zenoh_reason(exc)}") from None
    if not config_file:
        cfg.insert_json5("mode", json.dumps(mode or ("client" if connect and not listen else "peer")))
        cfg.insert_json5("scouting/multicast/enabled", "false")
        cfg.insert_json5("scouting/gossip/enabled", "false")
    for key, endpoints in (("listen", listen), ("connect", connect)):
        if endpoints:
            try:
                cfg.insert_json5(f"{key}/endpoints", json.dumps(list(endpoints)))
            except zenoh.ZError as exc:
                raise NoZenoh(f"--{key} {' '.join(endpoints)}: {zenoh_reason(exc)}") from None
    return cfg


def zenoh_reason(exc: Exception) -> str:
    """zenoh's error text without its source locations (`` at /…/file.rs:61.``) and wrappers."""
    text = re.sub(r"\s+at /\S+?\.rs:\d+\.?", "", str(exc))
    text = re.sub(r'^Json5Err\(Message \{ msg: "(.*?)(?:", location.*)?$', r"\1", text)
    return text.strip().rstrip(".")


class NoZenoh(MicroCMMError, ConnectionError):
    """No zenoh session could be opened: nothing answers at the endpoints."""


def open_session(cfg: zenoh.Config, wait_s: float | None = 15.0, stop: threading.Event | None = None,
                 waiting=None) -> zenoh.Session:
    """``zenoh.open(cfg)``, tried again while its endpoints are not up yet: a client cannot open
    without one (a daemon started a moment before its router, a test before its daemon).
    ``wait_s`` None: until ``stop`` is set; ``waiting(exc)`` is called once, on the first refusal."""
    t0 = time.monotonic()
    told = False
    while True:
        try:
            return zenoh.open(cfg)
        except zenoh.ZError as exc:
            if "listener" in str(exc):  # a --listen endpoint that cannot be bound: waiting will not help
                raise NoZenoh(f"zenoh: {zenoh_reason(exc)}") from None
            if (wait_s is not None and time.monotonic() - t0 > wait_s) or (stop is not None and stop.is_set()):
                raise NoZenoh(f"zenoh: {zenoh_reason(exc)}") from None
            if waiting is not None and not told:
                waiting(exc)
                told = True
            time.sleep(0.2)
