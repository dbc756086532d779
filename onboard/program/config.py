"""Settings of ``uavf onboard`` (the YAML keys of ``--config`` are the field names; see ``deploy/onboard.example.yaml``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from onboard.core.autonomy import MPC_PROFILES
from onboard.errors import ConfigError
from onboard.settings import SettingError

__all__ = ["OnboardConfig", "load_onboard_config"]


@dataclass(frozen=True)
class OnboardConfig:
    """Settings of one onboard process (YAML keys are the field names).

    Attributes
    ----------
    serial_device:
        Ground-link serial port, e.g. ``/dev/ttyS0`` (a pty from ``uavf link`` in simulation).
    system_id:
        This UAV's MAVLink system id = its vehicle ``id`` in the mission file (1..254).
    mission_file:
        Scenario YAML stored on board (fleet, formation, limits, controller, danger settings).
    key_file:
        32-byte signing key shared with the ground station.
    baud:
        Serial line rate, bit/s.
    ground_system_id:
        The ground station's MAVLink system id.
    autopilot:
        ``direct`` (in-process vehicle model) or an adapter address (``udp:HOST:PORT``,
        ``tcp:HOST:PORT``, ``/dev/ttyUSB0:57600``, ...).
    autopilot_profile:
        Adapter profile (``px4-copter``, ``ardupilot-copter``, ``ardupilot-plane``, ``px4-plane``, ``mavsdk-px4``).
    autopilot_system_id:
        The autopilot's system id (0: from its first HEARTBEAT).
    autopilot_timeout_s:
        How long to wait for the autopilot at start, s.
    origin_lat_deg, origin_lon_deg, origin_alt_m:
        Geodetic origin of the mission's local ENU frame (deg, deg, m AMSL), given to the
        MAVLink adapter (default: the built-in vehicle's default origin).
    log_dir:
        Directory for ``uav<ID>.tlog`` (ground link) and ``uav<ID>_metrics.json``.
    duration_s:
        Stop this long after the mission start, s (0: run until SIGINT/SIGTERM).
    simulate_sensor:
        Detect the mission file's pop-up obstacles when within ``danger.sensor_range_m``
        (simulation only, default off: ``uavf run`` turns it on; a real UAV feeds its own sensor
        to :meth:`onboard.core.autonomy.AutonomyCore.on_detection`).
    mpc_profile:
        ``mission`` (the mission file's ``controller.mpc``) or a name of
        :data:`onboard.core.autonomy.MPC_PROFILES` (``486``: the reduced QP for the paper's PC-104 486).
    takeoff_alt_m:
        Bring-up: arm and take off to this height when the vehicle is on the ground, m (0: never;
        the vehicle is expected airborne, e.g. flown up by the pilot).
    arm_timeout_s, takeoff_timeout_s:
        Bring-up: keep retrying arming (real ArduPilot SITL: ~40 s after boot) / wait for the take-off height, s.
    vehicle_tlog:
        ``.tlog`` of the vehicle link (what the autopilot sent), or "" for none.
    prestream:
        Fixed-wing on an external autopilot: stream straight-and-level from the bring-up until the
        mission start (it would circle in its loiter mode otherwise).
    check_params:
        Bring-up: read the autopilot parameters the mission's limits depend on and set those that do
        not fit (:mod:`onboard.autopilot.bringup_params`); off: fly with whatever the autopilot has.
    speedup:
        Run the program's clock this many times faster than real time (with built-in vehicles and
        links started with the same ``--speedup``; 1: real time).
    insecure_key:
        Accept an all-zero signing key and a key file that group or others can access (lab only;
        refused otherwise, exit status 2).
    metrics_period_s:
        Rewrite ``uav<ID>_metrics.json`` (atomically) this often, s of real time (0: only at exit).
    """

    serial_device: str
    system_id: int
    mission_file: str
    key_file: str
    baud: int = 115_200
    ground_system_id: int = 255
    autopilot: str = "direct"
    autopilot_profile: str = "px4-copter"
    autopilot_system_id: int = 0
    autopilot_timeout_s: float = 30.0
    origin_lat_deg: float = 47.397742
    origin_lon_deg: float = 8.545594
    origin_alt_m: float = 488.0
    log_dir: str = "."
    duration_s: float = 0.0
    simulate_sensor: bool = False
    mpc_profile: str = "mission"
    takeoff_alt_m: float = 0.0
    arm_timeout_s: float = 60.0
    takeoff_timeout_s: float = 60.0
    vehicle_tlog: str = ""
    prestream: bool = False
    check_params: bool = True
    speedup: float = 1.0
    insecure_key: bool = False
    metrics_period_s: float = 5.0

    def __post_init__(self) -> None:
        if self.mpc_profile not in MPC_PROFILES:
            raise SettingError("mpc_profile", f"must be one of {sorted(MPC_PROFILES)}, got {self.mpc_profile!r}")
        if not 1 <= self.system_id <= 254:
            raise SettingError("system_id", f"must be 1..254, got {self.system_id}")
        if not 1 <= self.ground_system_id <= 255:
            raise SettingError("ground_system_id", f"must be 1..255, got {self.ground_system_id}")
        if self.baud <= 0:
            raise SettingError("baud", f"must be > 0 bit/s, got {self.baud}")
        if not (-90.0 <= self.origin_lat_deg <= 90.0 and -180.0 <= self.origin_lon_deg <= 180.0):
            raise SettingError("origin_lat_deg", f"origin ({self.origin_lat_deg}, {self.origin_lon_deg}) deg is not a position")
        if self.duration_s < 0 or self.autopilot_timeout_s <= 0:
            raise SettingError("duration_s", "duration_s must be >= 0 and autopilot_timeout_s > 0")
        for name in ("takeoff_alt_m", "arm_timeout_s", "takeoff_timeout_s", "metrics_period_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise SettingError(name, f"must be a finite number >= 0, got {v}")
        if not (math.isfinite(self.speedup) and 0 < self.speedup <= 100):
            raise SettingError("speedup", f"must be in (0, 100], got {self.speedup}")


def load_onboard_config(path: str | None, overrides: dict[str, Any]) -> OnboardConfig:
    """Read an onboard YAML config (optional) and apply command-line ``overrides`` (None values ignored).

    Relative paths in the file are taken relative to the file's directory.
    """
    from onboard.mission.loader import build

    data: dict[str, Any] = {}
    source = "command line"
    if path is not None:
        source = str(path)
        data = _read_yaml(Path(path))
        base = Path(path).resolve().parent
        for key in ("mission_file", "key_file", "log_dir", "vehicle_tlog"):
            if isinstance(data.get(key), str) and data[key] and not Path(data[key]).is_absolute():
                data[key] = str(base / data[key])
        if isinstance(data.get("serial_device"), str) is False and "serial_device" in data:
            raise ConfigError(source, "serial_device", "expected a device path")
    data.update({k: v for k, v in overrides.items() if v is not None})
    return build(OnboardConfig, data, source)


def _read_yaml(p: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(str(p), "", "no such file") from None
    except yaml.YAMLError as exc:
        raise ConfigError(str(p), "", f"not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(str(p), "", "expected a mapping of settings")
    return data

