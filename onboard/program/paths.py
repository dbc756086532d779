"""Start-up checks of the directories the flight programs write (``uavf onboard``, ``uavf gcs``).

Shared by both programs (the ground station imports it from here: ``onboard/`` must not import
``sitl_scenarios/``, whose report checks are for the simulator's ``--out``).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from onboard.errors import ConfigError

__all__ = ["ensure_writable_dir"]


def ensure_writable_dir(path: str | Path, key: str = "log_dir (--log-dir)") -> Path:
    """Create ``path`` (with its parents) if needed and check that a file can be written in it.

    Called at start-up, before anything runs, so that a log directory that cannot be used is a
    configuration error (one line, exit status 2) rather than a failure in flight.  The only
    reliable test (root, read-only mounts, ``/proc``, permissions) is to do it: the directory is
    created, and a probe file is created in it and removed.

    Parameters
    ----------
    path:
        The directory.
    key:
        The setting that named it, for the message.

    Returns
    -------
    Path
        ``path`` (it exists afterwards).

    Raises
    ------
    ConfigError
        The directory cannot be created (a parent is a file, a read-only or virtual file system,
        permissions) or written; the message names the directory and the reason.
    """
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(str(p), key, f"cannot create the directory: {_reason(exc, p)}") from None
    if not p.is_dir():  # pragma: no cover - mkdir(exist_ok=True) raises for a file
        raise ConfigError(str(p), key, "exists and is not a directory")
    try:
        fd, probe = tempfile.mkstemp(prefix=".uavf-probe-", dir=p)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigError(str(p), key, f"cannot write in the directory: {exc.strerror or exc}") from None
    return p


def _reason(exc: OSError, p: Path) -> str:
    """``exc``'s reason, naming the part of ``p`` that is in the way when it is a file."""
    if isinstance(exc, (FileExistsError, NotADirectoryError)):
        q = p
        while not q.exists() and q.parent != q:
            q = q.parent
        if q.exists() and not q.is_dir():
            return f"{q} is not a directory"
    return str(exc.strerror or exc)
