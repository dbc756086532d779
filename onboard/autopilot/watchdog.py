"""Stall watchdog: trips when the onboard loop stops feeding commands."""

from __future__ import annotations

import time
from collections.abc import Callable

from onboard.ports import Clock

__all__ = ["Watchdog"]


class Watchdog:
    """Trip once if :meth:`feed` is not called for ``timeout_s`` seconds of its clock.

    Parameters
    ----------
    timeout_s: allowed gap between commands, s (default in the adapter: 0.5 s, five 10 Hz MPC steps).
    clock: the time line, s: a :class:`~onboard.ports.Clock` (the link's) or a function returning seconds
        (default ``time.monotonic``).
    """

    def __init__(self, timeout_s: float, clock: Clock | Callable[[], float] = time.monotonic) -> None:
        if not timeout_s > 0:
            raise ValueError(f"watchdog timeout must be > 0 s, got {timeout_s}")
        self.timeout_s = timeout_s
        self._clock: Callable[[], float] = clock.now_s if isinstance(clock, Clock) else clock
        self._last_s: float | None = None
        self.tripped = False

    def arm(self) -> None:
        """Start watching (from now); clears a previous trip."""
        self._last_s = self._clock()
        self.tripped = False

    def disarm(self) -> None:
        """Stop watching."""
        self._last_s = None

    @property
    def armed(self) -> bool:
        """True while watching."""
        return self._last_s is not None

    def feed(self) -> None:
        """Record a fresh command."""
        if self._last_s is not None:
            self._last_s = self._clock()

    def check(self) -> bool:
        """True exactly once, at the first check after the gap exceeded ``timeout_s``."""
        if self._last_s is None or self.tripped:
            return False
        if self._clock() - self._last_s > self.timeout_s:
            self.tripped = True
            self._last_s = None
            return True
        return False
