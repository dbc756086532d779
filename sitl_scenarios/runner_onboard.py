"""The onboard process as ``uavf run`` starts it: ``uavf onboard`` plus the autopilot bring-up.

``python -m sitl_scenarios.runner_onboard --bringup-json JSON <uavf onboard options>``

:class:`onboard.program.process.OnboardProcess` opens a MAVLink autopilot with
:func:`onboard.autopilot.connect` but gives it no scenario origin, records no
vehicle-link tlog and neither arms nor takes off.  This module wraps it
without editing it: :class:`RunnerOnboard` overrides ``_open_vehicle`` to

1. connect with the scenario origin and a ``.tlog`` of the vehicle link,
2. wait for HEARTBEAT, vehicle type, EKF origin and a position,
3. on the ground (disarmed): GUIDED (ArduPilot), arm (retrying through
   pre-arm failures), take off to ``takeoff_alt_m``,
4. fixed-wing on external SITL (``prestream``): start streaming
   straight-and-level (zero acceleration) right away, so the aircraft keeps
   its course until the mission starts instead of circling in its loiter
   mode; built-in airborne vehicles wait paused at their start state;
   multicopters hover until the start.

Errors are printed as one line ``uavf onboard: error: UAV uav<ID>: ...`` on
stderr (the per-process log the runner reads) and set the exit status.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from onboard.errors import ConfigError, UavfError
from onboard.program.process import OnboardConfig, OnboardProcess, load_onboard_config

__all__ = ["Bringup", "RunnerOnboard", "VehicleProxy", "main"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Bringup:
    """How one onboard process brings its autopilot up.

    Attributes
    ----------
    origin_lat_deg, origin_lon_deg, origin_alt_m:
        Scenario origin (deg, deg, m AMSL); every state and setpoint is ENU about it.
    takeoff_alt_m:
        Height above home to take off to when the vehicle is on the ground, m.
    ready_timeout_s:
        Wait for HEARTBEAT, EKF origin and position, s.
    arm_timeout_s:
        Keep retrying arming this long (real ArduPilot SITL: ~40 s after boot), s.
    takeoff_timeout_s:
        Wait for the takeoff altitude, s.
    connect_timeout_s:
        TCP connect retry budget, s.
    vehicle_tlog:
        ``.tlog`` of the vehicle link (received MAVLink), or "" for none.
    prestream:
        Fixed-wing: stream straight-and-level from the bring-up until the mission start (external
        SITL, which would circle in LOITER).  False for built-in vehicles started airborne: they
        wait paused at the scenario's initial state until the mission's first command.
    """

    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float
    takeoff_alt_m: float = 10.0
    ready_timeout_s: float = 30.0
    arm_timeout_s: float = 60.0
    takeoff_timeout_s: float = 60.0
    connect_timeout_s: float = 5.0
    vehicle_tlog: str = ""
    prestream: bool = True

    def __post_init__(self) -> None:
        for name in ("takeoff_alt_m", "ready_timeout_s", "arm_timeout_s", "takeoff_timeout_s", "connect_timeout_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError("--bringup-json", name, f"expected a positive number, got {v!r}")


class VehicleProxy:
    """The adapter link, with :meth:`start_offboard` idempotent while streaming.

    The fixed-wing bring-up streams before the mission start; the process's
    own ``start_offboard`` at the start must not reset that stream (PX4
    would also pause 0.3 s for its stream-before-switch rule).
    """

    def __init__(self, link: Any) -> None:
        self.link = link

    def start_offboard(self, hold_altitude_m: float | None = None, timeout_s: float = 5.0) -> None:
        """Enter the guided mode unless the stream is already running."""
        if not self.link.streaming:
            self.link.start_offboard(hold_altitude_m, timeout_s)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.link, name)


class RunnerOnboard(OnboardProcess):
    """:class:`OnboardProcess` with the runner's autopilot bring-up (see the module docstring)."""

    def __init__(self, config: OnboardConfig, bringup: Bringup) -> None:
        self.bringup = bringup
        self._prestream = False
        super().__init__(config)

    def _open_vehicle(self, init: Any) -> Any:
        from onboard.autopilot import GeoOrigin, connect
        from onboard.autopilot.adapter import LinkSettings

        c, b = self.config, self.bringup
        name = f"uav{c.system_id}"
        link = connect(
            c.autopilot, c.autopilot_profile, target_system=c.autopilot_system_id or None,
            origin=GeoOrigin(b.origin_lat_deg, b.origin_lon_deg, b.origin_alt_m), name=name,
            settings=LinkSettings(tlog_path=Path(b.vehicle_tlog) if b.vehicle_tlog else None),
            connect_timeout_s=b.connect_timeout_s,
        )
        try:
            link.wait_ready(b.ready_timeout_s)
            st = link.state()
            _log.info("UAV %s ready: armed=%s mode=%s position %s", name, st.armed, st.mode, np.round(st.position_enu_m, 1))
            if not st.armed:
                if not link.profile.is_px4 and link.profile.takeoff_mode is None:
                    link.start_guided()  # ArduCopter: GUIDED before arming and takeoff
                link.arm(b.arm_timeout_s)
                link.takeoff(b.takeoff_alt_m, b.takeoff_timeout_s)
                _log.info("UAV %s took off to %.1f m", name, b.takeoff_alt_m)
            if link.profile.airframe != "multicopter" and b.prestream:
                link.start_offboard()
                self._prestream = True
        except BaseException:
            link.close()
            raise
        return VehicleProxy(link)

    def cycle(self, now_s: float) -> None:
        """Before the mission start, keep a fixed-wing flying straight (zero acceleration); then the normal cycle."""
        started = self.t_start_mono is not None and now_s >= self.t_start_mono
        if self._prestream and not started and self.vehicle.streaming:
            self.vehicle.send_acceleration(np.zeros(self.dim), now_s)
        super().cycle(now_s)


def main(argv: list[str] | None = None) -> int:
    """Entry point: ``uavf onboard`` options plus ``--bringup-json``."""
    from onboard.program.cmd_onboard import CONFIG_KEYS, register

    parser = argparse.ArgumentParser(prog="python -m sitl_scenarios.runner_onboard", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output [count]")
    sub = parser.add_subparsers(dest="command", required=True)
    p = register(sub, "onboard", "onboard process")
    p.add_argument("--bringup-json", required=True, metavar="JSON", help="Bringup fields as a JSON object")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO - 10 * min(args.verbose, 1), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        try:
            fields = json.loads(args.bringup_json)
        except json.JSONDecodeError as exc:
            raise ConfigError("--bringup-json", "", f"not JSON: {exc}") from None
        if not isinstance(fields, dict):
            raise ConfigError("--bringup-json", "", "expected a JSON object")
        try:
            bringup = Bringup(**fields)
        except TypeError as exc:
            raise ConfigError("--bringup-json", "", str(exc)) from None
        cfg = load_onboard_config(args.config, {k: getattr(args, k) for k in CONFIG_KEYS})
        return RunnerOnboard(cfg, bringup).run()
    except UavfError as exc:
        print(f"uavf onboard: error: {exc}", file=sys.stderr, flush=True)
        return exc.exit_status
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
