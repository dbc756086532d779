"""Danger-mode path planners on the visibility graph (paper Section III-B).

One façade, :func:`plan`, selects a planner by name:

``"gnn"`` (default)
    Modified GNN, exact variant: winner-take-all Grossberg network whose
    steady state is the exact graph distance (:func:`gnn.gnn_exact`).
``"gnn-paper"``
    The paper's modified GNN, eq. (19)-(20), with its greedy read-out
    (:func:`gnn.gnn_paper`).
``"dijkstra"``
    Exact shortest path, the oracle (:func:`exact.dijkstra`).

Failed plans are never returned as paths.  Every result :func:`plan` returns
passes :func:`path_defect`, a check independent of the planners (each segment
clear of the planning polygons by :func:`onboard.geometry.planar.segments_blocked`
and by the graph's own visibility test, finite waypoints, endpoints equal to
the query's, length consistent with the waypoints); a path that fails it gets
status ``"invalid_path"``.  When the named planner's read-out fails
(``"cycle"``, ``"not_converged"``, ``"invalid_path"``, or a ``"no_path"`` that
the exact planner contradicts), :func:`plan` answers with ``"dijkstra"`` on the
same graph and says so in :attr:`PlanResult.fallback_from` and
:attr:`PlanResult.fallback_reason` (see ``docs/planning.md``).

Typical use::

    buffered = [buffer_polygon(p, 4.0) for p in obstacles]
    graph = StaticGraph.build(buffered)          # ground station, once
    result = plan(graph, start_m, target_m)      # onboard, every re-plan
    if result.ok:
        follow(result.waypoints_m)
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from onboard.errors import ConfigError, PlanningError
from onboard.geometry.planar import segments_blocked
from onboard.planning.exact import DijkstraSettings, dijkstra
from onboard.planning.gnn import GnnExactSettings, GnnPaperSettings, gnn_exact, gnn_paper
from onboard.planning.result import READOUT_FAILURES, PlanResult, PlanStatus, failure
from onboard.planning.visibility import QueryGraph, StaticGraph

__all__ = [
    "PLANNERS",
    "DEFAULT_PLANNER",
    "PlanResult",
    "PlanStatus",
    "PlannerSettings",
    "GnnExactSettings",
    "GnnPaperSettings",
    "DijkstraSettings",
    "EXACT_PLANNER",
    "plan",
    "path_defect",
    "default_settings",
]

_log = logging.getLogger(__name__)

PlannerSettings = GnnExactSettings | GnnPaperSettings | DijkstraSettings

_REGISTRY: dict[str, tuple[type, Callable[[QueryGraph, Any], PlanResult]]] = {
    "gnn": (GnnExactSettings, gnn_exact),
    "gnn-paper": (GnnPaperSettings, gnn_paper),
    "dijkstra": (DijkstraSettings, dijkstra),
}

#: Planner names accepted by :func:`plan`.
PLANNERS: tuple[str, ...] = tuple(_REGISTRY)
#: The planner used when none is named.
DEFAULT_PLANNER: str = "gnn"
#: The planner :func:`plan` falls back on when another one's read-out fails.
EXACT_PLANNER: str = "dijkstra"

#: One default settings object per planner (frozen dataclasses: shared, validated once).
_DEFAULT_SETTINGS: dict[str, Any] = {name: entry[0]() for name, entry in _REGISTRY.items()}

#: Relative tolerance of the length check in :func:`path_defect`.
_LENGTH_RTOL = 1e-9


def default_settings(planner: str) -> PlannerSettings:
    """Default settings object of a planner.

    Raises
    ------
    ConfigError
        If the planner name is unknown.
    """
    if planner not in _REGISTRY:
        raise ConfigError("planner", "planner", f"unknown planner {planner!r}; expected one of {', '.join(PLANNERS)}")
    settings: PlannerSettings = _REGISTRY[planner][0]()
    return settings


def plan(
    graph: StaticGraph | QueryGraph,
    start_m: ArrayLike | None = None,
    target_m: ArrayLike | None = None,
    planner: str = DEFAULT_PLANNER,
    settings: PlannerSettings | None = None,
    *,
    exact_fallback: bool = True,
) -> PlanResult:
    """Plan an obstacle-free path from the UAV position to the target.

    Parameters
    ----------
    graph:
        A :class:`StaticGraph` (then ``start_m`` and ``target_m`` are
        required and :meth:`StaticGraph.with_endpoints` is called) or a
        :class:`QueryGraph` that already holds them.
    start_m, target_m:
        ``(2,)`` UAV position and target (x east, y north), metres.
    planner:
        ``"gnn"`` (default), ``"gnn-paper"`` or ``"dijkstra"``.
    settings:
        Settings of that planner (default: its defaults).
    exact_fallback:
        True (default, what the danger mode uses): if the planner's read-out
        fails (status in :data:`~onboard.planning.result.READOUT_FAILURES`, or
        ``"no_path"`` where ``"dijkstra"`` finds a path), return the
        ``"dijkstra"`` result on the same graph with ``fallback_from`` set to
        this planner and ``fallback_reason`` to why.  False: the planner's own
        (checked) result, for studying a planner (tests, benchmarks).

    Returns
    -------
    PlanResult
        Blocked start/target, no path and non-convergence are statuses, not
        exceptions.  Every returned path has passed :func:`path_defect`; one
        that did not is never returned as ``"ok"`` (status ``"invalid_path"``,
        or the exact planner's path when ``exact_fallback``).

    Raises
    ------
    ConfigError
        Unknown planner name, or settings of the wrong type.
    PlanningError
        ``start_m``/``target_m`` missing for a :class:`StaticGraph`, or
        differing from those of a :class:`QueryGraph`.
    """
    if planner not in _REGISTRY:
        raise ConfigError("planner", "planner", f"unknown planner {planner!r}; expected one of {', '.join(PLANNERS)}")
    settings_type, func = _REGISTRY[planner]
    if settings is None:
        settings = _DEFAULT_SETTINGS[planner]
    elif not isinstance(settings, settings_type):
        raise ConfigError(
            "planner", "settings", f"planner {planner!r} takes {settings_type.__name__}, got {type(settings).__name__}"
        )
    if isinstance(graph, StaticGraph):
        if start_m is None or target_m is None:
            raise PlanningError("plan: start_m and target_m are required with a StaticGraph")
        query = graph.with_endpoints(start_m, target_m)
    elif isinstance(graph, QueryGraph):
        query = graph
        for given, have, what in ((start_m, query.start_m, "start_m"), (target_m, query.target_m, "target_m")):
            if given is not None and not np.array_equal(np.asarray(given, dtype=np.float64), have):
                raise PlanningError(f"plan: {what} differs from the QueryGraph's; call with_endpoints again")
    else:
        raise PlanningError(f"plan: expected StaticGraph or QueryGraph, got {type(graph).__name__}")
    if query.start_blocked:
        return failure(PlanStatus.START_BLOCKED, planner)
    if query.target_blocked:
        return failure(PlanStatus.TARGET_BLOCKED, planner)
    result, defect = _checked(query, func(query, settings), planner)
    if planner == EXACT_PLANNER or not exact_fallback or result.ok:
        return result
    if result.status is not PlanStatus.NO_PATH and result.status not in READOUT_FAILURES:
        return result  # a blocked endpoint: the exact planner can do no better
    exact, exact_defect = _checked(query, dijkstra(query), EXACT_PLANNER)
    if result.status is PlanStatus.NO_PATH and not exact.ok and not exact_defect:
        return result  # both agree there is no path
    reason = f"invalid_path: {defect}" if defect else str(result.status)
    _log.info("plan: %s read-out failed (%s); using %s (%s)", planner, reason, EXACT_PLANNER, exact.status)
    return dataclasses.replace(exact, fallback_from=planner, fallback_reason=reason)


def path_defect(query: QueryGraph, result: PlanResult) -> str | None:
    """What makes a result's path unfit to fly, or None if it passes.

    A check independent of the planners: a result with status ``"ok"`` must
    carry ``(k, 2)`` finite waypoints, ``k >= 2``, that start exactly at
    ``query.start_m`` and end exactly at ``query.target_m``, a ``length_m``
    equal to the polyline's length (relative tolerance 1e-9), and every
    segment must stay out of the planning polygons -- by
    :func:`onboard.geometry.planar.segments_blocked` on ``query.static.polygons``
    (the polygons themselves, not the graph built from them) and by the
    graph's visibility predicate :meth:`StaticGraph.segments_blocked` (which
    also closes walls where two buffers touch).  A result without a path must
    carry no waypoints.

    Parameters
    ----------
    query:
        The graph the result was planned on.
    result:
        A planner's result.

    Returns
    -------
    str or None
        A short description of the first defect found, or None.
    """
    w = np.asarray(result.waypoints_m)
    if not result.ok:
        return None if w.size == 0 else f"status {result.status} with {len(w)} waypoints"
    if w.ndim != 2 or w.shape[1] != 2 or len(w) < 2:
        return f"path of shape {w.shape}, expected (k >= 2, 2)"
    if not np.all(np.isfinite(w)):
        return "non-finite waypoints"
    if not np.array_equal(w[0], query.start_m):
        return f"path starts at {w[0].tolist()}, not at the query's start {query.start_m.tolist()}"
    if not np.array_equal(w[-1], query.target_m):
        return f"path ends at {w[-1].tolist()}, not at the query's target {query.target_m.tolist()}"
    d = np.diff(w, axis=0)
    length_m = float(np.hypot(d[:, 0], d[:, 1]).sum())
    if not math.isfinite(result.length_m) or abs(result.length_m - length_m) > _LENGTH_RTOL * max(1.0, length_m):
        return f"length_m {result.length_m!r} differs from the waypoints' {length_m!r}"
    bad = segments_blocked(w[:-1], w[1:], query.static.polygons) | query.static.segments_blocked(w[:-1], w[1:])
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        return f"segment {k} {w[k].tolist()} -> {w[k + 1].tolist()} enters a planning obstacle"
    return None


def _checked(query: QueryGraph, result: PlanResult, planner: str) -> tuple[PlanResult, str | None]:
    """``result`` if it passes :func:`path_defect`, else an ``"invalid_path"`` failure; and the defect."""
    defect = path_defect(query, result)
    if defect is None:
        return result, None
    if result.ok:
        _log.error("plan: planner %r returned a path unfit to fly (bug): %s", planner, defect)
        return failure(PlanStatus.INVALID_PATH, planner, result.iterations, result.converged), defect
    # a failed result with waypoints: keep the status, drop the waypoints
    return failure(result.status, planner, result.iterations, result.converged), None
