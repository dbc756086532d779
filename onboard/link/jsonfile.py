"""JSON files rewritten while a loop runs: whole files only.

:func:`write_json_atomic` replaces a file through a temporary one (a reader never sees half a file).  It
encodes with ``json.dumps`` (the C encoder): ``json.dump`` streams through the pure-Python one, about 4 times
slower.  The onboard metrics file is rewritten in the control loop, so what it holds must not grow with the
flight: the trajectory rows go to their own appended file (:mod:`onboard.program.records`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

__all__ = ["write_json_atomic"]


def write_json_atomic(path: Path, doc: Any) -> None:
    """Write ``doc`` as JSON to ``path`` through a temporary file and ``os.replace`` (never half a file)."""
    text = json.dumps(doc)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)  # no fsync: the loops must not block on the disk; atomic against a crash, not a power cut
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
