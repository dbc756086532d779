"""Map codec: exact round trips, canonical CRC, deltas, and rejection of malformed bytes (fuzzed)."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.link.mapcodec import (
    GroundMap,
    MapDelta,
    MapFormatError,
    apply_delta,
    decode_delta,
    decode_map,
    diff_maps,
    encode_delta,
    encode_map,
    map_crc32,
)


def square(cx: float, cy: float, r: float = 1.0) -> np.ndarray:
    return np.array([[cx - r, cy - r], [cx + r, cy - r], [cx + r, cy + r], [cx - r, cy + r]])


def make_map(n_obst: int = 7, seed: int = 0, version: int = 1, density: float = 0.3) -> GroundMap:
    rng = np.random.default_rng(seed)
    polys = [square(*rng.uniform(-500, 500, 2), rng.uniform(5, 30)) for _ in range(n_obst)]
    corners = np.concatenate(polys)
    verts = np.concatenate([corners, [[-600.0, -600.0], [600.0, 600.0]]])
    n = len(verts)
    iu = np.array(np.triu_indices(n, 1)).T
    edges = iu[rng.random(len(iu)) < density]
    return GroundMap.build(version, polys, verts, edges)


def test_roundtrip_is_exact_and_canonical() -> None:
    m = make_map()
    blob = encode_map(m)
    back = decode_map(blob)
    assert back == m and encode_map(back) == blob and map_crc32(back) == map_crc32(m)
    assert back.version == 1 and back.obstacle_count == 7 and len(back.vertices) == 30
    np.testing.assert_array_equal(back.edges, m.edges)
    # Edge order and direction do not matter: canonical form.
    shuffled = GroundMap.build(1, m.polygons, m.vertices, m.edges[::-1, ::-1])
    assert encode_map(shuffled) == blob


def test_vertices_sharing_polygon_corners_are_not_sent_twice() -> None:
    m = make_map(20, density=0.0)
    assert len(encode_map(m)) < 20 + 20 + 80 * 8 + 2 * 8 + 82 + 10  # corners once + 2 extra vertices


def test_encoding_is_compact() -> None:
    m = make_map(100, seed=2, density=0.1)
    blob = encode_map(m)
    n, e = len(m.vertices), len(m.edges)
    # float32 corners (8 B) + about 1-2 B per edge with gap coding.
    assert len(blob) < 8 * n + 2 * e + n + 200
    print(f"100 obstacles, {n} vertices, {e} edges -> {len(blob)} bytes")


def test_edge_lengths_are_derived() -> None:
    m = GroundMap.build(1, [], [[0, 0], [3, 4], [3, 0]], [[0, 1], [1, 2]])
    np.testing.assert_allclose(m.edge_lengths_m(), [5.0, 4.0])


@pytest.mark.parametrize(
    "polys, verts, edges",
    [
        ([], [[0, 0], [1, 1]], [[0, 2]]),  # missing vertex
        ([], [[0, 0], [1, 1]], [[1, 1]]),  # self loop
        ([[[0, 0], [1, 0]]], [], []),  # 2-corner polygon
        ([], [[0, np.nan]], []),
        ([], [[0, 1e9]], []),
    ],
)
def test_build_rejects_bad_content(polys: list, verts: list, edges: list) -> None:
    with pytest.raises(MapFormatError):
        GroundMap.build(1, polys, verts, edges)


def test_decoder_rejects_edge_to_missing_vertex() -> None:
    m = GroundMap.build(3, [], [[0, 0], [1, 0], [2, 0]], [[0, 2]])
    blob = bytearray(encode_map(m))
    # Header(18) + 3*8 vertex bytes, then adjacency: deg0=1, gap=2 -> change gap to 5.
    adj = 18 + 24
    assert blob[adj : adj + 2] == b"\x01\x02"
    blob[adj + 1] = 5
    with pytest.raises(MapFormatError, match="missing vertex"):
        decode_map(bytes(blob))


def test_decoder_rejects_truncation_and_trailing_bytes() -> None:
    blob = encode_map(make_map(3))
    for cut in range(0, len(blob), 7):
        with pytest.raises(MapFormatError):
            decode_map(blob[:cut])
    with pytest.raises(MapFormatError, match="trailing"):
        decode_map(blob + b"\0")


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400))
def test_fuzzed_bytes_raise_only_map_format_error(data: bytes) -> None:
    for dec in (decode_map, decode_delta):
        for prefix in (b"", b"UMAP\x01\x00", b"UDLT\x01\x00"):
            try:
                dec(prefix + data)
            except MapFormatError:
                pass


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 10_000), st.integers(0, 7), st.data())
def test_bitflipped_map_never_crashes(pos: int, bit: int, data: st.DataObject) -> None:
    blob = bytearray(encode_map(make_map(3, seed=data.draw(st.integers(0, 3)))))
    blob[pos % len(blob)] ^= 1 << bit
    try:
        m = decode_map(bytes(blob))
    except MapFormatError:
        return
    assert int(m.edges.max(initial=-1)) < len(m.vertices)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4)), min_size=0, max_size=30),
    st.data(),
)
def test_roundtrip_property(points: list[tuple[float, float]], data: st.DataObject) -> None:
    n = len(points)
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    edges = data.draw(st.lists(st.sampled_from(pairs), max_size=60)) if pairs else []
    m = GroundMap.build(data.draw(st.integers(0, 2**32 - 1)), [], np.array(points).reshape(-1, 2), edges)
    assert decode_map(encode_map(m)) == m


def test_delta_popup_obstacle() -> None:
    old = make_map(30, seed=5, version=4)
    n0 = len(old.vertices)
    pop = square(0.0, 0.0, 10.0)
    verts = np.concatenate([old.vertices, pop])
    rng = np.random.default_rng(1)
    keep = old.edges[rng.random(len(old.edges)) > 0.05]  # edges the pop-up blocks
    new_edges = np.concatenate([keep, [[0, n0], [n0, n0 + 1], [5, n0 + 2]]])
    new = GroundMap.build(5, list(old.polygons) + [pop], verts, new_edges)
    d = diff_maps(old, new)
    assert d is not None
    blob = encode_delta(d)
    assert len(blob) < len(encode_map(new)) / 5
    got = apply_delta(old, decode_delta(blob))
    assert got == new and map_crc32(got) == map_crc32(new)
    print(f"pop-up delta {len(blob)} B vs full map {len(encode_map(new))} B")


def test_delta_against_wrong_base_or_old_version_is_rejected() -> None:
    old = make_map(3, version=4)
    with pytest.raises(MapFormatError, match="against version"):
        apply_delta(old, MapDelta(3, 5))
    with pytest.raises(MapFormatError, match="not newer"):
        apply_delta(old, MapDelta(4, 4))
    with pytest.raises(MapFormatError, match="missing vertex"):
        apply_delta(old, MapDelta(4, 5, add_edges=np.array([[0, 10_000]])))
    with pytest.raises(MapFormatError, match="does not have"):
        apply_delta(old, MapDelta(4, 5, remove_edges=np.array([[0, 1]]) if not
                                  any((old.edges == [0, 1]).all(1)) else np.array([[0, 29]])))


def test_diff_returns_none_when_vertices_reordered() -> None:
    old = make_map(3, version=1)
    new = GroundMap.build(2, old.polygons, old.vertices[::-1], [])
    assert diff_maps(old, new) is None


def test_decode_header_fields_are_checked() -> None:
    blob = bytearray(encode_map(make_map(2)))
    bad = bytes(blob[:4]) + bytes([9]) + bytes(blob[5:])
    with pytest.raises(MapFormatError, match="unsupported"):
        decode_map(bad)
    hdr = struct.Struct("<4sBBIHHI")
    f = list(hdr.unpack(bytes(blob[: hdr.size])))
    f[5] = 3  # fewer vertices than polygon corners
    with pytest.raises(MapFormatError):
        decode_map(hdr.pack(*f) + bytes(blob[hdr.size :]))
