"""Static conformance: mypy checks that every ground-link backend and clock fits its port (never called).

``tests/test_ports.py`` checks the same at run time.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from onboard.link.links import TcpLink, UdpLink
    from onboard.link.replay import TlogReplay
    from onboard.link.transport import SerialTransport
    from onboard.ports import Clock, GroundLink, ManualClock, MonotonicClock, ScaledClock


def _ground_links(serial: SerialTransport, udp: UdpLink, tcp: TcpLink, replay: TlogReplay) -> None:
    links: list[GroundLink] = [serial, udp, tcp, replay]
    del links


def _clocks(mono: MonotonicClock, scaled: ScaledClock, manual: ManualClock) -> None:
    clocks: list[Clock] = [mono, scaled, manual]
    del clocks
