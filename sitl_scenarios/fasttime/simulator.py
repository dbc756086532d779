"""Fast-time simulation of the whole stack: N autonomy cores, the ground core, modelled links and vehicles.

What flies here is what flies in ``uavf onboard``/``uavf gcs``: each UAV is an
:class:`onboard.core.node.OnboardNode` (the autonomy core, its vehicle port,
its simulated sensor, its ground link) and the ground is a
:class:`groundstation.core.GroundCore`.  They exchange the same signed
MAVLink 2 frames, built by the same codec and released by the same byte
scheduler, through an in-memory model of each 115.2 kb/s serial link
(:class:`sitl_scenarios.fasttime.link.ModelLink`: 11,520 B/s, latency, loss,
bit errors and outages from the scenario's ``link`` section, seeded).  Map
delivery, gains, the neighbour relay, pop-up reports and signing all run, on a
simulated clock, deterministically for a given scenario and seed.

Timeline: at ``t = 0`` the ground core publishes map v1 and the gains; the
nodes cycle every ``dt_s`` and service their link every ``service_s`` (the
real driver's 10 ms); the vehicles wait paused at their initial states.  Once
every UAV flies on the current map and gains, the ground sends
MISSION_START with its delay; sample 0 of the result is the first control
cycle at which every UAV has started, and the result's times are seconds
since then.

``ideal_link=True`` is the no-link model of studies: bytes are delivered at
once and unpaced, and before each control cycle every UAV's state of that
instant is relayed to all (so every UAV sees the exact fleet state, as if
there were no link).

Service ticks left out: every ``service_s`` each node services its link and the
ground its links, as the drivers do; where such a call provably does nothing it
is not made.  A node's (or the ground's) service of one link is left out when
no byte is due at its end of the link (:meth:`ModelLink.pending`: none in the
inbox, none in flight due by now) and its scheduler is quiet
(:meth:`onboard.link.scheduler.LinkScheduler.quiet_at`: quiescent, or only holding states back; quiescent: no command, no
telemetry, every pull source idle, both token buckets full -- a full bucket
stays exactly full however long between polls).  Then reading finds nothing and
polling releases nothing and changes nothing a later poll computes, so the
cores see the same bytes at the same times.  The traced ticks
(``trace[uid]["ticks"]``) still list every tick: the parity test's replay
services at all of them and must write the same frames.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from groundstation.core import GroundCore, GroundCoreSettings
from onboard.autopilot.homing import HomingSettings
from onboard.core.autonomy import AutonomyCore
from onboard.core.node import OnboardNode
from onboard.core.sensor import SimulatedSensor
from onboard.danger.modes import ObstacleMap, PlanEvent
from onboard.errors import UavfError
from onboard.link.codec import MavCodec
from onboard.link.keys import SigningKey
from onboard.link.relay import RelaySettings
from onboard.link.scheduler import SchedulerSettings
from onboard.mission.schema import Scenario
from onboard.model.vehicle import DoubleIntegrator
from onboard.ports import ManualClock
from sitl_scenarios.fasttime.link import ModelLink
from sitl_scenarios.fasttime.vehicles import ModelVehicle
from sitl_scenarios.serial_link import LinkSettings

__all__ = ["SimResult", "simulate", "VEHICLE_MODELS", "SimulationError", "SIM_EPOCH_UNIX_S"]

#: ``vehicle_model`` names: the MPC's own double integrator, or the built-in fixed-wing
#: dynamics behind the adapter's attitude conversion (:mod:`sitl_scenarios.fasttime.fixedwing`).
VEHICLE_MODELS = ("double-integrator", "fixedwing")
#: Unix time of the simulated clock's zero (signing timestamps), s: 2026-01-01.
SIM_EPOCH_UNIX_S = 1_767_225_600.0
#: How long the ground may take to get every UAV ready before the simulation gives up, s.
STARTUP_LIMIT_S = 60.0

FloatArray = NDArray[np.float64]


class SimulationError(UavfError):
    """The simulated stack did not start (e.g. a map or the gains never got through the link): exit status 1."""

    exit_status = 1


@dataclass
class SimResult:
    """Time histories of a simulated flight (sample k is the state after k periods).

    Attributes
    ----------
    t_s:
        ``(K+1,)`` sample times, s since the mission start.
    position_m, velocity_m_s:
        ``(K+1, N, dim)`` ENU states.
    accel_m_s2:
        ``(K+1, N, dim)`` command applied from sample k to k+1 (last row repeats).
    formation_error_m:
        ``(K+1,)`` shape error (see :meth:`onboard.model.formation.Formation.error_m`).
    mpc_solved:
        ``(K, N)`` True where the MPC's QP was solved.
    fallback_reasons:
        Distinct reasons for fallback commands, with counts.
    wall_time_s:
        Wall-clock time of the loop (not part of the deterministic output).
    link:
        Per UAV: bytes each way, the wire counters, the codec counters (empty for an ideal link).
    startup_s:
        Simulated time from the ground's first map to the mission start, s.
    """

    t_s: FloatArray
    position_m: FloatArray
    velocity_m_s: FloatArray
    accel_m_s2: FloatArray
    formation_error_m: FloatArray
    mpc_solved: NDArray[np.bool_]
    fallback_reasons: dict[str, int] = field(default_factory=dict)
    wall_time_s: float = 0.0
    mpc_solve_s: list[float] = field(default_factory=list)
    danger: NDArray[np.bool_] | None = None
    plan_events: list[PlanEvent] = field(default_factory=list)
    popups_seen: list[tuple[str, float, int]] = field(default_factory=list)
    final_map: ObstacleMap | None = None
    threats: list[tuple[float, int, int]] = field(default_factory=list)
    single_file: list[tuple[float, int]] = field(default_factory=list)
    link: dict[str, Any] = field(default_factory=dict)
    startup_s: float = 0.0
    ground: dict[str, Any] = field(default_factory=dict)
    #: per UAV id: (mission time s, commanded acceleration) of every cycle (``record_commands``)
    commands: dict[int, list[tuple[float, Any]]] = field(default_factory=dict)
    #: per UAV id: the safety filter's and the MPC's last-resort counters (docs/safety.md)
    safety: dict[int, dict[str, Any]] = field(default_factory=dict)


class _RecordingSensor(SimulatedSensor):
    """The mission's pop-ups, recording who saw what when (mission time)."""

    def __init__(self, base: SimulatedSensor, index: int, seen: list[tuple[str, float, int]],
                 t_mission: Callable[[], float]) -> None:
        super().__init__([], base.range_m)
        self._hidden, self._circles = base._hidden, base._circles  # noqa: SLF001 - same object, shared state
        self._index, self._seen, self._t = index, seen, t_mission

    def sense(self, position_m: Any) -> list[Any]:
        out = super().sense(position_m)
        for oid, _ in out:
            if all(s[0] != oid for s in self._seen):  # the first UAV to see it (as the runner reports it)
                self._seen.append((oid, self._t(), self._index))
        return out


class _TracingLink:
    """A :class:`LinkEnd` that records what it reads and writes."""

    def __init__(self, inner: Any, rec: dict[str, Any], clock: ManualClock) -> None:
        self._inner, self._rec, self._clock = inner, rec, clock

    def read(self, max_bytes: int = 4096) -> bytes:
        data: bytes = self._inner.read(max_bytes)
        if data:
            self._rec["rx"].append((self._clock.t_s, data))
        return data

    def write(self, data: bytes) -> int:
        self._rec["tx"].append((self._clock.t_s, bytes(data)))
        return int(self._inner.write(data))

    def close(self) -> None:
        self._inner.close()


class _TracingVehicle:
    """A :class:`ModelVehicle` that records every state it reports."""

    def __init__(self, inner: ModelVehicle, rec: dict[str, Any]) -> None:
        self._inner, self._rec = inner, rec

    def state(self) -> Any:
        s = self._inner.state()
        self._rec["states"].append(s)
        return s

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


def _vehicles(scenario: Scenario, clock: ManualClock, vehicle_model: str) -> list[ModelVehicle]:
    dim, lim = scenario.dimension, scenario.limits
    init = scenario.initial_states()
    if vehicle_model == "fixedwing":  # cruise = the commanded speed, as the runner starts the built-in vehicle
        from onboard.autopilot.fixedwing import FixedWingSettings
        from sitl_scenarios.fasttime.fixedwing import FixedWingModel, airframe_limits

        if scenario.in_formation:
            speeds = np.full(len(init), scenario.formation.speed_m_s)
        else:
            speeds = np.linalg.norm(init[:, dim:], axis=1)
        return [ModelVehicle(FixedWingModel(s[:dim], s[dim:], airframe_limits(float(c), lim.speed_min_m_s, lim.speed_max_m_s),
                                            FixedWingSettings()),
                             clock.now_s, airframe="fixedwing") for s, c in zip(init, speeds, strict=False)]
    # RTL / LAND (issue 14): at most the mission's speed, and the acceleration an autopilot's RTL brakes and turns
    # with (ArduCopter WPNAV_ACCEL 2.5 m/s^2), within the mission's limit
    homing = HomingSettings(speed_m_s=lim.speed_max_m_s, accel_m_s2=min(HomingSettings().accel_m_s2, lim.accel_max_m_s2))
    return [ModelVehicle(DoubleIntegrator(s[:dim], s[dim:]), clock.now_s, homing=homing) for s in init]


def simulate(
    scenario: Scenario,
    *,
    progress: Callable[[int], None] | None = None,
    vehicle_model: str = "double-integrator",
    ideal_link: bool = False,
    link: LinkSettings | None = None,
    seed: int = 0,
    mpc_profile: str = "mission",
    service_s: float = 0.01,
    record_commands: bool = False,
    trace: dict[int, dict[str, Any]] | None = None,
) -> SimResult:
    """Fly ``scenario`` in fast time through the whole stack and return its histories.

    Parameters
    ----------
    scenario:
        A validated scenario.
    progress:
        Called with the number of completed steps since the last call (for a progress bar).
    vehicle_model:
        One of :data:`VEHICLE_MODELS` (``fixedwing``: 2-D scenarios only).
    ideal_link:
        No link model (see the module docstring).
    link:
        Line rate and impairments of every link (default: the scenario's, else 115.2 kb/s, unimpaired);
        each UAV's link draws from its own seed ``(seed, uav id)``.
    seed:
        Seeds the links' impairments and the signing key.
    mpc_profile:
        The onboard MPC profile every core flies (``mission``, ``486``).
    service_s:
        How often the nodes and the ground service their links (the drivers' loop period), s.
    record_commands:
        Keep every node's commands (:attr:`OnboardNode.commands`) for parity tests.
    trace:
        If given, filled per UAV id with what crossed its node's ports: ``rx``/``tx`` (time, bytes) of the
        ground link, ``states`` (every vehicle state read) and ``key`` (the signing key): the inputs that
        drive ``uavf onboard`` to the same commands (``tests/test_parity.py``).
    """
    if vehicle_model not in VEHICLE_MODELS:
        raise ValueError(f"vehicle_model must be one of {VEHICLE_MODELS}, got {vehicle_model!r}")
    dt = scenario.controller.dt_s
    n, dim, steps = scenario.n_vehicles, scenario.dimension, scenario.steps
    sub = max(1, int(round(dt / service_s)))
    tick = dt / sub
    clock = ManualClock(0.0)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5EED]))
    key = SigningKey(rng.bytes(32), "<simulation>")
    signing = lambda: SIM_EPOCH_UNIX_S + clock.t_s  # noqa: E731
    sched = SchedulerSettings(rate_b_s=1e12, burst_s=1.0) if ideal_link else None
    ids = [v.id for v in scenario.vehicles]
    base = link if link is not None else _scenario_link(scenario)
    links = [ModelLink(_seeded(base, seed, uid), clock.now_s, ideal=ideal_link) for uid in ids]
    # the ideal link relays every state at once (the relay by need sub-rates the non-neighbours of N >= 5)
    relay = RelaySettings(mode="full", align_clocks=False) if ideal_link else None
    ground = GroundCore(scenario, key, ids, GroundCoreSettings(start_delay_s=_start_delay(dt)), signing_clock=signing,
                        scheduler=sched, relay=relay)
    vehicles = _vehicles(scenario, clock, vehicle_model)
    seen: list[tuple[str, float, int]] = []
    t_zero = [math.nan]
    nodes: list[OnboardNode] = []
    for i, uid in enumerate(ids):
        core = AutonomyCore(scenario, uid, MavCodec(uid, 191, key, link_id=uid, clock=signing),
                            mpc_profile=mpc_profile, record_trajectory=False, scheduler=sched)
        # each UAV its own sensor, as on board: a pop-up several UAVs see is reported by each, the ground keeps one
        sensor = _RecordingSensor(SimulatedSensor.popups_of(scenario), i, seen, lambda: clock.t_s - t_zero[0])
        air: Any = links[i].air
        veh: Any = vehicles[i]
        if trace is not None:
            rec = trace[uid] = {"rx": [], "tx": [], "states": [], "key": key.secret}
            air, veh = _TracingLink(air, rec, clock), _TracingVehicle(veh, rec)
        node = OnboardNode(core, veh, air, sensor)
        node.record_commands = record_commands
        nodes.append(node)

    ticks = [trace[uid].setdefault("ticks", []) for uid in ids] if trace is not None else None

    node_sched = [nd.core.link.sched for nd in nodes]
    ground_sched = [ground.link(uid).sched for uid in ids]

    def service() -> None:
        now = clock.t_s
        for i, nd in enumerate(nodes):
            if ticks is not None:
                ticks[i].append(now)  # every tick: the replay services even where this loop leaves it out
            lk = links[i]
            if lk.pending(1) or not node_sched[i].quiet_at(now):  # else nd.service(now) is a no-op
                nd.service(now)
            if lk.pending(0):
                ground.receive(ids[i], lk.ground.read(1 << 20), now)
        ground.tick(now)
        for i, lk in enumerate(links):
            if not ground_sched[i].quiet_at(now):
                for frame in ground.transmit(ids[i], now):
                    lk.ground.write(frame)
        if ideal_link:  # what the ground relayed arrives now, too
            for i, nd in enumerate(nodes):
                if links[i].pending(1) or not node_sched[i].quiet_at(now):
                    nd.service(now)

    def relay_states() -> None:  # ideal link: every UAV's state of this instant reaches all before they decide
        for nd in nodes:
            nd.core.publish_state(vehicles[nodes.index(nd)].state(), clock.t_s)
        service()

    def cycle_all() -> list[float]:
        if ideal_link and all(nd.core.mission_time_s(clock.t_s) is not None for nd in nodes):
            relay_states()
        cpu = []
        for nd in nodes:
            ts = time.perf_counter()
            nd.cycle(clock.t_s)
            cpu.append(time.perf_counter() - ts)
        return cpu

    # ---- start-up: map, gains, MISSION_START over the links; vehicles paused
    ground.begin(0.0)
    next_cycle_s = 0.0
    while True:
        starts = [nd.core.t_start_s for nd in nodes]
        if all(s is not None for s in starts):
            t0_s = max(s for s in starts if s is not None)
            break
        if clock.t_s > STARTUP_LIMIT_S:
            raise SimulationError(f"{scenario.name}: the mission did not start within {STARTUP_LIMIT_S:.0f} s of "
                                  f"simulated time: {ground.status()}")
        if clock.t_s >= next_cycle_s - 1e-9:
            cycle_all()
            next_cycle_s += dt
        service()
        clock.advance(tick)
    # the nodes re-phase their cycles on the mission start (as the driver does): the first flying
    # cycle is at mission time 0 of the last UAV to start
    while clock.t_s < t0_s - 1e-12:
        service()
        clock.advance(min(tick, t0_s - clock.t_s))
    t_zero[0] = clock.t_s
    startup_s = clock.t_s
    for v in vehicles:  # airborne from the mission start, commanded or not: a vehicle never stops in mid-air
        v.flying = True

    pos = np.zeros((steps + 1, n, dim))
    vel = np.zeros((steps + 1, n, dim))
    acc = np.zeros((steps + 1, n, dim))
    err = np.zeros(steps + 1)
    solved = np.ones((steps, n), dtype=bool)
    danger = np.zeros((steps + 1, n), dtype=bool)
    shape_error: Callable[[FloatArray], float]
    if scenario.in_formation:
        shape_error = scenario.formation_model().error_m
    else:
        shape_error = lambda _p: float("nan")  # noqa: E731 - no formation to keep
    for i, v in enumerate(vehicles):
        pos[0, i], vel[0, i] = v.dynamics.position_m, v.dynamics.velocity_m_s
    err[0] = shape_error(pos[0])
    solve_s: list[float] = []
    fallbacks = [nd.core.counters.mpc_fallbacks for nd in nodes]
    t0 = time.perf_counter()
    for k in range(steps):
        solve_s += cycle_all()
        for i, nd in enumerate(nodes):
            acc[k, i] = vehicles[i].accel_m_s2
            c = nd.core.counters.mpc_fallbacks
            solved[k, i] = c == fallbacks[i]
            fallbacks[i] = c
            danger[k, i] = nd.core.mode_name == "danger"
        for _ in range(sub):
            service()
            clock.advance(tick)
        for v in vehicles:  # nothing reads a vehicle between cycles: one step per period, as the old loop
            v.advance(dt)
        for i, v in enumerate(vehicles):
            pos[k + 1, i], vel[k + 1, i] = v.dynamics.position_m, v.dynamics.velocity_m_s
        err[k + 1] = shape_error(pos[k + 1])
        if progress is not None and (k % 50 == 49 or k == steps - 1):
            progress(50 if k % 50 == 49 else (k % 50) + 1)
    acc[steps] = acc[steps - 1]
    danger[steps] = danger[steps - 1]
    wall = time.perf_counter() - t0
    return SimResult(
        t_s=np.arange(steps + 1) * dt, position_m=pos, velocity_m_s=vel, accel_m_s2=acc,
        formation_error_m=err, mpc_solved=solved,
        fallback_reasons=_merge_counts(nd.core.counters.fallback_reasons for nd in nodes),
        wall_time_s=wall, mpc_solve_s=solve_s, danger=danger,
        plan_events=_own_plan_events(nodes), popups_seen=seen, final_map=ground.authority.world,
        threats=_own_entries(nodes, "threat_log"), single_file=_own_entries(nodes, "single_file_log"),
        link={} if ideal_link else {str(uid): {"bytes_ground_to_air": lk.bytes_sent[0], "bytes_air_to_ground": lk.bytes_sent[1],
                                               **lk.counters(), "codec_air": nodes[i].core.codec.counters.as_dict()}
                                    for i, (uid, lk) in enumerate(zip(ids, links, strict=False))},
        startup_s=startup_s, ground=ground.metrics(0.0),
        commands={uid: nd.commands for uid, nd in zip(ids, nodes, strict=False)} if record_commands else {},
        safety={uid: _safety_counters(nd) for uid, nd in zip(ids, nodes, strict=True)},
    )


def _safety_counters(nd: OnboardNode) -> dict[str, Any]:
    c = nd.core.counters
    return {"interventions": c.safety_interventions, "slack_steps": c.safety_slack_steps,
            "mpc_slack_steps": c.mpc_slack_steps, "mpc_slack_max_m": c.mpc_slack_max_m,
            "stream_reengagements": c.stream_reengagements}


def _start_delay(dt_s: float) -> float:
    """MISSION_START's delay: long enough for the command to reach every UAV first (s)."""
    return 10 * dt_s


def _scenario_link(scenario: Scenario) -> LinkSettings:
    cfg = getattr(scenario, "link", None)
    if cfg is None:
        return LinkSettings()
    return LinkSettings(baud=cfg.baud, latency_s=cfg.latency_s, loss_prob=cfg.loss_prob, ber=cfg.ber,
                        outages=tuple(tuple(o) for o in cfg.outages), seed=cfg.seed)


def _seeded(s: LinkSettings, seed: int, uid: int) -> LinkSettings:
    from dataclasses import replace

    return replace(s, seed=int(np.random.SeedSequence([s.seed, seed, uid]).generate_state(1)[0]))


def _merge_counts(counts: Any) -> dict[str, int]:
    out: dict[str, int] = {}
    for c in counts:
        for k, v in c.items():
            out[k] = out.get(k, 0) + v
    return out


def _own_plan_events(nodes: list[OnboardNode]) -> list[PlanEvent]:
    """Each UAV's own plans, in time order (mission times)."""

    ev = [e for nd in nodes for e in nd.core.plan_events if e.uav_index == nd.core.index]
    ev.sort(key=lambda e: (e.t_s, e.uav_index))
    return ev


def _own_entries(nodes: list[OnboardNode], attr: str) -> list[Any]:
    """The mode logic's log entries about each UAV itself, from that UAV's core, time ordered."""
    out: set[Any] = set()
    for nd in nodes:
        m = nd.core.modes
        if m is None:
            continue
        for e in getattr(m, attr):
            if e[1] == nd.core.index:
                out.add(tuple(e))
    return sorted(out)
