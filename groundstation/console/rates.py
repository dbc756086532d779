"""Link gauges from two fleet snapshots: bytes/s by message class against the capacity, losses, errors (pure).

The ground core's counters are cumulative (:func:`groundstation.operator.snapshot`); a rate is the
difference of two snapshots over the difference of their ground times ``t_s``.  Frame loss of the
UAV -> ground direction is estimated from the UAV's own states: it sends ``state_rate_hz`` (10) a
second, so ``1 - states received / (rate x dt)`` (0 when at least the nominal number arrived).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = ["LinkGauge", "link_gauges"]


@dataclass(frozen=True)
class LinkGauge:
    """One UAV's ground link over the last interval.

    Attributes
    ----------
    uav: system id.
    tx_b_s_by_class: ground -> UAV bytes/s per scheduler class (COMMAND, MAP, TELEMETRY, ...).
    tx_b_s: their sum.
    rx_b_s: UAV -> ground bytes/s.
    capacity_b_s: the line's capacity (11,520 B/s at 115.2 kb/s).
    loss: estimated UAV -> ground state loss, 0..1.
    bad_crc, bad_frame, security_rejects: frames refused by the ground's codec (cumulative).
    uav_bad_crc, uav_bad_signature: what the UAV reports refusing (cumulative).
    queue: frames waiting in the ground's scheduler.
    """

    uav: int
    tx_b_s_by_class: dict[str, float] = field(default_factory=dict)
    tx_b_s: float = 0.0
    rx_b_s: float = 0.0
    capacity_b_s: float = 11520.0
    loss: float = 0.0
    bad_crc: int = 0
    bad_frame: int = 0
    security_rejects: int = 0
    uav_bad_crc: int = 0
    uav_bad_signature: int = 0
    queue: int = 0

    @property
    def use(self) -> float:
        """The busier direction's share of the capacity, 0..1+."""
        return max(self.tx_b_s, self.rx_b_s) / self.capacity_b_s if self.capacity_b_s > 0 else 0.0


def link_gauges(prev: dict[str, Any] | None, cur: dict[str, Any]) -> dict[int, LinkGauge]:
    """Per UAV id, its :class:`LinkGauge` between snapshot ``prev`` and ``cur`` (rates 0 without ``prev``)."""
    dt = 0.0 if prev is None else float(cur.get("t_s", 0.0)) - float(prev.get("t_s", 0.0))
    before = {int(u["id"]): u for u in (prev or {}).get("uavs", [])}
    cap = float(cur.get("link_capacity_b_s", 11520.0))
    rate_hz = float(cur.get("state_rate_hz", 10.0))
    out: dict[int, LinkGauge] = {}
    for u in cur.get("uavs", []):
        sid, lk = int(u["id"]), u.get("link", {})
        p = before.get(sid)
        by_class: dict[str, float] = {}
        rx = loss = 0.0
        if p is not None and dt > 0:
            plk = p.get("link", {})
            for k, v in lk.get("tx_bytes_by_class", {}).items():
                by_class[k] = max(0.0, (v - plk.get("tx_bytes_by_class", {}).get(k, 0)) / dt)
            rx = max(0.0, (lk.get("rx_bytes", 0) - plk.get("rx_bytes", 0)) / dt)
            if u.get("started") and not u.get("lost"):
                states = u.get("states_rx", 0) - p.get("states_rx", 0)
                loss = round(min(1.0, max(0.0, 1.0 - states / (rate_hz * dt))), 6)
            elif u.get("lost"):
                loss = 1.0
        out[sid] = LinkGauge(sid, by_class, sum(by_class.values()), rx, cap, loss, int(lk.get("bad_crc", 0)),
                             int(lk.get("bad_frame", 0)), int(lk.get("security_rejects", 0)), int(lk.get("uav_bad_crc", 0)),
                             int(lk.get("uav_bad_signature", 0)), int(lk.get("queue", 0)))
    return out
