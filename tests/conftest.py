"""Shared test helpers."""

from __future__ import annotations

import copy
from typing import Any

import pytest

PAPER_SQUARE: dict[str, Any] = {
    "name": "t",
    "duration_s": 60.0,
    "vehicles": [
        {"id": 1, "position_m": [0.0, 60.0], "velocity_m_s": [25.0, 0.0]},
        {"id": 2, "position_m": [-40.0, -20.0], "velocity_m_s": [25.0, 0.0]},
        {"id": 3, "position_m": [30.0, -70.0], "velocity_m_s": [25.0, 0.0]},
        {"id": 4, "position_m": [-70.0, 20.0], "velocity_m_s": [25.0, 0.0]},
    ],
    "formation": {"shape": "square", "spacing_m": 20.0, "course_deg": 90.0, "speed_m_s": 25.0},
}


@pytest.fixture
def square_doc() -> dict[str, Any]:
    """A fresh copy of a valid 4-UAV square scenario document."""
    return copy.deepcopy(PAPER_SQUARE)


@pytest.fixture(scope="session")
def sped_up_process_run() -> type:
    """:class:`sitl_scenarios.process_run.ProcessRun` with every process on a clock ``speedup`` times faster.

    The link relay (``uavf link --speedup``), the ground station (``uavf gcs --speedup``) and every
    onboard process (``uavf onboard --speedup``) get the same K; built-in vehicles started beside it
    must be given the same ``speedup`` (``running_vehicle(..., speedup=K)``).
    """
    import functools

    import sitl_scenarios.process_run as process_run

    class SpedUpProcessRun(process_run.ProcessRun):
        def __init__(self, *args: Any, speedup: float = 1.0, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self.speedup = float(speedup)
            self.gcs_args = [*self.gcs_args, "--speedup", repr(self.speedup)]
            self.onboard_args = [*self.onboard_args, "--speedup", repr(self.speedup)]

        def start(self) -> None:
            spawn = process_run.spawn_link_process
            with pytest.MonkeyPatch.context() as mp:
                mp.setattr(process_run, "spawn_link_process", functools.partial(spawn, speedup=self.speedup))
                super().start()

    return SpedUpProcessRun


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """With pytest-xdist (``-n 2``, ``--dist loadgroup``): the tests that start real OS processes
    (``integration``) run one after another on one worker, so two multi-process flights never share the
    two cores; every other file is one group (its module fixtures are built once)."""
    for item in items:
        group = "processes" if item.get_closest_marker("integration") else item.module.__name__
        item.add_marker(pytest.mark.xdist_group(group))
