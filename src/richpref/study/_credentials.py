"""Credentials: participant token hashes, the admin password, and secrets shared by servers.

Only hashes are stored: a participant's token as its SHA-256 (it is a random 256-bit
secret), the admin password as a salted scrypt hash. Everything here needs only the
database, not the driving domain, so `richpref study admin` can use it without loading an
artifact. Several server processes on one database agree: the first admin password and each
shared secret are stored once, whoever starts first.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets

from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from richpref.study.models import Setting

ADMIN_PASSWORD = "admin_password"
"""The setting holding the admin password's hash."""


def hash_token(token: str) -> str:
    """SHA-256 of a participant's token: only the hash is stored."""
    return hashlib.sha256(token.encode()).hexdigest()


def hash_password(password: str, *, salt: bytes | None = None) -> str:
    """A salted scrypt hash of ``password``, as ``scrypt$n$r$p$salt$hash`` (hex).

    Raises:
        ValueError: for an empty password.
    """
    if not password:
        raise ValueError("the admin password must not be empty.")
    salt = salt or secrets.token_bytes(16)
    n, r, p = 2**14, 8, 1
    digest = hashlib.scrypt(password.encode(), salt=salt, n=n, r=r, p=p, dklen=32)
    return f"scrypt${n}${r}${p}${salt.hex()}${digest.hex()}"


def verify_password(password: str, stored: str) -> bool:
    """Whether ``password`` matches a :func:`hash_password` string (constant time)."""
    try:
        kind, n, r, p, salt, digest = stored.split("$")
        if kind != "scrypt":
            return False
        candidate = hashlib.scrypt(
            password.encode(), salt=bytes.fromhex(salt), n=int(n), r=int(r), p=int(p), dklen=32
        )
    except (ValueError, TypeError):
        return False
    return hmac.compare_digest(candidate.hex(), digest)


def set_admin_password(sessions: sessionmaker[Session], password: str) -> None:
    """Stores the hash of the admin password (replacing any earlier one)."""
    hashed = hash_password(password)
    with sessions.begin() as session:
        session.merge(Setting(key=ADMIN_PASSWORD, value=hashed))


def make_admin_password(sessions: sessionmaker[Session]) -> str | None:
    """Generates and stores an admin password unless one is set; returns it, or None.

    Safe when several server processes start together: only one of them stores one.
    """
    password = secrets.token_urlsafe(12)
    try:
        with sessions.begin() as session:
            if session.get(Setting, ADMIN_PASSWORD) is not None:
                return None
            session.add(Setting(key=ADMIN_PASSWORD, value=hash_password(password)))
    except IntegrityError:
        return None
    return password


def has_admin_password(sessions: sessionmaker[Session]) -> bool:
    """Whether an admin password has been set."""
    with sessions() as session:
        return session.get(Setting, ADMIN_PASSWORD) is not None


def check_admin_password(sessions: sessionmaker[Session], password: str) -> bool:
    """Whether ``password`` is the admin password."""
    with sessions() as session:
        stored = session.get(Setting, ADMIN_PASSWORD)
    return stored is not None and verify_password(password, stored.value)


def shared_secret(sessions: sessionmaker[Session], name: str) -> bytes:
    """A random 32-byte secret stored in the database under ``name``, made on first use.

    Every server process on the database gets the same one (e.g. the admin pages' CSRF
    key, so that a token one worker issued is valid on another).
    """
    key = f"secret_{name}"
    for _ in range(2):
        with sessions() as session:
            stored = session.get(Setting, key)
        if stored is not None:
            return bytes.fromhex(stored.value)
        try:
            with sessions.begin() as session:
                session.add(Setting(key=key, value=secrets.token_hex(32)))
        except IntegrityError:
            pass  # another process made it at the same moment: read theirs
    with sessions() as session:
        return bytes.fromhex(session.get(Setting, key).value)
