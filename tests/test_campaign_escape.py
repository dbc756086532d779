"""The lone-UAV escape search of the campaign (sitl_scenarios/campaign/escape.py) against hand-built geometry.

Oracles: a dead-end corridor narrower than the tightest U-turn (2 v_min^2 / a_max) has no escape at all, so
the search must not find one; one wide enough has, and the search must find it; a box whose inscribed
circle holds the circle at the floor only off-centre needs the swing; the half-plane clearance is a lower
bound of the exact one.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard.control.safety import polygon_gap
from sitl_scenarios.campaign.escape import halfplane_clearance_m, lone_escape_clearance_m

A, V_MIN, V0 = 4.9, 17.9, 25.0
R_MIN = V_MIN**2 / A  # 65.4 m


def _rect(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _corridor(half_w: float, depth: float = 600.0, thick: float = 20.0) -> list[np.ndarray]:
    """Keep-out walls (already buffered) of a corridor along +x around y = 0, closed at x = depth, open behind."""
    return [_rect(-3000.0, half_w, depth + thick, half_w + thick), _rect(-3000.0, -half_w - thick, depth + thick, -half_w),
            _rect(depth, -half_w, depth + thick, half_w)]


@pytest.mark.parametrize("half_w, escapable", [(0.9 * R_MIN, False), (1.05 * R_MIN, False), (1.6 * R_MIN, True)])
def test_dead_end_escape_exists_exactly_when_a_u_turn_fits(half_w: float, escapable: bool) -> None:
    c = lone_escape_clearance_m((0.0, 0.0), (V0, 0.0), _corridor(half_w), A, V_MIN, reverse_only=True)
    if escapable:
        assert c >= 0.0
    else:  # the U-turn at the floor alone is 2 R_MIN wide (and at 25 m/s wider): nothing can fit
        assert c < 0.0


def test_an_off_centre_start_in_a_box_needs_the_swing() -> None:
    """A square box of half-size 1.5 R_MIN (the circle at the floor fits, a turn at 25 m/s does not), the UAV near
    its west wall flying east, north of the centre: turning at once clips a wall; the searched swings find the
    escape, and without swings the search does not."""
    h = 1.5 * R_MIN
    box = [_rect(-h - 20, h, h + 20, h + 20), _rect(-h - 20, -h - 20, h + 20, -h), _rect(h, -h, h + 20, h),
           _rect(-h - 20, -h, -h, h)]
    start = (-0.8 * h, 0.5 * h)
    with_swing = lone_escape_clearance_m(start, (V0, 0.0), box, A, V_MIN, reverse_only=False)
    at_once = lone_escape_clearance_m(start, (V0, 0.0), box, A, V_MIN, reverse_only=False, swings_s=(0.0,))
    assert with_swing >= 0.0 > at_once


def test_no_walls_is_no_constraint() -> None:
    assert lone_escape_clearance_m((0.0, 0.0), (V0, 0.0), [], A, V_MIN, reverse_only=False) == math.inf


def test_halfplane_clearance_bounds_the_exact_one() -> None:
    rng = np.random.default_rng(3)
    poly = _rect(0.0, 0.0, 40.0, 10.0)
    pts = rng.uniform(-60.0, 100.0, size=(400, 2))
    lo = halfplane_clearance_m(pts, [poly])
    exact = np.array([polygon_gap(p, poly) for p in pts])
    assert np.all(lo <= exact + 1e-9)
    inside = exact < 0
    assert inside.any() and np.allclose(lo[inside], exact[inside])  # exact inside


def test_campaign_enclosures_the_stack_entered_split_by_the_search() -> None:
    """Two enclosure scenes whose walls the stack entered (campaigns seed 12 and 31): a 166 m wide dead end where each
    UAV alone could have turned back (certified), and a 150 m one where the search finds no escape."""
    from sitl_scenarios.campaign.families import make_scene
    from sitl_scenarios.campaign.score import _lone_escapes

    certified = make_scene("enclosure", 1390414499)
    not_found = make_scene("enclosure", 779505295)
    assert _lone_escapes(certified, certified.scenario())
    assert not _lone_escapes(not_found, not_found.scenario())
