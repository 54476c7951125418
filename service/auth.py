"""Who is calling: API keys and the owner name a key stands for.

Keys come from `GOALMOTION_API_KEYS` (`name=key,...`, hashed when read) and/or
`GOALMOTION_API_KEYS_FILE` (`name sha256-hex` lines: only digests on disk). A request proves
its key with `Authorization: Bearer <key>`; the key's name is the owner of what it creates.

- no keys configured: the service is open; every caller is the owner `anonymous`.
- keys configured, no (or a malformed) Authorization header: 401 with `WWW-Authenticate`.
- keys configured, a key that is not one of them: 403.

`Caller` is the dependency routes take the owner by; FastAPI runs it once per request.
"""

from __future__ import annotations

import hashlib
import hmac
import re
import secrets
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

from fastapi import Depends, Request

from service.problems import ProblemError
from service.settings import ServiceSettings

ANONYMOUS = "anonymous"
OWNER_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
DIGEST = re.compile(r"^[0-9a-f]{64}$")
KEY_PREFIX = "gm_"


class KeyConfigError(ValueError):
    """The configured keys cannot be read (a bad line, a duplicate name, a missing file)."""


def hash_key(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()


def new_key() -> str:
    """A fresh key: 256 random bits, URL-safe."""
    return KEY_PREFIX + secrets.token_urlsafe(32)


@dataclass(frozen=True)
class KeyTable:
    """SHA-256 digest of a key -> its owner name."""

    by_digest: dict[str, str] = field(default_factory=dict)

    @property
    def enabled(self) -> bool:
        return bool(self.by_digest)

    def owner_of(self, key: str) -> str | None:
        digest = hash_key(key)
        for known, owner in self.by_digest.items():  # constant-time per comparison
            if hmac.compare_digest(known, digest):
                return owner
        return None

    @classmethod
    def from_settings(cls, settings: ServiceSettings) -> KeyTable:
        entries: list[tuple[str, str, str]] = []  # (owner, digest, where)
        if settings.api_keys is not None:
            for i, pair in enumerate(settings.api_keys.get_secret_value().split(",")):
                if not pair.strip():
                    continue
                name, sep, key = pair.strip().partition("=")
                if not sep or not key:
                    raise KeyConfigError(
                        f"GOALMOTION_API_KEYS entry {i + 1} is not `name=key`"
                    )  # the entry itself is not echoed: it may hold a key
                entries.append((name, hash_key(key), f"GOALMOTION_API_KEYS entry {i + 1}"))
        if settings.api_keys_file is not None:
            entries += read_key_file(settings.api_keys_file)
        table: dict[str, str] = {}
        names: set[str] = set()
        for owner, digest, where in entries:
            if not OWNER_NAME.match(owner):
                raise KeyConfigError(f"{where}: the name must match {OWNER_NAME.pattern}")
            if owner == ANONYMOUS:
                raise KeyConfigError(f"{where}: {ANONYMOUS!r} is reserved for the open mode")
            if owner in names:
                raise KeyConfigError(f"{where}: the name {owner!r} has a key already")
            names.add(owner)
            table[digest] = owner
        return cls(table)


def read_key_file(path: Path) -> list[tuple[str, str, str]]:
    try:
        lines = path.read_text().splitlines()
    except OSError as e:
        raise KeyConfigError(f"the API key file cannot be read ({e.strerror})") from None
    out = []
    for n, line in enumerate(lines, 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        if len(parts) != 2 or not DIGEST.match(parts[1]):
            raise KeyConfigError(
                f"API key file line {n}: expected `name sha256-hex-digest` (64 hex digits)"
            )
        out.append((parts[0], parts[1], f"API key file line {n}"))
    return out


def key_file_line(name: str, key: str) -> str:
    if not OWNER_NAME.match(name) or name == ANONYMOUS:
        raise KeyConfigError(f"the name must match {OWNER_NAME.pattern} and not be {ANONYMOUS!r}")
    return f"{name} {hash_key(key)}\n"


def _unauthorized(detail: str) -> ProblemError:
    return ProblemError(
        401, "unauthorized", detail, headers={"WWW-Authenticate": 'Bearer realm="goalmotion"'}
    )


async def caller(request: Request) -> str:
    """The owner name of the request's key (`anonymous` when no keys are configured)."""
    table: KeyTable = request.app.state.svc.auth
    if not table.enabled:
        return ANONYMOUS
    header = request.headers.get("authorization")
    if not header:
        raise _unauthorized("this service needs an API key: send `Authorization: Bearer <key>`")
    scheme, _, key = header.partition(" ")
    if scheme.lower() != "bearer" or not key.strip():
        raise _unauthorized("the Authorization header must be `Bearer <key>`")
    owner = table.owner_of(key.strip())
    if owner is None:
        raise ProblemError(403, "forbidden", "this API key is not valid here")
    return owner


Caller = Annotated[str, Depends(caller)]
