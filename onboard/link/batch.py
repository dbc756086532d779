"""Relayed neighbour states several to a frame (``UAVF_STATE_BATCH``), transparently to both cores.

The ground relays every UAV's ``UAVF_STATE_ENU`` to every other UAV: with N
UAVs each link carries N - 1 states per control period, each in a frame of its
own (12 header + CRC bytes and a 13-byte signature around a 41-byte payload),
and every frame costs a signature, a parse and a verification at both ends.
The sending link end's scheduler packs the states waiting in its telemetry
slots into one ``UAVF_STATE_BATCH`` (:func:`pack_states`); the receiving link
end unpacks it into the ``UAVF_STATE_ENU`` messages it carried, each with the
batch frame's header (:func:`expand`).  The entries are the messages' own
fields, bit for bit (float32), so the cores see exactly what the single frames
carried; only fewer frames cross the link.  Signing, the per-link replay
checks and the CRC cover the batch frame as any other.

A single waiting state is sent as a plain ``UAVF_STATE_ENU``: a fleet of two,
or a ground whose states arrive one at a time, sends the same bytes as before.

The ground now relays quantised states (``UAVF_STATE_PACK``,
:mod:`onboard.link.statepack`; :attr:`SchedulerSettings.quantise_states`); this
float batch is what ``quantise_states=False`` sends, and :func:`expand` opens
both, so tlogs recorded before the pack replay as they did.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable
from typing import Any

from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.statepack import unpack as unpack_quantised

__all__ = ["BATCH_MAX", "ENTRY_BYTES", "pack_states", "expand", "batchable"]

_ENTRY = struct.Struct("<IB9f")
#: Bytes of one packed entry (time_boot_ms, source_system, 9 float32).
ENTRY_BYTES = _ENTRY.size
#: Entries one ``UAVF_STATE_BATCH`` holds (its ``entries`` field is 246 bytes).
BATCH_MAX = 246 // ENTRY_BYTES
_STATE = mavlink.MAVLINK_MSG_ID_UAVF_STATE_ENU
_BATCH = mavlink.MAVLINK_MSG_ID_UAVF_STATE_BATCH
_PACK = mavlink.MAVLINK_MSG_ID_UAVF_STATE_PACK


def batchable(msg: Any) -> bool:
    """True for the message type a batch carries (``UAVF_STATE_ENU``)."""
    return bool(msg.get_msgId() == _STATE)


def pack_states(states: list[Any]) -> Any:
    """One ``UAVF_STATE_BATCH`` holding ``states`` (1 to :data:`BATCH_MAX` ``UAVF_STATE_ENU`` messages)."""
    if not 1 <= len(states) <= BATCH_MAX:
        raise ValueError(f"a batch holds 1..{BATCH_MAX} states, got {len(states)}")
    blob = b"".join(
        _ENTRY.pack(int(m.time_boot_ms), int(m.source_system), m.x_m, m.y_m, m.z_m, m.vx_m_s, m.vy_m_s, m.vz_m_s,
                    m.ax_m_s2, m.ay_m_s2, m.az_m_s2)
        for m in states)
    return mavlink.MAVLink_uavf_state_batch_message(len(states), list(blob.ljust(246, b"\0")))


def _unpack(batch: Any) -> list[Any]:
    count = int(batch.count)
    if not 0 <= count <= BATCH_MAX:
        return []  # a signed, CRC-valid frame with an impossible count: nothing usable in it
    raw = bytes(batch.entries)
    h = batch.get_header()
    out = []
    for k in range(count):
        fields = _ENTRY.unpack_from(raw, k * ENTRY_BYTES)
        m = mavlink.MAVLink_uavf_state_enu_message(*fields)
        # whose frame it came in: the relay's system, component and sequence number
        m._header = mavlink.MAVLink_header(_STATE, h.incompat_flags, h.compat_flags, h.mlen, h.seq, h.srcSystem,
                                           h.srcComponent)
        out.append(m)
    return out


def expand(messages: Iterable[Any]) -> list[Any]:
    """``messages`` with every ``UAVF_STATE_BATCH`` and ``UAVF_STATE_PACK`` replaced, in place, by the states it carries."""
    out: list[Any] = []
    for m in messages:
        mid = m.get_msgId()
        if mid == _BATCH:
            out.extend(_unpack(m))
        elif mid == _PACK:
            out.extend(unpack_quantised(m))
        else:
            out.append(m)
    return out
