"""Run a campaign on local processes or a Dask cluster, summarise it and write its directory.

A campaign is the list of jobs ``(family, campaign seed, index)``; each job is a pure function
(:func:`sitl_scenarios.campaign.score.run_job`), so where it runs (inline, a process pool, a Dask worker) changes
nothing in its record, and :func:`summarize` sorts the records before it counts: the same command gives the
same ``summary.json``.
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from onboard.errors import UavfError
from sitl_scenarios.campaign.families import FAMILIES, SceneSpec, make_scene
from sitl_scenarios.campaign.score import FAILURE_KINDS, FLAG_KINDS, run_job

__all__ = ["CampaignError", "Job", "jobs", "run_campaign", "summarize", "write_campaign", "SUMMARY_FORMAT",
           "QUANTITIES"]

_log = logging.getLogger(__name__)

#: ``summary.json`` format version.
SUMMARY_FORMAT = 1
#: Scene figures whose distributions the summary gives per family (quantiles).
QUANTITIES: tuple[str, ...] = ("clearance_minus_buffer_m", "separation_min_m", "formed_time_s", "regroup_time_s",
                               "mpc_fallbacks", "danger_phases")
_QUANTILES = {"min": 0.0, "p01": 0.01, "p05": 0.05, "p25": 0.25, "p50": 0.5, "p75": 0.75, "p95": 0.95, "max": 1.0}

Job = tuple[str, int, int]
Record = dict[str, Any]


class CampaignError(UavfError):
    """Bad campaign input (unknown family, no scenes, unreachable scheduler, an output directory not ours): exit 2."""

    exit_status = 2


def jobs(families: Sequence[str], scenes: int, seed: int) -> list[Job]:
    """The campaign's jobs: ``scenes`` per family, ``(family, seed, index)``.

    Raises
    ------
    CampaignError
        Unknown family (``all`` expands to every family) or ``scenes <= 0``.
    """
    fams = list(FAMILIES) if list(families) == ["all"] else list(families)
    for f in fams:
        if f not in FAMILIES:
            raise CampaignError(f"unknown family {f!r}; expected one of {', '.join(FAMILIES)} or all")
    if scenes <= 0:
        raise CampaignError(f"--scenes must be a positive number of scenes per family, got {scenes}")
    return [(f, int(seed), i) for f in fams for i in range(scenes)]


_QUIET = ("onboard", "groundstation", "sitl_scenarios")


def _quiet_worker() -> None:
    """A worker process logs errors only: thousands of scenes' warnings (e.g. 'no 3-D path') are the summary's job."""
    for name in _QUIET:
        logging.getLogger(name).setLevel(logging.ERROR)


def _job_quiet(family: str, seed: int, index: int, ideal_link: bool, duration_s: float | None) -> Record:
    """:func:`run_job` with the stack's warnings muted for its duration (the loggers' levels are restored)."""
    levels = {name: logging.getLogger(name).level for name in _QUIET}
    _quiet_worker()
    try:
        return run_job(family, seed, index, ideal_link, duration_s)
    finally:
        for name, level in levels.items():
            logging.getLogger(name).setLevel(level)


def run_campaign(
    job_list: Sequence[Job],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    ideal_link: bool = False,
    duration_s: float | None = None,
    progress: Callable[[int], None] | None = None,
) -> list[Record]:
    """Fly and score every job; records sorted by (family order, index).

    Parameters
    ----------
    job_list:
        From :func:`jobs`.
    workers:
        Local processes (default: every core; 1 runs in this process).  Ignored with ``scheduler``.
    scheduler:
        Address of a running ``dask.distributed`` scheduler (``tcp://HOST:8786``): the jobs go there.
    ideal_link:
        Fly without the link model (faster; see ``uavf sim --ideal-link``).
    duration_s:
        Every scene's flight duration instead of its family's, s.
    progress:
        Called with 1 after each finished scene.

    Raises
    ------
    CampaignError
        ``workers <= 0``, or the scheduler cannot be reached.
    """
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        raise CampaignError(f"--duration-s must be a positive number of seconds, got {duration_s}")
    args = [(f, s, i, ideal_link, duration_s) for f, s, i in job_list]
    records: list[Record] = []
    tick = progress or (lambda _n: None)
    if scheduler is not None:
        records = _run_dask(scheduler, args, tick)
    else:
        n = (os.cpu_count() or 1) if workers is None else workers
        if n <= 0:
            raise CampaignError(f"--workers must be at least 1, got {n}")
        if n == 1 or len(args) == 1:
            for a in args:
                records.append(_job_quiet(*a))
                tick(1)
        else:
            with ProcessPoolExecutor(max_workers=min(n, len(args)), initializer=_quiet_worker) as pool:
                futures = [pool.submit(run_job, *a) for a in args]
                for fut in as_completed(futures):
                    records.append(fut.result())
                    tick(1)
    order = {f: k for k, f in enumerate(FAMILIES)}
    return sorted(records, key=lambda r: (order[r["family"]], r["index"]))


def _run_dask(address: str, args: list[tuple[Any, ...]], tick: Callable[[int], None]) -> list[Record]:
    from sitl_scenarios.extras import require

    require("distributed", "campaign", "uavf campaign --scheduler")
    from distributed import Client
    from distributed import as_completed as dask_completed

    try:
        client = Client(address, timeout="5s")  # type: ignore[no-untyped-call]
    except (OSError, TimeoutError, ValueError) as exc:
        raise CampaignError(f"--scheduler {address}: cannot reach the dask scheduler ({exc})") from None
    try:
        futures = client.map(_job_quiet, *zip(*args, strict=True), pure=False)
        records = []
        for fut in dask_completed(futures):  # type: ignore[no-untyped-call]
            records.append(fut.result())
            tick(1)
        return records
    finally:
        client.close()  # type: ignore[no-untyped-call]


def _quantiles(values: list[float]) -> dict[str, float | int | None]:
    out: dict[str, float | int | None] = {"n": len(values)}
    a = np.asarray(values, dtype=float)
    for k, q in _QUANTILES.items():
        out[k] = float(round(float(np.quantile(a, q)), 4)) if a.size else None
    return out


def _family_summary(recs: list[Record]) -> dict[str, Any]:
    passed = [r for r in recs if r["verdict"] == "pass"]
    solv = [r for r in recs if r["solvable"]]
    unsolv = [r for r in recs if not r["solvable"]]

    def rate(sub: list[Record]) -> float | None:
        return round(sum(r["verdict"] == "pass" for r in sub) / len(sub), 4) if sub else None

    return {
        "scenes": len(recs),
        "passed": len(passed),
        "pass_rate": rate(recs),
        "solvable": len(solv),
        "pass_rate_solvable": rate(solv),
        "unsolvable": len(unsolv),
        "pass_rate_unsolvable": rate(unsolv),
        "failures_by_kind": {k: sum(k in r["failures"] for r in recs) for k in FAILURE_KINDS},
        "flags": {k: sum(k in r["flags"] for r in recs) for k in FLAG_KINDS},
        "quantiles": {q: _quantiles([r[q] for r in recs if r.get(q) is not None]) for q in QUANTITIES},
        "failing": [r["name"] for r in recs if r["verdict"] != "pass"],
    }


def summarize(records: Sequence[Record], command: dict[str, Any]) -> dict[str, Any]:
    """The campaign summary (deterministic: no timings; ``cpu_s`` is dropped from the scenes)."""
    order = {f: k for k, f in enumerate(FAMILIES)}
    recs = sorted(records, key=lambda r: (order[r["family"]], r["index"]))
    fams = [f for f in FAMILIES if any(r["family"] == f for r in recs)]
    summary: dict[str, Any] = {
        "format": SUMMARY_FORMAT,
        "command": command,
        "verdict": ("pass: no obstacle entered (clearance >= buffer_m on every sample) and no pair of UAVs below "
                    "separation_min_m; the oracle ('solvable') is recorded beside it (docs/campaign.md)"),
        "total": {k: v for k, v in _family_summary(recs).items() if k != "failing"},
        "families": {f: _family_summary([r for r in recs if r["family"] == f]) for f in fams},
        "scenes": [{k: v for k, v in r.items() if k != "cpu_s"} for r in recs],
    }
    return summary


def _is_campaign_dir(out: Path) -> bool:
    try:
        return bool(json.loads((out / "summary.json").read_text()).get("format") == SUMMARY_FORMAT)
    except (OSError, ValueError, AttributeError):
        return False


def check_out_dir(out: Path) -> None:
    """``out`` is absent, empty or an earlier campaign's directory (else CampaignError, before any flight)."""
    if out.exists() and not out.is_dir():
        raise CampaignError(f"--out {out}: not a directory")
    if out.is_dir() and any(out.iterdir()) and not _is_campaign_dir(out):
        raise CampaignError(f"--out {out}: neither empty nor an earlier campaign (no summary.json of format "
                            f"{SUMMARY_FORMAT}); refusing to write into it")


def failing_yaml(rec: Record, duration_s: float | None, ideal_link: bool, *, spec: SceneSpec | None = None) -> str:
    """The failing scene as a scenario file (``uavf sim`` reproduces its verdict), with a header saying so.

    The scene is redrawn from the record's family and seed (and the campaign's ``duration_s``) unless ``spec``
    gives it.
    """
    if spec is None:
        spec = make_scene(rec["family"], rec["seed"], duration_s=duration_s, index=rec["index"])
    why = ", ".join(rec["failures"]) or "-"
    margin = rec.get("clearance_minus_buffer_m")
    detail = ("no obstacles" if margin is None else f"clearance - buffer {margin} m") + (
        f", min separation {rec.get('separation_min_m')} m (required {rec.get('separation_required_m')} m)")
    head = [
        f"# uavf campaign: {rec['family']} scene seed {rec['seed']} (index {rec['index']}): {rec['verdict']} ({why})",
        f"# {detail}" if rec["verdict"] != "error" else f"# error: {rec.get('error', '')}",
        f"# oracle: solvable = {str(rec['solvable']).lower()} ({rec['oracle']})",
        f"# reproduce: uavf sim {rec['name']}.yaml --out /tmp/{rec['name']}"
        + (" --ideal-link" if ideal_link else "") + " --no-plots",
        "# (its obstacle_clearance_min_m / separation_min_m criteria are the campaign's verdict; frame: local ENU, m, s)",
    ]
    return "\n".join(head) + "\n" + yaml.safe_dump(spec.document, sort_keys=False, default_flow_style=None, width=120)


def write_campaign(out: Path, summary: dict[str, Any], records: Sequence[Record], *, plots: bool,
                   timing: dict[str, Any]) -> list[Path]:
    """Write ``summary.json``, ``timing.json``, ``failing/*.yaml`` and (``plots``) the histograms into ``out``.

    Files of an earlier campaign there (its ``failing/*.yaml``, ``plots/*.png``) are replaced.
    """
    check_out_dir(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    fail_dir, plot_dir = out / "failing", out / "plots"
    for d, pattern in ((fail_dir, "*.yaml"), (plot_dir, "*.png")):
        if d.is_dir():
            for old in d.glob(pattern):
                old.unlink()
    cmd = summary["command"]
    bad = [r for r in records if r["verdict"] != "pass"]
    if bad:
        fail_dir.mkdir(exist_ok=True)
    for r in bad:
        p = fail_dir / f"{r['name']}.yaml"
        p.write_text(failing_yaml(r, cmd.get("duration_s"), bool(cmd.get("ideal_link"))), encoding="utf-8")
        written.append(p)
    if plots:
        from sitl_scenarios.campaign.plots import histograms

        plot_dir.mkdir(exist_ok=True)
        written += histograms(plot_dir, summary)
    (out / "timing.json").write_text(json.dumps(timing, indent=1) + "\n", encoding="utf-8")
    s = out / "summary.json"
    s.write_text(json.dumps(summary, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    return [s, out / "timing.json", *written]
