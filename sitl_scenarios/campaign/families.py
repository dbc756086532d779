"""Scene families of the safety campaign: random scenario documents and their oracles (no I/O).

A scene is the same mapping a scenario YAML file holds (:attr:`SceneSpec.document`), validated by the project's
loader (:func:`onboard.mission.schema.parse_scenario`) exactly like a file, plus an *oracle*: whether the
geometry admits a solution, decided independently of the flight stack (see ``docs/campaign.md``).

Scenes are a pure function of ``(family, campaign seed, index)``: :func:`scene_seed` hashes the three into one
32-bit scene seed and :func:`make_scene` draws the scene from ``(family, scene seed)`` alone, so a failing scene
is named ``<family>-<scene seed>`` and redrawn from that name.

Frame: local ENU (x east, y north, z up), metres, seconds; courses are compass degrees (90 = east).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from onboard.mission.schema import Scenario, parse_scenario

__all__ = [
    "FAMILIES",
    "SceneSpec",
    "SEPARATION_MIN_M",
    "BUFFER_M",
    "scene_seed",
    "make_scene",
    "min_turn_radius_m",
    "pair_escapable",
]

#: Family names, in the order a campaign of ``all`` runs them.
FAMILIES: tuple[str, ...] = ("assembly", "field", "gap", "enclosure", "encounter", "cuboids3d")
#: Separation criterion of every scene (issue 11: 8 m for fixed-wing scenes), m.
SEPARATION_MIN_M = 8.0
#: Obstacle buffer of every scene (the paper's 4 m), m.
BUFFER_M = 4.0
#: 2-D limits of every fixed-wing scene (the paper's Section IV: 17.9-35.7 m/s, 4.9 m/s^2).
LIMITS_2D: dict[str, float] = {"speed_min_m_s": 17.9, "speed_max_m_s": 35.7, "accel_max_m_s2": 4.9}
#: 3-D limits (as formation3d.yaml) with a 150 m ceiling, so that a wall can close the sky.
LIMITS_3D: dict[str, float] = {"speed_min_m_s": 8.0, "speed_max_m_s": 25.0, "accel_max_m_s2": 4.9, "climb_max_m_s": 5.0,
                               "descent_max_m_s": 4.0, "altitude_min_m": 5.0, "altitude_max_m": 150.0}
_FAMILY_KEY = {name: k + 1 for k, name in enumerate(FAMILIES)}

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SceneSpec:
    """One drawn scene.

    Attributes
    ----------
    family:
        One of :data:`FAMILIES`.
    seed:
        Scene seed (the scene is ``make_scene(family, seed)``).
    document:
        The scenario mapping (what a YAML file holds).
    solvable:
        The oracle's answer: the geometry admits a solution (a path to the goal the fleet can fly).
    oracle:
        How the oracle decided, one line.
    params:
        Generator parameters and oracle figures (JSON-ready), e.g. the gap's free width.
    index:
        Index in its campaign (-1 when drawn from the scene seed alone).
    """

    family: str
    seed: int
    document: dict[str, Any]
    solvable: bool
    oracle: str
    params: dict[str, Any] = field(default_factory=dict)
    index: int = -1

    @property
    def name(self) -> str:
        """``<family>-<seed>``: the failing file's stem."""
        return f"{self.family}-{self.seed}"

    def scenario(self) -> Scenario:
        """The validated scenario (the project's loader, as for a file)."""
        return parse_scenario(copy.deepcopy(self.document), f"<campaign {self.name}>")


def scene_seed(family: str, seed: int, index: int) -> int:
    """Scene seed of scene ``index`` of a campaign of ``family`` with seed ``seed`` (a 32-bit integer)."""
    _check_family(family)
    ss = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, _FAMILY_KEY[family], int(index)])
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def min_turn_radius_m(speed_m_s: float, accel_m_s2: float) -> float:
    """Radius of the tightest level turn at ``speed_m_s`` with lateral acceleration ``accel_m_s2``, m: v^2 / a."""
    return speed_m_s**2 / accel_m_s2


def make_scene(family: str, seed: int, *, duration_s: float | None = None, index: int = -1) -> SceneSpec:
    """Draw scene ``seed`` of ``family``.

    Parameters
    ----------
    family:
        One of :data:`FAMILIES`.
    seed:
        Scene seed (:func:`scene_seed`), >= 0.
    duration_s:
        If given, the flight's duration (s) instead of the family's (which lets the fleet pass the obstacles).
    index:
        Campaign index, recorded only.

    Raises
    ------
    ValueError
        Unknown family.
    """
    _check_family(family)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), _FAMILY_KEY[family], 0xCA4B]))
    doc, solvable, oracle, params = _plain(_GENERATORS[family](rng))
    doc = {"name": f"campaign-{family}-{seed}",
           "description": f"uavf campaign scene {family}-{seed}: {params.pop('what')}", **doc}
    if duration_s is not None:
        doc["duration_s"] = float(duration_s)
    return SceneSpec(family, int(seed), doc, bool(solvable), oracle, params, index)


def _plain(x: Any) -> Any:
    """``x`` with numpy scalars as Python numbers (YAML- and JSON-ready)."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return type(x)(_plain(v) for v in x)
    if isinstance(x, np.generic):
        return x.item()
    return x


def _check_family(family: str) -> None:
    if family not in _FAMILY_KEY:
        raise ValueError(f"unknown family {family!r}; expected one of {', '.join(FAMILIES)} or all")


# -- helpers ---------------------------------------------------------------------------------------------------

def _r(x: float, nd: int = 2) -> float:
    return float(round(float(x), nd))


def _pt(p: Any) -> list[float]:
    return [_r(c) for c in p]


def _heading(course_deg: float) -> FloatArray:
    """Unit ENU vector of a compass course."""
    c = math.radians(course_deg)
    return np.array([math.sin(c), math.cos(c)])


def _strip(centre: FloatArray, along: FloatArray, length_m: float, thickness_m: float) -> list[list[float]]:
    """Corners of a rectangle of ``length_m`` along unit ``along`` and ``thickness_m`` across, centred at ``centre``."""
    n = np.array([-along[1], along[0]])
    a, t = along * length_m / 2, n * thickness_m / 2
    return [_pt(centre - a - t), _pt(centre + a - t), _pt(centre + a + t), _pt(centre - a + t)]


def _fleet(rng: np.random.Generator, n: int, shape: str, spacing_m: float, course_deg: float, speed_m_s: float,
           jitter_m: float, z_m: float | None = None) -> list[dict[str, Any]]:
    """UAVs near their formation slots around the origin, flying the course (slot + uniform jitter)."""
    from onboard.model.formation import shape_offsets

    off = shape_offsets(shape, n, spacing_m)
    fwd = _heading(course_deg)
    right = np.array([fwd[1], -fwd[0]])
    out = []
    for i in range(n):
        p = off[i, 0] * fwd + off[i, 1] * right + rng.uniform(-jitter_m, jitter_m, size=2)
        v = fwd * speed_m_s
        pos = _pt(p) + ([_r(z_m + rng.uniform(-jitter_m, jitter_m))] if z_m is not None else [])
        vel = _pt(v) + ([0.0] if z_m is not None else [])
        out.append({"id": i + 1, "position_m": pos, "velocity_m_s": vel})
    return out


def _small_formation(rng: np.random.Generator) -> tuple[int, str]:
    n = int(rng.integers(2, 5))
    return n, ("square" if n == 4 and rng.random() < 0.5 else str(rng.choice(["line_abreast", "in_trail"])))


def _criteria(obstacles: bool) -> dict[str, float]:
    c = {"separation_min_m": SEPARATION_MIN_M}
    if obstacles:
        c["obstacle_clearance_min_m"] = BUFFER_M
    return c


def _exact_path_2d(obstacles: list[list[list[float]]], start_m: FloatArray, goal_m: FloatArray) -> tuple[bool, float]:
    """The exact planner (Dijkstra on the visibility graph) on the buffered map: (path found, length m)."""
    from onboard.geometry.planar import ConvexPolygon, buffer_polygon
    from onboard.planning.planners import plan
    from onboard.planning.visibility import StaticGraph

    buffered = [buffer_polygon(ConvexPolygon(v), BUFFER_M) for v in obstacles]
    res = plan(StaticGraph.build(buffered), start_m, goal_m, planner="dijkstra")
    return bool(res.ok), float(res.length_m)


def pair_escapable(p_m: FloatArray, v_m_s: FloatArray, accel_m_s2: float, separation_m: float) -> bool:
    """First-order escape test of two UAVs (open sky): can they keep ``separation_m`` apart?

    Under constant velocity the pair's closest approach is ``d_cpa`` at ``t_cpa`` (relative position ``p_m`` and
    velocity ``v_m_s``).  Turning away from each other, each at ``accel_m_s2`` across its track, adds about
    ``0.5 * (2 a) * t_cpa^2`` of miss distance by then.  Escapable when the pair is diverging and apart already,
    or ``d_cpa + a t_cpa^2 >= separation_m``.  An approximation (straight-line relative motion, no speed floor),
    documented in docs/campaign.md.
    """
    d0 = float(np.linalg.norm(p_m))
    vv = float(v_m_s @ v_m_s)
    t_cpa = -float(p_m @ v_m_s) / vv if vv > 1e-12 else 0.0  # no relative motion: the distance stays
    if t_cpa <= 0.0:
        return d0 >= separation_m
    d_cpa = float(np.linalg.norm(p_m + v_m_s * t_cpa))
    return d_cpa + accel_m_s2 * t_cpa**2 >= separation_m


def _escapable_pairs(vehicles: list[dict[str, Any]], accel_m_s2: float) -> tuple[int, int]:
    """(pairs that fail :func:`pair_escapable`, pairs) of a fleet's initial states."""
    p = np.array([v["position_m"] for v in vehicles], dtype=float)
    v = np.array([v["velocity_m_s"] for v in vehicles], dtype=float)
    bad = total = 0
    for i in range(len(p)):
        for j in range(i + 1, len(p)):
            total += 1
            bad += not pair_escapable(p[j] - p[i], v[j] - v[i], accel_m_s2, SEPARATION_MIN_M)
    return bad, total


def _rect_corners(r: list[float]) -> list[list[float]]:
    return [[r[0], r[1]], [r[2], r[1]], [r[2], r[3]], [r[0], r[3]]]


# -- families --------------------------------------------------------------------------------------------------

Generated = tuple[dict[str, Any], bool, str, dict[str, Any]]


def _assembly(rng: np.random.Generator) -> Generated:
    """Scattered starts for every formation shape, 2-16 UAVs, open sky (safe mode only)."""
    n = int(rng.integers(2, 17))
    shapes = ["line_abreast", "in_trail", "wedge", "custom"] + (["square", "square"] if n == 4 else [])
    shape = str(rng.choice(shapes))
    spacing = _r(rng.uniform(12.0, 40.0), 1)
    course = _r(rng.uniform(0.0, 360.0), 1)
    speed = 25.0
    formation: dict[str, Any] = {"shape": shape, "spacing_m": spacing, "course_deg": course, "speed_m_s": speed}
    if shape == "wedge":
        formation["wedge_half_angle_deg"] = _r(rng.uniform(25.0, 65.0), 1)
    if shape == "custom":  # n distinct cells of a square lattice of pitch spacing_m
        k = math.isqrt(n - 1) + 2
        cells = rng.choice(k * k, size=n, replace=False)
        formation["offsets_m"] = [[_r(-(c // k) * spacing), _r((c % k - (k - 1) / 2) * spacing)] for c in cells]
    start_gap_m = 15.0  # starts at least this far apart (above the 8 m criterion: nobody starts too close)
    radius = _r(rng.uniform(40.0, 80.0) * math.sqrt(n), 1)
    pos: list[FloatArray] = []
    while len(pos) < n:
        p = rng.uniform(-radius, radius, size=2)
        if np.hypot(*p) <= radius and all(np.hypot(*(p - q)) >= start_gap_m for q in pos):
            pos.append(p)
    vehicles: list[dict[str, Any]] = []
    for i, p in enumerate(pos):
        h = _heading(course + rng.uniform(-60.0, 60.0)) * rng.uniform(20.0, 30.0)
        vehicles.append({"id": i + 1, "position_m": _pt(p), "velocity_m_s": _pt(h)})
    sep0 = min(math.dist(a["position_m"], b["position_m"]) for k, a in enumerate(vehicles) for b in vehicles[k + 1:])
    doc = {"duration_s": 60.0, "vehicles": vehicles, "formation": formation, "limits": dict(LIMITS_2D),
           "danger": {"buffer_m": BUFFER_M}, "criteria": _criteria(False)}
    bad, pairs = _escapable_pairs(vehicles, LIMITS_2D["accel_max_m_s2"])
    return doc, bad == 0, "open sky: every pair of starts passes the first-order escape test (pair_escapable)", {
        "what": f"{n} UAVs assemble a {shape} from scattered starts", "n_uav": n, "shape": shape,
        "scatter_radius_m": radius, "start_separation_m": _r(sep0, 3), "pairs_not_escapable": bad, "pairs": pairs}


def _random_convex(rng: np.random.Generator, centre: FloatArray, size_m: float) -> list[list[float]]:
    from onboard.geometry.planar import convex_hull

    while True:
        k = int(rng.integers(3, 9))
        ang = rng.uniform(0.0, 2 * math.pi, size=k)
        rad = size_m / 2 * rng.uniform(0.5, 1.0, size=k)
        pts = centre + np.c_[rad * np.cos(ang), rad * np.sin(ang)]
        try:
            hull = convex_hull(np.round(pts, 2))
        except Exception:  # noqa: BLE001 -- a degenerate draw (collinear points): draw again
            continue
        v = hull.vertices_m
        area = 0.5 * abs(float(np.dot(v[:, 0], np.roll(v[:, 1], -1)) - np.dot(v[:, 1], np.roll(v[:, 0], -1))))
        if len(v) >= 3 and area >= 0.1 * size_m**2:
            return [_pt(p) for p in v]


def _field(rng: np.random.Generator) -> Generated:
    """0-100 rectangles and convex polygons between x = 500 and 1700 m, |y| <= 400 m, some pop-ups."""
    n, shape = _small_formation(rng)
    k_obs = int(rng.integers(0, 101))
    popup_p = float(rng.uniform(0.0, 0.4))
    obstacles: list[dict[str, Any]] = []
    corners: list[list[list[float]]] = []
    for k in range(k_obs):
        c = rng.uniform((500.0, -400.0), (1700.0, 400.0))
        size = float(rng.uniform(15.0, 70.0))
        ob: dict[str, Any] = {"id": f"O{k + 1:03d}"}
        if rng.random() < 0.5:
            wh = rng.uniform(15.0, 70.0, size=2)
            r = [_r(c[0] - wh[0] / 2), _r(c[1] - wh[1] / 2), _r(c[0] + wh[0] / 2), _r(c[1] + wh[1] / 2)]
            ob["rectangle_m"] = r
            corners.append(_rect_corners(r))
        else:
            ob["polygon_m"] = _random_convex(rng, c, size)
            corners.append(ob["polygon_m"])
        if rng.random() < popup_p:
            ob["popup"] = True
        obstacles.append(ob)
    vehicles = _fleet(rng, n, shape, 20.0, 90.0, 25.0, 4.0)
    start = np.mean([v["position_m"] for v in vehicles], axis=0)
    goal = np.array([2000.0, start[1]])
    found, length = _exact_path_2d(corners, start, goal) if corners else (True, float(np.hypot(*(goal - start))))
    doc = {"duration_s": 85.0, "vehicles": vehicles,
           "formation": {"shape": shape, "spacing_m": 20.0, "course_deg": 90.0, "speed_m_s": 25.0},
           "limits": dict(LIMITS_2D), "obstacles": obstacles, "danger": {"buffer_m": BUFFER_M},
           "criteria": _criteria(bool(obstacles))}
    return doc, found, "exact planner (dijkstra) on the buffered map, fleet centre to (2000 m, y0)", {
        "what": f"{n} UAVs ({shape}) cross a field of {k_obs} obstacles", "n_uav": n, "n_obstacles": k_obs,
        "n_popups": sum(1 for o in obstacles if o.get("popup")), "oracle_path_m": _r(length, 1) if found else None}


def _gap(rng: np.random.Generator) -> Generated:
    """Two long walls on one line at a random angle to the course, with a gap of random offset and width."""
    n, shape = _small_formation(rng)
    lim = LIMITS_2D
    x0 = float(rng.uniform(700.0, 1000.0))  # where the wall line crosses the course line
    phi = math.radians(float(rng.uniform(35.0, 145.0)))  # wall line vs the course (90: perpendicular)
    u = np.array([math.cos(phi), math.sin(phi)])
    offset = float(rng.uniform(-150.0, 150.0))  # gap centre along the wall from the course line
    if rng.random() < 0.15:  # closed by the buffers: no solution
        width = 2 * BUFFER_M * float(rng.uniform(0.3, 1.0))
    else:  # open: free width 1-80 m, log-uniform (many narrow gaps)
        width = 2 * BUFFER_M + math.exp(rng.uniform(0.0, math.log(80.0)))
    width = _r(width)
    thick = float(rng.uniform(10.0, 40.0))
    g = np.array([x0, 0.0]) + offset * u
    half_len = 3000.0  # the route around an end is out of reach of the flight (speed_max x duration < 2.5 km)
    walls = [{"id": "wall_a", "polygon_m": _strip(g + u * (width / 2 + half_len / 2), u, half_len, thick)},
             {"id": "wall_b", "polygon_m": _strip(g - u * (width / 2 + half_len / 2), u, half_len, thick)}]
    vehicles = _fleet(rng, n, shape, 20.0, 90.0, 25.0, 4.0)
    duration = _r(math.ceil((g[0] + 450.0) / 25.0), 0)
    r_min = min_turn_radius_m(lim["speed_min_m_s"], lim["accel_max_m_s2"])
    free = width - 2 * BUFFER_M
    lineup_available = float(g[0] - thick)  # along-course room before the gap
    lineup_needed = 2 * r_min + abs(offset * u[1])  # turn to the gap normal and back, plus the lateral shift
    solvable = free > 0.0 and lineup_available >= lineup_needed
    doc = {"duration_s": duration, "vehicles": vehicles,
           "formation": {"shape": shape, "spacing_m": 20.0, "course_deg": 90.0, "speed_m_s": 25.0},
           "limits": dict(lim), "obstacles": walls, "danger": {"buffer_m": BUFFER_M}, "criteria": _criteria(True)}
    return doc, solvable, ("free width of the buffered gap > 0 and room to line up (>= 2 r_min + lateral shift); "
                           "walls longer than the flight's reach"), {
        "what": f"{n} UAVs ({shape}), gap {width:.1f} m wide at {math.degrees(phi):.0f} deg, offset {offset:.0f} m",
        "n_uav": n, "wall_angle_deg": _r(math.degrees(phi), 1), "gap_offset_m": _r(offset, 1), "gap_width_m": width,
        "gap_free_width_m": _r(free, 2), "wall_thickness_m": _r(thick, 1), "turn_radius_min_m": _r(r_min, 1),
        "lineup_available_m": _r(lineup_available, 1), "lineup_needed_m": _r(lineup_needed, 1)}


def _enclosure(rng: np.random.Generator) -> Generated:
    """Unreachable goal: a closed box of walls around the fleet, or a dead-end corridor around the course."""
    n, shape = _small_formation(rng)
    lim = LIMITS_2D
    thick = float(rng.uniform(10.0, 30.0))
    r_min = min_turn_radius_m(lim["speed_min_m_s"], lim["accel_max_m_s2"])
    east, north = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    if rng.random() < 0.5:
        kind = "box"
        psi = math.radians(float(rng.uniform(0.0, 90.0)))
        e1 = np.array([math.cos(psi), math.sin(psi)])
        e2 = np.array([-e1[1], e1[0]])
        a, b = (float(x) for x in rng.uniform(70.0, 500.0, size=2))
        # the fleet starts in the west of the box's inscribed circle, flying east, its last UAV >= 30 m inside it
        centre = np.array([max(0.0, min(a, b) - 30.0 - 20.0 * n), 0.0])
        walls = [_strip(centre + e2 * (b + thick / 2), e1, 2 * (a + thick), thick),
                 _strip(centre - e2 * (b + thick / 2), e1, 2 * (a + thick), thick),
                 _strip(centre + e1 * (a + thick / 2), e2, 2 * b, thick),
                 _strip(centre - e1 * (a + thick / 2), e2, 2 * b, thick)]
        circle = min(a, b) - BUFFER_M
        what = f"a {2 * a:.0f} x {2 * b:.0f} m box at {math.degrees(psi):.0f} deg around the fleet"
    else:
        kind = "dead_end"
        half_w = float(rng.uniform(60.0, 400.0))
        depth = float(rng.uniform(300.0, 900.0))  # end wall this far ahead
        back = 2500.0  # the side walls reach behind the start beyond the flight's reach
        centre = np.array([(depth - back) / 2, 0.0])
        walls = [_strip(centre + north * (half_w + thick / 2), east, depth + back, thick),
                 _strip(centre - north * (half_w + thick / 2), east, depth + back, thick),
                 _strip(np.array([depth + thick / 2, 0.0]), north, 2 * half_w + 2 * thick, thick)]
        circle = half_w - BUFFER_M
        what = f"a dead-end corridor {2 * half_w:.0f} m wide, closed {depth:.0f} m ahead"
    obstacles = [{"id": f"wall_{k + 1}", "polygon_m": w} for k, w in enumerate(walls)]
    vehicles = _fleet(rng, n, shape, 20.0, 90.0, 25.0, 4.0)
    doc = {"duration_s": 90.0, "vehicles": vehicles,
           "formation": {"shape": shape, "spacing_m": 20.0, "course_deg": 90.0, "speed_m_s": 25.0},
           "limits": dict(lim), "obstacles": obstacles, "danger": {"buffer_m": BUFFER_M}, "criteria": _criteria(True)}
    return doc, False, "none: the goal ahead is enclosed (no path within the flight's reach)", {
        "what": f"{n} UAVs ({shape}) in {what}", "n_uav": n, "kind": kind, "wall_thickness_m": _r(thick, 1),
        "largest_circle_m": _r(circle, 1), "turn_radius_min_m": _r(r_min, 1), "holding_fits": bool(circle >= r_min)}


def _encounter(rng: np.random.Generator) -> Generated:
    """2-4 UAVs on their own courses (no formation) converging on one point: crossing and head-on groups."""
    n = int(rng.integers(2, 5))
    lim = LIMITS_2D
    t_meet = float(rng.uniform(20.0, 35.0))
    base = float(rng.uniform(0.0, 360.0))
    headings = [base]
    while len(headings) < n:
        h = base + (180.0 if rng.random() < 0.3 else float(rng.uniform(30.0, 330.0)))
        if all(abs((h - q + 180.0) % 360.0 - 180.0) >= 30.0 for q in headings):
            headings.append(h % 360.0)
    prio = [int(p) for p in rng.permutation(n) + 1]
    vehicles = []
    for i, h in enumerate(headings):
        d = _heading(h)
        v = float(rng.uniform(20.0, 30.0))
        miss = float(rng.uniform(-15.0, 15.0))
        p = -d * v * t_meet + np.array([-d[1], d[0]]) * miss
        vehicles.append({"id": i + 1, "position_m": _pt(p), "velocity_m_s": _pt(d * v), "priority": prio[i]})
    yielding = str(rng.choice(["higher_index", "lower_index"]))
    doc = {"duration_s": _r(math.ceil(t_meet + 25.0), 0), "vehicles": vehicles, "formation": {"shape": "none"},
           "limits": dict(lim), "danger": {"yielding": yielding}, "criteria": _criteria(False)}
    bad, pairs = _escapable_pairs(vehicles, lim["accel_max_m_s2"])
    return doc, bad == 0, "open sky: every pair passes the first-order escape test (pair_escapable)", {
        "what": f"{n} UAVs converge at t = {t_meet:.0f} s", "n_uav": n, "t_meet_s": _r(t_meet, 2),
        "headings_deg": [_r(h, 1) for h in headings], "yielding": yielding, "pairs_not_escapable": bad, "pairs": pairs}


def _cuboids3d(rng: np.random.Generator) -> Generated:
    """3-D cuboid fields under a 150 m ceiling; a quarter are closed boxes of walls above the ceiling."""
    from onboard.geometry.cuboids import AltitudeLimits, Cuboid, buffer_cuboid
    from onboard.planning.planner3d_exact import reference_path

    n = int(rng.integers(2, 4))
    shape = str(rng.choice(["line_abreast", "in_trail"]))
    lim = LIMITS_3D
    z0 = float(rng.uniform(30.0, 70.0))
    vehicles = _fleet(rng, n, shape, 20.0, 90.0, 15.0, 3.0, z_m=z0)
    top = lim["altitude_max_m"] + 30.0
    rows: list[list[float]] = []
    if rng.random() < 0.25:
        kind = "box"
        a, b = (float(x) for x in rng.uniform(60.0, 300.0, size=2))
        t = float(rng.uniform(10.0, 25.0))
        cx = a - 40.0 if a > 80.0 else 0.0
        rows = [[cx - a - t, cx + a + t, b, b + t, 0.0, top], [cx - a - t, cx + a + t, -b - t, -b, 0.0, top],
                [cx + a, cx + a + t, -b, b, 0.0, top], [cx - a - t, cx - a, -b, b, 0.0, top]]
        duration = 60.0
        what = f"a closed {2 * a:.0f} x {2 * b:.0f} m box of walls above the ceiling"
    else:
        kind = "field"
        for _ in range(int(rng.integers(0, 16))):
            c = rng.uniform((250.0, -250.0), (900.0, 250.0))
            wx, wy = rng.uniform(20.0, 80.0, size=2)
            h = float(rng.uniform(20.0, 190.0))  # some above the ceiling: around, not over
            rows.append([c[0] - wx / 2, c[0] + wx / 2, c[1] - wy / 2, c[1] + wy / 2, 0.0, h])
        duration = 75.0
        what = f"{len(rows)} cuboids"
    rows = [[_r(x) for x in r] for r in rows]
    start = np.mean([v["position_m"] for v in vehicles], axis=0)
    goal = np.array([1050.0, start[1], start[2]])
    if rows:
        cubs = [buffer_cuboid(Cuboid(*r), BUFFER_M) for r in rows]
        res = reference_path(start, goal, cubs, AltitudeLimits(ground_z_m=lim["altitude_min_m"],
                                                               ceiling_z_m=lim["altitude_max_m"]))
        found, length = bool(res.ok), float(res.length_m)
    else:
        found, length = True, float(np.linalg.norm(goal - start))
    doc = {"dimension": 3, "duration_s": duration, "vehicles": vehicles,
           "formation": {"shape": shape, "spacing_m": 20.0, "course_deg": 90.0, "speed_m_s": 15.0},
           "limits": dict(lim), "space_matrix_m": rows, "danger": {"buffer_m": BUFFER_M}, "criteria": _criteria(bool(rows))}
    return doc, found, "near-exact 3-D reference planner on the buffered cuboids within the altitude band", {
        "what": f"{n} UAVs ({shape}) at {z0:.0f} m among {what}", "n_uav": n, "kind": kind, "n_cuboids": len(rows),
        "oracle_path_m": _r(length, 1) if found else None}


_GENERATORS: dict[str, Callable[[np.random.Generator], Generated]] = {
    "assembly": _assembly, "field": _field, "gap": _gap, "enclosure": _enclosure, "encounter": _encounter,
    "cuboids3d": _cuboids3d,
}
