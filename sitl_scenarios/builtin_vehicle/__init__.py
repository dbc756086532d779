"""The built-in MAVLink vehicle (``uavf vehicle``): PX4 / ArduPilot personalities, multicopter / fixed-wing.

From Python::

    from sitl_scenarios import vehicle
    proc = vehicle.spawn(0, "ardupilot", "multicopter", start_enu_m=(10, 0, 0))
    ...
    vehicle.stop(proc)
"""

from sitl_scenarios.builtin_vehicle.config import DEFAULT_ORIGIN, VehicleConfig
from sitl_scenarios.builtin_vehicle.launch import spawn, stop, vehicle_argv

__all__ = ["spawn", "stop", "vehicle_argv", "VehicleConfig", "DEFAULT_ORIGIN"]
