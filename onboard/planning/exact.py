"""Exact shortest path on the visibility graph (Dijkstra): the oracle planner ``"dijkstra"``."""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

from onboard.planning.result import PlanResult, PlanStatus, failure, path_result, trivial_result
from onboard.planning.visibility import QueryGraph

__all__ = ["DijkstraSettings", "dijkstra", "shortest_length_m"]


@dataclass(frozen=True)
class DijkstraSettings:
    """Settings of the ``"dijkstra"`` planner (it has none; present for a uniform API)."""


def dijkstra(query: QueryGraph, settings: DijkstraSettings | None = None) -> PlanResult:
    """Shortest start-target path on the query graph (binary-heap Dijkstra).

    Parameters
    ----------
    query:
        Visibility graph with start and target.
    settings:
        Unused.

    Returns
    -------
    PlanResult
        ``status`` is ``"ok"`` or ``"no_path"`` (blocked endpoints give
        ``"start_blocked"`` / ``"target_blocked"``); ``iterations`` is the
        number of settled nodes.
    """
    del settings
    name = "dijkstra"
    early = trivial_result(query, name)
    if early is not None:
        return early
    n = query.n_static
    s, t = query.start, query.target
    ip, ix, wt = query.static.csr_lists
    tvis = query.target_visible.tolist()
    tdist = query.target_dist_m.tolist()
    dist = [float("inf")] * (n + 2)
    prev = [-1] * (n + 2)
    done = [False] * (n + 2)
    heap: list[tuple[float, int]] = []
    dist[s] = 0.0
    for j in np.flatnonzero(query.start_visible).tolist():
        dist[j] = float(query.start_dist_m[j])
        prev[j] = s
        heap.append((dist[j], j))
    heapq.heapify(heap)
    settled = 0
    while heap:
        d, i = heapq.heappop(heap)
        if done[i]:
            continue
        done[i] = True
        settled += 1
        if i == t:
            break
        if tvis[i]:
            nd = d + tdist[i]
            if nd < dist[t]:
                dist[t] = nd
                prev[t] = i
                heapq.heappush(heap, (nd, t))
        for k in range(ip[i], ip[i + 1]):
            j = ix[k]
            nd = d + wt[k]
            if nd < dist[j]:
                dist[j] = nd
                prev[j] = i
                heapq.heappush(heap, (nd, j))
    if prev[t] < 0:
        return failure(PlanStatus.NO_PATH, name, settled)
    path = [t]
    while path[-1] != s:
        path.append(prev[path[-1]])
    path.reverse()
    return path_result(query, path, name, settled)


def shortest_length_m(query: QueryGraph) -> float:
    """Length (m) of the shortest start-target path, ``inf`` if there is none."""
    return dijkstra(query).length_m
