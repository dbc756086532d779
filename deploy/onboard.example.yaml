# uavf onboard settings (one file per UAV; OnboardConfig in onboard/program/config.py).
# Every key can be overridden on the command line (--serial-device, --system-id, ...;
# `uavf onboard --help`).  Relative paths are taken relative to this file.
# Units: baud in bit/s, times in s, heights in m.

# --- ground link -------------------------------------------------------------------------
# An address (onboard/link/links.py, docs/processes.md): a serial path (/dev/ttyS0, or a
# `uavf link` air pty in simulation), DEV:BAUD (/dev/ttyUSB0:57600), serial:DEV[:BAUD],
# udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, or tlog:FILE (replay a recorded flight
# deterministically in fast time).
serial_device: /dev/ttyS0          # radio modem (RS232, 115.2 kb/s)
baud: 115200                       # serial addresses that name no baud rate
system_id: 1                       # = this UAV's vehicle id in the mission file
ground_system_id: 255
mission_file: /etc/uavf/mission.yaml   # scenario YAML stored on board (fleet, formation, limits, danger settings)
key_file: /etc/uavf/link.key       # 32 raw bytes, mode 0600 (refused otherwise), same file as the ground station's
insecure_key: false                # true: accept an all-zero key or a key file readable by others (lab only)

# --- vehicle and its bring-up (onboard/program/bringup.py) -----------------------------------
autopilot: udp:127.0.0.1:14540     # adapter address (docs/mavlink.md), or `direct` for the in-process vehicle model
autopilot_profile: px4-copter      # px4-copter | ardupilot-copter | ardupilot-plane | px4-plane | mavsdk-px4 (needs the mavsdk extra)
autopilot_system_id: 0             # 0: take it from the autopilot's HEARTBEAT
autopilot_timeout_s: 30.0          # connect and wait for HEARTBEAT, vehicle type, EKF origin, position
origin_lat_deg: 47.397742          # geodetic origin of the mission's ENU frame (deg, deg, m AMSL)
origin_lon_deg: 8.545594
origin_alt_m: 488.0
takeoff_alt_m: 0.0                 # > 0: arm and take off to this height if the vehicle is on the ground (0: never)
arm_timeout_s: 60.0                # keep retrying arming through pre-arm failures
takeoff_timeout_s: 60.0            # wait for the take-off height
prestream: false                   # fixed-wing on an external autopilot: fly straight and level until the mission start
# vehicle_tlog: /var/log/uavf/vehicle1.tlog   # .tlog of the vehicle link (what the autopilot sent); unset: none

# --- the program ---------------------------------------------------------------------------
log_dir: /var/log/uavf             # uav<ID>.tlog, uav<ID>_metrics.json
duration_s: 0.0                    # 0: fly until stopped
simulate_sensor: false             # the default; true detects the mission file's pop-up obstacles (simulation: uavf run sets it)
mpc_profile: "486"                 # mission (the default: the mission file's controller.mpc) | 486: horizon 8, 8-sided polygons, <= 15 QP iterations (the PC-104 486 budget)
speedup: 1.0                       # clock K times faster than real time (0 < K <= 100; simulation with built-in vehicles and links only)
