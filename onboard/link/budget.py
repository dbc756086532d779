"""The ground link's analytic budget in steady formation flight, from encoded frame sizes (pure, no I/O).

docs/groundlink.md section 6 in code: per link, ground -> UAV the relayed
neighbour states (``UAVF_STATE_PACK`` frames, or the float ``UAVF_STATE_BATCH``
of the design before) plus HEARTBEAT and TIMESYNC at 1 Hz; UAV -> ground its own
``UAVF_STATE_ENU`` every control period plus HEARTBEAT, ``UAVF_LINK_STATUS``
and its answer to the ground's TIMESYNC at 1 Hz.  Every frame is signed; sizes are of frames encoded by the codec (the
states with nonzero fields: MAVLink 2 trims trailing zero bytes, so a real frame
may be a byte or two shorter).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from onboard.link import statepack
from onboard.link.batch import BATCH_MAX, pack_states
from onboard.link.codec import MavCodec
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.keys import SigningKey

__all__ = ["LINK_CAPACITY_B_S", "FrameSizes", "frame_sizes", "Budget", "steady_budget"]

#: 115,200 baud, 8N1: bytes per second each way.
LINK_CAPACITY_B_S = 11_520.0


@dataclass(frozen=True)
class FrameSizes:
    """Signed frame sizes, bytes."""

    state: int
    heartbeat: int
    timesync: int
    link_status: int

    def pack(self, entries: int, dim: int) -> int:
        """A ``UAVF_STATE_PACK`` frame with ``entries`` states."""
        return _pack_size(entries, dim)

    def batch(self, entries: int) -> int:
        """A float ``UAVF_STATE_BATCH`` frame with ``entries`` states (a lone one is a plain state frame)."""
        return self.state if entries == 1 else _batch_size(entries)


def _codec() -> MavCodec:
    return MavCodec(1, 191, SigningKey(bytes(range(1, 33))), clock=lambda: 1.7e9)


def _state(src: int, dim: int) -> object:
    z = 3.0 if dim == 3 else 0.0
    return mavlink.MAVLink_uavf_state_enu_message(1000, src, 101.0, 202.0, z, 24.5, 1.5, z, 0.31, -0.27, z / 10)


def _pack_size(entries: int, dim: int) -> int:
    msg, used = statepack.pack([_state(2 + k, dim) for k in range(entries)])
    if len(used) != entries:
        raise ValueError(f"{entries} states do not fit one {dim}-D pack")
    return len(_codec().encode(msg))


def _batch_size(entries: int) -> int:
    return len(_codec().encode(pack_states([_state(2 + k, 2) for k in range(entries)])))


def frame_sizes(dim: int = 2) -> FrameSizes:
    """The signed sizes of the steady-flight frames (states with acceleration, ``dim`` axes)."""
    c = _codec()
    return FrameSizes(
        state=len(c.encode(_state(1, dim))),
        heartbeat=len(c.encode(c.mav.heartbeat_encode(18, 8, 0, 0, 4))),
        timesync=len(c.encode(c.mav.timesync_encode(0, 123456789))),
        link_status=len(c.encode(c.mav.uavf_link_status_encode(1, 1, 0, 0, 0, 1, 2, b"offboard"))),  # with the autopilot's
    )


@dataclass(frozen=True)
class Budget:
    """Bytes per second on one link, each way, and as fractions of the capacity."""

    ground_to_uav_b_s: float
    uav_to_ground_b_s: float
    states_b_s: float
    frames_per_s: float

    @property
    def ground_to_uav_fraction(self) -> float:
        return self.ground_to_uav_b_s / LINK_CAPACITY_B_S

    @property
    def uav_to_ground_fraction(self) -> float:
        return self.uav_to_ground_b_s / LINK_CAPACITY_B_S


def steady_budget(full_rate: int, low_rate: int, *, dim: int = 2, rate_hz: float = 10.0, low_every: int = 5,
                  quantised: bool = True) -> Budget:
    """One link's budget: ``full_rate`` neighbours relayed every period, ``low_rate`` every ``low_every``-th.

    The ground sends the states of one period together (they arrive together: the UAVs cycle in
    step); the low-rate states of a period are all in the same period of ``low_every`` (they
    start together), so one period in ``low_every`` carries ``full_rate + low_rate`` states and
    the others ``full_rate``.  ``quantised=False``: the float batch of the design before
    (``UAVF_STATE_BATCH``, 6 to a frame).
    """
    if full_rate < 0 or low_rate < 0 or low_every < 1 or rate_hz <= 0:
        raise ValueError("neighbour counts must be >= 0, low_every >= 1, rate_hz > 0")
    fs = frame_sizes(dim)
    cap = (statepack.MAX_ENTRIES_3D if dim == 3 else statepack.MAX_ENTRIES_2D) if quantised else BATCH_MAX

    def period_bytes(k: int) -> tuple[int, int]:
        frames = math.ceil(k / cap)
        sizes = [min(cap, k - i * cap) for i in range(frames)]
        return sum(fs.pack(e, dim) if quantised else fs.batch(e) for e in sizes), frames

    heavy, heavy_frames = period_bytes(full_rate + low_rate)
    light, light_frames = period_bytes(full_rate)
    periods_s = rate_hz / low_every  # heavy periods per second
    states = heavy * periods_s + light * (rate_hz - periods_s)
    frames = heavy_frames * periods_s + light_frames * (rate_hz - periods_s)
    down = fs.heartbeat + fs.timesync
    up = rate_hz * fs.state + fs.heartbeat + fs.link_status + fs.timesync  # the UAV answers the ground's TIMESYNC
    return Budget(ground_to_uav_b_s=states + down, uav_to_ground_b_s=up, states_b_s=states, frames_per_s=frames)
