"""The ground core's operator commands beyond the original seven (issue 14: what the console sends).

:func:`extended_command` is called by :meth:`groundstation.core.GroundCore.on_operator` before its own
commands; it answers the words of :data:`EXTENDED_COMMANDS` (and a mode word with a target UAV, and an
``obstacle`` that covers the operator's goal) and returns None for everything else.  It does no I/O and
reads no clock, like the core.  Every answer is a JSON-ready dict with ``ok``; a refusal has ``error``
(one line) and sends nothing; a command sent has ``sent``: the MAVLink command (name, id, params), the
UAVs it went to and, per UAV, the core's command number (:attr:`~groundstation.core.CommandState.seq`),
by which a client finds the acknowledgement in :func:`snapshot` (``commands``); for a formation change
(``kind: gains``) the gains version, acknowledged by the UAV's UAVF_LINK_STATUS (``gains_acked``).

Commands (ENU metres, SI units)::

    snapshot                       everything a console shows (see :func:`snapshot`)
    events [SINCE]                 the core's events from number SINCE on (default 0)
    map                            obstacles (raw and buffered corners), version, buffer, goal
    hold|auto|safe [UAV]           MAV_CMD_UAVF_SET_FLIGHT_MODE to every UAV, or to one
    formation SHAPE [SPACING_M]    new safe-mode gains (the next UAVF_GAINS version) for that formation
    speed M_S                      the same for the formation's speed
    course DEG                     the same for its compass course
    goal X_M Y_M                   the formation flies there (the course, re-aimed as it goes: new gains), then
                                   every UAV holds (:mod:`groundstation.goal`)
    rtl [UAV] / land [UAV]         MAV_CMD_NAV_RETURN_TO_LAUNCH / MAV_CMD_NAV_LAND
    obstacle remove ID             the next map version without obstacle ID (1-based, as ``map`` lists them)

Ranges checked here (nothing is sent when one fails): speed within the mission's
``limits.speed_min_m_s .. speed_max_m_s``, spacing > 0 and finite, course in [0, 360), a known shape that
fits the fleet (square: 4 UAVs), a UAV the core serves, coordinates finite within the link's limit.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, get_args

from onboard.errors import UavfError
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.mapcodec import MAX_COORD_M
from onboard.mission.schema import ShapeName

if TYPE_CHECKING:
    from groundstation.core import GroundCore

__all__ = ["EXTENDED_COMMANDS", "SHAPES", "COMMANDABLE_SHAPES", "extended_command", "command_name", "result_name",
           "snapshot", "map_listing", "parse_uav"]

#: The words :func:`extended_command` adds to the core's.
EXTENDED_COMMANDS = ("snapshot", "events", "map", "formation", "speed", "course", "goal", "rtl", "land")
#: Formation shapes, in the order of MAV_CMD_UAVF_SET_FORMATION's param1 (the schema's ``formation.shape``).
SHAPES: tuple[str, ...] = tuple(get_args(ShapeName))
#: Shapes an operator may command (``custom`` needs offsets, ``none`` is no formation).
COMMANDABLE_SHAPES = tuple(s for s in SHAPES if s not in ("custom", "none"))
_MODE_WORDS = {"hold": mavlink.UAVF_FLIGHT_MODE_HOLD, "auto": mavlink.UAVF_FLIGHT_MODE_AUTO,
               "safe": mavlink.UAVF_FLIGHT_MODE_SAFE}
_COMMAND_NAMES = {
    mavlink.MAV_CMD_UAVF_SET_FLIGHT_MODE: "MAV_CMD_UAVF_SET_FLIGHT_MODE",
    mavlink.MAV_CMD_UAVF_SET_FORMATION: "MAV_CMD_UAVF_SET_FORMATION",
    mavlink.MAV_CMD_UAVF_SET_GOAL: "MAV_CMD_UAVF_SET_GOAL",
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: "MAV_CMD_NAV_RETURN_TO_LAUNCH",
    mavlink.MAV_CMD_NAV_LAND: "MAV_CMD_NAV_LAND",
    mavlink.MAV_CMD_MISSION_START: "MAV_CMD_MISSION_START",
}
_FLIGHT_MODES = {e: v.name.removeprefix("UAVF_FLIGHT_MODE_").lower() for e, v in mavlink.enums["UAVF_FLIGHT_MODE"].items()
                 if v.name.startswith("UAVF_FLIGHT_MODE_") and not v.name.endswith("ENUM_END")}
_RESULTS = {e: v.name.removeprefix("MAV_RESULT_") for e, v in mavlink.enums["MAV_RESULT"].items()}
#: the UAVs send their own state at this rate (uavf onboard's 10 Hz cycle), Hz
STATE_RATE_HZ = 10.0


class _Refused(Exception):
    """An operator command refused before anything was sent (the message is the answer's ``error``)."""


def command_name(command: int) -> str:
    """The MAV_CMD name of ``command`` (its number if unknown)."""
    return _COMMAND_NAMES.get(command, str(command))


def result_name(result: int | None) -> str:
    """MAV_RESULT name (``ACCEPTED``, ``UNSUPPORTED``, ...) or ``-``."""
    return "-" if result is None else _RESULTS.get(result, str(result))


def parse_uav(core: GroundCore, word: str) -> int:
    """The system id ``word`` names, if the core serves it (else :class:`_Refused`)."""
    try:
        uav = int(word)
    except ValueError:
        raise _Refused(f"UAV must be a system id, got {word!r}") from None
    if uav not in core.uav_ids:
        raise _Refused(f"no UAV {uav} (the UAVs are {', '.join(map(str, core.uav_ids))})")
    return uav


def _number(name: str, word: str) -> float:
    try:
        v = float(word)
    except ValueError:
        raise _Refused(f"{name} must be a number, got {word!r}") from None
    if not math.isfinite(v):
        raise _Refused(f"{name} must be finite, got {word!r}")
    return v


def _targets(core: GroundCore, rest: list[str], usage: str) -> list[int]:
    if len(rest) > 1:
        raise _Refused(f"too many arguments; usage: {usage}")
    return [parse_uav(core, rest[0])] if rest else list(core.uav_ids)


def _send(core: GroundCore, command: int, params: tuple[float, ...], uavs: list[int], t_s: float) -> dict[str, Any]:
    full = tuple(float(p) for p in params) + (0.0,) * (7 - len(params))
    seq = {str(u): core.send_command(core.uav(u), command, full, t_s).seq for u in uavs}
    return {"ok": True, "sent": {"name": command_name(command), "command": command, "params": list(full),
                                 "uavs": uavs, "seq": seq}}


def extended_command(core: GroundCore, cmd: str, rest: list[str], t_s: float) -> dict[str, Any] | None:
    """Answer ``cmd rest...`` if it is one of this module's commands, else None (see the module docstring)."""
    try:
        return _dispatch(core, cmd, rest, t_s)
    except _Refused as exc:
        return {"ok": False, "error": str(exc)}


def _dispatch(core: GroundCore, cmd: str, rest: list[str], t_s: float) -> dict[str, Any] | None:
    lim = core.mission.limits
    if cmd == "snapshot":
        return {"ok": True, "snapshot": snapshot(core, t_s)}
    if cmd == "events":
        since = int(_number("SINCE", rest[0])) if rest else 0
        evs = [dict(e, seq=i) for i, e in enumerate(core.events) if i >= since]
        return {"ok": True, "events": evs, "next": len(core.events)}
    if cmd == "map":
        return {"ok": True, "map": map_listing(core)}
    if cmd == "start":
        if rest:
            raise _Refused("usage: start")
        before = core.command_seq
        core.start_mission(t_s)
        start = mavlink.MAV_CMD_MISSION_START
        seq = {str(u): core.uav(u).commands[start].seq for u in core.uav_ids
               if start in core.uav(u).commands and core.uav(u).commands[start].seq > before}
        return {"ok": True, "sent": {"name": command_name(start), "command": start, "params": [],
                                     "uavs": [int(u) for u in seq], "seq": seq},
                **({} if seq else {"note": "every UAV has started already"})}
    if cmd in _MODE_WORDS:
        uavs = _targets(core, rest, f"{cmd} [UAV]")
        return _send(core, mavlink.MAV_CMD_UAVF_SET_FLIGHT_MODE, (float(_MODE_WORDS[cmd]),), uavs, t_s)
    if cmd == "formation":
        if not 1 <= len(rest) <= 2:
            raise _Refused("usage: formation SHAPE [SPACING_M]")
        shape = rest[0].lower()
        if shape not in COMMANDABLE_SHAPES:
            raise _Refused(f"unknown formation shape {rest[0]!r} ({', '.join(COMMANDABLE_SHAPES)})")
        if shape == "square" and len(core.uav_ids) != 4:
            raise _Refused(f"a square needs exactly 4 UAVs, the fleet has {len(core.uav_ids)}")
        spacing = _number("SPACING_M", rest[1]) if len(rest) == 2 else core.commanded.formation.spacing_m
        if spacing <= 0:
            raise _Refused(f"SPACING_M must be > 0 m, got {spacing:g}")
        return new_formation(core, t_s, shape=shape, spacing_m=spacing)
    if cmd == "speed":
        if len(rest) != 1:
            raise _Refused("usage: speed M_S")
        v = _number("M_S", rest[0])
        if not lim.speed_min_m_s <= v <= lim.speed_max_m_s:
            raise _Refused(f"speed {v:g} m/s outside the band [{lim.speed_min_m_s:g}, {lim.speed_max_m_s:g}] m/s")
        return new_formation(core, t_s, speed_m_s=v)
    if cmd == "course":
        if len(rest) != 1:
            raise _Refused("usage: course DEG")
        deg = _number("DEG", rest[0])
        if not 0.0 <= deg < 360.0:
            raise _Refused(f"course {deg:g} deg outside [0, 360)")
        return new_formation(core, t_s, course_deg=deg)
    if cmd == "goal":
        if len(rest) != 2:
            raise _Refused("usage: goal X_M Y_M (the formation flies there, then holds)")
        x, y = (_number(n, w) for n, w in zip(("X_M", "Y_M"), rest, strict=True))
        if max(abs(x), abs(y)) > MAX_COORD_M:
            raise _Refused(f"goal beyond the link's limit of {MAX_COORD_M:g} m")
        from groundstation.goal import GoalTracker, bearing_deg, fleet_centre_m

        tracker = GoalTracker((x, y), t_s)
        v0 = core.mission.vehicles
        centre = fleet_centre_m(core) or (sum(float(v.position_m[0]) for v in v0) / len(v0),
                                          sum(float(v.position_m[1]) for v in v0) / len(v0))
        if math.dist(centre, (x, y)) <= tracker.arrive_radius_m(core):
            raise _Refused(f"the goal is within {tracker.arrive_radius_m(core):.0f} m of the fleet (its arrival radius: "
                           "two turn radii at the commanded speed)")
        ans = new_formation(core, t_s, course_deg=round(bearing_deg(centre, (x, y)), 1))
        core.goal_m, core.goal = (x, y), tracker
        return {**ans, "goal_m": [x, y]}
    if cmd in ("rtl", "land"):
        uavs = _targets(core, rest, f"{cmd} [UAV]")
        return _send(core, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH if cmd == "rtl" else mavlink.MAV_CMD_NAV_LAND, (), uavs, t_s)
    if cmd == "obstacle" and rest and rest[0].lower() == "remove":
        if len(rest) != 2:
            raise _Refused("usage: obstacle remove ID")
        oid = _number("ID", rest[1])
        if oid != int(oid):
            raise _Refused(f"an obstacle ID is a whole number, got {rest[1]!r}")
        from groundstation.authority import ObstacleRefused

        try:
            content = core.authority.remove_obstacle(int(oid) - 1)
        except ObstacleRefused as exc:
            raise _Refused(str(exc)) from None
        core.publish_map(t_s)
        return {"ok": True, "map_version": content.version, "removed": int(oid)}
    if cmd == "obstacle" and core.goal_m is not None:
        _check_goal(core, rest)
    return None


def new_formation(core: GroundCore, t_s: float, **changes: Any) -> dict[str, Any]:
    """New safe-mode gains for the commanded formation with ``changes``, sent to every UAV as the next gains version.

    The paper's safe-mode law ``u = -K x + u_ff`` carries the formation: its offsets, course and speed
    are the LQR's desired state (:func:`onboard.control.lqr.safe_mode_gains`), so a UAV that applies
    the new version flies the new formation (:class:`~groundstation.authority.GainsSender` repeats it
    until the UAV's UAVF_LINK_STATUS reports it: the acknowledgement).
    """
    from dataclasses import replace

    from groundstation.authority import mission_gains

    if not core.mission.in_formation or core.gains is None:
        raise _Refused("the mission flies no formation (formation.shape: none): there are no formation gains to change")
    try:
        formation = replace(core.commanded.formation, **changes)
        mission = replace(core.commanded, formation=formation)
        gains = mission_gains(mission)
    except (ValueError, UavfError) as exc:
        raise _Refused(f"cannot fly that formation: {exc}") from None
    core.commanded, core.gains = mission, gains
    core.gains_version += 1
    f = formation
    core.formation_history.append({"t_s": t_s, "gains_version": core.gains_version, "shape": f.shape,
                                   "spacing_m": f.spacing_m, "course_deg": f.course_deg, "speed_m_s": f.speed_m_s})
    for sid in core.uav_ids:
        u = core.uav(sid)
        u.gains.set_gains(core.gains_version, gains)
        u.gains_set_s, u.gains_warned = t_s, False
    return {"ok": True, "sent": {"name": "UAVF_GAINS", "kind": "gains", "version": core.gains_version,
                                 "uavs": list(core.uav_ids),
                                 "formation": {"shape": f.shape, "spacing_m": f.spacing_m, "course_deg": f.course_deg,
                                               "speed_m_s": f.speed_m_s}}}


def _check_goal(core: GroundCore, rest: list[str]) -> None:
    """Refuse an operator obstacle whose buffer covers the goal, unless it ends with ``confirm``/``force``."""
    from onboard.geometry.planar import buffer_polygon, convex_hull, distance_point_polygon

    if rest and rest[-1].lower() in ("confirm", "force"):
        return
    try:
        xy = [float(w) for w in rest]
    except ValueError:
        return  # the core's own parser explains
    if len(xy) < 6 or len(xy) % 2 or not all(map(math.isfinite, xy)):
        return
    try:
        poly = convex_hull([(x, y) for x, y in zip(xy[0::2], xy[1::2], strict=True)])
        keep = buffer_polygon(poly, core.mission.danger.buffer_m)
    except Exception:  # noqa: BLE001 - a degenerate polygon: the core's own checks name it
        return
    assert core.goal_m is not None
    if distance_point_polygon(core.goal_m, keep) == 0.0:
        raise _Refused(f"the obstacle's {core.mission.danger.buffer_m:g} m buffer covers the goal "
                       f"({core.goal_m[0]:g}, {core.goal_m[1]:g}); repeat with 'confirm' to add it anyway")


def map_listing(core: GroundCore) -> dict[str, Any]:
    """The authority's map: version, buffer, obstacles (id = 1-based index; raw and buffered corners), goal."""
    world = core.authority.world
    return {
        "version": core.authority.version,
        "buffer_m": core.mission.danger.buffer_m,
        "obstacles": [{"id": i + 1, "corners_m": o.vertices_m.tolist(), "buffer_m": k.vertices_m.tolist()}
                      for i, (o, k) in enumerate(zip(world.obstacles, world.keep_out, strict=True))],
        "goal_m": None if core.goal_m is None else list(core.goal_m),
    }


def _slot_errors_m(core: GroundCore) -> dict[int, float]:
    """Each UAV's distance to its formation slot, translation removed (the mission's formation), m."""
    import numpy as np

    if not core.mission.in_formation:
        return {}
    pos = {u: core.uav(u).state_enu for u in core.uav_ids}
    if any(p is None for p in pos.values()):
        return {}
    ids = [v.id for v in core.mission.vehicles if v.id in pos]
    if len(ids) != core.mission.n_vehicles:
        return {}
    # each state brought to the latest one's mission time at its velocity: the UAVs' states are sampled at
    # different instants (25 m/s and 40 ms apart is 1 m along track; uavf run's progress line showed a steady
    # "form err 1.00 m" on paper_square, whose RMS error after forming was 0.17 m)
    t_ref = max(core.uav(u).state_time_s for u in ids)
    rows = []
    for u in ids:
        st = pos[u]
        assert st is not None
        dt = t_ref - core.uav(u).state_time_s
        rows.append([st[0] + st[3] * dt, st[1] + st[4] * dt])
    p = np.array(rows)
    d = core.commanded.formation_model().positions_enu_m()[:, :2]
    e = np.linalg.norm((p - p.mean(axis=0)) - (d - d.mean(axis=0)), axis=1)
    return {u: float(x) for u, x in zip(ids, e, strict=True)}


def snapshot(core: GroundCore, t_s: float) -> dict[str, Any]:
    """Everything a console shows, JSON-ready (SI units; cumulative counters, the client takes rates).

    Per UAV: ``mode`` (auto/safe/danger/single_file/loiter/hold/rtl/land from its UAVF_LINK_STATUS, ``-`` before
    one), ``lost``,
    ``started``, ``position_m`` / ``velocity_m_s`` (ENU, its last own state), ``speed_m_s``, ``course_deg``
    (compass), ``formation_error_m`` (distance to its slot of the mission's formation), ``map_acked`` (the
    version it reports), ``heartbeat_age_s``, ``states_rx``, ``link`` (codec counters, bytes sent by class,
    queue depth), ``commands`` (by MAV_CMD id: state, result name, seq), ``armed`` (its autopilot's: True,
    False, None unknown), ``autopilot_mode`` (the autopilot's mode name, "" unknown), ``plan_m`` (the
    danger-mode path it last reported, horizontal waypoints, None without one).
    """
    err = _slot_errors_m(core)
    uavs = []
    for sid in core.uav_ids:
        u = core.uav(sid)
        st = u.state_enu
        vx, vy = (st[3], st[4]) if st else (0.0, 0.0)
        c = u.link.codec.counters
        uavs.append({
            "id": sid,
            "mode": _FLIGHT_MODES.get(u.last_status["flight_mode"], "?") if "flight_mode" in u.last_status else "-",
            "armed": {1: False, 2: True}.get(u.last_status.get("autopilot_armed", 0)),
            "autopilot_mode": u.autopilot_mode,
            "plan_m": None if u.plan is None else u.plan["waypoints_m"],
            "lost": u.lost,
            "started": u.started,
            "position_m": None if st is None else [st[0], st[1], st[2]],
            "velocity_m_s": None if st is None else [st[3], st[4], st[5]],
            "speed_m_s": None if st is None else math.hypot(vx, vy),
            "course_deg": None if st is None else math.degrees(math.atan2(vx, vy)) % 360.0,
            "formation_error_m": err.get(sid),
            "map_acked": u.last_status.get("map_version"),
            "gains_acked": u.last_status.get("gains_version"),
            "map_state": u.maps.state,
            "heartbeat_age_s": None if u.last_heartbeat_s == -math.inf else t_s - u.last_heartbeat_s,
            "states_rx": u.states_rx,
            "link": {
                "rx_bytes": c.bytes_received, "rx_frames": c.frames_ok, "tx_bytes": c.bytes_sent,
                "tx_bytes_by_class": dict(u.link.sched.counters.bytes_by_class),
                "bad_crc": c.bad_crc, "bad_frame": c.bad_frame, "security_rejects": c.security_rejects,
                "uav_bad_crc": u.last_status.get("bad_crc", 0), "uav_bad_signature": u.last_status.get("bad_signature", 0),
                "queue": len(u.link.sched._commands) + u.link.sched.pending_telemetry,  # noqa: SLF001 - depth only
            },
            "commands": {str(k): {"name": command_name(k), "state": cs.state, "result": result_name(cs.result),
                                  "seq": cs.seq, "attempts": cs.attempts} for k, cs in u.commands.items()},
        })
    f = core.commanded.formation
    return {
        "t_s": t_s,
        "mission": core.mission.name,
        "mission_time_s": None if core.t_start_s is None else t_s - core.t_start_s,
        "duration_s": core.settings.duration_s or core.mission.duration_s,
        "started": core.t_start_s is not None,
        "finished": core.finished,
        "map_version": core.authority.version,
        "gains_version": core.gains_version,
        "events_total": len(core.events),
        "popups": [{"uav": r["from"], "map_version": r["map_version"], "t_s": r["t_rx_s"]} for r in core.reports
                   if "map_version" in r],
        "formation": {"shape": f.shape, "spacing_m": f.spacing_m, "course_deg": f.course_deg, "speed_m_s": f.speed_m_s},
        "limits": {"speed_min_m_s": core.mission.limits.speed_min_m_s, "speed_max_m_s": core.mission.limits.speed_max_m_s},
        "link_capacity_b_s": core.link(core.uav_ids[0]).sched.settings.rate_b_s,
        "state_rate_hz": STATE_RATE_HZ,
        "uavs": uavs,
    }
