"""Planner result type, statuses and the read-out helpers shared by all planners."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from onboard.errors import ConfigError
from onboard.planning.visibility import QueryGraph

__all__ = [
    "PlanStatus",
    "PlanResult",
    "READOUT_FAILURES",
    "failure",
    "path_result",
    "trivial_result",
    "shortcut_farthest_visible",
    "reachable_from_start",
    "check_positive",
    "check_int_at_least",
    "check_bool",
]

FloatArray = NDArray[np.float64]


class PlanStatus(enum.StrEnum):
    """Outcome of a planning call."""

    #: A path was found; ``waypoints_m`` runs from start to target.
    OK = "ok"
    #: The target cannot be reached from the start on the visibility graph.
    NO_PATH = "no_path"
    #: The start lies inside a buffered obstacle.
    START_BLOCKED = "start_blocked"
    #: The target lies inside a buffered obstacle.
    TARGET_BLOCKED = "target_blocked"
    #: The neural network did not reach steady state within the iteration cap.
    NOT_CONVERGED = "not_converged"
    #: The greedy activity walk revisited a node (``gnn-paper`` only): a path
    #: exists but the read-out rule of the paper cannot find it.
    CYCLE = "cycle"
    #: The planner returned a path that fails the independent check of
    #: :func:`onboard.planning.planners.path_defect` (a segment enters a
    #: planning obstacle, a non-finite or empty path, endpoints other than the
    #: query's, a wrong length): a planner bug, never flown.
    INVALID_PATH = "invalid_path"


#: Statuses that say the planner's read-out failed, not that no path exists:
#: :func:`onboard.planning.planners.plan` then asks the exact planner.
READOUT_FAILURES: frozenset[PlanStatus] = frozenset(
    {PlanStatus.NOT_CONVERGED, PlanStatus.CYCLE, PlanStatus.INVALID_PATH}
)


@dataclass(frozen=True, eq=False)
class PlanResult:
    """Result of :func:`onboard.planning.planners.plan`.

    Attributes
    ----------
    status:
        :class:`PlanStatus`; only ``"ok"`` carries a path.
    waypoints_m:
        ``(k, 2)`` waypoints from start to target inclusive, metres (x east,
        y north); ``(0, 2)`` unless ``status == "ok"``.
    length_m:
        Path length, metres (``inf`` without a path).
    planner:
        Planner name (``"gnn"``, ``"gnn-paper"``, ``"dijkstra"``).
    iterations:
        Network iterations to steady state (Dijkstra: settled nodes).
    converged:
        The network reached steady state (always True for Dijkstra).
    node_path:
        Query-graph node indices of the waypoints (start is ``n``, target ``n+1``).
    fallback_from:
        ``None`` if ``planner`` is the planner that was asked for.  Otherwise
        the name of the planner whose result :func:`~onboard.planning.planners.plan`
        rejected and replaced by the exact planner's (``planner`` is then
        ``"dijkstra"``).
    fallback_reason:
        Why the rejected result was not used: its status (``"cycle"``,
        ``"not_converged"``, ``"no_path"``) or, for ``"invalid_path"``, the
        defect found; ``""`` without a fallback.
    """

    status: PlanStatus
    waypoints_m: FloatArray
    length_m: float
    planner: str
    iterations: int = 0
    converged: bool = True
    node_path: tuple[int, ...] = field(default=())
    fallback_from: str | None = None
    fallback_reason: str = ""

    @property
    def ok(self) -> bool:
        """True if a path was found."""
        return self.status is PlanStatus.OK


def failure(status: PlanStatus, planner: str, iterations: int = 0, converged: bool = True) -> PlanResult:
    """A result without a path."""
    return PlanResult(status, np.zeros((0, 2)), float("inf"), planner, iterations, converged, ())


def path_result(
    query: QueryGraph, node_path: list[int], planner: str, iterations: int, converged: bool = True
) -> PlanResult:
    """A successful result from a node sequence start ... target."""
    pts = np.array([query.node_m(i) for i in node_path], dtype=np.float64).reshape(-1, 2)
    d = np.diff(pts, axis=0)
    length = float(np.hypot(d[:, 0], d[:, 1]).sum())
    return PlanResult(PlanStatus.OK, pts, length, planner, iterations, converged, tuple(node_path))


def trivial_result(query: QueryGraph, planner: str) -> PlanResult | None:
    """The answer every planner gives without searching: a blocked start or target, or a direct line; else None."""
    if query.start_blocked:
        return failure(PlanStatus.START_BLOCKED, planner)
    if query.target_blocked:
        return failure(PlanStatus.TARGET_BLOCKED, planner)
    if query.direct_visible:
        return path_result(query, [query.start, query.target], planner, 0)
    return None


def shortcut_farthest_visible(query: QueryGraph, node_path: list[int]) -> list[int]:
    """Paper Section III-B-1: from each waypoint go to the farthest visible later waypoint.

    Visibility is the query graph's own (so the shortcut never crosses an
    obstacle); by the triangle inequality the result is never longer.
    """
    out = [node_path[0]]
    i = 0
    last = len(node_path) - 1
    while i < last:
        j = last
        while j > i + 1 and not query.visible(node_path[i], node_path[j]):
            j -= 1
        out.append(node_path[j])
        i = j
    return out


def reachable_from_start(query: QueryGraph) -> bool:
    """True if the target is connected to the start in the query graph (BFS)."""
    if query.direct_visible:
        return True
    indptr, indices, _ = query.static.csr
    seen = np.zeros(query.n_static, dtype=bool)
    frontier = np.flatnonzero(query.start_visible)
    seen[frontier] = True
    while len(frontier):
        if query.target_visible[frontier].any():
            return True
        nxt = np.concatenate([indices[indptr[i] : indptr[i + 1]] for i in frontier.tolist()])
        nxt = np.unique(nxt[~seen[nxt]])
        seen[nxt] = True
        frontier = nxt
    return False


def check_positive(obj: Any, *names: str) -> None:
    """Raise :class:`ConfigError` unless each named field is a finite number > 0."""
    for name in names:
        value = getattr(obj, name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
            raise ConfigError(
                "planner settings", f"{type(obj).__name__}.{name}", f"must be a finite number > 0, got {value!r}"
            )


def check_int_at_least(obj: Any, name: str, low: int) -> None:
    """Raise :class:`ConfigError` unless the named field is an int >= ``low``."""
    value = getattr(obj, name)
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ConfigError(
            "planner settings", f"{type(obj).__name__}.{name}", f"must be an integer >= {low}, got {value!r}"
        )


def check_bool(obj: Any, *names: str) -> None:
    """Raise :class:`ConfigError` unless each named field is a bool."""
    for name in names:
        value = getattr(obj, name)
        if not isinstance(value, bool):
            raise ConfigError("planner settings", f"{type(obj).__name__}.{name}", f"must be a bool, got {value!r}")
