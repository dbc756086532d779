"""Modified Grossberg neural network planners (paper Section III-B-1b, eq. 19-20).

Two planners on the same visibility graph, one neuron per usable buffered
vertex plus one for the target (the UAV position is where the read-out starts,
it is not a neuron):

``"gnn-paper"`` -- :func:`gnn_paper`
    The paper's network.  Shunting dynamics (19)

        dx_i/dt = -a x_i + (b - x_i) (E_i + sum_j w_ij x_j),

    excitation (20) ``E_i = alpha / d_per,i + E2_i`` (``E2 = 100`` on the
    target), interconnection ``w_ij = mu / d_ij`` over visible neighbours.
    The steady state ``x_i = b S_i / (a + S_i)``, ``S_i = E_i + sum_j w_ij x_j``
    is found by fixed-point iteration from ``x = 0`` (the map is monotone and
    bounded by ``b``, so the iterates increase to the steady state).  Read-out:
    from the UAV go to the visible neighbour of highest activity, straight to
    the target when it is visible, then shorten to the farthest visible
    waypoint.  Not always the shortest path (see ``docs/planning.md``).

``"gnn"`` -- :func:`gnn_exact` (default)
    A winner-take-all Grossberg network whose steady state encodes the exact
    graph distance.  Interconnection is ``max_j`` instead of ``sum_j`` with
    ``w_ij = exp(-lambda d_ij)``, the target neuron is clamped at ``x_T = 1``
    (its excitation) and the network runs in the unsaturated regime
    (``x_i << b``, gain ``b / a = 1``), where (19) reduces to

        dx_i/dt = -a x_i + a max_j w_ij x_j.

    Its steady state is ``x_i = max_j w_ij x_j = exp(-lambda D_i)``, with ``D_i``
    the shortest visibility-graph distance from vertex i to the target
    (Bellman's equation).  The iteration is the Euler step ``dt = 1/a`` of the
    dynamics; it is carried out on the log activity ``u_i = -ln(x_i)/lambda``
    (metres), which never underflows.  Read-out: go to the neighbour maximising
    ``w_ij x_j`` -- that is, minimising ``d_ij + u_j`` -- which traces the
    exact shortest path.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from onboard.planning.result import (
    PlanResult,
    PlanStatus,
    check_bool,
    check_int_at_least,
    check_positive,
    failure,
    path_result,
    reachable_from_start,
    shortcut_farthest_visible,
    trivial_result,
)
from onboard.planning.visibility import QueryGraph

__all__ = [
    "GnnPaperSettings",
    "GnnExactSettings",
    "paper_activities",
    "exact_potentials_m",
    "gnn_paper",
    "gnn_exact",
]

_log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class GnnPaperSettings:
    """Parameters of the paper's modified GNN (``"gnn-paper"``); defaults from Section IV-C.

    Attributes
    ----------
    alpha:
        Weight of the excitation ``E1 = alpha / d_per`` (m), > 0.  Paper: 0.05.
    mu:
        Weight of the interconnection ``w_ij = mu / d_ij`` (m), > 0.  Paper: 0.1.
    a:
        Passive decay rate (1/s), > 0.  Paper: 10.
    b:
        Upper bound of the activity, > 0.  Paper: 1.
    e2_target:
        Extra excitation ``E2`` of the target neuron, > 0.  Paper: 100.
    d_min_m:
        Floor on ``d_per`` and ``d_ij`` (m), > 0, guarding the division for a
        vertex on the UAV-target line or coincident vertices.  Not in the paper.
    tol:
        Steady state when ``max |x_new - x| <= tol``, > 0.
    max_iterations:
        Iteration cap, >= 1; exceeding it gives status ``"not_converged"``.
    shortcut:
        Apply the farthest-visible-waypoint shortening (paper); False exposes
        the raw greedy walk.
    skip_visited:
        Not in the paper.  False (default): a revisit ends the walk with
        status ``"cycle"``.  True: already visited vertices are excluded from
        the choice (the walk fails only when every neighbour is visited).
    """

    alpha: float = 0.05
    mu: float = 0.1
    a: float = 10.0
    b: float = 1.0
    e2_target: float = 100.0
    d_min_m: float = 1.0
    tol: float = 1e-12
    max_iterations: int = 10_000
    shortcut: bool = True
    skip_visited: bool = False

    def __post_init__(self) -> None:
        check_positive(self, "alpha", "mu", "a", "b", "e2_target", "d_min_m", "tol")
        check_int_at_least(self, "max_iterations", 1)
        check_bool(self, "shortcut", "skip_visited")


@dataclass(frozen=True)
class GnnExactSettings:
    """Parameters of the exact winner-take-all GNN (``"gnn"``).

    Attributes
    ----------
    lambda_per_m:
        Decay constant of ``w_ij = exp(-lambda d_ij)`` (1/m), > 0.  It only
        scales the reported activities ``x = exp(-lambda u)``; the path does
        not depend on it because the network is iterated in the log domain.
    a:
        Passive decay rate (1/s), > 0; the iteration is the Euler step
        ``dt = 1/a`` of the unsaturated dynamics, so ``a`` does not change the
        steady state.
    max_iterations:
        Iteration cap, >= 1.  The steady state is reached in at most
        ``n + 1`` iterations for ``n`` vertices (Bellman-Ford bound).
    tie_tol_m:
        Read-out tolerance (m), > 0: neighbours within this of the best
        ``d_ij + u_j`` are ties, broken towards the lowest ``u_j`` (never
        back-tracks over zero-length edges).
    shortcut:
        Apply the farthest-visible-waypoint shortening (harmless on an exact
        shortest path; it only drops collinear waypoints).
    """

    lambda_per_m: float = 0.01
    a: float = 10.0
    max_iterations: int = 100_000
    tie_tol_m: float = 1e-9
    shortcut: bool = True

    def __post_init__(self) -> None:
        check_positive(self, "lambda_per_m", "a", "tie_tol_m")
        check_int_at_least(self, "max_iterations", 1)
        check_bool(self, "shortcut")


#: Default settings objects (frozen, validated once).
_PAPER_DEFAULTS = GnnPaperSettings()
_EXACT_DEFAULTS = GnnExactSettings()


def _rows(indptr: IntArray) -> IntArray:
    return np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))


def _perpendicular_m(query: QueryGraph) -> FloatArray:
    """Distance (m) of every static node to the infinite line start-target."""
    s, t = query.start_m, query.target_m
    d = t - s
    length = math.hypot(float(d[0]), float(d[1]))
    rel = query.static.nodes_m - s
    if length == 0.0:
        dist: FloatArray = np.hypot(rel[:, 0], rel[:, 1])
        return dist
    perp: FloatArray = np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0]) / length
    return perp


def paper_activities(query: QueryGraph, settings: GnnPaperSettings) -> tuple[FloatArray, int, bool]:
    """Steady state of eq. (19)-(20) on the query graph.

    Parameters
    ----------
    query:
        Visibility graph with start and target.
    settings:
        Network parameters.

    Returns
    -------
    x:
        ``(n + 1,)`` activities; ``x[:n]`` static vertices, ``x[n]`` target.
    iterations:
        Fixed-point iterations performed.
    converged:
        ``max |x_new - x| <= settings.tol`` was reached within the cap.
    """
    st = settings
    n = query.n_static
    indptr, indices, lengths = query.static.csr
    rows = _rows(indptr)
    w = st.mu / np.maximum(lengths, st.d_min_m)
    tv = np.flatnonzero(query.target_visible)
    wt = st.mu / np.maximum(query.target_dist_m[tv], st.d_min_m)
    e = np.empty(n + 1)
    e[:n] = st.alpha / np.maximum(_perpendicular_m(query), st.d_min_m)
    e[n] = st.alpha / st.d_min_m + st.e2_target
    x = np.zeros(n + 1)
    converged = False
    it = 0
    for it in range(1, st.max_iterations + 1):  # noqa: B007  (it is read after the loop)
        s_in = e.copy()
        if len(rows):
            s_in[:n] += np.bincount(rows, weights=w * x[indices], minlength=n)
        s_in[tv] += wt * x[n]
        s_in[n] += float(np.dot(wt, x[tv]))
        x_new = st.b * s_in / (st.a + s_in)
        delta = float(np.max(np.abs(x_new - x)))
        x = x_new
        if delta <= st.tol:
            converged = True
            break
    return x, it, converged


def gnn_paper(query: QueryGraph, settings: GnnPaperSettings | None = None) -> PlanResult:
    """The paper's modified GNN planner (``"gnn-paper"``).

    Parameters
    ----------
    query:
        Visibility graph with start and target.
    settings:
        Network parameters (default: the paper's).

    Returns
    -------
    PlanResult
        ``"ok"``, ``"no_path"``, ``"start_blocked"``, ``"target_blocked"``,
        ``"not_converged"`` or ``"cycle"`` (the greedy walk revisited a vertex).
    """
    st = settings or _PAPER_DEFAULTS
    name = "gnn-paper"
    early = trivial_result(query, name)
    if early is not None:
        return early
    s, t = query.start, query.target
    x, iterations, converged = paper_activities(query, st)
    if not converged:
        _log.warning("gnn-paper: no steady state after %d iterations", iterations)
        return failure(PlanStatus.NOT_CONVERGED, name, iterations, False)
    indptr, indices, _ = query.static.csr
    path = [s]
    visited = np.zeros(query.n_static, dtype=bool)
    cand = np.flatnonzero(query.start_visible)
    while True:
        if st.skip_visited:
            cand = cand[~visited[cand]]
        if len(cand) == 0:
            status = PlanStatus.CYCLE if reachable_from_start(query) else PlanStatus.NO_PATH
            return failure(status, name, iterations)
        j = int(cand[np.argmax(x[cand])])
        if visited[j]:
            status = PlanStatus.CYCLE if reachable_from_start(query) else PlanStatus.NO_PATH
            return failure(status, name, iterations)
        visited[j] = True
        path.append(j)
        if query.target_visible[j]:
            path.append(t)
            break
        cand = indices[indptr[j] : indptr[j + 1]]
    if st.shortcut:
        path = shortcut_farthest_visible(query, path)
    return path_result(query, path, name, iterations)


def exact_potentials_m(query: QueryGraph, settings: GnnExactSettings) -> tuple[FloatArray, int, bool]:
    """Steady state of the winner-take-all network as log activities.

    Parameters
    ----------
    query:
        Visibility graph with start and target.
    settings:
        Network parameters.

    Returns
    -------
    u_m:
        ``(n,)`` log activities ``u_i = -ln(x_i) / lambda`` of the static
        vertices, metres; at steady state the graph distance to the target
        (``inf``: activity 0, target unreachable).
    iterations:
        Iterations performed.
    converged:
        No activity changed in the last iteration.
    """
    indptr, indices, lengths = query.static.csr
    # Input from the clamped target neuron (x_T = 1, u_T = 0).
    u_target = np.where(query.target_visible, query.target_dist_m, np.inf)
    u = u_target.copy()
    nonempty = np.flatnonzero(np.diff(indptr) > 0)
    if len(nonempty) == 0:
        return u, 1, True
    starts = indptr[nonempty]
    u_target_nonempty = u_target[nonempty]
    inputs = np.empty(len(indices))
    converged = False
    it = 0
    for it in range(1, settings.max_iterations + 1):  # noqa: B007  (it is read after the loop)
        # x_i <- max_j w_ij x_j, in u = -ln(x)/lambda: u_i <- min(u_target_i, min_j d_ij + u_j)
        np.add(lengths, u.take(indices), out=inputs)
        u_new = np.minimum(u_target_nonempty, np.minimum.reduceat(inputs, starts))
        if np.array_equal(u_new, u[nonempty]):
            converged = True
            break
        u[nonempty] = u_new
    return u, it, converged


def _best_step(d_m: list[float], u_m: list[float], cand: list[int], tie_tol_m: float) -> int:
    """Neighbour maximising w_ij x_j (minimising d_ij + u_j), ties to lowest u_j (the first of equals); -1 if none.

    Python floats are IEEE doubles: the sums and comparisons are those of the array form.
    """
    vals = [d + u_m[j] for d, j in zip(d_m, cand, strict=True)]
    if not vals:
        return -1
    best = min(vals)
    if not math.isfinite(best):
        return -1
    limit = best + tie_tol_m
    pick, pick_u = -1, math.inf
    for j, v in zip(cand, vals, strict=True):
        if v <= limit and u_m[j] < pick_u:
            pick, pick_u = j, u_m[j]
    return pick


def gnn_exact(query: QueryGraph, settings: GnnExactSettings | None = None) -> PlanResult:
    """The exact winner-take-all GNN planner (``"gnn"``, the default).

    Parameters
    ----------
    query:
        Visibility graph with start and target.
    settings:
        Network parameters.

    Returns
    -------
    PlanResult
        The shortest visibility-graph path (same length as ``"dijkstra"`` up
        to rounding), or ``"no_path"`` / ``"start_blocked"`` /
        ``"target_blocked"`` / ``"not_converged"``.
    """
    st = settings or _EXACT_DEFAULTS
    name = "gnn"
    early = trivial_result(query, name)
    if early is not None:
        return early
    s, t = query.start, query.target
    u, iterations, converged = exact_potentials_m(query, st)
    if not converged:
        _log.warning("gnn: no steady state after %d iterations", iterations)
        return failure(PlanStatus.NOT_CONVERGED, name, iterations, False)
    ip, ix, wl = query.static.csr_lists
    u_list = u.tolist()
    tvis = query.target_visible.tolist()
    sv = np.flatnonzero(query.start_visible)
    j = _best_step(query.start_dist_m[sv].tolist(), u_list, sv.tolist(), st.tie_tol_m)
    if j < 0:
        return failure(PlanStatus.NO_PATH, name, iterations)
    path = [s]
    visited = [False] * query.n_static
    while True:
        if visited[j]:  # cannot happen at an exact steady state; guard anyway
            _log.error("gnn: read-out revisited vertex %d", j)
            return failure(PlanStatus.CYCLE, name, iterations)
        visited[j] = True
        path.append(j)
        if tvis[j]:
            path.append(t)
            break
        a, b = ip[j], ip[j + 1]
        j = _best_step(wl[a:b], u_list, ix[a:b], st.tie_tol_m)
        if j < 0:
            return failure(PlanStatus.NO_PATH, name, iterations)
    if st.shortcut:
        path = shortcut_farthest_visible(query, path)
    return path_result(query, path, name, iterations)
