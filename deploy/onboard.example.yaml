# uavf onboard settings (one file per UAV).  Every key can be overridden on the
# command line (--serial-device, --system-id, ...).  Relative paths are taken
# relative to this file.  Units: baud in bit/s, times in s.
serial_device: /dev/ttyS0          # radio modem (RS232, 115.2 kb/s); a `uavf link` air pty in simulation
baud: 115200
system_id: 1                       # = this UAV's vehicle id in the mission file
ground_system_id: 255
mission_file: /etc/uavf/mission.yaml   # scenario YAML stored on board (fleet, formation, limits, danger settings)
key_file: /etc/uavf/link.key       # 32 raw bytes, mode 0600, same file as the ground station's
autopilot: udp:127.0.0.1:14540     # adapter address, or `direct` for the in-process vehicle model
autopilot_profile: px4-copter      # px4-copter | ardupilot-copter | ardupilot-plane | px4-plane | mavsdk-px4
autopilot_system_id: 0             # 0: take it from the autopilot's HEARTBEAT
autopilot_timeout_s: 30.0
log_dir: /var/log/uavf             # uav<ID>.tlog, uav<ID>_metrics.json
duration_s: 0.0                    # 0: fly until stopped
simulate_sensor: false             # true only in simulation (pop-up obstacles of the mission file)
mpc_profile: "486"                 # mission (the mission file's controller.mpc) | 486: horizon 8, 8-sided polygons, <= 15 QP iterations (the PC-104 486 budget)
