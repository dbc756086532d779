# uavf gcs settings.  --link ADDRESS:SYSID on the command line replaces `links`.
# A link is `serial_device` (a path, at `baud`) or `address` (docs/processes.md, "Ground links"):
#   /dev/ttyUSB0, /dev/ttyUSB0:57600, serial:/dev/ttyUSB0:115200,
#   udpin:HOST:PORT (listen, reply to the last sender), udpout:HOST:PORT, tcp:HOST:PORT
links:
  - {serial_device: /dev/ttyUSB0, system_id: 1}
  - {address: "serial:/dev/ttyUSB1:57600", system_id: 2}   # this modem runs at 57,600 bit/s
  - {address: "/dev/ttyUSB2", system_id: 3}
  # - {address: "udpin:0.0.0.0:14553", system_id: 3}      # a network radio / mavlink-router instead
  - {serial_device: /dev/ttyUSB3, system_id: 4}
baud: 115200                       # serial links whose address names no baud rate
system_id: 255
mission_file: /etc/uavf/mission.yaml   # same mission file as the UAVs
key_file: /etc/uavf/link.key
log_dir: /var/log/uavf             # gcs_link<ID>.tlog, gcs_metrics.json
command_port: 14600                # operator commands over UDP 127.0.0.1 (0: none)
command_token_file: /etc/uavf/operator.token   # >= 16 characters, mode 0600 (openssl rand -hex 16);
                                   # each datagram: "<token> <command>" (docs/processes.md)
command_allow_unauthenticated: false   # true: plain `echo status | nc -u 127.0.0.1 14600` (anyone on this machine)
insecure_key: false                # true: accept an all-zero key, key/token files readable by others (lab only)
auto_start: true                   # start when every UAV flies on the current map and gains
start_delay_s: 0.5
duration_s: 0.0                    # 0: run until stopped
startup_timeout_s: 0.0
speedup: 1.0                       # clock K times faster than real time (0 < K <= 100), as SITL's --speedup
