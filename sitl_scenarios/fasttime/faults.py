"""Fault injection in fast time: the real cores, the link model, model vehicles, and scheduled faults.

:func:`fly_with_faults` drives the same :class:`~onboard.core.node.OnboardNode` s and
:class:`~groundstation.core.GroundCore` as :func:`sitl_scenarios.fasttime.simulator.simulate`
over the same :class:`~sitl_scenarios.fasttime.link.ModelLink` s, but with its own simple loop
(one 10 ms tick: due control cycles, link service, ground tick, vehicles advanced by the tick) so
that a fault can replace a core, silence a link or freeze a loop at any tick.  It is a test harness,
not the product's simulator: it does not skip idle service ticks and it re-phases every node's
cycle on its own start, as ``uavf onboard`` does.

Fault kinds (:class:`Fault`; ``t_s`` is simulated time since the ground's begin, s):

``onboard_restart``
    The onboard process of ``uavs`` dies at ``t_s`` and a fresh one (new core, new codec,
    nothing remembered) starts ``duration_s`` later on the same vehicle and link.
``ground_restart``
    The ground core dies at ``t_s``; a fresh one starts ``duration_s`` later.
``outage``
    Nothing crosses the links of ``uavs`` (all if empty), either way, for ``duration_s``.
``latency``
    Bytes reaching either end of those links are held ``value`` s longer, for ``duration_s``.
``drop_command``
    COMMAND_LONG frames the ground writes to ``uavs`` are lost for ``duration_s``.
``clock_jump``
    The Unix (signing) clock of ``uavs`` (0 in ``uavs``: the ground's) steps by ``value`` s.
``stall``
    The onboard loop of ``uavs`` neither cycles nor services its link for ``duration_s``.
``autopilot_loss``
    The autopilot of ``uavs`` stops answering for ``duration_s``: its telemetry freezes and
    it receives no setpoint.

Model autopilot (:class:`_Autopilot`): with no setpoint for :data:`OFFBOARD_LOSS_S` it leaves
the stream for its hold (zero acceleration), as PX4's offboard-loss failsafe does after
``COM_OF_LOSS_T`` (default 1 s).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from groundstation.core import GroundCore, GroundCoreSettings
from onboard.autopilot.errors import CommandRefusedError
from onboard.core.autonomy import AutonomyCore
from onboard.core.node import OnboardNode
from onboard.core.sensor import SimulatedSensor
from onboard.geometry.planar import distance_point_polygon
from onboard.link.codec import MavCodec
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.keys import SigningKey
from onboard.mission.schema import Scenario
from onboard.ports import ManualClock, VehicleState
from sitl_scenarios.fasttime.link import ModelLink
from sitl_scenarios.fasttime.simulator import SIM_EPOCH_UNIX_S, _scenario_link, _seeded, _start_delay, _vehicles
from sitl_scenarios.serial_link import LinkSettings

__all__ = ["Fault", "FaultRun", "fly_with_faults", "FAULT_KINDS", "OFFBOARD_LOSS_S"]

FAULT_KINDS = ("onboard_restart", "ground_restart", "outage", "latency", "drop_command", "clock_jump", "stall",
               "autopilot_loss")
#: The model autopilot holds after this long without a setpoint, s.
OFFBOARD_LOSS_S = 1.0
_TICK_S = 0.01
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Fault:
    """One scheduled fault (see the module docstring)."""

    kind: str
    t_s: float
    duration_s: float = 0.0
    uavs: tuple[int, ...] = ()
    value: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"fault kind must be one of {FAULT_KINDS}, got {self.kind!r}")

    def active(self, t_s: float) -> bool:
        return self.t_s <= t_s < self.t_s + self.duration_s

    def hits(self, uid: int) -> bool:
        return not self.uavs or uid in self.uavs


@dataclass
class FaultRun:
    """What a faulted flight did (times: simulated seconds since the ground's begin)."""

    t_s: FloatArray
    #: ``(K, N, dim)`` positions sampled every control period
    position_m: FloatArray
    ids: list[int]
    #: mission start (ground), s
    t_start_s: float | None
    #: every onboard event of every core incarnation: (uav id, time s, text); core times converted to sim time
    onboard_events: list[tuple[int, float, str]] = field(default_factory=list)
    ground_events: list[dict[str, Any]] = field(default_factory=list)
    #: per UAV: the times its current core started flying (first acceleration commanded), per incarnation
    flying_since_s: dict[int, list[float]] = field(default_factory=dict)
    #: per UAV: whether the last core incarnation is flying at the end
    flying_at_end: dict[int, bool] = field(default_factory=dict)
    #: per UAV: whether its autopilot runs the acceleration stream at the end (False: in its hold)
    streaming_at_end: dict[int, bool] = field(default_factory=dict)
    status: dict[str, Any] = field(default_factory=dict)
    #: per UAV: the last core's metrics (counters)
    core_metrics: dict[int, dict[str, Any]] = field(default_factory=dict)
    formation_error_m: FloatArray = field(default_factory=lambda: np.zeros(0))
    #: per UAV: (time s, position) of every state another UAV held for it (sampled each period)
    neighbour_errors_m: dict[int, float] = field(default_factory=dict)

    def min_separation_m(self, t_from_s: float = 0.0) -> float:
        """Smallest distance between two UAVs from ``t_from_s`` on, m."""
        p = self.position_m[self.t_s >= t_from_s]
        n = p.shape[1]
        best = math.inf
        for i in range(n):
            for j in range(i + 1, n):
                best = min(best, float(np.linalg.norm(p[:, i] - p[:, j], axis=1).min()))
        return best

    def obstacle_distance_m(self, scenario: Scenario) -> float:
        """Smallest distance of any UAV to any raw obstacle polygon (0 inside), m (inf: none)."""
        pts = self.position_m[:, :, :2].reshape(-1, 2)
        best = math.inf
        for poly in scenario.obstacle_polygons():
            bb = poly.bbox_m
            dx = np.maximum(np.maximum(bb[0] - pts[:, 0], pts[:, 0] - bb[2]), 0.0)
            dy = np.maximum(np.maximum(bb[1] - pts[:, 1], pts[:, 1] - bb[3]), 0.0)
            near = np.flatnonzero(np.hypot(dx, dy) < 50.0)
            for k in near:
                best = min(best, float(distance_point_polygon(pts[k], poly)))
        return best

    def first_event_s(self, uav: int | None, text: str, after_s: float = 0.0) -> float | None:
        """Time of the first onboard event of ``uav`` (None: any) containing ``text`` at or after ``after_s``."""
        ts = [t for u, t, e in self.onboard_events if (uav is None or u == uav) and text in e and t >= after_s]
        return min(ts) if ts else None

    def first_ground_event_s(self, kind: str, uav: int | None = None, after_s: float = 0.0) -> float | None:
        ts = [e["t_s"] for e in self.ground_events
              if e["kind"] == kind and (uav is None or e["uav"] == uav) and e["t_s"] >= after_s]
        return min(ts) if ts else None

    def settled_s(self, after_s: float, threshold_m: float) -> float | None:
        """First sample time at or after ``after_s`` from which the formation error stays below ``threshold_m``."""
        idx = np.flatnonzero(self.t_s >= after_s)
        if idx.size == 0:
            return None
        err = self.formation_error_m[idx]
        bad = np.flatnonzero(err >= threshold_m)
        if bad.size == 0:
            return float(self.t_s[idx[0]])
        k = bad[-1] + 1
        return float(self.t_s[idx[k]]) if k < idx.size else None


class _Autopilot:
    """A model vehicle behind the Vehicle port, with an offboard-loss failsafe and a fault switch (dead)."""

    def __init__(self, inner: Any, clock: ManualClock) -> None:
        self.inner = inner
        self._clock = clock
        self.dead = False
        self._frozen: VehicleState | None = None
        self._last_setpoint_s = -math.inf

    @property
    def streaming(self) -> bool:
        return bool(self.inner.streaming)

    def state(self) -> VehicleState:
        if self.dead:
            if self._frozen is None:
                self._frozen = self.inner.state()
            return self._frozen
        self._frozen = None
        s: VehicleState = self.inner.state()
        return s

    def start_offboard(self, hold_altitude_m: float | None = None, timeout_s: float = 5.0) -> None:
        if not self.dead:
            self.inner.start_offboard()

    def send_acceleration(self, accel_enu_m_s2: Any, t_s: float) -> Any:
        if self.dead:
            return np.asarray(accel_enu_m_s2, dtype=float)
        self._last_setpoint_s = self._clock.t_s
        return self.inner.send_acceleration(accel_enu_m_s2, t_s)

    def hold(self, timeout_s: float = 5.0) -> None:
        if not self.dead:
            self.inner.hold()
            self._last_setpoint_s = -math.inf

    def return_to_launch(self, timeout_s: float = 5.0) -> None:
        if self.dead:  # a dead autopilot answers nothing
            raise CommandRefusedError("no COMMAND_ACK for MAV_CMD_NAV_RETURN_TO_LAUNCH", 20, None)
        self.inner.return_to_launch()
        self._last_setpoint_s = -math.inf

    def land(self, timeout_s: float = 5.0) -> None:
        if self.dead:
            raise CommandRefusedError("no COMMAND_ACK for MAV_CMD_NAV_LAND", 21, None)
        self.inner.land()
        self._last_setpoint_s = -math.inf

    def close(self) -> None:
        self.inner.close()

    def advance(self, dt_s: float) -> None:
        if self.inner.flying and self._last_setpoint_s > -math.inf and self._clock.t_s - self._last_setpoint_s > OFFBOARD_LOSS_S:
            self.inner.hold()  # the autopilot's own failsafe: no setpoints
            self._last_setpoint_s = -math.inf
        self.inner.advance(dt_s)


class _FaultEnd:
    """One end of a ModelLink with outages, latency bursts and dropped commands (per the fault list)."""

    def __init__(self, inner: Any, uid: int, faults: Sequence[Fault], clock: ManualClock, ground_side: bool) -> None:
        self.inner, self.uid, self._clock, self._ground = inner, uid, clock, ground_side
        self._outages = [f for f in faults if f.kind == "outage" and f.hits(uid)]
        self._latency = [f for f in faults if f.kind == "latency" and f.hits(uid)]
        self._drops = [f for f in faults if f.kind == "drop_command" and f.hits(uid)] if ground_side else []
        self._held: list[tuple[float, bytes]] = []
        self.dropped_commands = 0

    def _out(self, t: float) -> bool:
        return any(f.active(t) for f in self._outages)

    def read(self, max_bytes: int = 4096) -> bytes:
        t = self._clock.t_s
        data: bytes = self.inner.read(1 << 20)
        if data and self._out(t):
            data = b""
        extra = max((f.value for f in self._latency if f.active(t)), default=0.0)
        if data and (extra > 0 or self._held):
            self._held.append((t + extra, data))
            data = b""
        if self._held:
            due = [d for tt, d in self._held if tt <= t]
            self._held = [(tt, d) for tt, d in self._held if tt > t]
            data = b"".join(due)
        return data

    def write(self, data: bytes) -> int:
        t = self._clock.t_s
        if self._out(t):
            return len(data)
        if self._drops and len(data) > 9 and data[0] == 0xFD and any(f.active(t) for f in self._drops):
            if int.from_bytes(data[7:10], "little") == mavlink.MAVLINK_MSG_ID_COMMAND_LONG:
                self.dropped_commands += 1
                return len(data)
        return int(self.inner.write(data))

    def close(self) -> None:
        self.inner.close()


def fly_with_faults(
    scenario: Scenario, faults: Sequence[Fault] = (), *, duration_s: float | None = None,
    link: LinkSettings | None = None, seed: int = 0, ground_settings: GroundCoreSettings | None = None,
) -> FaultRun:
    """Fly ``scenario`` for ``duration_s`` (default: its duration plus 3 s of start-up) with ``faults``."""
    dt = scenario.controller.dt_s
    total = duration_s if duration_s is not None else scenario.duration_s + 3.0
    clock = ManualClock(0.0)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5EED]))
    key = SigningKey(rng.bytes(32), "<faults>")
    ids = [v.id for v in scenario.vehicles]
    n, dim = len(ids), scenario.dimension
    jumps = [f for f in faults if f.kind == "clock_jump"]

    def offset(uid: int) -> float:
        return sum(f.value for f in jumps if f.hits(uid) and clock.t_s >= f.t_s)

    def signing(uid: int) -> Any:
        return lambda: SIM_EPOCH_UNIX_S + clock.t_s + offset(uid)

    base = link if link is not None else _scenario_link(scenario)
    links = [ModelLink(_seeded(base, seed, uid), clock.now_s) for uid in ids]
    gends = [_FaultEnd(lk.ground, uid, faults, clock, True) for lk, uid in zip(links, ids, strict=True)]
    aends = [_FaultEnd(lk.air, uid, faults, clock, False) for lk, uid in zip(links, ids, strict=True)]
    gset = ground_settings or GroundCoreSettings(start_delay_s=_start_delay(dt))

    def new_ground() -> GroundCore:
        return GroundCore(scenario, key, ids, gset, signing_clock=signing(0))

    vehicles = [_Autopilot(v, clock) for v in _vehicles(scenario, clock, "double-integrator")]
    sensors = [SimulatedSensor.popups_of(scenario) for _ in ids]

    def new_node(i: int) -> OnboardNode:
        core = AutonomyCore(scenario, ids[i], MavCodec(ids[i], 191, key, link_id=ids[i], clock=signing(ids[i])),
                            record_trajectory=False)
        return OnboardNode(core, vehicles[i], aends[i], sensors[i])

    ground: GroundCore | None = new_ground()
    nodes: list[OnboardNode | None] = [new_node(i) for i in range(n)]
    retired: list[tuple[int, AutonomyCore]] = []
    deadlines = [0.0] * n
    rephased = [False] * n
    flying_since: dict[int, list[float]] = {u: [] for u in ids}
    flying = [False] * n
    pending = sorted((f for f in faults if f.kind in ("onboard_restart", "ground_restart")), key=lambda f: f.t_s)
    restarts: list[tuple[float, str, int]] = []  # (time, what, index) to bring back
    stalls = [f for f in faults if f.kind == "stall"]
    ap_loss = [f for f in faults if f.kind == "autopilot_loss"]
    samples_t: list[float] = []
    samples_p: list[FloatArray] = []
    nb_err: dict[int, float] = {u: 0.0 for u in ids}
    steps = int(round(total / _TICK_S))
    sub = int(round(dt / _TICK_S))
    assert ground is not None
    ground.begin(0.0)
    for k in range(steps):
        now = clock.t_s
        # ---- faults: deaths and rebirths
        while pending and pending[0].t_s <= now + 1e-9:
            f = pending.pop(0)
            if f.kind == "ground_restart":
                ground = None
                restarts.append((f.t_s + f.duration_s, "ground", -1))
            else:
                for i, uid in enumerate(ids):
                    nd = nodes[i]
                    if f.hits(uid) and nd is not None:
                        retired.append((uid, nd.core))
                        nodes[i] = None
                        restarts.append((f.t_s + f.duration_s, "onboard", i))
        for r in [r for r in restarts if r[0] <= now + 1e-9]:
            restarts.remove(r)
            if r[1] == "ground":
                ground = new_ground()
                ground.begin(now)
            else:
                i = r[2]
                nodes[i] = new_node(i)
                deadlines[i], rephased[i], flying[i] = now, False, False
        for i, uid in enumerate(ids):
            vehicles[i].dead = any(f.active(now) and f.hits(uid) for f in ap_loss)
        # ---- onboard loops
        for i, uid in enumerate(ids):
            nd = nodes[i]
            if nd is None or any(f.active(now) and f.hits(uid) for f in stalls):
                continue
            core = nd.core
            if not rephased[i] and core.t_start_s is not None:
                rephased[i] = True
                if core.t_start_s > now:
                    deadlines[i] = core.t_start_s
            if now >= deadlines[i] - 1e-6:
                cmd = nd.cycle(now)
                if cmd.accel_enu_m_s2 is not None and not flying[i]:
                    flying[i] = True
                    flying_since[uid].append(now)
                elif cmd.accel_enu_m_s2 is None:
                    flying[i] = False
                deadlines[i] += dt
                if now > deadlines[i]:
                    deadlines[i] += (int((now - deadlines[i]) / dt) + 1) * dt
            nd.service(now)
        # ---- ground
        if ground is not None:
            for i, uid in enumerate(ids):
                data = gends[i].read()
                if data:
                    ground.receive(uid, data, now)
            ground.tick(now)
            for i, uid in enumerate(ids):
                for frame in ground.transmit(uid, now):
                    gends[i].write(frame)
        else:
            for e in gends:
                e.read()  # bytes reaching a dead ground are lost
        # ---- vehicles, samples
        if ground is not None and ground.t_start_s is not None and now >= ground.t_start_s:
            for v in vehicles:  # airborne from the mission start, commanded or not (a late start flies on)
                v.inner.flying = True
        for v in vehicles:
            v.advance(_TICK_S)
        clock.advance(_TICK_S)
        if k % sub == sub - 1:
            samples_t.append(clock.t_s)
            pos = np.array([v.inner.dynamics.position_m for v in vehicles])
            samples_p.append(pos)
            _neighbour_errors(nodes, ids, pos, clock.t_s, nb_err)
    t = np.asarray(samples_t)
    p = np.asarray(samples_p).reshape(len(samples_t), n, dim)
    err = (np.array([scenario.formation_model().error_m(q) for q in p]) if scenario.in_formation
           else np.full(len(t), np.nan))
    events: list[tuple[int, float, str]] = []
    for uid, core in retired + [(ids[i], nd.core) for i, nd in enumerate(nodes) if nd is not None]:
        for ev in core.events:
            events.append((uid, float(ev["t_s"]), ev["text"]))  # (the core stamps every event on its clock)
    events.sort(key=lambda x: (x[1], x[0]))
    g = ground
    return FaultRun(
        t_s=t, position_m=p, ids=ids, t_start_s=None if g is None else g.t_start_s, onboard_events=events,
        ground_events=list(getattr(g, "events", [])) if g is not None else [],
        flying_since_s=flying_since, flying_at_end={u: flying[i] for i, u in enumerate(ids)},
        streaming_at_end={u: bool(vehicles[i].streaming) for i, u in enumerate(ids)},
        status=g.status() if g is not None else {},
        core_metrics={ids[i]: _counters(nd.core) for i, nd in enumerate(nodes) if nd is not None},
        formation_error_m=err, neighbour_errors_m=nb_err,
    )


def _counters(core: AutonomyCore) -> dict[str, Any]:
    c = core.counters
    return {"neighbour_states_dropped": getattr(c, "neighbour_states_dropped", 0),
            "lost_neighbour_cycles": getattr(c, "lost_neighbour_cycles", 0),
            "autopilot_stale_cycles": getattr(c, "autopilot_stale_cycles", 0),
            "loop_stalls": getattr(c, "loop_stalls", 0), "stale_neighbour_cycles": c.stale_neighbour_cycles,
            "stream_reengagements": c.stream_reengagements, "safety_interventions": c.safety_interventions,
            "safety_slack_steps": c.safety_slack_steps, "started": core.started, "mode": core.mode_name}


def _neighbour_errors(nodes: Sequence[OnboardNode | None], ids: list[int], pos: FloatArray, now: float,
                      out: dict[int, float]) -> None:
    """Largest distance between a UAV's true position and a fresh (under 1 s old) state another UAV holds for it."""
    for nd in nodes:
        if nd is None or nd.core.t_start_s is None:
            continue
        t = nd.core.mission_time_s(now)
        if t is None:
            continue
        d = nd.core.dim
        for sid, nb in nd.core.neighbours.items():
            age = t - nb.t_s
            if 0.0 <= age < 1.0:
                j = ids.index(sid)
                guess = nb.state[:d] + nb.state[d:] * age
                out[sid] = max(out[sid], float(np.linalg.norm(guess - pos[j])))
