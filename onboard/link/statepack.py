"""Relayed neighbour states quantised and packed several to a frame (``UAVF_STATE_PACK``).

A relayed ``UAVF_STATE_ENU`` costs 41 payload bytes (nine float32 and a
timestamp) and, alone in its frame, 25 more for the header, CRC and signature.
``UAVF_STATE_PACK`` carries up to :data:`MAX_ENTRIES_2D` (15) states in 2-D or
:data:`MAX_ENTRIES_3D` (11) in 3-D in one signed frame, each as:

=====================  ======  ===========================================
field                  bytes   meaning
=====================  ======  ===========================================
``source_system``      1       whose state
time offset            2       int16 ms, added to the frame's ``time_boot_ms``
position x, y[, z]     2 each  int16 cm, added to the frame's ``origin_*_cm``
velocity               2 each  int16 cm/s
acceleration           2 each  int16 cm/s², the acceleration commanded from then on
=====================  ======  ===========================================

15 bytes per state in 2-D, 21 in 3-D (``flags`` bit 0).  Every value is rounded
to the nearest centimetre (cm/s, cm/s²) of a grid that does not depend on the
frame's origin (the origin is an integer number of centimetres), so

* the quantisation error is at most **0.5 cm, 0.5 cm/s and 0.5 cm/s² per axis**
  (the float32 the source sent is the reference; its own rounding is below
  1 mm inside 10 km of the mission origin);
* what a receiver holds is :func:`quantise_state` of what the ground relayed,
  whichever frame and origin carried it: the relay policy predicts the receiver's
  extrapolation from exactly that (:mod:`onboard.link.relay`);
* the timestamp is exact (ms), so the receivers' per-neighbour monotonic checks and
  their extrapolation ages are those of the float frames.

The origin of a frame is the middle of its states' bounding box and the
reference time the middle of their time span, so a frame holds states that lie
within 655.35 m of each other on every axis and within 65.535 s.  A state that
cannot be represented (a velocity beyond 327.67 m/s, an acceleration beyond
327.67 m/s², a value that is not finite) is never clipped: :func:`packable` is
False and the scheduler sends it as a plain float ``UAVF_STATE_ENU``.

Signing, the per-link replay window and the CRC cover the pack frame as any
other (``UAVF_STATE_PACK`` is in :data:`onboard.link.codec.NEVER_UNSIGNED`).
Pure functions, no I/O.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from typing import Any, NamedTuple

from onboard.link.dialect import uavf_mavlink as mavlink

__all__ = ["QUANTUM_M", "MAX_ENTRIES_2D", "MAX_ENTRIES_3D", "ENTRY_BYTES_2D", "ENTRY_BYTES_3D", "QuantisedState",
           "quantise_cm", "quantise_state", "packable", "pack", "unpack", "is_pack"]

#: Grid step of positions (m), velocities (m/s) and accelerations (m/s²): 1 cm.
QUANTUM_M = 0.01
_ENTRIES_FIELD_BYTES = 237
_I16 = 32767
_SPAN = 65535  # int16 offsets around the middle of a span of at most this many units
_E2 = struct.Struct("<Bh6h")
_E3 = struct.Struct("<Bh9h")
#: Bytes of one entry in 2-D / 3-D.
ENTRY_BYTES_2D = _E2.size
ENTRY_BYTES_3D = _E3.size
#: Entries one frame holds in 2-D / 3-D.
MAX_ENTRIES_2D = _ENTRIES_FIELD_BYTES // ENTRY_BYTES_2D
MAX_ENTRIES_3D = _ENTRIES_FIELD_BYTES // ENTRY_BYTES_3D
_FLAG_3D = 1
_STATE = mavlink.MAVLINK_MSG_ID_UAVF_STATE_ENU
_PACK = mavlink.MAVLINK_MSG_ID_UAVF_STATE_PACK


class QuantisedState(NamedTuple):
    """One state on the centimetre grid: integers (ms, cm, cm/s, cm/s²)."""

    time_boot_ms: int
    source_system: int
    pos_cm: tuple[int, int, int]
    vel_cm_s: tuple[int, int, int]
    acc_cm_s2: tuple[int, int, int]

    @property
    def planar(self) -> bool:
        """z, vz and az are all 0 on the grid (the entry fits a 2-D frame)."""
        return self.pos_cm[2] == 0 and self.vel_cm_s[2] == 0 and self.acc_cm_s2[2] == 0

    def values_m(self) -> tuple[float, ...]:
        """The nine values in SI units (m, m/s, m/s²), as the receiver holds them."""
        return tuple(c * QUANTUM_M for c in (*self.pos_cm, *self.vel_cm_s, *self.acc_cm_s2))


def quantise_cm(value: float) -> int:
    """``value`` (SI) to the nearest centimetre-grid integer (ValueError if not finite)."""
    if not math.isfinite(value):
        raise ValueError(f"cannot quantise {value!r}")
    return int(round(value * 100.0))


def quantise_state(msg: Any) -> QuantisedState:
    """The grid values of a ``UAVF_STATE_ENU`` (ValueError if a field is not finite)."""
    m = msg
    vals = (m.x_m, m.y_m, m.z_m, m.vx_m_s, m.vy_m_s, m.vz_m_s, m.ax_m_s2, m.ay_m_s2, m.az_m_s2)
    try:
        # quantise_cm on each field, in one expression (the relay and every pack quantise each state they touch):
        # round() of an infinite float raises OverflowError and of a NaN ValueError; int() does for numpy scalars
        # (written out: a generator here was a tenth of a 16-UAV fast-time run)
        x, y, z = int(round(vals[0] * 100.0)), int(round(vals[1] * 100.0)), int(round(vals[2] * 100.0))
        vx, vy, vz = int(round(vals[3] * 100.0)), int(round(vals[4] * 100.0)), int(round(vals[5] * 100.0))
        ax, ay, az = int(round(vals[6] * 100.0)), int(round(vals[7] * 100.0)), int(round(vals[8] * 100.0))
    except (OverflowError, ValueError):
        bad = next((v for v in vals if not math.isfinite(v * 100.0)), vals)
        raise ValueError(f"cannot quantise {bad!r}") from None
    return QuantisedState(int(m.time_boot_ms), int(m.source_system), (x, y, z), (vx, vy, vz), (ax, ay, az))


def _quantised_packable(msg: Any) -> QuantisedState | None:
    """The grid values of ``msg`` if it fits a pack entry (finite, |v| and |a| per axis within int16), else None."""
    try:
        s = quantise_state(msg)
    except ValueError:
        return None
    v, a = s.vel_cm_s, s.acc_cm_s2
    lim = _I16
    ok = (-lim <= v[0] <= lim and -lim <= v[1] <= lim and -lim <= v[2] <= lim
          and -lim <= a[0] <= lim and -lim <= a[1] <= lim and -lim <= a[2] <= lim)
    return s if ok else None


def packable(msg: Any) -> bool:
    """True if ``msg`` (a ``UAVF_STATE_ENU``) fits a pack entry: finite, |v| and |a| per axis within int16."""
    return _quantised_packable(msg) is not None


class _Span:
    """Running min/max of integers: does the span stay within what int16 offsets can cover?"""

    __slots__ = ("lo", "hi")

    def __init__(self, v: int) -> None:
        self.lo = self.hi = v

    def admits(self, v: int) -> bool:
        return max(self.hi, v) - min(self.lo, v) <= _SPAN

    def add(self, v: int) -> None:
        self.lo, self.hi = min(self.lo, v), max(self.hi, v)

    @property
    def middle(self) -> int:
        # offsets lo - middle >= -32768 and hi - middle <= 32767 for any span <= 65535
        return self.lo + (self.hi - self.lo + 1) // 2


def pack(states: Sequence[Any]) -> tuple[Any, list[int]]:
    """One ``UAVF_STATE_PACK`` holding ``states[0]`` and the following states that fit with it.

    Parameters
    ----------
    states:
        ``UAVF_STATE_ENU`` messages in the order they should go; ``states[0]`` must be
        :func:`packable`.

    Returns
    -------
    (message, used):
        The frame's message and the indices into ``states`` it holds, in order (always
        starting with 0).  A state is left out if it is not packable, if the frame is full,
        or if it would stretch the frame's box beyond 655.35 m or its time span beyond 65.535 s.
        The frame is 3-D (21-byte entries) if any of the states is not planar.

    Raises
    ------
    ValueError
        ``states`` is empty or ``states[0]`` is not packable.
    """
    grid = [_quantised_packable(m) for m in states]  # each state quantised once
    first = grid[0] if grid else None
    if first is None:
        raise ValueError("pack needs a packable first state")
    # a 3-D frame if any state that could go in it is not planar (one frame rather than a 2-D and a 3-D one)
    three_d = not first.planar or any(q is not None and not q.planar for q in grid[1:])
    cap = MAX_ENTRIES_3D if three_d else MAX_ENTRIES_2D
    spans = [_Span(c) for c in first.pos_cm]
    t_span = _Span(first.time_boot_ms)
    chosen = [first]
    used = [0]
    for k in range(1, len(states)):
        if len(chosen) >= cap:
            break
        s = grid[k]
        if s is None:
            continue
        if not t_span.admits(s.time_boot_ms) or not all(sp.admits(c) for sp, c in zip(spans, s.pos_cm, strict=True)):
            continue
        t_span.add(s.time_boot_ms)
        for sp, c in zip(spans, s.pos_cm, strict=True):
            sp.add(c)
        chosen.append(s)
        used.append(k)
    origin = [sp.middle for sp in spans]
    t_ref = t_span.middle
    if not three_d:
        origin[2] = 0
    blob = bytearray()
    for s in chosen:
        p = [c - o for c, o in zip(s.pos_cm, origin, strict=True)]
        dt = s.time_boot_ms - t_ref
        if three_d:
            blob += _E3.pack(s.source_system, dt, *p, *s.vel_cm_s, *s.acc_cm_s2)
        else:
            blob += _E2.pack(s.source_system, dt, p[0], p[1], s.vel_cm_s[0], s.vel_cm_s[1], s.acc_cm_s2[0], s.acc_cm_s2[1])
    entries = list(bytes(blob).ljust(_ENTRIES_FIELD_BYTES, b"\0"))
    msg = mavlink.MAVLink_uavf_state_pack_message(t_ref, origin[0], origin[1], origin[2], len(chosen),
                                                   _FLAG_3D if three_d else 0, entries)
    return msg, used


def is_pack(msg: Any) -> bool:
    """True for a ``UAVF_STATE_PACK``."""
    return bool(msg.get_msgId() == _PACK)


def unpack(msg: Any) -> list[Any]:
    """The ``UAVF_STATE_ENU`` messages a ``UAVF_STATE_PACK`` carries, each with the pack frame's header.

    A frame with unknown flag bits, or a count its entries field cannot hold, yields nothing
    (it was signed and CRC-valid, but there is nothing usable in it).
    """
    flags, count = int(msg.flags), int(msg.count)
    if flags & ~_FLAG_3D:
        return []
    three_d = bool(flags & _FLAG_3D)
    ent = _E3 if three_d else _E2
    if count * ent.size > _ENTRIES_FIELD_BYTES:
        return []
    raw = bytes(msg.entries)
    t_ref, ox, oy, oz = int(msg.time_boot_ms), int(msg.origin_x_cm), int(msg.origin_y_cm), int(msg.origin_z_cm)
    h = msg.get_header()
    out = []
    for k in range(count):
        f = ent.unpack_from(raw, k * ent.size)
        if three_d:
            src, dt, x, y, z, vx, vy, vz, ax, ay, az = f
        else:
            src, dt, x, y, vx, vy, ax, ay = f
            z, vz, az = 0, 0, 0
        t_ms = t_ref + dt
        if not 0 <= t_ms <= 0xFFFFFFFF:
            continue
        q = QUANTUM_M
        m = mavlink.MAVLink_uavf_state_enu_message(
            t_ms, src, (ox + x) * q, (oy + y) * q, (oz + z) * q if three_d else 0.0,
            vx * q, vy * q, vz * q, ax * q, ay * q, az * q)
        # whose frame it came in: the relay's system, component and sequence number
        m._header = mavlink.MAVLink_header(_STATE, h.incompat_flags, h.compat_flags, h.mlen, h.seq, h.srcSystem,
                                           h.srcComponent)
        out.append(m)
    return out
