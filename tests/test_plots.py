"""Plots (issue 11 item 6): a distinct colour per UAV for any N, a bounded separation legend, equal-scaled 3-D axes.

The figures are inspected as matplotlib objects (Agg backend), built from
synthetic flights (no simulation).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.colors import to_rgb  # noqa: E402

from onboard.mission.schema import Scenario, VehicleConfig, load_scenario  # noqa: E402
from sitl_scenarios.fasttime.simulator import SimResult  # noqa: E402
from sitl_scenarios.plots import (  # noqa: E402
    SEPARATION_PAIRS_SHOWN,
    _srgb_to_lab,
    pair_separations_m,
    separation_figure,
    speed_accel_figure,
    trajectories_figure,
    uav_colors,
    write_plots,
)
from sitl_scenarios.plots3d import MIN_AXIS_FRACTION, set_equal_scale_3d, trajectories3d_figure, views3d_figure  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _close_figures() -> object:
    yield
    plt.close("all")


def fleet_scenario(n: int, name: str = "crossing.yaml") -> Scenario:
    s = load_scenario(ROOT / "sitl_scenarios" / name)
    dim = s.dimension
    vehicles = [VehicleConfig(id=k + 1, position_m=[0.0, 30.0 * k, 40.0][:dim], velocity_m_s=[20.0, 0.0, 0.0][:dim])
                for k in range(n)]
    return dataclasses.replace(s, vehicles=vehicles)


def fake_flight(n: int, dim: int = 2, steps: int = 200, seed: int = 0) -> SimResult:
    rng = np.random.default_rng(seed)
    t = np.arange(steps + 1) * 0.1
    start = rng.uniform(-200.0, 200.0, (n, dim))
    vel = rng.uniform(-20.0, 20.0, (n, dim))
    pos = start[None] + t[:, None, None] * vel[None] + rng.normal(0.0, 1.0, (steps + 1, n, dim)).cumsum(axis=0)
    return SimResult(t_s=t, position_m=pos, velocity_m_s=np.gradient(pos, 0.1, axis=0),
                     accel_m_s2=np.zeros_like(pos), formation_error_m=np.full(steps + 1, np.nan),
                     mpc_solved=np.ones((steps, n), dtype=bool))


def min_delta_e(colors: list[tuple[float, float, float]]) -> float:
    lab = _srgb_to_lab(np.array(colors))
    d = np.linalg.norm(lab[:, None] - lab[None], axis=2)
    d[np.eye(len(colors), dtype=bool)] = np.inf
    return float(d.min())


# ------------------------------------------------------------------ colours
def test_first_ten_colours_are_matplotlibs_default_cycle() -> None:
    tab10 = [tuple(c) for c in matplotlib.colormaps["tab10"].colors]
    np.testing.assert_allclose(uav_colors(10), tab10, atol=1e-9)
    np.testing.assert_allclose(uav_colors(16)[:10], tab10, atol=1e-9)
    assert uav_colors(0) == [] and len(uav_colors(3)) == 3


@pytest.mark.parametrize("n", [11, 16, 20, 40])
def test_colours_distinct_beyond_ten(n: int) -> None:
    c = uav_colors(n)
    assert len(c) == n and all(0.0 <= x <= 1.0 for rgb in c for x in rgb)
    # tab10's own closest pair is 27.7 apart (CIELAB Delta E); an added colour never comes closer than 20
    assert min_delta_e(c) >= (20.0 if n <= 40 else 10.0)


def test_colours_distinct_for_a_large_fleet() -> None:
    c = uav_colors(250)  # MAVLink's whole id range
    assert len({tuple(np.round(x, 6)) for x in c}) == 250
    assert min_delta_e(c) > 5.0


def _uav_line_colours(ax: object) -> list[tuple[float, float, float]]:
    return [to_rgb(line.get_color()) for line in ax.get_lines() if str(line.get_label()).startswith("UAV ")]  # type: ignore[attr-defined]


def test_sixteen_uav_plots_give_every_uav_its_own_colour() -> None:
    s, r = fleet_scenario(16), fake_flight(16)
    for fig in (trajectories_figure(s, r), speed_accel_figure(s, r)):
        colours = _uav_line_colours(fig.axes[0])
        assert len(colours) == 16
        assert len(set(colours)) == 16 and min_delta_e(colours) >= 20.0
    fig = trajectories3d_figure(fleet_scenario(16, "formation3d.yaml"), fake_flight(16, dim=3))
    colours = [to_rgb(h.get_color()) for h in fig.axes[0].get_legend().legend_handles[:16]]
    assert len(set(colours)) == 16


# -------------------------------------------------------------- separation
def test_separation_legend_bounded_and_minimum_is_over_all_pairs() -> None:
    n = 16
    r = fake_flight(n, seed=3)
    # a 4 x 4 grid 100 m apart flying east together, the neighbour distances perturbed ...
    grid = np.array([[100.0 * (k % 4), 100.0 * (k // 4)] for k in range(n)])
    wobble = 10.0 * np.sin(np.outer(r.t_s, np.arange(1, n + 1)))[:, :, None]
    pos = grid[None] + np.array([20.0, 0.0]) * r.t_s[:, None, None] + wobble
    # ... and two pairs close by construction: UAV 4-9 at 3 m, UAV 12-15 at 5 m
    pos[:, 8] = pos[:, 3] + [3.0, 0.0]
    pos[:, 14] = pos[:, 11] + [0.0, 5.0]
    fig = separation_figure(r.t_s, pos, list(range(1, n + 1)), separation_min_m=8.0)
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert len(labels) <= 8 and len(labels) == SEPARATION_PAIRS_SHOWN + 2
    assert labels[1].startswith("UAV 4-9") and labels[2].startswith("UAV 12-15")
    # the oracle: brute-force minimum over the 120 pairs at every sample
    brute = np.array([min(np.linalg.norm(p[i] - p[j]) for i in range(n) for j in range(i + 1, n)) for p in pos])
    minimum = next(line for line in ax.get_lines() if line.get_label().startswith("minimum over all 120"))
    np.testing.assert_allclose(minimum.get_ydata(), brute, rtol=1e-12)
    np.testing.assert_allclose(minimum.get_ydata(), 3.0, rtol=0, atol=1e-9)  # the 4-9 pair is closest throughout
    sep, pairs = pair_separations_m(pos)
    assert sep.shape == (len(r.t_s), 120) and pairs[0] == (0, 1) and pairs[-1] == (14, 15)


def test_separation_of_two_uavs_is_the_one_pair() -> None:
    r = fake_flight(2)
    ax = separation_figure(r.t_s, r.position_m, [7, 9]).axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert len(labels) == 1 and labels[0].startswith("UAV 7-9")
    np.testing.assert_allclose(ax.get_lines()[0].get_ydata(), np.linalg.norm(r.position_m[:, 0] - r.position_m[:, 1], axis=1))


def test_write_plots_sixteen_uavs(tmp_path: Path) -> None:
    s, r = fleet_scenario(16), fake_flight(16)
    names = {p.name for p in write_plots(s, r, tmp_path)}
    assert {"trajectories.png", "separation.png", "speed_accel.png"} <= names
    assert all((tmp_path / x).stat().st_size > 0 for x in names)
    assert plt.get_fignums() == []  # every figure written is closed


# ----------------------------------------------------------- 3-D equal scale
def _spans(ax: object) -> np.ndarray:
    return np.array([np.ptp(ax.get_xlim()), np.ptp(ax.get_ylim()), np.ptp(ax.get_zlim())])  # type: ignore[attr-defined]


def test_box_aspect_proportional_to_data_ranges() -> None:
    ax = plt.figure().add_subplot(projection="3d")
    pts = np.array([[100.0, -50.0, 10.0], [1100.0, 150.0, 110.0], [600.0, 0.0, 50.0]])  # ranges 1000, 200, 100
    span = set_equal_scale_3d(ax, pts, pad_fraction=0.0)
    np.testing.assert_allclose(span, [1000.0, 200.0, 100.0])
    np.testing.assert_allclose(_spans(ax), span)
    aspect = np.asarray(ax.get_box_aspect())
    np.testing.assert_allclose(aspect / aspect[0], span / span[0], rtol=1e-9)
    # padding keeps the scale equal and the data inside
    span = set_equal_scale_3d(ax, pts)
    np.testing.assert_allclose(span, np.array([1000.0, 200.0, 100.0]) + 2 * 0.02 * 1000.0)
    aspect = np.asarray(ax.get_box_aspect())
    np.testing.assert_allclose(aspect / aspect[0], _spans(ax) / _spans(ax)[0], rtol=1e-9)
    for k, lim in enumerate((ax.get_xlim(), ax.get_ylim(), ax.get_zlim())):
        assert lim[0] <= pts[:, k].min() and pts[:, k].max() <= lim[1]


def test_level_flight_widened_not_flattened() -> None:
    ax = plt.figure().add_subplot(projection="3d")
    pts = np.array([[0.0, 0.0, 40.0], [800.0, 300.0, 40.0], [np.nan, 0.0, 0.0]])  # z range 0; a NaN row ignored
    span = set_equal_scale_3d(ax, pts, pad_fraction=0.0)
    np.testing.assert_allclose(span, [800.0, 300.0, MIN_AXIS_FRACTION * 800.0])
    assert ax.get_zlim()[0] < 40.0 < ax.get_zlim()[1]
    aspect = np.asarray(ax.get_box_aspect())
    np.testing.assert_allclose(aspect / aspect[0], span / span[0], rtol=1e-9)


def test_trajectories3d_equal_scale_covers_flight_and_cuboids() -> None:
    s = load_scenario(ROOT / "sitl_scenarios" / "formation3d.yaml")
    r = fake_flight(s.n_vehicles, dim=3, seed=5)
    r.position_m[..., 2] = 40.0 + np.abs(r.position_m[..., 2])
    ax = trajectories3d_figure(s, r).axes[0]
    spans = _spans(ax)
    aspect = np.asarray(ax.get_box_aspect())
    np.testing.assert_allclose(aspect / aspect[0], spans / spans[0], rtol=1e-9)
    pts = np.vstack([r.position_m.reshape(-1, 3)] + [np.array([c.lo_m, c.hi_m]) for c in s.cuboids()])
    for k, lim in enumerate((ax.get_xlim(), ax.get_ylim(), ax.get_zlim())):
        assert lim[0] <= pts[:, k].min() and pts[:, k].max() <= lim[1]
        # tight: the span is the data range plus 2 % of the largest range on each side (or the floor)
        rng = np.ptp(pts, axis=0)
        assert np.ptp(lim) == pytest.approx(max(rng[k], MIN_AXIS_FRACTION * rng.max(), 1.0) + 0.04 * rng.max())
    assert len(ax.get_legend().get_texts()) == s.n_vehicles + 2  # one entry per UAV plus the two line styles
    assert len(views3d_figure(s, r).axes[0].get_legend().get_texts()) == s.n_vehicles + 2
