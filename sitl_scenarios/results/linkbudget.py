"""The ground link's analytic budget for an N-UAV line abreast in steady flight, with the relay policy's classes.

Shared by ``bench/bench_link_budget.py`` (which also measures it through the simulated links) and
``uavf report`` (the link-budget table of ``docs/results.md``): per link, the formation neighbours the relay
sends every period and the rest at 2 Hz (:func:`onboard.link.budget.steady_budget`, from encoded frame sizes).
"""

from __future__ import annotations

from typing import Any

from onboard.link.budget import steady_budget

__all__ = ["SPACING_M", "SPEED_M_S", "mission_doc", "relay_classes", "analytic"]

SPACING_M = 20.0
SPEED_M_S = 25.0


def mission_doc(n: int, dim: int = 2) -> dict[str, Any]:
    """N UAVs already in their line-abreast slots at 25 m/s east (steady formation)."""
    vehicles = []
    for i in range(n):
        y = SPACING_M * ((n - 1) / 2 - i)  # slot i of a line abreast heading east: i-th to the right (south)
        vehicles.append({"id": i + 1, "position_m": [0.0, y] + ([60.0] if dim == 3 else []),
                         "velocity_m_s": [SPEED_M_S, 0.0] + ([0.0] if dim == 3 else [])})
    doc: dict[str, Any] = {"dimension": 3} if dim == 3 else {}
    return {**doc, "name": f"steady_line_{n}", "description": f"{n} UAVs in a 20 m line abreast at 25 m/s (link budget bench)",
            "duration_s": 60.0, "vehicles": vehicles,
            "formation": {"shape": "line_abreast", "spacing_m": SPACING_M, "course_deg": 90.0, "speed_m_s": SPEED_M_S},
            "limits": {"speed_min_m_s": 17.9, "speed_max_m_s": 35.7, "accel_max_m_s2": 4.9},
            "controller": {"dt_s": 0.1, "mpc": {"horizon_steps": 20}}}


def relay_classes(n: int, dim: int = 2) -> dict[int, int]:
    """Per UAV id, how many formation neighbours the relay sends it every period (the rest at 2 Hz)."""
    from groundstation.authority import mission_gains
    from onboard.link.relay import RelayPolicy
    from onboard.mission.schema import parse_scenario

    sc = parse_scenario(mission_doc(n, dim), "<bench>")
    pol = RelayPolicy.for_mission(sc, mission_gains(sc))
    return {u: len(pol.neighbours[u]) for u in pol.ids}


def analytic(n: int, dim: int = 2) -> dict[str, Any]:
    """The worst link's budget at N UAVs (relay by need), beside the full-rate float relay of the design before."""
    k = max(relay_classes(n, dim).values())
    need = steady_budget(k, n - 1 - k, dim=dim)
    before = steady_budget(n - 1, 0, dim=dim, quantised=False)
    full_q = steady_budget(n - 1, 0, dim=dim)
    return {"uavs": n, "dim": dim, "formation_neighbours_max": k,
            "need": {"ground_to_uav_b_s": need.ground_to_uav_b_s, "uav_to_ground_b_s": need.uav_to_ground_b_s,
                     "ground_to_uav_fraction": need.ground_to_uav_fraction,
                     "uav_to_ground_fraction": need.uav_to_ground_fraction, "frames_per_s": need.frames_per_s},
            "full_rate_float_before": {"ground_to_uav_b_s": before.ground_to_uav_b_s,
                                       "ground_to_uav_fraction": before.ground_to_uav_fraction},
            "full_rate_quantised": {"ground_to_uav_b_s": full_q.ground_to_uav_b_s,
                                    "ground_to_uav_fraction": full_q.ground_to_uav_fraction}}
