"""MAVLink adapter: acceleration commands -> PX4 / ArduPilot setpoints.

Public entry points::

    from onboard.autopilot import connect, GeoOrigin
    link = connect("udpin:0.0.0.0:14540", "px4-copter", sysid=245, compid=191,
                   target_system=1, origin=GeoOrigin(47.397742, 8.545594, 488.0))

Heavy modules (pymavlink, mavsdk) are imported only when :func:`connect` is called.
Every backend returns :class:`onboard.ports.VehicleState`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from onboard.autopilot.address import Address, AddressError, parse_address
from onboard.autopilot.frames import FrameMap, GeoOrigin

if TYPE_CHECKING:
    from onboard.autopilot.adapter import AutopilotLink, LinkSettings, connect

__all__ = [
    "Address",
    "AddressError",
    "parse_address",
    "FrameMap",
    "GeoOrigin",
    "connect",
    "AutopilotLink",
    "LinkSettings",
]


def __getattr__(name: str) -> Any:
    if name in ("connect", "AutopilotLink", "LinkSettings"):
        from onboard.autopilot import adapter

        return getattr(adapter, name)
    raise AttributeError(name)
