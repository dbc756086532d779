"""The onboard ``486`` MPC profile (bounded-time QP) flies the paper's scenarios (fast time).

``onboard.core.autonomy.MPC_PROFILES["486"]`` is what the deploy example runs on a
486-class board: horizon 8, octagons, at most 15 OSQP iterations per step.
Its operation count is bounded in ``bench/bench_onboard_footprint.py``; here
its flight: the same criteria as the mission file's MPC, every QP within the cap.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import onboard.control.mpc as mpc_module
from onboard.core.autonomy import MPC_PROFILES
from onboard.mission.schema import load_scenario
from sitl_scenarios.fasttime.simulator import simulate
from sitl_scenarios.metrics import compute_metrics, evaluate_criteria

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", ["paper_square", "paper_obstacles"])
def test_486_profile_flies_the_paper_scenarios(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    sc = load_scenario(ROOT / "sitl_scenarios" / f"{name}.yaml")
    prof = MPC_PROFILES["486"]
    sc = replace(sc, controller=replace(sc.controller, mpc=replace(sc.controller.mpc, **prof)))
    results: list[mpc_module.MpcResult] = []
    step = mpc_module.MpcTracker.step

    def recording_step(self, *a, **k):  # type: ignore[no-untyped-def]
        r = step(self, *a, **k)
        results.append(r)
        return r

    monkeypatch.setattr(mpc_module.MpcTracker, "step", recording_step)
    res = simulate(sc)
    m = compute_metrics(sc, res)
    failed = [v for v in evaluate_criteria(sc, m) if not v.passed]
    assert not failed, failed
    iters = np.array([r.iterations for r in results])
    assert iters.max() <= prof["max_iter"]
    fallbacks = sum(not r.solved for r in results)
    inexact = sum(r.inexact for r in results)
    assert fallbacks <= 0.001 * len(results), fallbacks
    assert inexact <= 0.1 * len(results), inexact  # measured: 3 of 4,800 / 359 of 6,800 steps, 0 fallbacks
