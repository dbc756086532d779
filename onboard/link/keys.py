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

__all__ = ["KEY_LEN", "KeyFileError", "SigningKey", "load_key", "write_new_key"]

_log = logging.getLogger(__name__)

#: Length of a MAVLink 2 signing key, bytes.
KEY_LEN = 32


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


def load_key(path: str | Path) -> SigningKey:
    """Read a key file holding exactly 32 raw bytes.

    Raises
    ------
    KeyFileError
        Missing or unreadable file, or a length other than 32 bytes; the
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
    try:
        mode = p.stat().st_mode
        if mode & (stat.S_IRWXG | stat.S_IRWXO):
            _log.warning("signing key file %s is readable by group/others (chmod 600 it)", p)
    except OSError:  # pragma: no cover
        pass
    key = SigningKey(data, str(p))
    _log.info("loaded signing key %s from %s", key.fingerprint, p)
    return key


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
