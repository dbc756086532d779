"""The console's features, one module each (MAVProxy style): each registers its commands and hooks.

A new feature is a new :class:`~groundstation.console.registry.ConsoleModule` added to
:func:`default_modules` (or passed to :class:`~groundstation.console.console.Console`); nothing else changes.
"""

from __future__ import annotations

from groundstation.console.registry import ConsoleModule

__all__ = ["default_modules"]


def default_modules() -> list[ConsoleModule]:
    """basics (help, quit, status, start), flight, obstacles, link, log (event log), map."""
    from groundstation.console.modules.basics import BasicsModule
    from groundstation.console.modules.eventlog import EventLogModule
    from groundstation.console.modules.flight import FlightModule
    from groundstation.console.modules.link import LinkModule
    from groundstation.console.modules.mapmod import MapModule
    from groundstation.console.modules.obstacles import ObstacleModule

    return [BasicsModule(), FlightModule(), ObstacleModule(), LinkModule(), EventLogModule(), MapModule()]
