"""Fast-time closed-loop simulation: the onboard controllers against the vehicle model.

Deterministic for a given scenario: a simulated clock, no wall-clock input,
fixed iteration order.  Used by ``uavf sim``, tests and benchmarks.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from onboard.control.controller import FlightController
from onboard.danger.avoidance import Mode
from onboard.geometry.planar import distance_point_polygon
from onboard.control.lqr import safe_mode_gains
from onboard.danger.modes import ModeManager, ObstacleMap, PlanEvent, add_obstacle, build_map
from onboard.danger.modes3d import ModeManager3d, build_cuboid_map
from onboard.planning.planner3d import Planner3dSettings
from onboard.model.vehicle import DoubleIntegrator
from onboard.mission.schema import Scenario

__all__ = ["SimResult", "simulate", "VEHICLE_MODELS"]

#: ``vehicle_model`` names: the MPC's own double integrator, or the built-in fixed-wing
#: dynamics behind the adapter's attitude conversion (:mod:`sitl_scenarios.fasttime.fixedwing`).
VEHICLE_MODELS = ("double-integrator", "fixedwing")

FloatArray = NDArray[np.float64]


@dataclass
class SimResult:
    """Time histories of a simulated flight (sample k is the state after k periods).

    Attributes
    ----------
    t_s:
        ``(K+1,)`` sample times.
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


def simulate(
    scenario: Scenario,
    *,
    progress: Callable[[int], None] | None = None,
    vehicle_model: str = "double-integrator",
) -> SimResult:
    """Fly ``scenario`` in fast time and return its histories.

    Parameters
    ----------
    scenario:
        A validated scenario.
    progress:
        Called with the number of completed steps since the last call (for a progress bar).
    vehicle_model:
        One of :data:`VEHICLE_MODELS` (``fixedwing``: 2-D scenarios only).
    """
    dt = scenario.controller.dt_s
    n, dim, steps = scenario.n_vehicles, scenario.dimension, scenario.steps
    init = scenario.initial_states()
    if vehicle_model not in VEHICLE_MODELS:
        raise ValueError(f"vehicle_model must be one of {VEHICLE_MODELS}, got {vehicle_model!r}")
    obstacle_rows = bool(scenario.obstacles) or bool(scenario.space_matrix_m) or not scenario.in_formation
    lim, mpc = scenario.limits, scenario.controller.mpc
    turn_accel = scenario.danger.turn_accel_fraction * lim.accel_max_m_s2
    if scenario.in_formation:
        formation = scenario.formation_model()
        gains = safe_mode_gains(formation, scenario.controller.safe_mode, dt)
        controllers = [FlightController(i, gains, lim, mpc, obstacle_constraints=obstacle_rows) for i in range(n)]
        speeds = np.full(n, formation.speed_m_s)
        courses = np.tile(formation.velocity_enu_m_s() / formation.speed_m_s, (n, 1))
        groups = [0] * n
        shape_error: Callable[[FloatArray], float] = formation.error_m
    else:
        controllers = [FlightController(i, None, lim, mpc, obstacle_constraints=obstacle_rows,
                                        hold_velocity_m_s=init[i, dim:], hold_start_m=init[i, :dim], dt_s=dt,
                                        turn_accel_m_s2=turn_accel)
                       for i in range(n)]
        speeds = np.linalg.norm(init[:, dim:], axis=1)
        courses = init[:, dim:] / speeds[:, None]
        groups = list(range(n))
        shape_error = lambda _p: float("nan")  # noqa: E731 - no formation to keep
    for c in controllers:
        c.setup()
    vehicles: list[Any]
    if vehicle_model == "fixedwing":  # cruise = the commanded speed, as the runner starts the built-in vehicle
        from onboard.autopilot.fixedwing import FixedWingSettings
        from sitl_scenarios.fasttime.fixedwing import FixedWingModel, airframe_limits

        vehicles = [FixedWingModel(s[:dim], s[dim:], airframe_limits(float(c), lim.speed_min_m_s), FixedWingSettings())
                    for s, c in zip(init, speeds)]
    else:
        vehicles = [DoubleIntegrator(s[:dim], s[dim:]) for s in init]
    polys = scenario.obstacle_polygons()
    known = [p for p, o in zip(polys, scenario.obstacles) if not o.popup]
    hidden = [(o.id, p) for p, o in zip(polys, scenario.obstacles) if o.popup]
    dz = scenario.danger
    priorities = [v.priority if v.priority is not None else i + 1 for i, v in enumerate(scenario.vehicles)]
    slow = max(lim.speed_min_m_s + 1.0, 0.8 * float(speeds.min()))
    world = build_map(known, dz, dz.buffer_m, n)
    boxes = None
    if dim == 3:
        world3 = build_cuboid_map(scenario.cuboids(), dz, dz.buffer_m, n, scenario.altitude_limits())
        boxes = (world3.keep_out_lo, world3.keep_out_hi)
        modes3 = ModeManager3d(n, courses, speeds, dt, mpc.horizon_steps, turn_accel, dz,
                               Planner3dSettings(variant=dz.planner3d_variant, planner2d=dz.planner),
                               priorities=priorities, slow_speed_m_s=slow,
                               climb_max_m_s=lim.climb_max_m_s, descent_max_m_s=lim.descent_max_m_s)
    modes = ModeManager(n, courses[:, :2], speeds, dt, mpc.horizon_steps, turn_accel,
                        dz, dz.planner, groups=groups, priorities=priorities, slow_speed_m_s=slow)
    check_modes = dim == 2 and (bool(scenario.obstacles) or not scenario.in_formation)
    danger = np.zeros((steps + 1, n), dtype=bool)
    seen: list[tuple[str, float, int]] = []

    pos = np.zeros((steps + 1, n, dim))
    vel = np.zeros((steps + 1, n, dim))
    acc = np.zeros((steps + 1, n, dim))
    err = np.zeros(steps + 1)
    solved = np.zeros((steps, n), dtype=bool)
    reasons: dict[str, int] = {}
    solve_s: list[float] = []
    pos[0], vel[0] = init[:, :dim], init[:, dim:]
    err[0] = shape_error(pos[0])
    t0 = time.perf_counter()
    for k in range(steps):
        fleet = np.concatenate([pos[k], vel[k]], axis=1)
        t_s = k * dt
        for j in range(len(hidden) - 1, -1, -1):  # the sensors: pop-up obstacles within range
            oid, poly = hidden[j]
            d = [distance_point_polygon(pos[k, i, :2], poly) for i in range(n)]
            if min(d) <= dz.sensor_range_m:
                world = add_obstacle(world, poly, dz, dz.buffer_m)
                seen.append((oid, t_s, int(np.argmin(d))))
                del hidden[j]
        if dim == 3:
            if world3.obstacles:
                modes3.step(pos[k], t_s, world3, vel[k])
            paths = modes3.paths()
            danger[k] = [m is Mode.DANGER for m in modes3.modes()]
        else:
            if check_modes:
                modes.step(pos[k, :, :2], t_s, world, vel[k, :, :2])
            paths = modes.paths()
            danger[k] = [m is Mode.DANGER for m in modes.modes()]
        for i, c in enumerate(controllers):
            ts = time.perf_counter()
            out = c.step(fleet, t_s, paths[i], world.keep_out, boxes)
            solve_s.append(time.perf_counter() - ts)
            acc[k, i] = out.accel_m_s2
            solved[k, i] = out.mpc.solved
            if not out.mpc.solved:
                reasons[out.mpc.status] = reasons.get(out.mpc.status, 0) + 1
        for i, v in enumerate(vehicles):
            v.step(acc[k, i], dt)
            pos[k + 1, i], vel[k + 1, i] = v.position_m, v.velocity_m_s
        err[k + 1] = shape_error(pos[k + 1])
        if progress is not None and (k % 50 == 49 or k == steps - 1):
            progress(50 if k % 50 == 49 else (k % 50) + 1)
    acc[steps] = acc[steps - 1]
    danger[steps] = danger[steps - 1]
    wall = time.perf_counter() - t0
    return SimResult(
        t_s=np.arange(steps + 1) * dt, position_m=pos, velocity_m_s=vel, accel_m_s2=acc,
        formation_error_m=err, mpc_solved=solved, fallback_reasons=reasons, wall_time_s=wall,
        mpc_solve_s=solve_s, danger=danger, plan_events=modes3.events if dim == 3 else modes.events,
        popups_seen=seen, final_map=world,
        threats=modes.threat_log, single_file=modes.single_file_log,
    )
