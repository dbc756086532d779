"""``docs/results.md`` from the collected numbers (pure: a dict in, Markdown out).

Every number the document prints comes from ``results`` (the flights' metrics, the planner statistics, the
link budget, the committed benchmark files); the paper's numbers are quoted from the paper with their
section.  The comparison table names, for each of our numbers, the JSON file and key it was read from, so a
reader (and ``tests/test_report.py``) can check any of them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

__all__ = ["render", "lookup", "PAPER"]

#: What the paper reports, quoted (section, figure).
PAPER: dict[str, dict[str, Any]] = {
    "formed_x_m": {
        "value": 1000.0,
        "text": "≈ 1000 m",
        "where": 'Sec. IV-A, Fig. 8: "a square formation occurs when x is about 1000 m"',
    },
    "regroup_x_m": {
        "value": 3200.0,
        "text": "≈ 3200 m",
        "where": 'Sec. IV-A, Fig. 8: "they regroup ... when the value of the x coordinate is around 3200 m"',
    },
    "crossing_m": {"value": 46.6, "text": "46.6 m", "where": 'Sec. IV-C-2: "a minimum separation distance of 46.6 m"'},
    "head_on": {"value": None, "text": '"high enough" (no number)', "where": "Sec. IV-C-2, Fig. 13"},
    "gnn_time_s": {
        "value": 0.1,
        "text": "0.1 s",
        "where": 'Sec. III-B-2: "the time was 0.1 s with seven obstacles" (3.2 GHz desktop)',
    },
    "gnn_obstacles": {"value": 7, "text": "7", "where": "Sec. III-B-2"},
    "growth": {"value": 1.0, "text": "linear, O(N)", "where": "Sec. IV-E, Fig. 16"},
    "mpc_3d": {"value": None, "text": "smoother, constraints satisfied (no number)", "where": "Sec. IV-D, Fig. 15"},
}

_DASH = "–"


def lookup(results: dict[str, Any], source: str) -> Any:
    """The value at ``source``: ``CASE:a/b/c`` in a case's metrics, or ``:a/b/c`` in the top-level results."""
    where, _, path = source.partition(":")
    node: Any = (results["cases"][where] if where in results["cases"] else results["runs"][where]) if where else results
    for part in path.split("/"):
        node = node[int(part)] if isinstance(node, list) else node[part]
    return node


def _num(v: Any, nd: int = 0, unit: str = "") -> str:
    if v is None:
        return _DASH
    if isinstance(v, bool):
        return "yes" if v else "no"
    text = f"{float(v):.{nd}f}"
    return f"{text} {unit}".rstrip() if unit else text


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out + [""]


class _Rows:
    """The comparison table: each of our numbers with the key it was read from."""

    def __init__(self, results: dict[str, Any]) -> None:
        self.results = results
        self.rows: list[list[str]] = []

    def add(
        self, what: str, paper: str, source: str, nd: int, unit: str, setting: str, why: str, scale: float = 1.0
    ) -> None:
        try:
            v = lookup(self.results, source)
        except (KeyError, IndexError, TypeError):
            return  # a case not flown (``--only``): no row
        shown = None if v is None else float(v) * scale
        self.rows.append(
            [
                what,
                paper,
                _num(shown, nd, unit),
                setting,
                why,
                f"`{source}`" + ("" if scale == 1.0 else f" × {scale:g}"),
            ]
        )


def _case(results: dict[str, Any], key: str) -> dict[str, Any] | None:
    c: dict[str, Any] | None = results["cases"].get(key)
    return c


def _fig(results: dict[str, Any], name: str, alt: str) -> list[str]:
    path = results["figures"].get(name)
    return [f"![{alt}]({path})", ""] if path else []


def _verdicts(results: dict[str, Any]) -> list[str]:
    rows = []
    for key, m in results["cases"].items():
        failed = [c["name"] for c in m["criteria"] if not c["passed"]]
        obst = [o["min_distance_m"] for o in m["obstacles"]]
        rows.append(
            [
                f"`{key}`",
                m["case"]["file"],
                m["case"]["title"],
                "pass" if m["passed"] else "FAIL: " + ", ".join(failed),
                _num(m["separation"]["min_m"], 1, "m"),
                _num(min(obst) if obst else None, 2, "m"),
                str(m["mpc"]["fallbacks"]),
            ]
        )
    return _table(
        ["case", "file", "what", "criteria", "min separation", "closest to an obstacle (raw)", "MPC fallbacks"], rows
    )


def _summary(results: dict[str, Any]) -> list[str]:
    r = _Rows(results)
    sq = _case(results, "obstacles")
    thr = "the shape error below the threshold for good (the criterion's 1 m, and tighter)"
    for th in ("1", "0.2", "0.1"):
        r.add(
            f"square formed at x (threshold {th} m)",
            PAPER["formed_x_m"]["text"],
            f"obstacles:milestones/{th}/formed_x_m",
            0,
            "m",
            f"paper_obstacles.yaml; threshold {th} m",
            "the paper reads Fig. 8 by eye; " + thr,
        )
    for th in ("1", "0.2"):
        r.add(
            f"regrouped at x (threshold {th} m)",
            PAPER["regroup_x_m"]["text"],
            f"obstacles:milestones/{th}/regroup_x_m",
            0,
            "m",
            f"paper_obstacles.yaml; threshold {th} m",
            "regroup is read after the last danger phase; " + thr,
        )
    if sq is not None:
        r.add(
            "closest approach to an obstacle",
            "not given",
            "obstacles:closest_obstacle_m",
            1,
            "m",
            f"buffer {_num(sq['settings']['buffer_m'], 0, 'm')}",
            "the paper gives no clearance; ours is the raw polygon's",
        )
    cr = _case(results, "crossing")
    lit = _case(results, "crossing_literal")
    if cr is not None:
        s = cr["settings"]
        r.add(
            "crossing: minimum separation",
            PAPER["crossing_m"]["text"],
            "crossing:encounter/closest_m",
            1,
            "m",
            f"swept {s['keepout_length_m']:g} × {s['keepout_width_m']:g} m box + {s['keepout_margin_m']:g} m margin (default)",
            "the box is swept to the predicted closest approach: a static box re-planned each second is seen too late for "
            "the turn radius",
        )
    if lit is not None:
        s = lit["settings"]
        r.add(
            "crossing: minimum separation, literal box",
            PAPER["crossing_m"]["text"],
            "crossing_literal:encounter/closest_m",
            1,
            "m",
            f"the paper's {s['keepout_length_m']:g} × {s['keepout_width_m']:g} m box, no sweep, no margin",
            "the literal box: the yielding UAV turns late (why the default sweeps it)",
        )
    r.add(
        "head-on: minimum separation",
        PAPER["head_on"]["text"],
        "head_on:encounter/closest_m",
        1,
        "m",
        "swept box + margin (default)",
        "the paper shows a plot only",
    )
    r.add(
        "head-on: minimum separation, literal box",
        PAPER["head_on"]["text"],
        "head_on_literal:encounter/closest_m",
        1,
        "m",
        "the paper's box, no sweep, no margin",
        "as for the crossing",
    )
    pl = results.get("planning")
    if pl:
        k = pl["timing_index_7"]
        r.add(
            f"onboard re-plan time, {PAPER['gnn_obstacles']['text']} obstacles (gnn)",
            PAPER["gnn_time_s"]["text"],
            f":planning/timing/rows/{k}/replan_s/gnn",
            2,
            "ms",
            "CPU time, median; Python on this machine",
            "a different machine and language; the paper's time is its network's settling in Matlab",
            scale=1e3,
        )
        r.add(
            f"paper's time over ours, {PAPER['gnn_obstacles']['text']} obstacles",
            _DASH,
            ":planning/paper_over_ours_7",
            0,
            "×",
            "the paper's time divided by our median re-plan (gnn)",
            "see the row above",
        )
        r.add(
            "re-plan growth exponent (gnn, log-log fit)",
            PAPER["growth"]["text"],
            ":planning/timing/growth_exponent_loglog/replan gnn",
            2,
            "",
            "random scenes in a fixed 1000 × 600 m field",
            "the onboard re-plan on a precomputed graph (the ground builds it)",
        )
        r.add(
            "graph build growth exponent (ground)",
            "not measured",
            ":planning/timing/growth_exponent_loglog/build",
            2,
            "",
            "same scenes",
            "the paper times the GNN only; the visibility graph is the ground's job here",
        )
    cu = _case(results, "cuboids")
    if cu is not None:
        r.add(
            "3-D: peak acceleration (limit " + _num(cu["settings"]["accel_max_m_s2"], 1, "m/s²") + ")",
            PAPER["mpc_3d"]["text"],
            "cuboids:limits/observed_accel_max_m_s2",
            2,
            "m/s²",
            "cuboids_paper.yaml, MPC under its limits",
            "ours measured",
        )
        r.add(
            "3-D: closest approach to a cuboid",
            "not given",
            "cuboids:closest_obstacle_m",
            1,
            "m",
            f"buffer {_num(cu['settings']['buffer_m'], 0, 'm')}",
            "ours measured",
        )
    return _table(["quantity", "paper", "ours", "our setting", "why they differ", "read from"], r.rows)


def _milestones(m: dict[str, Any]) -> list[str]:
    rows = []
    for th, s in m["milestones"].items():
        rows.append(
            [
                f"{th} m",
                _num(s.get("formed_x_m"), 0, "m"),
                _num(s.get("formed_time_s"), 1, "s"),
                _num(s.get("break_x_m"), 0, "m"),
                _num(s.get("regroup_x_m"), 0, "m"),
                _num(s.get("regroup_time_s"), 1, "s"),
                _num(s.get("rms_error_after_formed_m"), 3, "m"),
            ]
        )
    return _table(
        [
            "threshold",
            "formed at x",
            "formed at t",
            "break at x",
            "regrouped at x",
            "regrouped at t",
            "RMS error after forming",
        ],
        rows,
    )


def _danger_table(results: dict[str, Any], keys: Sequence[str]) -> list[str]:
    rows = []
    for key in keys:
        m = _case(results, key)
        if m is None:
            continue
        f = m.get("formation") or {}
        obst = m["obstacles"]
        closest = min(obst, key=lambda o: o["min_distance_m"]) if obst else None
        rows.append(
            [
                f"`{key}`",
                _num(f.get("break_x_m"), 0, "m"),
                _num(f.get("regroup_x_m"), 0, "m"),
                _DASH if closest is None else f"{_num(closest['min_distance_m'], 1, 'm')} ({closest['id']})",
                _num(m["settings"]["buffer_m"], 0, "m"),
                _num(m["separation"]["min_m"], 1, "m"),
                str(len(m["single_file"])),
                str(m["mpc"]["fallbacks"]),
                str(m["plans"]["count"]),
            ]
        )
    return _table(
        [
            "case",
            "break at x",
            "regrouped at x (1 m)",
            "closest to an obstacle (raw)",
            "buffer",
            "min separation",
            "single-file events",
            "MPC fallbacks",
            "plans",
        ],
        rows,
    )


def _replans(m: dict[str, Any]) -> list[str]:
    rows = []
    for v, row in m["replans"].items():
        lengths = ", ".join(f"UAV {u}: {_num(x, 0, 'm')}" for u, x in sorted(row["first_length_m"].items()))
        name = f"{v} (ground)" if not row.get("own_detection") else "own detection (local, before the ground's version)"
        rows.append([name, _num(row["first_t_s"], 1, "s"), str(row["plans"]), lengths or _DASH])
    pops = [o for o in m["obstacles"] if o["popup"]]
    out = _table(["map version", "first plan at t", "plans on it", "first plan's length per UAV"], rows)
    for o in pops:
        out += [
            f"Pop-up `{o['id']}`: seen at t = {_num(o.get('detected_time_s'), 1, 's')} by UAV "
            f"{o.get('detected_by_uav', _DASH)} at x = {_num(o.get('detected_x_m'), 0, 'm')}; closest approach "
            f"{_num(o['min_distance_m'], 1, 'm')}.",
            "",
        ]
    return out


def _encounters(results: dict[str, Any]) -> list[str]:
    rows = []
    for key in (
        "head_on",
        "head_on_no_margin",
        "head_on_literal",
        "head_on_lower_index",
        "crossing",
        "crossing_literal",
    ):
        m = _case(results, key)
        if m is None:
            continue
        s, e = m["settings"], m["encounter"]
        rows.append(
            [
                f"`{key}`",
                f"{s['keepout_length_m']:g} × {s['keepout_width_m']:g} m",
                "yes" if s["keepout_swept"] else "no",
                _num(s["keepout_margin_m"], 0, "m"),
                s["yielding"],
                ", ".join(map(str, e["yielding_uavs"])) or _DASH,
                _num(e["closest_m"], 1, "m"),
                _num(e["closest_time_s"], 1, "s"),
                _num(s["separation_criterion_m"], 0, "m"),
                "pass" if m["passed"] else "FAIL",
            ]
        )
    return _table(
        [
            "case",
            "box",
            "swept",
            "margin",
            "yielding",
            "UAV that yielded",
            "min separation",
            "at t",
            "criterion",
            "verdict",
        ],
        rows,
    )


def _three_d(results: dict[str, Any]) -> list[str]:
    rows = []
    for key in ("cuboids", "cuboids_paper_planner"):
        m = _case(results, key)
        if m is None:
            continue
        closest = m["closest_obstacle_m"]
        alt = m.get("altitude") or {}
        rows.append(
            [
                f"`{key}`",
                m["settings"]["planner3d_variant"],
                ", ".join(_num(x, 0, "m") for x in m["path_length_m"]),
                _num(closest, 1, "m"),
                _num(m["limits"]["observed_accel_max_m_s2"], 2, "m/s²"),
                _num(m["limits"]["accel_max_m_s2"], 1, "m/s²"),
                _num(alt.get("observed_altitude_max_m"), 0, "m"),
                str(m["plans"]["count"]),
                "pass" if m["passed"] else "FAIL",
            ]
        )
    return _table(
        [
            "case",
            "planner",
            "flown path per UAV",
            "closest to a cuboid (raw)",
            "peak acceleration",
            "limit",
            "highest altitude",
            "plans",
            "verdict",
        ],
        rows,
    )


def _planning(pl: dict[str, Any]) -> list[str]:
    rows = []
    for r in pl["timing"]["rows"]:
        rows.append(
            [
                str(r["obstacles"]),
                _num(r["nodes_median"]),
                _num(r["edges_median"]),
                _num(1e3 * r["build_s"], 2, "ms"),
                _num(1e3 * r["add_obstacle_s"], 2, "ms"),
                _num(1e3 * r["replan_s"]["gnn"], 3, "ms"),
                _num(1e3 * r["replan_s"]["gnn-paper"], 3, "ms"),
                _num(1e3 * r["replan_s"]["dijkstra"], 3, "ms"),
            ]
        )
    out = _table(
        [
            "obstacles",
            "nodes",
            "edges",
            "graph build (ground)",
            "pop-up update (ground)",
            "re-plan gnn",
            "re-plan gnn-paper",
            "re-plan dijkstra",
        ],
        rows,
    )
    exps = pl["timing"]["growth_exponent_loglog"]
    out += [
        "Fitted growth exponents (log-log least squares over the sizes above): "
        + ", ".join(f"{k} {_num(v, 2)}" for k, v in exps.items())
        + ".",
        "",
    ]
    out += [
        f"The paper's {PAPER['gnn_time_s']['text']} at {PAPER['gnn_obstacles']['text']} obstacles against our median gnn re-plan "
        f"there: {_num(pl['paper_over_ours_7'], 0)}× (different machine, language and problem split: the paper's time includes "
        "its network's settling, ours runs on a graph the ground station precomputed).",
        "",
    ]
    return out


def _optimality(pl: dict[str, Any]) -> list[str]:
    rows = []
    for n, res in pl["ratios"].items():
        for name in pl["planners_shown"]:
            p = res["planners"][name]
            within = p["fraction_within_1.0001_of_solvable"]
            rows.append(
                [
                    n,
                    f"`{name}`",
                    f"{res['solvable']}/{res['scenes']}",
                    _num(100 * p["failure_fraction"], 1, "%"),
                    _num(p["ratio_mean"], 4),
                    _num(p["ratio_p99"], 4),
                    _num(p["ratio_max"], 4),
                    _num(None if within is None else 100 * within, 1, "%"),
                ]
            )
    return _table(
        [
            "obstacles",
            "planner",
            "solvable scenes",
            "read-out failed",
            "length / Dijkstra: mean",
            "p99",
            "max",
            "within 0.01 % of the shortest",
        ],
        rows,
    )


def _link(link: list[dict[str, Any]]) -> list[str]:
    rows = []
    for b in link:
        rows.append(
            [
                str(b["uavs"]),
                str(b["formation_neighbours_max"]),
                _num(b["need"]["ground_to_uav_b_s"], 0, "B/s"),
                _num(100 * b["need"]["ground_to_uav_fraction"], 1, "%"),
                _num(b["need"]["uav_to_ground_b_s"], 0, "B/s"),
                _num(100 * b["need"]["uav_to_ground_fraction"], 1, "%"),
                _num(100 * b["full_rate_float_before"]["ground_to_uav_fraction"], 1, "%"),
            ]
        )
    return _table(
        [
            "UAVs",
            "formation neighbours relayed every period",
            "ground → UAV",
            "of the link",
            "UAV → ground",
            "of the link",
            "ground → UAV, full-rate float relay (the design before)",
        ],
        rows,
    )


def _footprint(fp: dict[str, Any], source: str) -> list[str]:
    rows = []
    for name, p in fp.get("profiles", {}).items():
        ops = (p.get("ops") or {}).get("ops_per_cycle_bound")
        ratio = p.get("ratio_ops_to_budget_bound")
        rows.append(
            [
                f"`{name}`",
                _num(p.get("cpu_median_ms"), 2, "ms"),
                _num(p.get("cpu_p99_ms"), 2, "ms"),
                _num(p.get("peak_rss_max_mb"), 1, "MB"),
                _num(ops, 0, "flops") if isinstance(ops, (int, float)) else _DASH,
                _num(ratio, 3) if isinstance(ratio, (int, float)) else _DASH,
            ]
        )
    t = fp.get("targets", {})
    out = [
        f"From `{source}` (the benchmark `bench/bench_onboard_footprint.py`, run {fp.get('when', _DASH)}; it flies real "
        f"onboard processes, so it is not rerun here). Targets: CPU {_num(t.get('cpu_ms'), 1, 'ms')} per cycle, "
        f"{_num(t.get('rss_mb'), 0, 'MB')} resident.",
        "",
    ]
    return out + _table(
        [
            "MPC profile",
            "CPU per cycle, median",
            "p99",
            "peak resident memory",
            "worst cycle by construction",
            "of the 486 budget",
        ],
        rows,
    )


def _campaign(cp: dict[str, Any], source: str) -> list[str]:
    tot = cp.get("total", {})
    cmd = cp.get("command", {})
    out = [
        f"From `{source}` (`uavf campaign`, commit {cp.get('commit', _DASH)}, {cmd.get('scenes', _DASH)} scenes per family, seed "
        f"{cmd.get('seed', _DASH)}; a campaign takes longer than this report may, see `docs/campaign.md`): "
        f"{tot.get('passed', _DASH)} of {tot.get('scenes', _DASH)} scenes pass "
        f"({_num(100 * tot['pass_rate'] if 'pass_rate' in tot else None, 0, '%')}).",
        "",
    ]
    fam = cp.get("families") or cp.get("by_family") or {}
    rows = [
        [f"`{k}`", str(v.get("passed", _DASH)), str(v.get("scenes", _DASH))]
        for k, v in fam.items()
        if isinstance(v, dict)
    ]
    return out + (_table(["family", "passed", "scenes"], rows) if rows else [])


def _runs(results: dict[str, Any]) -> list[str]:
    """The ``uavf run`` flights, and paper_square three ways (the MPC's model, the fixed-wing model, real processes)."""
    rows = []
    for key, m in results["runs"].items():
        c = m["case"]
        f = m.get("formation") or {}
        mpc = m.get("mpc") or {}
        verdict = "pass" if m.get("passed") else "FAIL" + (f": {m['error']}" if m.get("error") else "")
        rows.append([f"`{key}`", c["title"], f"`uavf run sitl_scenarios/{c['file']} {' '.join(c['args'])}`",
                     _num(f.get("formed_time_s"), 1, "s"), _num(f.get("rms_error_after_formed_m"), 3, "m"),
                     _num((m.get("separation") or {}).get("min_m"), 2, "m"), str(mpc.get("fallbacks", _DASH)),
                     _num(c["wall_s"], 0, "s"), verdict])
    out = ["Every program as its own process (`uavf run`): built-in MAVLink vehicles, `uavf onboard` per UAV, `uavf gcs`, the "
           "simulated 115.2 kb/s serial links over pseudo-terminals; the clocks run faster than the wall clock by the factor "
           "given (`--speedup`).", ""]
    out += _table(["case", "what", "command", "formed at t", "RMS error after forming", "min separation", "MPC fallbacks",
                   "wall time", "verdict"], rows)
    trio = [("`uavf sim`, the MPC's double integrator", _case(results, "square")),
            ("`uavf sim --vehicle-model fixedwing`", _case(results, "square_fixedwing")),
            ("`uavf run`, built-in PX4 fixed-wing processes", results["runs"].get("run_square"))]
    rows = []
    for what, m in trio:
        if m is None:
            continue
        f = m.get("formation") or {}
        rows.append([what, _num(f.get("formed_time_s"), 1, "s"), _num(f.get("formed_x_m"), 0, "m"),
                     _num(f.get("rms_error_after_formed_m"), 3, "m"), _num(f.get("max_error_after_formed_m"), 3, "m"),
                     _num((m.get("separation") or {}).get("min_m"), 2, "m")])
    if len(rows) > 1:
        out += ["paper_square three ways:", ""]
        out += _table(["flown by", "formed at t", "formed at x", "RMS error after forming", "max error after forming",
                       "min separation"], rows)
    return out


def _departures(results: dict[str, Any]) -> list[str]:
    out = ["## Where this implementation departs from the paper", ""]
    eq = results.get("eq14") or []
    out += [
        "### Eq. 14",
        "",
        "The paper prints `P A + Aᵀ P − P B R Bᵀ P + Q = 0` and `Aᵀ H − P B R Bᵀ H − Q x_d = 0`. The second line is "
        "already the closed-loop form `(A − B R⁻¹ Bᵀ P)ᵀ H = Q x_d`; both lines carry one typo, `R` where `R⁻¹` belongs. "
        "We solve the corrected equations (`onboard/control/lqr.py`, derivation in `docs/safe_mode.md`). Measured on the "
        "square's formation system with its weights (`R` scaled):",
        "",
    ]
    out += _table(
        ["R scale", "printed P's residual in the true CARE (relative to ‖Q‖)", "printed gain / true gain"],
        [[_num(e["r_scale"], 0), f"{e['care_residual_relative']:.2e}", _num(e["gain_ratio"], 3)] for e in eq],
    )
    out += [
        "With `R = I` the typo is invisible (the residual is round-off), which may be why it went unnoticed.",
        "",
    ]
    pl = results.get("planning")
    if pl:
        worst = max(pl["ratios"].values(), key=lambda r: r["planners"]["gnn-paper"]["failure_fraction"])
        g = worst["planners"]["gnn-paper"]
        out += [
            "### The GNN read-out",
            "",
            "The paper walks the neural activity greedily from the start (eq. 19-20, `gnn-paper`). That walk can cycle or stop "
            "short: at " + next(n for n, r in pl["ratios"].items() if r is worst) + " obstacles it failed on "
            f"{_num(100 * g['failure_fraction'], 1, '%')} of the solvable scenes and its paths were up to "
            f"{_num(g['ratio_max'], 3)}× "
            "the shortest. The default `gnn` reads the same network's steady state exactly (the distance field), and a failed "
            "read-out falls back to Dijkstra on board; the table of the planner section shows all three on the same scenes.",
            "",
        ]
    hi, lo = _case(results, "head_on"), _case(results, "head_on_lower_index")
    if hi and lo:
        out += [
            "### The priority convention",
            "",
            "The paper's text (Sec. III-B-3) lets the UAV with the lower priority index give way; its Fig. 12 shows UAV 2 "
            "avoiding "
            "UAV 1. We default to `yielding: higher_index` (Fig. 12: priority 1 keeps its course). Measured on the head-on case: "
            f"with `higher_index` UAV {', '.join(map(str, hi['encounter']['yielding_uavs']))} yields, minimum separation "
            f"{_num(hi['encounter']['closest_m'], 1, 'm')}; with `lower_index` UAV "
            f"{', '.join(map(str, lo['encounter']['yielding_uavs']))} "
            f"yields, {_num(lo['encounter']['closest_m'], 1, 'm')}. Either is one setting.",
            "",
        ]
    cr, lit = _case(results, "crossing"), _case(results, "crossing_literal")
    if cr and lit:
        out += [
            "### The swept keep-out box",
            "",
            f"The paper plans around a {lit['settings']['keepout_length_m']:g} × {lit['settings']['keepout_width_m']:g} m "
            "box at the "
            "other UAV's current position. Re-planned each second around a static box, a fixed-wing UAV with this turn radius "
            f"turns too late: the literal box gives {_num(lit['encounter']['closest_m'], 1, 'm')} at the crossing (criterion "
            f"{_num(lit['settings']['separation_criterion_m'], 0, 'm')}). The default sweeps the box to the predicted "
            "closest approach "
            f"and adds a {_num(cr['settings']['keepout_margin_m'], 0, 'm')} margin: "
            f"{_num(cr['encounter']['closest_m'], 1, 'm')}.",
            "",
        ]
    ob = _case(results, "oblique_gap")
    if ob:
        closest = ob["closest_obstacle_m"]
        out += [
            "### Curvature-limited references",
            "",
            "The paper's upper layer hands the MPC straight legs with sharp turns (its Fig. 14). A fixed-wing UAV cannot fly a "
            "corner, so the MPC's soft obstacle constraints would be violated in the turn. Our references are flown on the turn "
            f"radius at the current speed (`turn_accel_fraction` {_num(ob['settings']['turn_accel_fraction'], 1)} of the "
            "acceleration limit) and never enter the buffer; the safety filter (`docs/safety.md`) enforces the buffer and "
            f"separation. Measured on the oblique, off-centre gap: closest approach {_num(closest, 2, 'm')} to the raw "
            "walls against "
            f"a {_num(ob['settings']['buffer_m'], 0, 'm')} buffer, peak acceleration "
            f"{_num(ob['limits']['observed_accel_max_m_s2'], 2, 'm/s²')} (limit "
            f"{_num(ob['limits']['accel_max_m_s2'], 1, 'm/s²')}).",
            "",
        ]
    cu, cp = _case(results, "cuboids"), _case(results, "cuboids_paper_planner")
    if cu and cp:
        out += [
            "### The 3-D planner",
            "",
            "The paper plans in one plane through the UAV and the target and re-plans at every waypoint "
            "(`planner3d_variant: paper`). "
            "The default `improved` searches a pencil of planes through the same line and keeps the shortest "
            "(`docs/planning3d.md`). "
            "Flown path per UAV on the paper's cuboids: paper "
            + ", ".join(_num(x, 0, "m") for x in cp["path_length_m"])
            + "; improved "
            + ", ".join(_num(x, 0, "m") for x in cu["path_length_m"])
            + ".",
            "",
        ]
    return out


def render(results: dict[str, Any]) -> str:
    """The whole ``docs/results.md``."""
    meta = results["meta"]
    cases = results["cases"]
    out = [
        "# Results: the paper side by side with this implementation",
        "",
        "<!-- generated by `uavf report`: do not edit by hand; rerun it instead -->",
        "",
        f"Generated by `{meta['command']}` on {meta['date']} at commit `{meta['commit']}`, on {meta['machine']} "
        f"(Python {meta['python']}), in {_num(meta['wall_time_s'], 0, 's')}. Every flight is the fast-time simulator "
        "(`uavf sim`): the real autonomy and ground cores over a model of each 115.2 kb/s link, seed "
        f"{meta['seed']}. Each case's `metrics.json` is in `docs/results/<case>/`; the numbers below are read from those "
        "files and from `docs/results/results.json`. Rebuild: `.venv/bin/uavf report` after the README's install."
        + (" **Reduced run** (`--quick`): fewer planner scenes." if meta["quick"] else ""),
        "",
    ]
    out += ["## The paper's numbers and ours", ""] + _summary(results)
    out += ["The paper's numbers, where it gives them:", ""]
    out += [f"- {v['text']}: {v['where']}" for k, v in PAPER.items() if k != "gnn_obstacles"] + [""]
    if "obstacles" in cases or "square" in cases:
        out += ["## Safe mode: forming the square (Fig. 8–9)", ""]
        if "square" in cases:
            out += ["`paper_square.yaml`: four UAVs from non-square starts form the square heading east.", ""]
            out += _milestones(cases["square"]) + _fig(results, "fig09_square", "Fig. 9: the square forming")
        if "obstacles" in cases:
            out += [
                "`paper_obstacles.yaml` (the paper's Fig. 8 mission): where the square forms, breaks and regroups depends on the "
                "threshold on the shape error (the largest distance of a UAV from its slot). The paper reads its figure by eye.",
                "",
            ]
            out += _milestones(cases["obstacles"]) + _fig(
                results, "fig08_forming", "Fig. 8: forming and regrouping against x"
            )
    if "obstacles" in cases:
        out += ["## Danger mode: three obstacles and a pop-up (Fig. 10–11)", ""] + _replans(cases["obstacles"])
        out += _fig(results, "fig10_11_replan", "Fig. 10-11: plans before and after the pop-up")
    if any(k in cases for k in ("obstacles", "narrow", "dense", "oblique_gap")):
        out += ["### The danger-mode cases", ""] + _danger_table(
            results, ("obstacles", "narrow", "dense", "oblique_gap")
        )
    if any(k.startswith(("head_on", "crossing")) for k in cases):
        out += ["## Collision avoidance: head-on and crossing (Fig. 12–13)", ""] + _encounters(results)
        out += _fig(results, "fig12_13_encounters", "Fig. 12-13: encounters and separation")
    if "cuboids" in cases or "cuboids_paper_planner" in cases:
        out += (
            ["## 3-D: three cuboids (Fig. 14–15)", ""]
            + _three_d(results)
            + _fig(results, "fig14_15_3d", "Fig. 14-15: 3-D paths")
        )
    pl = results.get("planning")
    if pl:
        out += (
            [
                "## Computation time against the number of obstacles (Fig. 16)",
                "",
                f"CPU time (`time.process_time`), medians over {pl['timing_scenes']} random scenes × {pl['timing_reps']} "
                "repetitions per "
                "size, fixed 1000 × 600 m field.",
                "",
            ]
            + _planning(pl)
            + _fig(results, "fig16_time", "Fig. 16: time against obstacles")
        )
        out += [
            "## Planner optimality",
            "",
            f"Path length over Dijkstra's on the same visibility graph, {pl['ratio_scenes']} random scenes per size (seed "
            f"{pl['seed']}). `gnn` is the default, `gnn-paper` the paper's read-out, `dijkstra` the exact oracle.",
            "",
        ]
        out += _optimality(pl) + _fig(results, "optimality", "planner optimality")
    if results.get("link"):
        out += [
            "## Link budget (115.2 kb/s, steady formation flight)",
            "",
            "Analytic, from encoded signed frame sizes and the relay policy (`onboard/link/budget.py`; the benchmark "
            "`bench/bench_link_budget.py` measures it through the simulated links).",
            "",
        ] + _link(results["link"])
    if results.get("footprint"):
        out += ["## Onboard footprint", ""] + _footprint(results["footprint"], results["footprint_source"])
    if results.get("campaign"):
        out += ["## Safety campaign", ""] + _campaign(results["campaign"], results["campaign_source"])
    if results.get("runs"):
        out += ["## Real processes (`uavf run`)", ""] + _runs(results)
    out += _departures(results)
    if "copter_square" in cases:
        cs = cases["copter_square"]
        out += [
            "## One scenario file for `uavf sim` and `uavf run`",
            "",
            f"`{cs['case']['file']}` carries a `runner:` section (for `uavf run`); `uavf sim` and this report fly the same "
            "file and "
            f"ignore that section (`uavf sim` says so once). Here it "
            + ("passes" if cs["passed"] else "fails")
            + " its criteria.",
            "",
        ]
    out += ["## Every case", ""] + _verdicts(results)
    return "\n".join(out).rstrip() + "\n"
