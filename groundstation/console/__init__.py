"""``uavf console``: the operator's console for a running ``uavf gcs`` (issue 14).

Layers, each its own module (the pure ones take data and return data):

* :mod:`~groundstation.console.client`: one connection interface to a ground station, over its UDP
  operator port (:class:`UdpGroundClient`) or in process around a :class:`~groundstation.core.GroundCore`
  (:class:`CoreClient`, tests and the fast-time simulator);
* :mod:`~groundstation.console.registry`: commands with usage, help and completions; modules
  (MAVProxy style) register commands and hooks on snapshots, events and ticks;
* :mod:`~groundstation.console.console`: :class:`Console` executes a command line (parse, confirm,
  send, wait for the acknowledgements), keeps the fleet's last snapshot, the event log, the connection state;
* :mod:`~groundstation.console.modules`: the features (fleet commands, obstacles, link, log, map);
* :mod:`~groundstation.console.rates`, :mod:`~groundstation.console.mapview`: link gauges and the
  terminal map from snapshots (pure);
* :mod:`~groundstation.console.forward`: ``--out udp:HOST:PORT`` telemetry for MAVProxy / QGroundControl;
* :mod:`~groundstation.console.tui`: the textual terminal UI; :mod:`~groundstation.console.cmd_console`:
  the ``uavf console`` command.
"""

__all__: list[str] = []
