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
from onboard.geometry.planar import ConvexPolygon
from sitl_scenarios.campaign.escape import halfplane_clearance_m, lone_escape_clearance_m

A, V_MIN, V0 = 4.9, 17.9, 25.0
R_MIN = V_MIN**2 / A  # 65.4 m


def _rect(x0: float, y0: float, x1: float, y1: float) -> ConvexPolygon:
    return ConvexPolygon(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float))


def _corridor(half_w: float, depth: float = 600.0, thick: float = 20.0) -> list[ConvexPolygon]:
    """Keep-out walls (already buffered) of a corridor along +x around y = 0, closed at x = depth, open behind."""
    return [_rect(-3000.0, half_w, depth + thick, half_w + thick), _rect(-3000.0, -half_w - thick, depth + thick, -half_w),
            _rect(depth, -half_w, depth + thick, half_w)]


@pytest.mark.parametrize("half_w, escapable", [(0.9 * R_MIN, False), (0.98 * R_MIN, False), (1.6 * R_MIN, True)])
def test_dead_end_escape_exists_exactly_when_a_u_turn_fits(half_w: float, escapable: bool) -> None:
    """A heading reversal at speed >= v_min and lateral acceleration <= a spans >= 2 R_MIN across the course
    (curvature-bounded paths): a corridor narrower than that has no escape whatever the manoeuvre."""
    c = lone_escape_clearance_m((0.0, 0.0), (V0, 0.0), _corridor(half_w), A, V_MIN, reverse_only=True)
    if escapable:
        assert c >= 0.0
    else:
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
    exact = np.array([polygon_gap(p, poly.vertices_m) for p in pts])
    assert np.all(lo <= exact + 1e-9)
    inside = exact < 0
    assert inside.any() and np.allclose(lo[inside], exact[inside])  # exact inside


def test_the_scene_flag_certifies_a_campaign_dead_end_and_not_an_impossible_one() -> None:
    """enclosure-1390414499 (campaign seed 12, a 166 m wide dead end whose walls the stack entered): every UAV
    alone could have turned back.  The same scene with the corridor narrowed below 2 R_MIN: no escape exists."""
    import copy

    from sitl_scenarios.campaign.families import SceneSpec, make_scene
    from sitl_scenarios.campaign.score import _lone_escapes

    spec = make_scene("enclosure", 1390414499)
    assert _lone_escapes(spec, spec.scenario())
    doc = copy.deepcopy(spec.document)
    half_w = 0.9 * R_MIN + 4.0  # the walls' inner faces, before the 4 m buffer
    doc["vehicles"] = [{**v, "position_m": [v["position_m"][0], 0.5 * v["position_m"][1]]} for v in doc["vehicles"]]
    for w, sign in zip(doc["obstacles"][:2], (1.0, -1.0), strict=True):  # the two side walls, 20 m thick
        xs = [q[0] for q in w["polygon_m"]]
        w["polygon_m"] = [[min(xs), sign * half_w], [max(xs), sign * half_w], [max(xs), sign * (half_w + 20.0)],
                          [min(xs), sign * (half_w + 20.0)]]
    narrow = SceneSpec(spec.family, spec.seed, doc, spec.solvable, spec.oracle, spec.params)
    assert not _lone_escapes(narrow, narrow.scenario())
