"""``--out udp:HOST:PORT``: every UAV's telemetry for MAVProxy and QGroundControl, with its real system id.

The ground link speaks the project's dialect (UAVF_STATE_ENU, ...), which standard tools do not know;
this module turns each fleet snapshot into standard common-dialect MAVLink 2 from each UAV's own
system id (component 1, as an autopilot): HEARTBEAT at 1 Hz (MAV_TYPE_FIXED_WING, MAV_AUTOPILOT_GENERIC,
armed, ``MAV_STATE_ACTIVE`` once started) and GLOBAL_POSITION_INT + VFR_HUD at every snapshot (the
console's refresh rate).  Positions are converted from the mission's local ENU frame with
:func:`onboard.autopilot.frames.enu_to_geodetic` about ``--origin`` (default: ``uavf onboard``'s default
origin), so MAVProxy's and QGroundControl's maps show the formation where the autopilots put it.
Unsigned (standard tools on the operator's machine; the ground link itself stays signed).
"""

from __future__ import annotations

import math
import socket
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from groundstation.console.registry import ConsoleModule
from onboard.autopilot.frames import GeoOrigin, enu_to_geodetic
from onboard.errors import ConfigError

if TYPE_CHECKING:
    from groundstation.console.console import Console

__all__ = ["OutAddress", "parse_out_address", "Forwarder", "ForwardModule", "DEFAULT_ORIGIN"]

#: ``uavf onboard``'s default origin (onboard.program.config: origin_lat_deg, origin_lon_deg, origin_alt_m).
DEFAULT_ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)


@dataclass(frozen=True)
class OutAddress:
    host: str
    port: int

    def __str__(self) -> str:
        return f"udp:{self.host}:{self.port}"


def parse_out_address(text: str) -> OutAddress:
    """``udp:HOST:PORT`` or ``udpout:HOST:PORT`` (ConfigError naming the grammar otherwise)."""
    grammar = "expected udp:HOST:PORT (e.g. udp:127.0.0.1:14550)"
    scheme, _, rest = text.partition(":")
    host, _, port_s = rest.rpartition(":")
    if scheme not in ("udp", "udpout") or not host:
        raise ConfigError("--out", "", f"{text!r}: {grammar}")
    try:
        port = int(port_s)
    except ValueError:
        raise ConfigError("--out", "", f"{text!r}: {grammar}") from None
    if not 1 <= port <= 65535:
        raise ConfigError("--out", "", f"{text!r}: port {port} outside 1..65535")
    return OutAddress(host, port)


class Forwarder:
    """Encodes snapshots as common-dialect MAVLink from each UAV's system id and sends them to every address."""

    def __init__(self, outs: list[OutAddress], origin: GeoOrigin = DEFAULT_ORIGIN, altitude_m: float = 100.0) -> None:
        from pymavlink.dialects.v20 import common

        self._common = common
        self.outs = outs
        self.origin = origin
        #: altitude shown for a 2-D mission's UAVs (their z is 0 in the mission frame), m above the origin
        self.altitude_m = altitude_m
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._mav: dict[int, Any] = {}
        self._last_hb_s: float = -math.inf
        self.frames_sent = 0

    def _mav_for(self, sid: int) -> Any:
        m = self._mav.get(sid)
        if m is None:
            m = self._mav[sid] = self._common.MAVLink(None, srcSystem=sid, srcComponent=1)
        return m

    def frames(self, snapshot: dict[str, Any], heartbeat: bool) -> list[bytes]:
        """The frames of one snapshot (HEARTBEAT too when ``heartbeat``)."""
        c = self._common
        t_ms = int(max(0.0, float(snapshot.get("t_s", 0.0))) * 1000) & 0xFFFFFFFF
        out = []
        for u in snapshot.get("uavs", []):
            mav = self._mav_for(int(u["id"]))
            if heartbeat:
                state = (c.MAV_STATE_CRITICAL if u.get("lost")
                         else c.MAV_STATE_ACTIVE if u.get("started") else c.MAV_STATE_STANDBY)
                flags = c.MAV_MODE_FLAG_SAFETY_ARMED | c.MAV_MODE_FLAG_GUIDED_ENABLED
                out.append(mav.heartbeat_encode(c.MAV_TYPE_FIXED_WING, c.MAV_AUTOPILOT_GENERIC, flags, 0, state).pack(mav))
            p, v = u.get("position_m"), u.get("velocity_m_s")
            if p is None or v is None:
                continue
            z = float(p[2]) if abs(float(p[2])) > 1e-6 else self.altitude_m
            lat, lon, alt = enu_to_geodetic([float(p[0]), float(p[1]), z], self.origin)
            hdg = math.degrees(math.atan2(float(v[0]), float(v[1]))) % 360.0
            out.append(mav.global_position_int_encode(
                t_ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)), int(round(z * 1000)),
                int(round(float(v[1]) * 100)), int(round(float(v[0]) * 100)), int(round(-float(v[2]) * 100)),
                int(round(hdg * 100)) % 36000).pack(mav))
            spd = math.hypot(float(v[0]), float(v[1]))
            out.append(mav.vfr_hud_encode(spd, spd, int(round(hdg)) % 360, 0, alt, float(v[2])).pack(mav))
        return out

    def send(self, snapshot: dict[str, Any], now_s: float) -> None:
        hb = now_s - self._last_hb_s >= 1.0
        if hb:
            self._last_hb_s = now_s
        for f in self.frames(snapshot, hb):
            for o in self.outs:
                try:
                    self._sock.sendto(f, (o.host, o.port))
                    self.frames_sent += 1
                except OSError:
                    pass  # nobody listening yet: as MAVProxy's --out, keep sending

    def close(self) -> None:
        self._sock.close()


class ForwardModule(ConsoleModule):
    """Forwards every snapshot (see the module docstring)."""

    name = "forward"

    def __init__(self, outs: list[OutAddress], origin: GeoOrigin = DEFAULT_ORIGIN) -> None:
        self.forwarder = Forwarder(outs, origin)

    def on_snapshot(self, console: Console, snapshot: dict[str, Any]) -> None:
        self.forwarder.send(snapshot, console.clock())
