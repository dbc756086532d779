"""The adapter's .tlog records both directions on UDP and TCP links (pymavlink's own logfile skips UDP).

The vehicle runs at ``--speedup 4`` and the adapter on ``ScaledClock(4)`` (``wait_ready``'s timeout in clock-seconds).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from onboard.autopilot import connect
from onboard.autopilot.adapter import LinkSettings
from onboard.ports import ScaledClock
from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN
from sitl_scenarios.builtin_vehicle.testing import running_vehicle
from sitl_scenarios.process_run import read_tlog

pytestmark = pytest.mark.integration

#: vehicle time (and the adapter's clock) runs this many times faster than real time
SPEEDUP = 4.0


@pytest.mark.parametrize("personality,profile", [("px4", "px4-copter"), ("ardupilot", "ardupilot-copter")])
def test_tlog_has_received_and_sent_messages(tmp_path: Path, personality: str, profile: str) -> None:
    tlog = tmp_path / "v.tlog"
    with running_vehicle(personality, "multicopter", sysid=7, speedup=SPEEDUP) as (_, address):
        link = connect(address, profile, origin=DEFAULT_ORIGIN, settings=LinkSettings(tlog_path=tlog), connect_timeout_s=5.0,
                       clock=ScaledClock(SPEEDUP))
        try:
            link.wait_ready(15.0)
        finally:
            link.close()
    msgs = [m for _, m in read_tlog(tlog)]
    received = {m.get_type() for m in msgs if m.get_srcSystem() == 7}
    sent = {m.get_type() for m in msgs if m.get_srcSystem() == 245}
    assert {"HEARTBEAT", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"} <= received
    assert {"HEARTBEAT", "COMMAND_LONG"} <= sent
