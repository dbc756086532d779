"""Neighbour-state relay rates set by need: which relayed states the ground sends to which UAV (pure, no I/O).

Every UAV sends its ``UAVF_STATE_ENU`` to the ground once per control period
(10 Hz).  Relaying every one of them to every other UAV costs each link
N - 1 states per period, which does not fit 32 UAVs in half of 11,520 B/s.
The receivers do not need them all: a UAV's safe-mode reference depends on
few others, and its separation and avoidance logic needs accurate states only
of UAVs that are, or may soon be, close.  :class:`RelayPolicy` decides, per
receiving UAV ``dst`` and relayed UAV ``src``, each time a state of ``src``
arrives at the ground (:meth:`RelayPolicy.due`):

1. **formation neighbours** -- every state (10 Hz): the UAVs whose states
   ``dst``'s safe-mode reference uses (the nonzero blocks of the closed-loop
   transition, :attr:`onboard.control.lqr.SafeModeGains.phi`, and their
   closure), and the UAVs whose formation slots are within ``slot_factor``
   times the formation's closest slot distance of ``dst``'s (its immediate
   neighbours in the shape);
2. **conflict partners** -- every state: a UAV of another danger-mode group
   whose constant-velocity closest approach to ``dst`` within
   ``conflict_horizon_s`` is below ``conflict_distance_m`` (defaults: the
   collision test's 20 s and 60 m plus 5 s and 50 %, so the pair is at full
   rate before either UAV's own collision test can fire), and any UAV whose
   closest approach within ``near_horizon_s`` is below ``near_distance_m``
   (default twice the safety filter's separation + margin + barrier cap: the
   pairs whose separation barrier may become active);
3. **the rest** -- every ``low_period_s`` (0.5 s: 2 Hz), and earlier
   whenever the receiver's extrapolation of the last state relayed to it is off
   by more than ``dr_position_m`` or ``dr_velocity_m_s`` (dead reckoning as in
   distributed simulation's DIS: the ground runs the receiver's own predictor,
   the double integrator under the commanded acceleration capped at
   ``prediction_cap_s`` = :data:`onboard.core.autonomy.NEIGHBOUR_STALE_S`, on
   the quantised values the receiver holds, :func:`onboard.link.statepack.quantise_state`).

So at every state of a low-rate ``src`` the ground holds, the receiver's
prediction of it is within ``dr_position_m`` / ``dr_velocity_m_s`` (else that
state is relayed); between those instants and while a state is on its way the
error can grow further (measured: ``bench/bench_relay.py``, docs/groundlink.md).
The age of a relayed state stays below ``low_period_s`` + one period + the link
delay, well inside the receivers' 1 s stale and 2 s lost limits.

``mode="full"`` relays every state to every UAV (the design before, kept for
comparisons).

Clocks: each UAV stamps its states with its own mission time, counted from
the moment *it* received MISSION_START; the ground relays a state stamped on
the receiver's mission clock instead (:meth:`RelayPolicy.time_for`), so that a
difference in the start command's latency (10 ms, one service tick, at 32 UAVs
in fast time: 25 cm at 25 m/s) does not become an extrapolation error.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from onboard.link.statepack import quantise_state
from onboard.settings import SettingError

__all__ = ["RelaySettings", "RelayCounters", "RelayPolicy", "RELAY_MODES", "MAX_CLOCK_SHIFT_MS", "formation_neighbours"]

#: The largest clock difference :meth:`RelayPolicy.time_for` corrects, ms: a start command's latency
#: difference (a frame on the wire, a service tick) is tens of ms; anything larger is not a skew.
MAX_CLOCK_SHIFT_MS = 100
#: ``RelaySettings.mode`` values.
RELAY_MODES = ("need", "full")
#: (t_s, position m, velocity m/s, acceleration m/s²), each vector of 3
_State = tuple[float, tuple[float, ...], tuple[float, ...], tuple[float, ...]]


@dataclass(frozen=True)
class RelaySettings:
    """How the ground relays neighbour states (validated).

    Attributes
    ----------
    mode:
        ``need`` (rates by need, see the module docstring) or ``full`` (every state to every UAV).
    low_period_s:
        Period of the states of a UAV that is neither a formation neighbour nor a conflict partner, s.
    period_slack_s:
        A low-rate state is due when ``low_period_s - period_slack_s`` has passed since the last one
        (ground clock; half a control period absorbs the jitter of the arrivals), s.
    dr_position_m, dr_velocity_m_s:
        A low-rate state is due at once when the receiver's prediction of it is off by more than this
        (m, m/s, Euclidean).
    prediction_cap_s:
        The receivers extrapolate a state at most this far (``NEIGHBOUR_STALE_S`` on board), s.
    near_distance_m, near_horizon_s:
        Any pair whose constant-velocity closest approach within ``near_horizon_s`` is below
        ``near_distance_m`` is at full rate (None: from the mission, see :meth:`RelayPolicy.for_mission`).
    conflict_distance_m, conflict_horizon_s:
        The same test for UAVs of different danger-mode groups (None: from the mission).
    slot_factor:
        Formation slots within this multiple of the closest slot distance are neighbours.
    align_clocks:
        Relay each state's time on the receiver's mission clock (:meth:`RelayPolicy.time_for`);
        False: as the source stamped it.  Off by default: with real processes (``uavf run paper_square
        --speedup 4``, idle machine) the arrival-based offset estimate put the formation out (formed at
        61.1 s against 32.9 s without it, RMS 0.419 against 0.177 m); it helps only the fast-time start skew
        of large fleets (bench/bench_relay.py at N = 32).
    """

    mode: str = "need"
    low_period_s: float = 0.5
    period_slack_s: float = 0.05
    dr_position_m: float = 0.25
    dr_velocity_m_s: float = 0.25
    prediction_cap_s: float = 1.0
    near_distance_m: float | None = None
    near_horizon_s: float = 8.0
    conflict_distance_m: float | None = None
    conflict_horizon_s: float | None = None
    slot_factor: float = 1.5
    align_clocks: bool = False

    def __post_init__(self) -> None:
        if self.mode not in RELAY_MODES:
            raise SettingError("mode", f"must be one of {RELAY_MODES}, got {self.mode!r}")
        for name in ("low_period_s", "dr_position_m", "dr_velocity_m_s", "prediction_cap_s", "near_horizon_s",
                     "slot_factor", "near_distance_m", "conflict_distance_m", "conflict_horizon_s", "period_slack_s"):
            v = getattr(self, name)
            if v is None and name in ("near_distance_m", "conflict_distance_m", "conflict_horizon_s"):
                continue
            ok = not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)
            if not ok or v < 0 or (v == 0 and name != "period_slack_s"):
                raise SettingError(name, f"must be a finite number > 0, got {v!r}")
        if not isinstance(self.align_clocks, bool):
            raise SettingError("align_clocks", f"must be true or false, got {self.align_clocks!r}")
        if self.period_slack_s >= self.low_period_s:
            raise SettingError("period_slack_s", f"must be below low_period_s ({self.low_period_s}), got {self.period_slack_s}")


@dataclass
class RelayCounters:
    """States relayed, by the reason they were due, and withheld (one count per receiving UAV)."""

    by_reason: dict[str, int] = field(default_factory=lambda: {r: 0 for r in (
        "full", "formation", "unknown", "conflict", "near", "period", "deviation", "unquantisable")})
    withheld: int = 0

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"relayed": dict(self.by_reason), "withheld": self.withheld}


def formation_neighbours(phi: Any, dim: int, slots_m: Any, slot_factor: float) -> list[frozenset[int]]:
    """Per fleet index, the indices of its formation neighbours (see the module docstring).

    Parameters
    ----------
    phi:
        ``(N 2dim, N 2dim)`` closed-loop transition (None: no formation, no coupling).
    dim:
        Spatial dimension.
    slots_m:
        ``(N, dim)`` formation slot positions.
    slot_factor:
        Slots within this multiple of the closest slot distance are neighbours.
    """
    slots = np.asarray(slots_m, dtype=float)
    n = slots.shape[0]
    reach = np.zeros((n, n), dtype=bool)
    if phi is not None:
        s = 2 * dim
        blocks = np.abs(np.asarray(phi, dtype=float)).reshape(n, s, n, s).max(axis=(1, 3))
        step = blocks > 1e-12 * max(1.0, float(blocks.max()))
        reach = step.copy()
        while True:  # transitive closure: what a reference propagated over any horizon depends on
            nxt = reach | ((reach.astype(np.int64) @ step.astype(np.int64)) > 0)
            if (nxt == reach).all():
                break
            reach = nxt
    dist = np.linalg.norm(slots[:, None, :] - slots[None, :, :], axis=2)
    off = dist[~np.eye(n, dtype=bool)]
    closest = float(off.min()) if off.size else 0.0
    adjacent = dist <= slot_factor * closest + 1e-9
    both = reach | adjacent
    return [frozenset(int(j) for j in np.flatnonzero(both[i]) if j != i) for i in range(n)]


class RelayPolicy:
    """Decides which relayed states are due on which link (see the module docstring).

    Parameters
    ----------
    ids:
        System ids of the fleet, in fleet order.
    settings:
        Rates and thresholds; its None distances/horizons must be resolved (:meth:`for_mission`).
    neighbours:
        Per system id, the system ids of its formation neighbours.
    groups:
        Per system id, its danger-mode group.
    """

    def __init__(self, ids: Sequence[int], settings: RelaySettings, neighbours: Mapping[int, frozenset[int]],
                 groups: Mapping[int, int]) -> None:
        if settings.near_distance_m is None or settings.conflict_distance_m is None or settings.conflict_horizon_s is None:
            raise SettingError("near_distance_m", "RelayPolicy needs resolved distances (RelayPolicy.for_mission)")
        self.settings = settings
        self.ids = tuple(ids)
        self.neighbours = {int(k): frozenset(v) for k, v in neighbours.items()}
        self.groups = dict(groups)
        self._near = (float(settings.near_distance_m), settings.near_horizon_s)
        self._conflict = (float(settings.conflict_distance_m), float(settings.conflict_horizon_s))
        #: latest exact state of each UAV at the ground: (t_s, p, v, a)
        self._latest: dict[int, _State] = {}
        #: each UAV's mission clock against the ground's (:meth:`time_for`)
        self._clocks: dict[int, _ClockOffset] = {}
        #: per (dst, src): the quantised state last relayed and the ground time it was relayed
        self._sent: dict[tuple[int, int], tuple[_State, float]] = {}
        #: the last message quantised and its grid state as held (None: not quantisable); one state is
        #: judged for every other UAV in turn, so this saves N - 2 quantisations of each
        self._q_msg: Any = None
        self._q_held: _State | None = None
        self.counters = RelayCounters()
        #: the safe-mode gains the neighbour sets were computed from (:meth:`for_mission`; None: none)
        self.gains: Any | None = None

    @classmethod
    def for_mission(cls, mission: Any, gains: Any | None, settings: RelaySettings | None = None) -> RelayPolicy:
        """The policy of ``mission`` (a :class:`onboard.mission.schema.Scenario`) flown with ``gains``.

        ``gains``: its :class:`onboard.control.lqr.SafeModeGains` (their closed-loop transition ``phi``
        says whose states a reference uses), or None (no formation).  The policy remembers them
        (:attr:`gains`): when the ground flies other gains, :meth:`retarget` builds the new policy.

        Unset distances come from the mission: ``near_distance_m`` = 2 (safety separation + margin +
        barrier cap), ``conflict_distance_m`` = 1.5 danger ``collision_distance_m``,
        ``conflict_horizon_s`` = danger ``collision_horizon_s`` + 5 s.
        """
        from dataclasses import replace

        st = settings or RelaySettings()
        sf, dz = mission.safety, mission.danger
        st = replace(
            st,
            near_distance_m=st.near_distance_m if st.near_distance_m is not None
            else 2.0 * (sf.separation_min_m + sf.margin_m + sf.barrier_cap_m),
            conflict_distance_m=st.conflict_distance_m if st.conflict_distance_m is not None
            else 1.5 * dz.collision_distance_m,
            conflict_horizon_s=st.conflict_horizon_s if st.conflict_horizon_s is not None
            else dz.collision_horizon_s + 5.0,
        )
        ids = [int(v.id) for v in mission.vehicles]
        n, dim = len(ids), mission.dimension
        if mission.in_formation:
            slots = mission.formation_model().positions_enu_m(np.zeros(dim))
            nb = formation_neighbours(None if gains is None else gains.phi, dim, slots, st.slot_factor)
            groups = {u: 0 for u in ids}
        else:
            nb = [frozenset() for _ in range(n)]
            groups = {u: k for k, u in enumerate(ids)}
        policy = cls(ids, st, {ids[i]: frozenset(ids[j] for j in nb[i]) for i in range(n)}, groups)
        policy.gains = gains
        return policy

    def retarget(self, mission: Any, gains: Any | None) -> RelayPolicy:
        """The policy for another formation of the same fleet (new gains): same settings and counters.

        What each UAV holds is forgotten, so every pair's next state is relayed (as at the start).
        """
        policy = RelayPolicy.for_mission(mission, gains, self.settings)
        policy.counters = self.counters
        policy._latest = dict(self._latest)
        policy._clocks = self._clocks
        return policy

    # ------------------------------------------------------------------ inputs
    def observe(self, msg: Any, t_s: float | None = None) -> None:
        """A ``UAVF_STATE_ENU`` of its own source arrived at the ground at ground time ``t_s``.

        The pair tests use the latest state of each UAV; ``t_s`` feeds the estimate of its mission
        clock (:meth:`time_for`).
        """
        src = int(msg.source_system)
        self._latest[src] = _exact(msg)
        if msg.time_boot_ms <= 0:
            self._clocks.pop(src, None)  # not started (again): its next mission clock is another one
        elif t_s is not None:
            self._clocks.setdefault(src, _ClockOffset()).add(t_s - msg.time_boot_ms / 1000.0)

    def time_for(self, dst: int, src: int, time_boot_ms: int) -> int:
        """``src``'s state time ``time_boot_ms`` on ``dst``'s mission clock, ms.

        Each UAV counts mission time from the moment *it* received MISSION_START (plus the delay), so
        two UAVs' clocks differ by the difference of the command's latency on their links (a frame
        already on the wire, the drivers' 10 ms service ticks: 10 ms at 32 UAVs in fast time), and a
        receiver extrapolating a neighbour's state by its own clock is off by that difference times the
        speed (25 cm at 25 m/s).  The ground sees each UAV's clock offset from the arrival of its own
        states, ``ground time - mission time``; the smallest seen is the offset plus the least link
        delay, the same on every link (the same 62-byte frames at the same rate), and a delay on one
        link (a burst, a backlog) cannot raise it.  The difference of two UAVs' offsets is their clock
        difference.  Unchanged: states of time 0 (before the start), pairs whose offsets are not known
        yet, agree within half a millisecond, or differ by more than :data:`MAX_CLOCK_SHIFT_MS`.
        """
        if time_boot_ms <= 0 or not self.settings.align_clocks:
            return time_boot_ms
        a, b = self._clocks.get(src), self._clocks.get(dst)
        if a is None or b is None or a.offset_s is None or b.offset_s is None:
            return time_boot_ms
        shift_ms = int(round((a.offset_s - b.offset_s) * 1000.0))
        if not shift_ms or abs(shift_ms) > MAX_CLOCK_SHIFT_MS:
            return time_boot_ms  # aligned, or more apart than a start's latency can make them: left alone
        return max(1, time_boot_ms + shift_ms)

    def due(self, dst: int, src: int, msg: Any, t_s: float) -> bool:
        """Should ``msg`` (``src``'s new state, arrived at ground time ``t_s``) be relayed to ``dst``?

        When it is, the policy records it as what ``dst`` now holds of ``src``.
        """
        reason = self._reason(dst, src, msg, t_s)
        c = self.counters
        if reason is None:
            c.withheld += 1
            return False
        c.by_reason[reason] += 1
        if reason != "unquantisable":
            held = self._held(msg)
            if held is None:  # relayed for a reason that does not look at the values (a formation neighbour)
                raise ValueError(f"cannot quantise the state of UAV {src}: {_exact(msg)}")
            self._sent[(dst, src)] = (held, t_s)
        return True

    def _held(self, msg: Any) -> _State | None:
        """``msg`` as a receiver holds it (its grid values in SI units), None if it cannot be quantised."""
        if msg is not self._q_msg:
            try:
                q = quantise_state(msg)
            except ValueError:
                held = None
            else:
                v = q.values_m()
                held = (q.time_boot_ms / 1000.0, v[0:3], v[3:6], v[6:9])
            self._q_msg, self._q_held = msg, held
        return self._q_held

    # ------------------------------------------------------------------ the decision
    def _reason(self, dst: int, src: int, msg: Any, t_s: float) -> str | None:
        st = self.settings
        if st.mode == "full":
            return "full"
        if src in self.neighbours.get(dst, ()):
            return "formation"
        a, b = self._latest.get(dst), self._latest.get(src)
        if a is None or b is None:
            return "unknown"  # no state of the receiver yet: nothing to judge by
        d_near, h_near = self._near
        if _closest_m(a, b, h_near) < d_near:
            return "near"
        d_c, h_c = self._conflict
        if self.groups.get(dst) != self.groups.get(src) and _closest_m(a, b, h_c) < d_c:
            return "conflict"
        sent = self._sent.get((dst, src))
        if self._held(msg) is None:
            return "unquantisable"
        if sent is None or t_s - sent[1] >= st.low_period_s - st.period_slack_s:
            return "period"
        dp, dv = _prediction_error(sent[0], b, st.prediction_cap_s)
        if dp > st.dr_position_m or dv > st.dr_velocity_m_s:
            return "deviation"
        return None

    def prediction_error(self, dst: int, src: int) -> tuple[float, float] | None:
        """(position m, velocity m/s) error of ``dst``'s prediction of ``src`` at ``src``'s latest state (None: none)."""
        sent, b = self._sent.get((dst, src)), self._latest.get(src)
        if sent is None or b is None:
            return None
        return _prediction_error(sent[0], b, self.settings.prediction_cap_s)


class _ClockOffset:
    """The least ``ground time - mission time`` seen (s): the offset plus the least link delay.

    Never raised: a delay on the link (a latency burst, a backlog) only makes arrivals later, so it
    cannot move the estimate; a UAV that restarts (a state of mission time 0 after flying ones) is
    estimated afresh (:meth:`RelayPolicy.observe`).
    """

    def __init__(self) -> None:
        self.offset_s: float | None = None

    def add(self, offset_s: float) -> None:
        if self.offset_s is None or offset_s < self.offset_s:
            self.offset_s = offset_s


def _exact(msg: Any) -> _State:
    return (msg.time_boot_ms / 1000.0, (float(msg.x_m), float(msg.y_m), float(msg.z_m)),
            (float(msg.vx_m_s), float(msg.vy_m_s), float(msg.vz_m_s)),
            (float(msg.ax_m_s2), float(msg.ay_m_s2), float(msg.az_m_s2)))


def _prediction_error(held: _State, truth: _State, cap_s: float) -> tuple[float, float]:
    """How far the receiver's prediction of ``held`` to ``truth``'s time is from ``truth`` (m, m/s)."""
    t0, p, v, a = held
    tau = max(0.0, min(truth[0] - t0, cap_s))
    # written out per axis (the relay judges every pair at 10 Hz): the same operations in the same order
    tp, tv = truth[1], truth[2]
    ep = math.sqrt((p[0] + v[0] * tau + 0.5 * a[0] * tau * tau - tp[0]) ** 2
                   + (p[1] + v[1] * tau + 0.5 * a[1] * tau * tau - tp[1]) ** 2
                   + (p[2] + v[2] * tau + 0.5 * a[2] * tau * tau - tp[2]) ** 2)
    ev = math.sqrt((v[0] + a[0] * tau - tv[0]) ** 2 + (v[1] + a[1] * tau - tv[1]) ** 2 + (v[2] + a[2] * tau - tv[2]) ** 2)
    return ep, ev


def _closest_m(a: _State, b: _State, horizon_s: float) -> float:
    """Constant-velocity closest approach of two states within ``horizon_s`` (b brought to a's time first), m."""
    dt = a[0] - b[0]
    (ax, ay, az), (avx, avy, avz) = a[1], a[2]
    (bx, by, bz), (bvx, bvy, bvz) = b[1], b[2]
    # written out per axis (the relay judges every pair at 10 Hz): the same operations in the same order
    d0, d1, d2 = bx + bvx * dt - ax, by + bvy * dt - ay, bz + bvz * dt - az
    w0, w1, w2 = bvx - avx, bvy - avy, bvz - avz
    vv = w0 * w0 + w1 * w1 + w2 * w2
    t = 0.0 if vv < 1e-12 else max(0.0, min(horizon_s, -(d0 * w0 + d1 * w1 + d2 * w2) / vv))
    return math.sqrt((d0 + w0 * t) ** 2 + (d1 + w1 * t) ** 2 + (d2 + w2 * t) ** 2)
