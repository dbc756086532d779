"""``uavf run``'s progress line: mission time against duration, formation error, each UAV's mode, link use.

:func:`progress_line` is pure (two snapshots in, one line out); :class:`ProgressReporter` asks the
ground station for a snapshot (through any :class:`~groundstation.console.client.GroundClient`) and
writes the line: on a terminal rewritten in place about once a second, otherwise one line every
``period_s`` (10 s) for logs and CI.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, TextIO

from groundstation.console.client import GroundClient, GroundUnreachable
from groundstation.console.rates import link_gauges

__all__ = ["progress_line", "ProgressReporter"]


def progress_line(snap: dict[str, Any], prev: dict[str, Any] | None = None) -> str:
    """``t  35.2/120 s  form err 0.42 m  modes 1:safe 2:safe ...  link 16 %  map v2`` (busiest link of the fleet)."""
    t = snap.get("mission_time_s")
    dur = float(snap.get("duration_s") or 0.0)
    head = "waiting for the start" if t is None else f"t {max(0.0, t):6.1f}/{dur:.0f} s"
    errs = [u["formation_error_m"] for u in snap.get("uavs", []) if u.get("formation_error_m") is not None]
    err = f"form err {max(errs):.2f} m" if errs else "form err -"
    modes = " ".join(f"{u['id']}:{'LOST' if u.get('lost') else u.get('mode')}" for u in snap.get("uavs", []))
    gauges = link_gauges(prev, snap) if prev is not None else {}
    use = f"link {100 * max(g.use for g in gauges.values()):.0f} %" if gauges else "link -"
    return f"{head}  {err}  modes {modes}  {use}  map v{snap.get('map_version')}"


class ProgressReporter:
    """Polls the ground station and writes the progress line to ``out``.

    Parameters
    ----------
    client:
        The ground station (its operator port).
    out:
        Where the line goes (stderr).
    live:
        ``out`` is a terminal: rewrite one line in place every ``live_period_s``; otherwise print a new
        line every ``period_s``.
    """

    def __init__(self, client: GroundClient, out: TextIO, live: bool, period_s: float = 10.0, sample_s: float = 1.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.client = client
        self.out = out
        self.live = live
        #: a line this often (live: every sample)
        self.period_s = sample_s if live else period_s
        #: snapshots this often (the link rates are taken over one sample)
        self.sample_s = sample_s
        self.clock = clock
        self._next_sample_s = clock()
        self._next_line_s = clock() + (0.0 if live else period_s)
        self._prev: dict[str, Any] | None = None
        self._width = 0
        self.lines = 0

    def poll(self) -> None:
        """Take a snapshot and write the line when due (a ground station that does not answer yet is skipped)."""
        now = self.clock()
        if now < self._next_sample_s:
            return
        self._next_sample_s = now + self.sample_s
        try:
            snap = self.client.request("snapshot").get("snapshot")
        except GroundUnreachable:
            return
        if not isinstance(snap, dict):
            return
        prev, self._prev = self._prev, snap
        if now < self._next_line_s:
            return
        self._next_line_s = now + self.period_s
        line = progress_line(snap, prev)
        self.lines += 1
        if self.live:
            pad = max(0, self._width - len(line))
            self.out.write("\r" + line + " " * pad)
            self._width = len(line)
        else:
            self.out.write(line + "\n")
        self.out.flush()

    def finish(self) -> None:
        """End a live line (a newline), so that what follows starts on its own line."""
        if self.live and self._width:
            self.out.write("\n")
            self.out.flush()
            self._width = 0
