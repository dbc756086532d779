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

Typical use::

    buffered = [buffer_polygon(p, 4.0) for p in obstacles]
    graph = StaticGraph.build(buffered)          # ground station, once
    result = plan(graph, start_m, target_m)      # onboard, every re-plan
    if result.ok:
        follow(result.waypoints_m)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from onboard.errors import ConfigError, PlanningError
from onboard.planning.exact import DijkstraSettings, dijkstra
from onboard.planning.gnn import GnnExactSettings, GnnPaperSettings, gnn_exact, gnn_paper
from onboard.planning.result import PlanResult, PlanStatus, failure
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
    "plan",
    "default_settings",
]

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

    Returns
    -------
    PlanResult
        Blocked start/target, no path and non-convergence are statuses, not
        exceptions.  Every returned path is re-checked against the buffered
        obstacles.

    Raises
    ------
    ConfigError
        Unknown planner name, or settings of the wrong type.
    PlanningError
        ``start_m``/``target_m`` missing for a :class:`StaticGraph`, or
        differing from those of a :class:`QueryGraph`; or (a bug) a planner
        produced a path through an obstacle.
    """
    if planner not in _REGISTRY:
        raise ConfigError("planner", "planner", f"unknown planner {planner!r}; expected one of {', '.join(PLANNERS)}")
    settings_type, func = _REGISTRY[planner]
    if settings is None:
        settings = settings_type()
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
    result = func(query, settings)
    if result.ok and len(result.waypoints_m) > 1:
        w = result.waypoints_m
        if query.static.segments_blocked(w[:-1], w[1:]).any():
            raise PlanningError(f"plan: planner {planner!r} returned a path through an obstacle (bug)")
    return result
