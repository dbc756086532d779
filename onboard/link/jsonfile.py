"""JSON files rewritten while a loop runs: whole files only, and a cost that does not grow with the flight.

:func:`write_json_atomic` replaces a file through a temporary one (a reader never sees half a file).

:class:`GrowingJsonFile` is for a document rewritten every few seconds whose large lists only grow (an onboard
process's trajectory and events): each write encodes only the items appended since the last one and joins the
text it kept of the others.  Rewriting the whole document each time costs in proportion to the flight so far, in
the control loop: at the end of a 120 s flight ``json.dump`` of the onboard metrics took 100-140 ms, which at
``--speedup 4`` is more than the 0.5 s stall watchdog of the setpoint stream (the loop held, the autopilot left
offboard; a 20 min flight in real time would pause the loop over a second every write).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["GrowingJsonFile", "write_json_atomic", "write_text_atomic"]


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and ``os.replace`` (never half a file)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)  # no fsync: the loops must not block on the disk; atomic against a crash, not a power cut
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_json_atomic(path: Path, doc: Any) -> None:
    """Write ``doc`` as JSON to ``path`` atomically (``json.dumps``: the C encoder; ``json.dump`` streams through
    the pure-Python one, about 4 times slower)."""
    write_text_atomic(path, json.dumps(doc))


@dataclass
class _Encoded:
    """The JSON text of the first ``n`` items of one list object (``source``), in chunks."""

    source: list[Any]
    n: int = 0
    chunks: list[str] = field(default_factory=list)


class GrowingJsonFile:
    """A JSON object file whose lists under ``growing`` keys only grow between writes.

    Contract: an item of such a list is never changed once it is in the list, and items are only appended.  A
    list replaced by another object, or shorter than at the last write, is encoded again from the start.  The
    file's text is the same JSON as ``json.dumps(doc)`` with the growing keys last.
    """

    def __init__(self, path: Path, growing: tuple[str, ...]) -> None:
        self.path = path
        self.growing = growing
        self._encoded: dict[str, _Encoded] = {}

    def text(self, doc: dict[str, Any]) -> str:
        """The file's text for ``doc`` (updates the kept encoding of the growing lists)."""
        tail: list[str] = []
        for key in self.growing:
            items = doc.get(key)
            if not isinstance(items, list):
                self._encoded.pop(key, None)
                continue
            enc = self._encoded.get(key)
            if enc is None or enc.source is not items or enc.n > len(items):
                enc = self._encoded[key] = _Encoded(items)
            if len(items) > enc.n:
                enc.chunks.append(json.dumps(items[enc.n:])[1:-1])
                enc.n = len(items)
            tail.append(f"{json.dumps(key)}: [{', '.join(enc.chunks)}]")
        rest = json.dumps({k: v for k, v in doc.items() if not (k in self.growing and isinstance(v, list))})
        if not tail:
            return rest
        return rest[:-1] + (", " if rest != "{}" else "") + ", ".join(tail) + "}"

    def write(self, doc: dict[str, Any]) -> None:
        """Replace the file with ``doc`` (atomic)."""
        write_text_atomic(self.path, self.text(doc))
