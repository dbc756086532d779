"""What the ground station sends a UAV besides raw telemetry: gains and map content.

Pure functions and small sans-IO classes (no sockets, no scipy):

* **Gains** (``UAVF_GAINS``, 56 float32 values per message): the world-frame
  safe-mode law ``u_w = -K_w x_w + u_ff`` (:class:`onboard.control.lqr.SafeModeGains`),
  flattened as ``[K_w row-major, u_ff]``.  :func:`gains_messages` splits it,
  :class:`GainsAssembler` collects one version and returns it complete.
  The onboard side then discretises the closed loop itself
  (:func:`closed_loop_transition`: one 17 x 17 matrix exponential by scaling
  and squaring, numpy only, once per gains version) -- the Riccati equation is
  never solved on board.
* **Map content**: an :class:`onboard.danger.modes.ObstacleMap` travels as a
  :class:`onboard.link.mapcodec.GroundMap` whose polygons are the raw
  obstacles and whose vertices / edges are every lane's planning graph, lane
  after lane.  The buffers (keep-out, zone, each lane's planning polygons) are
  re-derived on board (a handful of corners per obstacle); the graphs are not.
  :func:`ground_map_from_obstacle_map` (ground) and
  :func:`obstacle_map_from_ground_map` (UAV, through
  :meth:`onboard.planning.visibility.StaticGraph.from_arrays`, no graph construction)
  are inverses up to float32 rounding.
* **Only the lanes a UAV flies on**: UAV ``i`` plans on lane ``i`` and, through
  a narrow passage, on lane 0 (:func:`lanes_for_uav`); the other lanes'
  graphs are not sent to it (half the bytes or less).  Its other lanes keep
  their planning polygons with an empty graph.
* **Pop-up obstacles are derived on board**: the ground sends only the raw
  obstacle (:class:`onboard.link.mapcodec.ObstacleDelta`); the UAV adds
  it to its lanes with :meth:`onboard.planning.visibility.StaticGraph.add_obstacle`
  (:func:`derive_obstacle_map`), which equals a rebuild, and the whole-map
  CRC-32 proves the result is the ground's map.  For that both sides work on
  float32-exact obstacle corners (:func:`float32_polygon`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from onboard.danger.avoidance import DangerSettings
from onboard.danger.modes import Lane, ObstacleMap, lane_margin_m
from onboard.errors import GeometryError
from onboard.geometry.planar import ConvexPolygon, buffer_polygon
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.mapcodec import GroundMap, MapFormatError
from onboard.model.vehicle import fleet_model
from onboard.planning.visibility import GRAPH_FORMAT_VERSION, StaticGraph

__all__ = [
    "GAINS_PER_MESSAGE",
    "ReceivedGains",
    "gains_messages",
    "GainsAssembler",
    "closed_loop_transition",
    "expm",
    "ground_map_from_obstacle_map",
    "obstacle_map_from_ground_map",
    "lanes_for_uav",
    "float32_polygon",
    "derive_obstacle_map",
]

_log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]

#: A received graph vertex matches a planning-polygon corner derived on board within this, m
#: (float32 transport of coordinates up to ~10 km: ~1e-3 m).
MATCH_TOL_M = 0.01

#: Float values carried by one UAVF_GAINS message.
GAINS_PER_MESSAGE = 56


# ============================================================== gains
@dataclass(frozen=True)
class ReceivedGains:
    """A complete gains version as received (float32-exact values).

    Attributes
    ----------
    version:
        Gains version.
    k_w:
        ``(N dim, N 2dim)`` world-frame feedback, 1/s^2 and 1/s.
    u_ff:
        ``(N dim,)`` feedforward acceleration, m/s^2.
    """

    version: int
    k_w: FloatArray
    u_ff: FloatArray


def gains_messages(version: int, k_w: FloatArray, u_ff: FloatArray, target_system: int, target_component: int = 191) -> list[Any]:
    """Split ``[K_w row-major, u_ff]`` into UAVF_GAINS messages (ground side).

    Parameters
    ----------
    version:
        Gains version, 1 .. 2^32-1.
    k_w:
        ``(rows, cols)`` feedback matrix (rows, cols <= 255).
    u_ff:
        ``(ff_len,)`` feedforward (ff_len <= 255).
    target_system, target_component:
        The UAV's address.
    """
    k = np.asarray(k_w, dtype=float)
    ff = np.asarray(u_ff, dtype=float).reshape(-1)
    if k.ndim != 2 or max(k.shape) > 255 or len(ff) > 255:
        raise ValueError(f"gains of shape {k.shape} / {ff.shape} do not fit UAVF_GAINS")
    flat = np.concatenate([k.reshape(-1), ff]).astype(np.float32)
    out = []
    for off in range(0, len(flat), GAINS_PER_MESSAGE):
        chunk = flat[off : off + GAINS_PER_MESSAGE]
        values = list(map(float, chunk)) + [0.0] * (GAINS_PER_MESSAGE - len(chunk))
        out.append(
            mavlink.MAVLink_uavf_gains_message(
                target_system, target_component, int(version), off, k.shape[0], k.shape[1], len(ff), len(chunk), values
            )
        )
    return out


class GainsAssembler:
    """UAV side: collects the UAVF_GAINS messages of one version; never raises on bad input.

    Parameters
    ----------
    expected_shape:
        ``(rows, cols, ff_len)`` this UAV can use (from its configuration), or
        None to accept any consistent shape.
    """

    def __init__(self, expected_shape: tuple[int, int, int] | None = None) -> None:
        self.expected_shape = expected_shape
        self.current: ReceivedGains | None = None
        self.rejected = 0
        self._version = 0
        self._shape: tuple[int, int, int] | None = None
        self._values: NDArray[np.float64] | None = None
        self._have: NDArray[np.bool_] | None = None

    @property
    def current_version(self) -> int:
        """Version of the complete gains in use (0 = none)."""
        return self.current.version if self.current is not None else 0

    def on_message(self, msg: Any) -> ReceivedGains | None:
        """Handle one UAVF_GAINS message; returns the gains once a newer version is complete."""
        try:
            return self._on_message(msg)
        except (ValueError, TypeError, IndexError) as exc:  # malformed message: count, keep the old gains
            self._reject(f"malformed UAVF_GAINS: {exc}")
            return None

    def _reject(self, why: str) -> None:
        self.rejected += 1
        if self.rejected <= 5 or self.rejected % 100 == 0:
            _log.warning("gains rejected (#%d): %s", self.rejected, why)

    def _on_message(self, msg: Any) -> ReceivedGains | None:
        v = int(msg.version)
        if v <= self.current_version:
            return None  # repeat of what we have (the ground re-sends until it sees our status)
        shape = (int(msg.k_rows), int(msg.k_cols), int(msg.ff_len))
        if self.expected_shape is not None and shape != self.expected_shape:
            self._reject(f"version {v}: shape {shape}, this UAV needs {self.expected_shape}")
            return None
        total = shape[0] * shape[1] + shape[2]
        if total == 0:
            self._reject(f"version {v}: empty")
            return None
        if v != self._version or shape != self._shape:
            self._version, self._shape = v, shape
            self._values = np.zeros(total)
            self._have = np.zeros(total, dtype=bool)
        assert self._values is not None and self._have is not None
        off, count = int(msg.offset), int(msg.count)
        if count < 1 or count > GAINS_PER_MESSAGE or off + count > total:
            self._reject(f"version {v}: values [{off}, {off + count}) outside 0..{total}")
            return None
        vals = np.asarray(msg.values[:count], dtype=float)
        if not np.all(np.isfinite(vals)):
            self._reject(f"version {v}: non-finite values")
            return None
        self._values[off : off + count] = vals
        self._have[off : off + count] = True
        if not self._have.all():
            return None
        r, c, f = shape
        g = ReceivedGains(v, self._values[: r * c].reshape(r, c).copy(), self._values[r * c :].copy())
        self.current = g
        self._values = self._have = None
        self._version, self._shape = 0, None
        return g


def expm(a: FloatArray) -> FloatArray:
    """Matrix exponential by scaling and squaring with a degree-18 Taylor polynomial (numpy only).

    Accurate to a few ulps for the small, well-scaled closed-loop matrices of
    the safe mode (checked against ``scipy.linalg.expm`` in the tests).
    """
    a = np.asarray(a, dtype=float)
    norm = float(np.max(np.sum(np.abs(a), axis=1))) if a.size else 0.0
    s = max(0, int(np.ceil(np.log2(norm / 0.5))) if norm > 0.5 else 0)
    x = a / (2.0**s)
    term = np.eye(len(a))
    out = np.eye(len(a))
    for k in range(1, 19):
        term = term @ x / k
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


def closed_loop_transition(
    k_w: FloatArray, u_ff: FloatArray, n_vehicles: int, dim: int, dt_s: float
) -> tuple[FloatArray, FloatArray]:
    """Exact discrete closed loop ``x_w(k+1) = phi x_w(k) + gamma`` of ``u_w = -K_w x_w + u_ff``.

    The same discretisation as :func:`onboard.control.lqr.safe_mode_gains` (matrix
    exponential of the affine system over ``dt_s`` seconds), without scipy.
    """
    a_w, b_w = fleet_model(n_vehicles, dim)
    nx = a_w.shape[0]
    if np.shape(k_w) != (b_w.shape[1], nx) or np.shape(u_ff) != (b_w.shape[1],):
        raise ValueError(f"gains of shape {np.shape(k_w)}/{np.shape(u_ff)} do not fit {n_vehicles} UAVs in {dim}-D")
    aug = np.zeros((nx + 1, nx + 1))
    aug[:nx, :nx] = a_w - b_w @ np.asarray(k_w, dtype=float)
    aug[:nx, nx] = b_w @ np.asarray(u_ff, dtype=float)
    e = expm(aug * dt_s)
    return e[:nx, :nx], e[:nx, nx]


# ================================================================ map
def lanes_for_uav(index: int) -> tuple[int, ...]:
    """Lanes UAV ``index`` (0-based) plans on: its own and lane 0 (narrow-passage single file)."""
    return (0,) if index == 0 else (0, int(index))


def float32_polygon(poly: ConvexPolygon) -> ConvexPolygon:
    """``poly`` with float32-exact corners (what the link carries), so both ends derive the same buffers."""
    return ConvexPolygon(np.asarray(poly.vertices_m, dtype=np.float32).astype(np.float64))


def ground_map_from_obstacle_map(world: ObstacleMap, version: int, lanes: tuple[int, ...] | None = None) -> GroundMap:
    """Wire content of ``world`` (ground side).

    Polygons: the raw obstacles (the buffers are re-derived on board with the
    same :func:`onboard.geometry.planar.buffer_polygon`, a few corners each).
    Vertices / edges: the disjoint union of the planning graphs of ``lanes``
    (default: every lane), lane by lane (each lane's vertices are corners of
    that lane's planning polygons, which is how the UAV tells the lanes apart).
    """
    polys = [p.vertices_m for p in world.obstacles]
    verts: list[np.ndarray] = []
    edges: list[np.ndarray] = []
    base = 0
    keep = range(len(world.lanes)) if lanes is None else sorted(set(lanes))
    for li in keep:
        g = world.lanes[li].graph
        if g.n_nodes:
            verts.append(g.nodes_m)
            edges.append(np.asarray(g.edges, dtype=np.int64).reshape(-1, 2) + base)
        base += g.n_nodes
    v = np.vstack(verts) if verts else np.zeros((0, 2))
    e = np.vstack(edges) if edges else np.zeros((0, 2), dtype=np.int64)
    return GroundMap.build(version, polys, v, e)


def obstacle_map_from_ground_map(m: GroundMap, settings: DangerSettings, buffer_m: float, n_lanes: int) -> ObstacleMap:
    """Rebuild the :class:`ObstacleMap` a UAV flies on from received content (no graph construction).

    Parameters
    ----------
    m:
        Received, CRC-verified content.
    settings, buffer_m:
        The danger-mode settings and buffer width (m) of the mission (the same
        on the ground and on board).
    n_lanes:
        Lanes (= UAVs) in the map.

    Raises
    ------
    MapFormatError
        A polygon is not convex, a graph vertex is not a corner of a planning
        polygon, an edge joins two lanes, or a lane's graph is inconsistent.
    """
    try:
        obstacles = tuple(ConvexPolygon(np.asarray(p, dtype=float)) for p in m.polygons)
        keep = tuple(buffer_polygon(o, buffer_m) for o in obstacles)
        zone_w = buffer_m + settings.path_margin_m + settings.corridor_half_width_m
        zone = tuple(buffer_polygon(o, zone_w) for o in obstacles)
        margins = [lane_margin_m(settings, i) for i in range(n_lanes)]
        planning = [tuple(buffer_polygon(o, buffer_m + mg) for o in obstacles) for mg in margins]
    except (GeometryError, ValueError) as exc:
        raise MapFormatError(f"map v{m.version}: invalid obstacle: {exc}") from None
    verts = np.asarray(m.vertices, dtype=float).reshape(-1, 2)
    lane_of = np.full(len(verts), -1, dtype=np.int64)
    obst_of = np.zeros(len(verts), dtype=np.int64)
    vert_of = np.zeros(len(verts), dtype=np.int64)
    corners = []  # (lane, obstacle, vertex, x, y)
    for li, polys in enumerate(planning):
        for oi, p in enumerate(polys):
            for vi, xy in enumerate(p.vertices_m):
                corners.append((li, oi, vi, xy[0], xy[1]))
    if len(verts):
        if not corners:
            raise MapFormatError(f"map v{m.version}: graph vertices but no obstacles")
        c = np.array(corners)
        for j, xy in enumerate(verts):
            d = np.hypot(c[:, 3] - xy[0], c[:, 4] - xy[1])
            k = int(np.argmin(d))
            if d[k] > MATCH_TOL_M:
                raise MapFormatError(f"map v{m.version}: graph vertex {j} {xy.tolist()} is not a planning-polygon corner")
            lane_of[j], obst_of[j], vert_of[j] = int(c[k, 0]), int(c[k, 1]), int(c[k, 2])
        if np.any(np.diff(lane_of) < 0):
            raise MapFormatError(f"map v{m.version}: graph vertices are not grouped lane by lane")
    edges = np.asarray(m.edges, dtype=np.int64).reshape(-1, 2)
    if len(edges) and np.any(lane_of[edges[:, 0]] != lane_of[edges[:, 1]]):
        raise MapFormatError(f"map v{m.version}: an edge joins two lanes")
    lanes = []
    for li, polys in enumerate(planning):
        idx = np.nonzero(lane_of == li)[0]
        base = int(idx[0]) if len(idx) else 0
        sel = edges[lane_of[edges[:, 0]] == li] - base if len(edges) else np.zeros((0, 2), dtype=np.int64)
        nodes = np.array([polys[o].vertices_m[v] for o, v in zip(obst_of[idx], vert_of[idx], strict=True)]).reshape(-1, 2)
        d = nodes[sel[:, 1]] - nodes[sel[:, 0]] if len(sel) else np.zeros((0, 2))
        data = {
            "format": GRAPH_FORMAT_VERSION,
            "polygons_m": [p.to_list() for p in polys],
            "node_obstacle": obst_of[idx].tolist(),
            "node_vertex": vert_of[idx].tolist(),
            "edges": sel.tolist(),
            "lengths_m": np.hypot(d[:, 0], d[:, 1]).tolist(),
        }
        try:
            graph = StaticGraph.from_arrays(data)
        except GeometryError as exc:
            raise MapFormatError(f"map v{m.version}: lane {li}: inconsistent graph: {exc}") from None
        lanes.append(Lane(margins[li], polys, graph))
    return ObstacleMap(obstacles, keep, zone, tuple(lanes), m.version)


def _nodeless_graph(polys: tuple[ConvexPolygon, ...]) -> StaticGraph:
    """A graph of ``polys`` without nodes: a lane whose graph this UAV does not hold."""
    return StaticGraph.from_arrays({"format": GRAPH_FORMAT_VERSION, "polygons_m": [p.to_list() for p in polys],
                                    "node_obstacle": [], "node_vertex": [], "edges": [], "lengths_m": []})


def derive_obstacle_map(
    world: ObstacleMap, obstacles: tuple[ConvexPolygon, ...], settings: DangerSettings, buffer_m: float,
    lanes: tuple[int, ...], version: int,
) -> ObstacleMap:
    """``world`` with pop-up ``obstacles`` added, computed on board (as :func:`onboard.danger.modes.add_obstacle`).

    Only the graphs of ``lanes`` are updated (incrementally,
    :meth:`~onboard.planning.visibility.StaticGraph.add_obstacle`, equal to a rebuild);
    the other lanes get their planning polygons and an empty graph.

    Parameters
    ----------
    world:
        The map in use.
    obstacles:
        New raw obstacles (float32-exact corners, as received).
    settings, buffer_m:
        The mission's danger settings and buffer width, m.
    lanes:
        Lanes whose graphs this UAV holds (:func:`lanes_for_uav`).
    version:
        Version of the result.
    """
    held = set(lanes)
    obs, keep, zone = list(world.obstacles), list(world.keep_out), list(world.zone)
    new_lanes = list(world.lanes)
    zone_w = buffer_m + settings.path_margin_m + settings.corridor_half_width_m
    for ob in obstacles:
        obs.append(ob)
        keep.append(buffer_polygon(ob, buffer_m))
        zone.append(buffer_polygon(ob, zone_w))
        for li, lane in enumerate(new_lanes):
            p = buffer_polygon(ob, buffer_m + lane.margin_m)
            graph = lane.graph.add_obstacle(p) if li in held else None
            new_lanes[li] = Lane(lane.margin_m, lane.planning + (p,), graph if graph is not None else lane.graph)
    for li, lane in enumerate(new_lanes):
        if li not in held:
            new_lanes[li] = Lane(lane.margin_m, lane.planning, _nodeless_graph(lane.planning))
    return ObstacleMap(tuple(obs), tuple(keep), tuple(zone), tuple(new_lanes), int(version))
