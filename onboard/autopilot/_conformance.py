"""Static conformance: mypy checks that every backend fits the ports and roles (never called).

``tests/test_ports.py`` checks the same at run time.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from onboard.autopilot.adapter import AutopilotLink
    from onboard.autopilot.direct import DirectVehicle
    from onboard.autopilot.mavsdk_backend import MavsdkLink
    from onboard.autopilot.roles import Action, Param, Telemetry
    from onboard.ports import Vehicle


def _vehicles(link: AutopilotLink, mavsdk: MavsdkLink, direct: DirectVehicle) -> None:
    vehicles: list[Vehicle] = [link, mavsdk, direct]
    telemetry: list[Telemetry] = [link, mavsdk, direct, link.telemetry]
    actions: list[Action] = [link, mavsdk, direct, link.action]
    params: list[Param] = [link, mavsdk, link.param]
    del vehicles, telemetry, actions, params
