"""The adapter's time line: one :class:`onboard.ports.Clock` for every plugin.

Every time stamp, deadline, period and timeout in the adapter is in seconds of
the clock given to :func:`onboard.autopilot.connect` (default
:class:`~onboard.ports.MonotonicClock`, real time).  A
:class:`~onboard.ports.ScaledClock` runs ``speedup`` times faster than real
time (as ArduPilot SITL's ``--speedup``): a wait of ``d`` clock-seconds lasts
``d / speedup`` real seconds.  Clocks without a ``speedup`` attribute
(:class:`~onboard.ports.MonotonicClock`, :class:`~onboard.ports.ManualClock`)
count as speedup 1.
"""

from __future__ import annotations

import time

from onboard.ports import Clock

__all__ = ["speedup_of", "real_interval_s", "clock_sleep"]


def speedup_of(clock: Clock) -> float:
    """The clock's ``speedup`` (clock seconds per real second); 1 when it has none."""
    s = getattr(clock, "speedup", 1.0)
    return float(s) if isinstance(s, (int, float)) and s > 0 else 1.0


def real_interval_s(clock: Clock, interval_s: float) -> float:
    """How long ``interval_s`` clock-seconds last in real time, s."""
    return interval_s / speedup_of(clock)


def clock_sleep(clock: Clock, interval_s: float) -> None:
    """Sleep ``interval_s`` clock-seconds (``time.sleep(interval_s / speedup)``; nothing when <= 0)."""
    if interval_s > 0:
        time.sleep(real_interval_s(clock, interval_s))
