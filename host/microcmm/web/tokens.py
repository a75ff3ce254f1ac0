"""Who may do what on the web server: the operator's and the watcher's tokens.

A token file is TOML with ``operator = "…"`` and ``watcher = "…"`` (either may be left out;
at least 16 characters each), the same two roles as the zenoh ACL (``host/docs/zenoh-secure.json5``):
an operator commands the machine, a watcher watches. On a loopback bind without a token file
everyone on this computer is an operator; any other bind needs a token file.
"""

from __future__ import annotations

import hmac
import tomllib
from pathlib import Path

from ..errors import MicroCMMError

ROLES = ("operator", "watcher")
MIN_LENGTH = 16


class TokenFileError(MicroCMMError, ValueError):
    """A token file that cannot be used; the message names the file and the field."""


class Tokens:
    """``Tokens({"operator": t1, "watcher": t2})``; ``Tokens(None)``: no token, everyone operates."""

    def __init__(self, by_role: dict[str, str] | None):
        self.by_role = by_role

    @classmethod
    def load(cls, path) -> Tokens:
        try:
            data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
        except OSError as exc:
            raise TokenFileError(f"{path}: cannot read the token file: {exc.strerror}") from None
        except tomllib.TOMLDecodeError as exc:
            raise TokenFileError(f"{path}: not valid TOML: {exc}") from None
        unknown = sorted(set(data) - set(ROLES))
        if unknown:
            raise TokenFileError(f"{path}: {unknown[0]}: unknown role (roles: {', '.join(ROLES)})")
        for role, token in data.items():
            if not isinstance(token, str) or len(token) < MIN_LENGTH:
                raise TokenFileError(f"{path}: {role}: a token is a string of at least {MIN_LENGTH} characters")
        if not data:
            raise TokenFileError(f"{path}: no token (operator = \"…\", watcher = \"…\")")
        if len(set(data.values())) < len(data):
            raise TokenFileError(f"{path}: watcher: the same token as the operator's")
        return cls(dict(data))

    @property
    def required(self) -> bool:
        return self.by_role is not None

    def role(self, token: str | None) -> str | None:
        """The role a request's token gives, or None (refused)."""
        if self.by_role is None:
            return "operator"
        for role, t in self.by_role.items():
            if token and hmac.compare_digest(token.encode(), t.encode()):
                return role
        return None
