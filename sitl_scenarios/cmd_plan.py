"""``uavf plan SCENARIO.yaml``: plan one obstacle-free path and print it as JSON."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from onboard.errors import ConfigError
from onboard.mission.schema import Scenario

__all__ = ["register", "run", "parse_point"]


def parse_point(text: str, option: str, dim: int = 2) -> tuple[float, ...]:
    """``"X,Y"`` (or ``"X,Y,Z"`` in 3-D; metres, ENU) → a tuple; a ConfigError naming the option otherwise."""
    form = "X,Y" if dim == 2 else "X,Y,Z"
    try:
        values = tuple(float(p) for p in text.split(","))
    except ValueError:
        values = ()
    if len(values) != dim:
        example = "0,150" if dim == 2 else "0,150,40"
        raise ConfigError("command line", option, f"expected {form} in metres (e.g. {example}), got {text!r}")
    if not all(math.isfinite(v) for v in values):
        raise ConfigError("command line", option, f"expected finite numbers, got {text!r}")
    return values


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser], name: str, help_text: str) -> None:
    from onboard.planning.planners import PLANNERS

    p = sub.add_parser(
        name,
        help=help_text,
        description=(
            "Plan one path around the scenario's buffered obstacles and print JSON "
            '{"planner", "waypoints_m", "length_m", "plan_ms", "status"}. Status is "ok", '
            '"no_path", "start_blocked", "target_blocked", "not_converged" or "cycle"; exit status 0 '
            "for ok, 1 for a planning failure, 2 for bad input. See docs/planning.md."
        ),
    )
    p.add_argument("scenario", type=Path, help="scenario YAML file (its obstacles and danger.buffer_m are used)")
    p.add_argument("--from", dest="start", metavar="X,Y[,Z]",
                   help="start, metres ENU; X,Y,Z for a 3-D scenario (default: the first vehicle's initial position)")
    p.add_argument("--to", dest="target", metavar="X,Y[,Z]",
                   help="target, metres ENU (default: the first vehicle's danger-mode goal past the obstacle field)")
    p.add_argument("--planner", choices=PLANNERS, default=None, help="planner (default: the scenario's danger.planner)")
    p.add_argument("--known-only", action="store_true", help="ignore pop-up obstacles (plan on what is known at the start)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from onboard.danger.avoidance import choose_target, push_out
    from onboard.geometry.planar import buffer_polygon
    from onboard.mission.schema import load_scenario
    from onboard.planning.planners import plan
    from onboard.planning.visibility import StaticGraph

    s = load_scenario(args.scenario)
    if s.dimension == 3:
        return _run3d(args, s)
    start = np.array(parse_point(args.start, "--from")) if args.start else np.array(s.vehicles[0].position_m, dtype=float)
    polys = [p for p, o in zip(s.obstacle_polygons(), s.obstacles, strict=True) if not (args.known_only and o.popup)]
    buffered = [buffer_polygon(p, s.danger.buffer_m) for p in polys]
    if args.target:
        target = np.array(parse_point(args.target, "--to"))
    else:
        course = s.formation_model().velocity_enu_m_s()
        course = course / np.linalg.norm(course)
        # the goal past the whole field: look as far ahead as the farthest obstacle
        reach = max([float(np.max((b.vertices_m - start) @ course)) for b in buffered] + [s.danger.lookahead_m])
        target = push_out(choose_target(start, course, reach, s.danger.target_beyond_m, buffered), course, buffered)
    planner = args.planner or s.danger.planner
    t0 = time.perf_counter()
    graph = StaticGraph.build(buffered)
    t1 = time.perf_counter()
    result = plan(graph, start, target, planner)
    t2 = time.perf_counter()
    out = {
        "planner": planner,
        "status": str(result.status),
        # full precision (JSON floats round-trip): a waypoint rounded to 1 mm can sit inside a buffer
        "waypoints_m": [[float(x), float(y)] for x, y in result.waypoints_m],
        "length_m": float(result.length_m) if result.ok else None,
        "plan_ms": round((t2 - t1) * 1e3, 3),
        "graph_build_ms": round((t1 - t0) * 1e3, 3),
        "from_m": [float(start[0]), float(start[1])],
        "to_m": [float(target[0]), float(target[1])],
        "obstacles": len(buffered),
    }
    print(json.dumps(out))
    return 0 if result.ok else 1


def _run3d(args: argparse.Namespace, s: Scenario) -> int:
    """3-D scenarios: the plane-of-motion planner (``danger.planner3d_variant``) on the buffered cuboids."""
    import numpy as np

    from onboard.danger.modes3d import goal_past_boxes
    from onboard.geometry.cuboids import buffer_cuboid
    from onboard.planning.planner3d import Planner3dSettings, plan3d

    start = np.array(parse_point(args.start, "--from", 3)) if args.start else np.array(s.vehicles[0].position_m, dtype=float)
    buffered = [buffer_cuboid(c, s.danger.buffer_m) for c in s.cuboids()]
    if args.target:
        target = np.array(parse_point(args.target, "--to", 3))
    else:
        course = s.formation_model().velocity_enu_m_s() if s.in_formation else np.array(s.vehicles[0].velocity_m_s)
        course = course / np.linalg.norm(course)
        reach = max([float(np.max((c.vertices_m - start) @ course)) for c in buffered] + [s.danger.lookahead_m])
        target = goal_past_boxes(start, course, reach, s.danger.target_beyond_m, buffered)
    planner = args.planner or s.danger.planner
    t0 = time.perf_counter()
    res = plan3d(start, target, buffered, s.altitude_limits(),
                 Planner3dSettings(variant=s.danger.planner3d_variant, planner2d=planner))
    t1 = time.perf_counter()
    out = {"planner": f"plane-of-motion-{s.danger.planner3d_variant}+{planner}", **res.to_dict(),
           "plan_ms": round((t1 - t0) * 1e3, 3), "from_m": start.tolist(), "to_m": target.tolist(), "obstacles": len(buffered)}
    out["waypoints_m"] = [[float(v) for v in w] for w in out["waypoints_m"]]  # full precision, as in 2-D
    out["detail"] = str(out.get("detail", "")).replace("obstacles[", "space_matrix_m[")
    print(json.dumps(out))
    return 0 if out["status"] == "ok" else 1
