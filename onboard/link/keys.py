"""The ground link's shared MAVLink 2 signing key, provisioned as a 32-byte file.

The key is never logged: :class:`SigningKey` prints as a fingerprint (first 8
hex digits of SHA-256 of the key), and only :attr:`SigningKey.secret` exposes
the bytes, for the signer.  Frames and tlogs carry a 6-byte truncated
SHA-256 signature and a timestamp, never the key.
"""

from __future__ import annotations

import hashlib
import logging
import os
import secrets
import stat
from pathlib import Path

from onboard.errors import ConfigError

__all__ = ["KEY_LEN", "MIN_TOKEN_LEN", "KeyFileError", "SigningKey", "load_key", "load_token", "write_new_key"]

_log = logging.getLogger(__name__)

#: Length of a MAVLink 2 signing key, bytes.
KEY_LEN = 32
#: Shortest accepted operator token, characters.
MIN_TOKEN_LEN = 16


class KeyFileError(ConfigError):
    """The key file is missing, unreadable or not exactly 32 bytes (exit status 2)."""

    def __init__(self, source: str, message: str) -> None:
        super().__init__(source, "", message)


class SigningKey:
    """A 32-byte secret; ``repr``/``str`` show only its fingerprint.

    Parameters
    ----------
    secret:
        Exactly 32 bytes.
    source:
        Where it came from (file name), for messages.
    """

    __slots__ = ("_secret", "source")

    def __init__(self, secret: bytes, source: str = "<memory>") -> None:
        if not isinstance(secret, (bytes, bytearray)) or len(secret) != KEY_LEN:
            n = len(secret) if isinstance(secret, (bytes, bytearray)) else "non-bytes"
            raise KeyFileError(source, f"signing key must be exactly {KEY_LEN} bytes, got {n}")
        self._secret = bytes(secret)
        self.source = source

    @property
    def secret(self) -> bytes:
        """The key bytes (give them to the signer only; never log them)."""
        return self._secret

    @property
    def fingerprint(self) -> str:
        """First 8 hex digits of SHA-256 of the key: safe to log, identifies the key."""
        return hashlib.sha256(self._secret).hexdigest()[:8]

    def __repr__(self) -> str:
        return f"SigningKey(fingerprint={self.fingerprint}, source={self.source!r})"

    __str__ = __repr__

    def __eq__(self, other: object) -> bool:
        return isinstance(other, SigningKey) and secrets.compare_digest(self._secret, other._secret)

    def __hash__(self) -> int:
        return hash(self.fingerprint)

    def __reduce__(self) -> tuple[object, ...]:  # no pickling of secrets by accident
        raise TypeError("SigningKey cannot be pickled")


def load_key(path: str | Path, insecure: bool = False) -> SigningKey:
    """Read a key file holding exactly 32 raw bytes.

    Parameters
    ----------
    path:
        The key file.
    insecure:
        Accept (with a warning) an all-zero key and a key file that group or
        others can read or write (the programs' ``--insecure-key``; bench and
        lab use only).

    Raises
    ------
    KeyFileError
        Missing or unreadable file, a length other than 32 bytes, and unless
        ``insecure``: an all-zero key (no secret at all: anyone can sign) or a
        file with any group/other permission bit (``chmod 600`` it); the
        message names the file (never the content).
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise KeyFileError(str(p), f"cannot read signing key file: {exc.strerror or exc}") from None
    if len(data) != KEY_LEN:
        hint = " (looks like text; the file must hold the 32 raw bytes)" if len(data) in (64, 65) else ""
        raise KeyFileError(str(p), f"signing key file must be exactly {KEY_LEN} bytes, got {len(data)}{hint}")
    if not any(data):
        if not insecure:
            raise KeyFileError(str(p), "signing key is all zero bytes (no secret: anyone could sign); "
                                       "create a random key, or pass --insecure-key for a lab test")
        _log.warning("signing key file %s holds an all-zero key (accepted: --insecure-key)", p)
    _check_private(p, "signing key file", insecure)
    key = SigningKey(data, str(p))
    _log.info("loaded signing key %s from %s", key.fingerprint, p)
    return key


def _check_private(p: Path, what: str, insecure: bool) -> None:
    """Refuse (unless ``insecure``: warn) a secret file with any group/other permission bit."""
    try:
        mode = p.stat().st_mode
    except OSError as exc:  # pragma: no cover - read it a moment ago
        raise KeyFileError(str(p), f"cannot stat {what}: {exc.strerror or exc}") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        if not insecure:
            raise KeyFileError(str(p), f"{what} is accessible by group/others (mode {stat.S_IMODE(mode):04o}); "
                                       f"chmod 600 it, or pass --insecure-key for a lab test")
        _log.warning("%s %s is accessible by group/others (accepted: --insecure-key)", what, p)


def load_token(path: str | Path, insecure: bool = False) -> str:
    """Read the operator command token: one line of at least :data:`MIN_TOKEN_LEN` printable characters.

    Raises
    ------
    KeyFileError
        Missing or unreadable file, a token too short or with spaces, or (unless
        ``insecure``) a file that group or others can access.
    """
    p = Path(path)
    try:
        token = p.read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise KeyFileError(str(p), f"cannot read operator token file: {getattr(exc, 'strerror', None) or exc}") from None
    if len(token) < MIN_TOKEN_LEN or any(ch.isspace() or not ch.isprintable() for ch in token):
        raise KeyFileError(str(p), f"operator token must be one word of at least {MIN_TOKEN_LEN} printable characters "
                                   f"(e.g. `openssl rand -hex 16`)")
    _check_private(p, "operator token file", insecure)
    return token


def write_new_key(path: str | Path) -> SigningKey:
    """Create a new random key file (mode 0600); refuses to overwrite an existing file."""
    p = Path(path)
    secret = secrets.token_bytes(KEY_LEN)
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        raise KeyFileError(str(p), f"cannot create signing key file: {exc.strerror or exc}") from None
    with os.fdopen(fd, "wb") as f:
        f.write(secret)
    return SigningKey(secret, str(p))
