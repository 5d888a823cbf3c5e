"""Owners and bearer tokens.

A tokens file has one token a line, ``<owner> <token> [admin]``, with ``#`` comments. A request
carries ``Authorization: Bearer <token>``; its owner sees only the jobs it submitted, an admin
sees every job. Only SHA-256 digests of the tokens are kept in memory, compared in constant
time; no token is ever logged or echoed in an error. Without a tokens file the service is open:
every request acts as the one admin owner ``anonymous`` (and the service binds loopback only
unless told otherwise, see ``server.serve``).
"""

from __future__ import annotations

import hashlib
import hmac
import re
from dataclasses import dataclass
from pathlib import Path

OWNER_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.@-]{0,63}$")
MIN_TOKEN_LENGTH = 16
ANONYMOUS = "anonymous"


@dataclass(frozen=True)
class Principal:
    owner: str
    admin: bool = False

    def may_see(self, owner: str) -> bool:
        return self.admin or owner == self.owner


OPEN = Principal(ANONYMOUS, admin=True)
"""Who every request is when the service runs without a tokens file."""


class TokensFileError(ValueError):
    pass


def _digest(token: str) -> bytes:
    return hashlib.sha256(token.encode("utf-8", "surrogatepass")).digest()


class Tokens:
    """The tokens of a tokens file, as digests."""

    def __init__(self, entries: list[tuple[bytes, Principal]]):
        self._entries = entries

    @property
    def owners(self) -> set[str]:
        return {p.owner for _, p in self._entries}

    def __len__(self) -> int:
        return len(self._entries)

    def principal(self, token: str) -> Principal | None:
        """The owner of a token, or ``None``; every entry is compared (no early exit)."""
        presented = _digest(token)
        found = None
        for digest, who in self._entries:
            if hmac.compare_digest(presented, digest):
                found = who
        return found

    @classmethod
    def load(cls, path: str | Path) -> "Tokens":
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise TokensFileError(f"cannot read the tokens file {path}: {exc}") from None
        entries: list[tuple[bytes, Principal]] = []
        seen: set[bytes] = set()
        for number, raw in enumerate(text.splitlines(), 1):
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            words = line.split()
            where = f"{path} line {number}"
            if len(words) not in (2, 3) or (len(words) == 3 and words[2] != "admin"):
                raise TokensFileError(f"{where}: expected '<owner> <token> [admin]' ({len(words)} words)")
            owner, token = words[0], words[1]
            if not OWNER_NAME.match(owner):
                raise TokensFileError(f"{where}: owner {owner!r} must be 1-64 letters, digits or _.@- "
                                      "(starting with a letter or digit)")
            if len(token) < MIN_TOKEN_LENGTH:
                raise TokensFileError(f"{where}: the token of {owner!r} is shorter than {MIN_TOKEN_LENGTH} "
                                      "characters (make one with: python -c 'import secrets; "
                                      "print(secrets.token_urlsafe(32))')")
            digest = _digest(token)
            if digest in seen:
                raise TokensFileError(f"{where}: the token of {owner!r} is used on an earlier line too")
            seen.add(digest)
            entries.append((digest, Principal(owner, admin=len(words) == 3)))
        if not entries:
            raise TokensFileError(f"{path} holds no token")
        return cls(entries)


def bearer_token(header: str | None) -> str | None:
    """The token of an ``Authorization: Bearer <token>`` header (``None`` if absent or not Bearer)."""
    if not header:
        return None
    scheme, _, value = header.strip().partition(" ")
    if scheme.lower() != "bearer" or not value.strip():
        return None
    return value.strip()
