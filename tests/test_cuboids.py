"""Cuboid obstacles: space configuration matrix, buffers, 3-D predicates, limits (paper Section IV-D)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.errors import ConfigError, GeometryError
from onboard.geometry.cuboids import (
    AltitudeLimits,
    BoxSet,
    Cuboid,
    PointStatus,
    buffer_cuboid,
    classify_point,
    parse_space_matrix,
    path_clear_3d,
    point_in_interior_3d,
    segment_blocked_3d,
    segments_blocked_3d,
)

BOX = Cuboid(0.0, 10.0, 0.0, 10.0, 0.0, 10.0)


# ------------------------------------------------------------------ parsing
def test_parse_space_matrix_row_convention() -> None:
    cubs = parse_space_matrix([[1, 2, 3, 4, 5, 6], [0, 10, -5, 5, 0, 50.5]], "scene.yaml")
    assert cubs[0] == Cuboid(1, 2, 3, 4, 5, 6)
    assert cubs[1].to_row() == [0.0, 10.0, -5.0, 5.0, 0.0, 50.5]
    assert np.array_equal(cubs[0].lo_m, [1, 3, 5]) and np.array_equal(cubs[0].hi_m, [2, 4, 6])
    assert parse_space_matrix([]) == []
    assert parse_space_matrix(np.array([[1, 2, 3, 4, 5, 6]])) == [Cuboid(1, 2, 3, 4, 5, 6)]


def test_parse_wrong_columns_names_row() -> None:
    with pytest.raises(ConfigError) as e:
        parse_space_matrix([[0, 1, 0, 1, 0, 1], [0, 1, 0, 1, 0]], "scene.yaml")
    assert e.value.key == "obstacles[1]" and "6 columns" in e.value.message and e.value.source == "scene.yaml"


def test_parse_transpose_hint() -> None:
    # the paper's "6 x 3" read literally: six rows (variables) of three obstacles
    with pytest.raises(ConfigError, match="transpose"):
        parse_space_matrix([[0, 0, 0]] * 6)


@pytest.mark.parametrize(
    ("row", "needle"),
    [
        ([0, 1, 0, 1, 5, 5], "z_min (5) must be < z_max (5)"),
        ([2, 1, 0, 1, 0, 1], "x_min (2) must be < x_max (1)"),
        ([0, 1, 3, 1, 0, 1], "y_min"),
        ([0, 1, 0, math.nan, 0, 1], "finite"),
        ([0, 1, 0, math.inf, 0, 1], "finite"),
        ([0, 1, 0, "a", 0, 1], "number"),
        ([0, 1, 0, True, 0, 1], "number"),
    ],
)
def test_parse_bad_rows(row: list[object], needle: str) -> None:
    with pytest.raises(ConfigError) as e:
        parse_space_matrix([[0, 1, 0, 1, 0, 1], [0, 1, 0, 1, 0, 1], row], "m.yaml")
    assert e.value.key == "obstacles[2]"
    assert needle in str(e.value)


@pytest.mark.parametrize("rows", ["abc", 5, [5], [None]])
def test_parse_not_a_matrix(rows: object) -> None:
    with pytest.raises(ConfigError):
        parse_space_matrix(rows)


def test_cuboid_refuses_degenerate() -> None:
    with pytest.raises(GeometryError, match="z_min"):
        Cuboid(0, 1, 0, 1, 2, 2)
    with pytest.raises(GeometryError, match="finite"):
        Cuboid(0, math.nan, 0, 1, 0, 1)
    with pytest.raises(GeometryError, match="6 numbers"):
        Cuboid.from_row([0, 1, 0, 1, 0])


def test_vertices_and_edges() -> None:
    v = BOX.vertices_m
    assert v.shape == (8, 3) and len({tuple(p) for p in v.tolist()}) == 8
    e = BOX.edges
    lengths = np.linalg.norm(v[e[:, 1]] - v[e[:, 0]], axis=1)
    assert e.shape == (12, 2) and np.allclose(lengths, 10.0)


# ------------------------------------------------------------------ buffers and limits
def test_buffer_cuboid() -> None:
    b = buffer_cuboid(BOX, 4.0)
    assert b.to_row() == [-4, 14, -4, 14, -4, 14]
    assert buffer_cuboid(BOX, 0.0) == BOX
    with pytest.raises(GeometryError):
        buffer_cuboid(BOX, -1.0)
    with pytest.raises(GeometryError):
        buffer_cuboid(BOX, math.nan)


@settings(max_examples=60, deadline=None)
@given(
    p=st.tuples(*[st.floats(-30, 40, allow_nan=False)] * 3),
    w=st.floats(0.5, 10.0),
)
def test_buffer_contains_everything_within_width(p: tuple[float, float, float], w: float) -> None:
    q = np.array(p)
    nearest = np.clip(q, BOX.lo_m, BOX.hi_m)
    dist = float(np.linalg.norm(q - nearest))
    if dist < w - 1e-3:
        assert point_in_interior_3d(q, buffer_cuboid(BOX, w))


def test_altitude_limits_validation() -> None:
    assert AltitudeLimits().ceiling_or_inf_m == math.inf
    with pytest.raises(ConfigError, match="ceiling"):
        AltitudeLimits(0.0, 0.0)
    with pytest.raises(ConfigError, match="ground"):
        AltitudeLimits(math.nan)


# ------------------------------------------------------------------ predicates
def test_segment_hand_cases() -> None:
    assert segment_blocked_3d([-5, 5, 5], [15, 5, 5], BOX)  # through the middle
    assert not segment_blocked_3d([-5, 0, 5], [15, 0, 5], BOX)  # along a face
    assert not segment_blocked_3d([-5, 0, 0], [15, 0, 0], BOX)  # along an edge
    assert not segment_blocked_3d([-5, -5, -5], [0, 0, 0], BOX)  # ends at a corner
    assert not segment_blocked_3d([-5, 10, 5], [5, 10, 15], BOX)  # touches edge (0..10,10,10)? grazes face y=10
    assert segment_blocked_3d([0, 0, 0], [10, 10, 10], BOX)  # the diagonal
    assert not segment_blocked_3d([0, 0, 10], [10, 10, 10], BOX)  # diagonal of the top face
    assert segment_blocked_3d([5, 5, 5], [5, 5, 5.1], BOX)  # short segment inside
    assert not segment_blocked_3d([20, 20, 20], [30, 30, 30], BOX)


def test_wall_between_touching_cuboids() -> None:
    left = Cuboid(0, 10, 0, 10, 0, 10)
    right = Cuboid(10, 20, 0, 10, 0, 10)
    bs = BoxSet([left, right])
    # along the common face: interior to the union, blocked; along the outer face: free
    assert bs.segments_blocked([10, 2, 2], [10, 8, 8])[0]
    assert not bs.segments_blocked([10, 10, 2], [10, 10, 8])[0]
    assert classify_point([10, 5, 5], bs)[0] is PointStatus.INSIDE_CUBOID
    # corner-to-corner only: no wall
    diag = BoxSet([left, Cuboid(10, 20, 10, 20, 0, 10)])
    assert diag.n_walls == 2  # only the two faces on the ground
    assert not diag.segments_blocked([10, 10, 2], [10, 10, 8])[0]


def test_ground_and_ceiling_limits() -> None:
    lim = AltitudeLimits(0.0, 100.0)
    bs = BoxSet([BOX], lim)
    assert bs.segments_blocked([50, 50, 10], [60, 60, -1])[0]
    assert not bs.segments_blocked([50, 50, 0], [60, 60, 0])[0]  # along the ground
    assert bs.segments_blocked([50, 50, 10], [60, 60, 101])[0]
    assert not bs.segments_blocked([50, 50, 100], [60, 60, 100])[0]
    assert path_clear_3d([[20, 20, 0], [20, 20, 100]], [BOX], lim)
    assert not path_clear_3d([[20, 20, 0], [20, 20, 100.1]], [BOX], lim)


def test_classify_point() -> None:
    boxes = [BOX, Cuboid(20, 30, 0, 10, 0, 10)]
    lim = AltitudeLimits(0.0, 50.0)
    assert classify_point([5, 5, 5], boxes, lim) == (PointStatus.INSIDE_CUBOID, 0)
    assert classify_point([25, 5, 5], boxes, lim) == (PointStatus.INSIDE_CUBOID, 1)
    assert classify_point([10, 5, 5], boxes, lim) == (PointStatus.FREE, None)  # on a face
    assert classify_point([15, 5, -0.5], boxes, lim) == (PointStatus.BELOW_GROUND, None)
    assert classify_point([15, 5, 51], boxes, lim) == (PointStatus.ABOVE_CEILING, None)
    assert classify_point([15, 5, 0], boxes, lim) == (PointStatus.FREE, None)
    with pytest.raises(GeometryError):
        classify_point([1, 2], boxes)
    with pytest.raises(GeometryError):
        classify_point([1, 2, math.nan], boxes)


coord = st.floats(-15, 25, allow_nan=False)


@settings(max_examples=80, deadline=None)
@given(a=st.tuples(coord, coord, coord), b=st.tuples(coord, coord, coord), seed=st.integers(0, 2**31))
def test_segments_blocked_matches_sampling_oracle(a: tuple[float, ...], b: tuple[float, ...], seed: int) -> None:
    rng = np.random.default_rng(seed)
    boxes = []
    for _ in range(3):
        lo = rng.uniform(-10, 15, 3)
        boxes.append(Cuboid.from_bounds(lo, lo + rng.uniform(1, 10, 3)))
    lo = np.array([c.lo_m for c in boxes])
    hi = np.array([c.hi_m for c in boxes])
    pa, pb = np.array(a), np.array(b)
    t = np.linspace(0, 1, 4001)[:, None]
    pts = pa + t * (pb - pa)
    depth = np.minimum(pts[:, None, :] - lo, hi - pts[:, None, :]).min(axis=2)  # (k, n) depth inside each box
    blocked = bool(segments_blocked_3d(pa, pb, boxes, AltitudeLimits(-1e9))[0])
    if depth.max() > 1e-2:
        assert blocked
    if blocked:
        # the exact penetration may fall between samples: it is at most one sample step away
        step = float(np.linalg.norm(pb - pa)) / 4000
        assert depth.max() > -step - 1e-9
    else:
        assert depth.max() <= 1e-6 + 1e-12


def test_vectorised_equals_single() -> None:
    rng = np.random.default_rng(3)
    boxes = [Cuboid.from_bounds(lo, lo + 5) for lo in rng.uniform(0, 20, (4, 3))]
    a = rng.uniform(-5, 30, (200, 3))
    b = rng.uniform(-5, 30, (200, 3))
    vec = segments_blocked_3d(a, b, boxes, AltitudeLimits(-1e9))
    single = [any(segment_blocked_3d(p, q, c) for c in boxes) for p, q in zip(a, b, strict=True)]
    assert vec.tolist() == single
