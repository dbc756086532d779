"""The adapter writes nothing to os.environ at import and speaks MAVLink 2 on its own connection."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_PROBE = r"""
import json, os, socket, sys
before = dict(os.environ)
import onboard.autopilot, onboard.autopilot.adapter, onboard.autopilot.mavsdk_backend, onboard.autopilot.direct
after_import = dict(os.environ)
mavutil_at_import = "pymavlink.mavutil" in sys.modules
from onboard.autopilot import GeoOrigin, connect
rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
rx.bind(("127.0.0.1", 0))
rx.settimeout(5.0)
link = connect(f"udpout:127.0.0.1:{rx.getsockname()[1]}", "px4-copter", origin=GeoOrigin(47.0, 8.0, 400.0), name="uav1")
try:
    frame = rx.recv(512)  # the first HEARTBEAT
finally:
    link.close()
print(json.dumps({
    "import_changed": sorted(set(before.items()) ^ set(after_import.items())),
    "mavutil_at_import": mavutil_at_import,
    "mavlink20_after_connect": "MAVLINK20" in os.environ,
    "frame": list(frame[:10]),
}))
"""


def test_import_leaves_environ_alone_and_frames_are_mavlink2() -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("MAVLINK20", "MAVLINK_DIALECT")}
    env["PYTHONPATH"] = str(ROOT)
    out = subprocess.run([sys.executable, "-c", _PROBE], env=env, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["import_changed"] == []  # no os.environ write when the adapter modules are imported
    assert not r["mavutil_at_import"]  # pymavlink.mavutil (which sets MAVLINK_DIALECT when unset) waits for connect()
    assert not r["mavlink20_after_connect"]  # MAVLink 2 is chosen per connection, not through the environment
    frame = r["frame"]
    assert frame[0] == 0xFD  # MAVLink 2 magic
    assert frame[5] == 245 and frame[6] == 191  # our system / component id
    assert frame[7:10] == [0, 0, 0]  # message id 0: HEARTBEAT
