"""Near-exact 3-D shortest path among cuboids: the reference for the plane-of-motion planner.

Why edges
---------
Among convex polyhedral obstacles a shortest path is a polyline whose interior
vertices lie on obstacle *edges* (it never bends in the interior of a face or
in free space).  Here the obstacles are the buffered cuboids, and the ground /
ceiling are limits: a path may bend where a cuboid edge meets the ground or the
ceiling, or where it leaves another cuboid.  Every cuboid edge is therefore
clipped to the altitude limits and cut where it enters other cuboids, and each
remaining *free interval* is sampled.

Method
------
1. Nodes: on every free interval of every buffered cuboid edge, both interval
   end points (this includes the cuboid vertices) and evenly spaced points at
   most ``spacing_m`` apart; nodes on walls are dropped; coincident nodes merged.
2. A* with the Euclidean heuristic (consistent, so the result equals Dijkstra)
   on the visibility graph of nodes + start + target.  Edges are evaluated
   lazily: when a node is settled, only the segments that would improve a
   tentative distance are tested, vectorised (slab test,
   :meth:`onboard.geometry.cuboids.BoxSet.segments_blocked`).
3. Refinement: each bend point slides along its free edge interval to the
   position minimising ``|prev - q| + |q - next|`` (convex along a line;
   golden-section search), accepted only if both segments stay free; sweeps
   until the length improves by less than 1e-9 m.

Error bound
-----------
The result is a feasible path, so ``L_ref >= L*``.  Let the shortest path have
``m`` bends on edges.  Moving each bend to the nearest sample on its edge moves
it at most ``spacing_m / 2`` and lengthens the two adjacent segments by at most
that much each, so if the moved polyline is still free,
``L_graph <= L* + m * spacing_m``; refinement only shortens it further
(``L_ref <= L_graph``).  The moved polyline can fail to be free only when a
segment of the optimal path grazes another obstacle; the refinement then
still recovers the local optimum of the homotopy class found.  The benchmark
measures the remaining error by re-running with a 4x finer spacing.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from onboard.errors import ConfigError, PlanningError
from onboard.geometry.cuboids import AltitudeLimits, BoxSet, Cuboid
from onboard.geometry.planar import INTERIOR_TOL_M
from onboard.planning.planner3d import Plan3dStatus, _as_point3, _point_status, path_length_m

__all__ = ["ReferenceSettings", "Reference3dResult", "edge_samples", "reference_path"]

_log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

_EDGES = np.array([(k, k | (1 << a)) for k in range(8) for a in range(3) if not (k >> a) & 1], dtype=np.int64)
_CORNER_BITS = np.array([[(k >> a) & 1 for a in range(3)] for k in range(8)], dtype=bool)
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True)
class ReferenceSettings:
    """Settings of the reference planner.

    Attributes
    ----------
    spacing_m:
        Largest distance between samples along a cuboid edge, metres.
    refine:
        Slide the bend points along their edges after the graph search.
    max_sweeps:
        Refinement sweeps at most.
    """

    spacing_m: float = 10.0
    refine: bool = True
    max_sweeps: int = 100

    def __post_init__(self) -> None:
        src = "reference planner settings"
        v = self.spacing_m
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ConfigError(src, "ReferenceSettings.spacing_m", f"must be a finite number > 0, got {v!r}")
        if not isinstance(self.refine, bool):
            raise ConfigError(src, "ReferenceSettings.refine", f"must be a bool, got {self.refine!r}")
        if isinstance(self.max_sweeps, bool) or not isinstance(self.max_sweeps, int) or self.max_sweeps < 0:
            raise ConfigError(src, "ReferenceSettings.max_sweeps", f"must be an integer >= 0, got {self.max_sweeps!r}")


@dataclass(frozen=True, eq=False)
class Reference3dResult:
    """Result of :func:`reference_path`.

    Attributes
    ----------
    status:
        ``"ok"``, ``"no_path"`` or a blocked-endpoint status (:class:`~onboard.planning.planner3d.Plan3dStatus`).
    waypoints_m:
        ``(k, 3)`` path start .. target, metres (``(0, 3)`` on failure).
    length_m:
        Its length after refinement, metres (``inf`` on failure).
    graph_length_m:
        Length of the graph path before refinement, metres.
    n_nodes:
        Sampled edge nodes (without start and target).
    n_settled:
        Nodes settled by A*.
    """

    status: Plan3dStatus
    waypoints_m: FloatArray
    length_m: float
    graph_length_m: float
    n_nodes: int
    n_settled: int

    @property
    def ok(self) -> bool:
        """True if a path was found."""
        return self.status is Plan3dStatus.OK


def _free_intervals(a: FloatArray, b: FloatArray, boxes: BoxSet, own: int) -> list[tuple[float, float]]:
    """Parameter intervals of segment a->b outside the other boxes' interiors and within the limits."""
    d = b - a
    lo_t, hi_t = 0.0, 1.0
    g = boxes.limits.ground_z_m
    c = boxes.limits.ceiling_or_inf_m
    if d[2] == 0.0:
        if a[2] < g - INTERIOR_TOL_M or a[2] > c + INTERIOR_TOL_M:
            return []
    else:
        t_g = (g - a[2]) / d[2]
        t_c = (c - a[2]) / d[2] if math.isfinite(c) else (math.inf if d[2] > 0 else -math.inf)
        lo_t = max(lo_t, min(t_g, t_c))
        hi_t = min(hi_t, max(t_g, t_c))
    if lo_t > hi_t:
        return []
    others = [i for i in range(len(boxes)) if i != own]
    cuts: list[tuple[float, float]] = []
    if others:
        lo = boxes.lo_m[others] + INTERIOR_TOL_M
        hi = boxes.hi_m[others] - INTERIOR_TOL_M
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (lo - a) / d
            t2 = (hi - a) / d
        tmin = np.minimum(t1, t2)
        tmax = np.maximum(t1, t2)
        par = d == 0.0
        inside = (a > lo) & (a < hi)
        tmin = np.where(par, np.where(inside, -np.inf, np.inf), tmin)
        tmax = np.where(par, np.where(inside, np.inf, -np.inf), tmax)
        t0 = tmin.max(axis=1)
        t1_ = tmax.min(axis=1)
        for u0, u1 in zip(t0.tolist(), t1_.tolist(), strict=True):
            if u0 < u1:
                cuts.append((u0, u1))
    cuts.sort()
    out: list[tuple[float, float]] = []
    cur = lo_t
    for u0, u1 in cuts:
        if u1 <= cur:
            continue
        if u0 >= hi_t:
            break
        if u0 >= cur:
            out.append((cur, u0))
        cur = max(cur, u1)
        if cur >= hi_t:
            break
    if cur <= hi_t:
        out.append((cur, hi_t))
    return out


def edge_samples(boxes: BoxSet, spacing_m: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Sample points on the free parts of the cuboid edges.

    Parameters
    ----------
    boxes:
        Buffered cuboids and limits.
    spacing_m:
        Largest spacing along an edge, metres.

    Returns
    -------
    tuple
        ``(points, seg_a, seg_b)``, each ``(n, 3)`` metres: the sample points
        and the end points of the free edge interval each lies on.  Points on
        walls are removed; coincident points merged.
    """
    pts: list[FloatArray] = []
    sa: list[FloatArray] = []
    sb: list[FloatArray] = []
    for i in range(len(boxes)):
        corners = np.where(_CORNER_BITS, boxes.hi_m[i], boxes.lo_m[i])
        for e0, e1 in _EDGES:
            a, b = corners[e0], corners[e1]
            length = float(np.linalg.norm(b - a))
            for u0, u1 in _free_intervals(a, b, boxes, i):
                pa, pb = a + u0 * (b - a), a + u1 * (b - a)
                seg_len = (u1 - u0) * length
                k = max(1, math.ceil(seg_len / spacing_m - 1e-9)) if seg_len > 1e-9 else 0
                lam = np.linspace(0.0, 1.0, k + 1)[:, None]
                p = pa + lam * (pb - pa)
                pts.append(p)
                sa.append(np.repeat(pa[None], len(p), 0))
                sb.append(np.repeat(pb[None], len(p), 0))
    if not pts:
        z = np.zeros((0, 3))
        return z, z.copy(), z.copy()
    p = np.concatenate(pts)
    a = np.concatenate(sa)
    b = np.concatenate(sb)
    ok = ~boxes.points_blocked(p)
    p, a, b = p[ok], a[ok], b[ok]
    _, first = np.unique(np.round(p / 1e-6).astype(np.int64), axis=0, return_index=True)
    first = np.sort(first)
    return p[first], a[first], b[first]


def _golden_on_segment(a: FloatArray, b: FloatArray, prev: FloatArray, nxt: FloatArray) -> FloatArray:
    """Point of segment a-b minimising |prev - q| + |q - next| (convex in the parameter)."""

    def f(lam: float) -> float:
        q = a + lam * (b - a)
        return float(np.linalg.norm(q - prev) + np.linalg.norm(nxt - q))

    lo, hi = 0.0, 1.0
    x1 = hi - _GOLDEN * (hi - lo)
    x2 = lo + _GOLDEN * (hi - lo)
    f1, f2 = f(x1), f(x2)
    for _ in range(60):
        if f1 <= f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - _GOLDEN * (hi - lo)
            f1 = f(x1)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + _GOLDEN * (hi - lo)
            f2 = f(x2)
        if hi - lo < 1e-12:
            break
    best = min((0.0, f(0.0)), (1.0, f(1.0)), ((lo + hi) / 2, f((lo + hi) / 2)), key=lambda x: x[1])[0]
    return a + best * (b - a)


def _refine(w: FloatArray, seg_a: FloatArray, seg_b: FloatArray, boxes: BoxSet, max_sweeps: int) -> FloatArray:
    w = w.copy()
    total = path_length_m(w)
    for _ in range(max_sweeps):
        for i in range(1, len(w) - 1):
            q = _golden_on_segment(seg_a[i], seg_b[i], w[i - 1], w[i + 1])
            old = np.linalg.norm(w[i] - w[i - 1]) + np.linalg.norm(w[i + 1] - w[i])
            new = np.linalg.norm(q - w[i - 1]) + np.linalg.norm(w[i + 1] - q)
            if new < old - 1e-12 and not boxes.segments_blocked(np.array([w[i - 1], q]), np.array([q, w[i + 1]])).any():
                w[i] = q
        new_total = path_length_m(w)
        if total - new_total < 1e-9:
            total = new_total
            break
        total = new_total
    return w


def reference_path(
    start_m: ArrayLike,
    target_m: ArrayLike,
    buffered: Sequence[Cuboid] | BoxSet,
    limits: AltitudeLimits | None = None,
    settings: ReferenceSettings | None = None,
) -> Reference3dResult:
    """Near-exact shortest 3-D path among buffered cuboids (see the module docstring).

    Parameters
    ----------
    start_m, target_m:
        ``(3,)`` start and target (x east, y north, z up), metres.
    buffered:
        Buffered cuboids, or a :class:`~onboard.geometry.cuboids.BoxSet`.
    limits:
        Ground and optional ceiling (ignored with a BoxSet).
    settings:
        :class:`ReferenceSettings`.

    Returns
    -------
    Reference3dResult
        Path or status.
    """
    s = settings if settings is not None else ReferenceSettings()
    boxes = buffered if isinstance(buffered, BoxSet) else BoxSet(buffered, limits)
    p0 = _as_point3(start_m, "reference_path start_m")
    t = _as_point3(target_m, "reference_path target_m")
    fail = np.zeros((0, 3))
    problem = _point_status(boxes, p0, "UAV") or _point_status(boxes, t, "target")
    if problem is not None:
        return Reference3dResult(problem[0], fail, math.inf, math.inf, 0, 0)
    nodes, seg_a, seg_b = edge_samples(boxes, s.spacing_m)
    n = len(nodes)
    pts = np.concatenate([nodes, p0[None], t[None]])
    seg_a = np.concatenate([seg_a, p0[None], t[None]])
    seg_b = np.concatenate([seg_b, p0[None], t[None]])
    src, dst = n, n + 1
    g = np.full(n + 2, math.inf)
    g[src] = 0.0
    h = np.linalg.norm(pts - t, axis=1)
    parent = np.full(n + 2, -1, dtype=np.int64)
    closed = np.zeros(n + 2, dtype=bool)
    settled = 0
    while True:
        f = np.where(closed, math.inf, g + h)
        u = int(np.argmin(f))
        if not math.isfinite(f[u]):
            return Reference3dResult(Plan3dStatus.NO_PATH, fail, math.inf, math.inf, n, settled)
        closed[u] = True
        settled += 1
        if u == dst:
            break
        d = np.linalg.norm(pts - pts[u], axis=1)
        cand = np.flatnonzero(~closed & (g[u] + d < g - 1e-12))
        if len(cand):
            blocked = boxes.segments_blocked(np.repeat(pts[u][None], len(cand), 0), pts[cand])
            good = cand[~blocked]
            g[good] = g[u] + d[good]
            parent[good] = u
    order = [dst]
    while order[-1] != src:
        order.append(int(parent[order[-1]]))
    order.reverse()
    idx = np.array(order)
    w = pts[idx]
    graph_len = path_length_m(w)
    if s.refine and len(w) > 2:
        w = _refine(w, seg_a[idx], seg_b[idx], boxes, s.max_sweeps)
    if not boxes.path_clear(w):
        raise PlanningError("reference_path: path fails the 3-D obstacle check (bug)")
    return Reference3dResult(Plan3dStatus.OK, w, path_length_m(w), graph_len, n, settled)
