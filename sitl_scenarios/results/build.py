"""Run everything ``docs/results.md`` shows and write it: the cases, the planner statistics, the figures, the document.

The output is staged in a fresh directory beside the target and moved into place only when complete, so an
interrupted or failed run leaves the previous document and figures as they were.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from onboard.errors import ConfigError
from sitl_scenarios.results.cases import CaseRun, fly_case, fly_run, select_cases, select_runs

__all__ = ["ReportOptions", "build_report", "default_out_dir", "RESULTS_MD", "RESULTS_DIR", "REPO_ROOT", "SCENARIO_DIR"]

RESULTS_MD = "results.md"
RESULTS_DIR = "results"
#: The checkout this package lives in (committed benchmark results, docs/; an installed copy has neither).
REPO_ROOT = Path(__file__).resolve().parents[2]
#: The scenario files (package data of ``sitl_scenarios``: there in a checkout and in an install).
SCENARIO_DIR = Path(__file__).resolve().parents[1]


def default_out_dir() -> Path:
    """The checkout's ``docs/`` (an installed copy: ``./docs``)."""
    return REPO_ROOT / "docs" if (REPO_ROOT / "pyproject.toml").is_file() else Path("docs")
#: The planners the optimality section shows (the benchmark also times two gnn-paper ablations).
PLANNERS_SHOWN = ("gnn", "gnn-paper", "dijkstra")


@dataclass(frozen=True)
class ReportOptions:
    """What ``uavf report`` runs: ``only`` cases (None: all), ``quick`` (fewer planner scenes), into ``out_dir``."""

    out_dir: Path
    only: Sequence[str] | None = None
    quick: bool = False
    seed: int = 0
    planning: bool = True
    #: fly the ``uavf run`` cases (real processes, built-in vehicles)
    runs: bool = True
    command: str = "uavf report"


def _commit(root: Path) -> str:
    try:
        head = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown (not a git checkout)"
    return head + ("-dirty" if dirty else "")


def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    return f"{platform.system()} {platform.machine()} ({os.cpu_count()} CPUs, {cpu})"


def _planning(quick: bool, seed: int, log: Callable[[str], None]) -> dict[str, Any]:
    from sitl_scenarios.results.planner_stats import bench_ratios, bench_timing

    counts = [1, 7, 15] if quick else [1, 3, 7, 15, 30, 60, 100]
    t_scenes, t_reps = (1, 1) if quick else (3, 3)
    r_counts, r_scenes = ([3, 7], 10) if quick else ([3, 7, 15, 30], 200)
    timing = bench_timing(counts, t_scenes, t_reps, seed, log=log)
    ratios = bench_ratios(r_counts, r_scenes, seed + 1, log=log, keep_samples=True)
    k7 = next(i for i, r in enumerate(timing["rows"]) if r["obstacles"] == 7)
    return {
        "timing": timing,
        "ratios": ratios,
        "timing_index_7": k7,
        "seed": seed,
        "timing_scenes": t_scenes,
        "timing_reps": t_reps,
        "ratio_scenes": r_scenes,
        "planners_shown": list(PLANNERS_SHOWN),
        "paper_over_ours_7": 0.1 / timing["rows"][k7]["replan_s"]["gnn"],
    }


def _committed(name: str) -> tuple[dict[str, Any] | None, str]:
    path = REPO_ROOT / "bench" / "results" / name
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None, ""
    return (data if isinstance(data, dict) else None), f"bench/results/{name}"


def _figures(runs: dict[str, CaseRun], planning: dict[str, Any] | None, fig_dir: Path) -> dict[str, str]:
    from sitl_scenarios.plots import save_png
    from sitl_scenarios.results import figures as F

    made: dict[str, str] = {}

    def put(name: str, fig: Any) -> None:
        save_png(fig, fig_dir / f"{name}.png")
        made[name] = f"{RESULTS_DIR}/{name}.png"

    if "square" in runs:
        put("fig09_square", F.square_figure(runs["square"]))
    if "obstacles" in runs:
        put("fig08_forming", F.forming_figure(runs["obstacles"]))
        put("fig10_11_replan", F.replan_figure(runs["obstacles"]))
    enc = [runs[k] for k in ("head_on", "head_on_literal", "crossing", "crossing_literal") if k in runs]
    if enc:
        put("fig12_13_encounters", F.encounters_figure(enc))
    if "cuboids" in runs:
        put("fig14_15_3d", F.figure_3d(runs["cuboids"]))
    if planning is not None:
        from sitl_scenarios.results.document import PAPER

        put(
            "fig16_time",
            F.planning_time_figure(planning["timing"], PAPER["gnn_time_s"]["value"], PAPER["gnn_obstacles"]["value"]),
        )
        put("optimality", F.optimality_figure(planning["ratios"], PLANNERS_SHOWN))
    return made


def _install(stage: Path, out_dir: Path) -> None:
    """Move the staged document and figures into ``out_dir``, replacing the previous ones."""
    target_dir, target_md = out_dir / RESULTS_DIR, out_dir / RESULTS_MD
    old = None
    if target_dir.exists():
        old = out_dir / f".{RESULTS_DIR}.old-{os.getpid()}"
        os.replace(target_dir, old)
    os.replace(stage / RESULTS_DIR, target_dir)
    os.replace(stage / RESULTS_MD, target_md)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _check_out_dir(out_dir: Path) -> None:
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError(str(out_dir), "", "exists and is not a directory")
    target = out_dir / RESULTS_DIR
    if target.exists():
        stray = [p.name for p in target.iterdir() if not (p.suffix == ".png" or p.name == "results.json" or p.is_dir())]
        if stray:
            raise ConfigError(
                str(target),
                "",
                f"holds files the report did not write ({', '.join(sorted(stray)[:3])}); "
                "it replaces this directory, so move them first",
            )


def build_report(
    opts: ReportOptions, *, log: Callable[[str], None] = print, progress: Callable[[str, int, int], Any] | None = None
) -> dict[str, Any]:
    """Fly, measure, draw and write; returns the results the document was rendered from."""
    from sitl_scenarios.results.document import render
    from sitl_scenarios.results.linkbudget import analytic
    from sitl_scenarios.results.measures import eq14_printed_vs_corrected

    cases = select_cases(opts.only)
    _check_out_dir(opts.out_dir)
    opts.out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    runs: dict[str, CaseRun] = {}
    stage = Path(tempfile.mkdtemp(prefix=".results-stage-", dir=opts.out_dir))
    try:
        fig_dir = stage / RESULTS_DIR
        fig_dir.mkdir()
        for i, case in enumerate(cases):
            if progress is not None:
                progress(case.key, i, len(cases))
            run = fly_case(case, SCENARIO_DIR, seed=opts.seed)
            runs[case.key] = run
            (fig_dir / case.key).mkdir()
            (fig_dir / case.key / "metrics.json").write_text(json.dumps(run.metrics, indent=1) + "\n", encoding="utf-8")
            log(
                f"  {case.key}: {'pass' if run.metrics['passed'] else 'FAIL'} ({run.metrics['simulated_s']:.0f} s flown)"
            )
        run_cases = select_runs(opts.only) if opts.runs else []
        runs_m: dict[str, dict[str, Any]] = {}
        if run_cases:
            work = Path(tempfile.mkdtemp(prefix="uavf-report-runs-"))
            try:
                for rc in run_cases:
                    if progress is not None:
                        progress(rc.key, len(cases), len(cases))
                    m = runs_m[rc.key] = fly_run(rc, SCENARIO_DIR, work)
                    (fig_dir / rc.key).mkdir()
                    (fig_dir / rc.key / "metrics.json").write_text(json.dumps(m, indent=1) + "\n", encoding="utf-8")
                    log(f"  {rc.key}: {'pass' if m.get('passed') else 'FAIL'} ({m['case']['wall_s']:.0f} s wall)")
            finally:
                shutil.rmtree(work, ignore_errors=True)
        if progress is not None:
            progress("planner statistics", len(cases), len(cases))
        planning = _planning(opts.quick, opts.seed, log) if opts.planning else None
        sq = runs["square"].scenario if "square" in runs else None
        from onboard.control.lqr import LqrWeights

        eq14 = eq14_printed_vs_corrected(sq.n_vehicles if sq else 4, 2, sq.controller.safe_mode if sq else LqrWeights())
        footprint, fp_src = _committed("onboard_footprint.json")
        campaign, cp_src = _committed("campaign.json")
        results: dict[str, Any] = {
            "meta": {
                "command": opts.command,
                "date": _dt.date.today().isoformat(),
                "commit": _commit(REPO_ROOT),
                "machine": _machine(),
                "python": platform.python_version(),
                "quick": opts.quick,
                "seed": opts.seed,
                "cases": [c.key for c in cases],
            },
            "cases": {k: r.metrics for k, r in runs.items()},
            "runs": runs_m,
            "planning": planning,
            "link": [analytic(n) for n in (4, 8, 16, 32)],
            "footprint": footprint,
            "footprint_source": fp_src,
            "campaign": campaign,
            "campaign_source": cp_src,
            "eq14": eq14,
        }
        results["figures"] = _figures(runs, planning, fig_dir)
        results["meta"]["wall_time_s"] = time.monotonic() - t0
        top = {k: v for k, v in results.items() if k not in ("cases", "runs")}
        (fig_dir / "results.json").write_text(json.dumps(top, indent=1) + "\n", encoding="utf-8")
        (stage / RESULTS_MD).write_text(render(results), encoding="utf-8")
        _install(stage, opts.out_dir)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return results
