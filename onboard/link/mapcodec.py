"""Map content of the ground link <-> bytes: buffered obstacles and the visibility graph.

A :class:`GroundMap` is what the ground station computes ahead and the UAV
stores (paper Sec. IV-F): buffered obstacle polygons, visibility-graph vertices
(local ENU, metres) and undirected edges (vertex index pairs; lengths are
derived, :meth:`GroundMap.edge_lengths_m`).  Coordinates travel as float32
(about 1 mm at 10 km), which is also how the canonical map is defined: two
maps are equal exactly when their encodings are, and the whole-map CRC-32 of
the ground link is ``zlib.crc32(encode_map(m))``.

Full encoding (little-endian), ``b"UMAP"``::

    magic[4] fmt:u8 flags:u8 version:u32 n_poly:u16 n_vert:u16 n_edge:u32
    poly_len:u8[n_poly]                  # corners per polygon, 3..255
    poly_xy:f32[sum(poly_len), 2]
    vert_xy:f32[n_vert - P, 2]           # P = sum(poly_len) if flags & 1 else 0:
                                         # the first P vertices are the polygon corners
    adjacency: for i in 0..n_vert-1: varint(deg_i) then varint gaps to neighbours j > i

Delta encoding, ``b"UDLT"`` (a pop-up obstacle: new polygon, new vertices,
edges it blocks removed, edges to its corners added)::

    magic[4] fmt:u8 flags:u8 base_version:u32 new_version:u32
    n_rm_poly:u16 rm_poly:u16[n]   n_add_poly:u16 poly_len:u8[n] poly_xy:f32[.., 2]
    n_add_vert:u16 vert_xy:f32[n, 2]
    rm_edges, add_edges: varint(count) then per edge varint(i - previous i), varint(j - i)

Obstacle delta, ``b"UOBS"`` (only what the UAV cannot derive: the raw new
obstacles; the UAV adds them to its graphs itself, incrementally, and the
whole-map CRC-32 of the result proves it derived exactly the ground's map)::

    magic[4] fmt:u8 flags:u8 base_version:u32 new_version:u32
    n_add_poly:u16 poly_len:u8[n] poly_xy:f32[.., 2]

Decoders validate everything (sizes, finiteness, ranges, edges to missing
vertices, trailing bytes) and raise :class:`MapFormatError`, never anything else.
"""

from __future__ import annotations

import logging
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from onboard.errors import LinkError

__all__ = [
    "MapFormatError",
    "GroundMap",
    "MapDelta",
    "encode_map",
    "decode_map",
    "map_crc32",
    "encode_delta",
    "decode_delta",
    "apply_delta",
    "diff_maps",
    "ObstacleDelta",
    "encode_obstacle_delta",
    "decode_obstacle_delta",
    "is_obstacle_delta",
    "MAX_COORD_M",
]

_log = logging.getLogger(__name__)

_FULL_MAGIC = b"UMAP"
_DELTA_MAGIC = b"UDLT"
_OBST_MAGIC = b"UOBS"
_FMT = 1
_FLAG_VERTS_FROM_POLYS = 1
_FULL_HDR = struct.Struct("<4sBBIHHI")
_DELTA_HDR = struct.Struct("<4sBBII")
#: Largest accepted |coordinate|, m (keeps float32 resolution meaningful).
MAX_COORD_M = 1.0e7
_MAX_VERTS = 65_535


class MapFormatError(LinkError):
    """Map or delta bytes (or a map object) are malformed or inconsistent."""


def _f32(a: np.ndarray | Sequence[Sequence[float]], what: str) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise MapFormatError(f"{what}: expected an (n, 2) array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or (arr.size and float(np.max(np.abs(arr))) > MAX_COORD_M):
        raise MapFormatError(f"{what}: coordinates must be finite and within {MAX_COORD_M:g} m")
    return arr.astype(np.float32).astype(np.float64)


def _norm_edges(e: np.ndarray | Sequence[Sequence[int]], n: int, what: str) -> np.ndarray:
    arr = np.asarray(e, dtype=np.int64).reshape(-1, 2) if len(e) else np.zeros((0, 2), dtype=np.int64)
    if arr.size:
        if arr.min() < 0 or arr.max() >= n:
            raise MapFormatError(f"{what}: edge references a missing vertex (valid indices 0..{n - 1})")
        if np.any(arr[:, 0] == arr[:, 1]):
            raise MapFormatError(f"{what}: self-loop edge")
        arr = np.sort(arr, axis=1)
        arr = np.unique(arr, axis=0)
    return arr


@dataclass(frozen=True, eq=False)
class GroundMap:
    """The map a UAV flies on (canonical: float32-exact coordinates, sorted unique edges).

    Attributes
    ----------
    version:
        Map version, strictly increasing over a mission (0 = no map yet).
    polygons:
        Buffered obstacle polygons, each a (k, 2) array of ENU corners, m.
    vertices:
        (n, 2) visibility-graph vertices, ENU, m.
    edges:
        (m, 2) int64 vertex index pairs with i < j, sorted, unique.
    """

    version: int
    polygons: tuple[np.ndarray, ...]
    vertices: np.ndarray
    edges: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))

    @classmethod
    def build(
        cls,
        version: int,
        polygons: Sequence[np.ndarray | Sequence[Sequence[float]]],
        vertices: np.ndarray | Sequence[Sequence[float]],
        edges: np.ndarray | Sequence[Sequence[int]] = (),
    ) -> GroundMap:
        """Validate and canonicalise; raises :class:`MapFormatError`."""
        if not (0 <= int(version) <= 0xFFFFFFFF):
            raise MapFormatError(f"map version {version} out of range 0..2^32-1")
        polys = []
        for i, p in enumerate(polygons):
            a = _f32(p, f"polygon {i}")
            if not (3 <= len(a) <= 255):
                raise MapFormatError(f"polygon {i}: needs 3..255 corners, got {len(a)}")
            polys.append(a)
        if len(polys) > 65_535:
            raise MapFormatError(f"too many polygons ({len(polys)})")
        v = _f32(vertices, "vertices") if len(vertices) else np.zeros((0, 2))
        if len(v) > _MAX_VERTS:
            raise MapFormatError(f"too many vertices ({len(v)} > {_MAX_VERTS})")
        return cls(int(version), tuple(polys), v, _norm_edges(edges, len(v), "edges"))

    @property
    def obstacle_count(self) -> int:
        """Number of buffered obstacle polygons."""
        return len(self.polygons)

    def edge_lengths_m(self) -> np.ndarray:
        """Euclidean length of every edge, m (derived, not transmitted)."""
        d = self.vertices[self.edges[:, 1]] - self.vertices[self.edges[:, 0]]
        lengths: np.ndarray = np.hypot(d[:, 0], d[:, 1])
        return lengths

    def with_version(self, version: int) -> GroundMap:
        """The same content under another version number."""
        return GroundMap(int(version), self.polygons, self.vertices, self.edges)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, GroundMap) and encode_map(self) == encode_map(other)

    def __hash__(self) -> int:
        return map_crc32(self)


@dataclass(frozen=True, eq=False)
class MapDelta:
    """What changed between ``base_version`` and ``new_version``.

    Applied in this order: remove polygons (indices into the base's list), append
    ``add_polygons``, append ``add_vertices``, remove ``remove_edges``, add ``add_edges``.
    """

    base_version: int
    new_version: int
    remove_polygons: tuple[int, ...] = ()
    add_polygons: tuple[np.ndarray, ...] = ()
    add_vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    remove_edges: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    add_edges: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))


# ------------------------------------------------------------------ varints
def _put_varint(out: bytearray, x: int) -> None:
    while x >= 0x80:
        out.append((x & 0x7F) | 0x80)
        x >>= 7
    out.append(x)


class _Reader:
    def __init__(self, data: bytes) -> None:
        self.data = data
        self.pos = 0

    def take(self, n: int, what: str) -> bytes:
        if n < 0 or self.pos + n > len(self.data):
            raise MapFormatError(f"truncated map data while reading {what} ({len(self.data)} bytes)")
        b = self.data[self.pos : self.pos + n]
        self.pos += n
        return b

    def unpack(self, s: struct.Struct, what: str) -> tuple[Any, ...]:  # the headers mix bytes (magic) and ints
        return s.unpack(self.take(s.size, what))

    def varint(self, what: str) -> int:
        x, shift, data, pos = 0, 0, self.data, self.pos
        while True:
            if pos >= len(data):
                raise MapFormatError(f"truncated varint in {what}")
            b = data[pos]
            pos += 1
            x |= (b & 0x7F) << shift
            if not b & 0x80:
                break
            shift += 7
            if shift > 35:
                raise MapFormatError(f"varint too long in {what}")
        self.pos = pos
        return x

    def xy(self, n: int, what: str) -> np.ndarray:
        a = np.frombuffer(self.take(8 * n, what), dtype="<f4").astype(np.float64).reshape(n, 2)
        if not np.all(np.isfinite(a)) or (n and float(np.max(np.abs(a))) > MAX_COORD_M):
            raise MapFormatError(f"{what}: non-finite or out-of-range coordinate")
        return a

    def end(self) -> None:
        if self.pos != len(self.data):
            raise MapFormatError(f"{len(self.data) - self.pos} trailing bytes after map data")


def _xy_bytes(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype="<f4").tobytes()


def _polys_bytes(polys: Sequence[np.ndarray]) -> tuple[bytes, bytes]:
    sizes = bytes(len(p) for p in polys)
    xy = b"".join(_xy_bytes(p) for p in polys)
    return sizes, xy


def _read_polys(r: _Reader, n: int) -> tuple[np.ndarray, ...]:
    sizes = r.take(n, "polygon sizes")
    out = []
    for i, k in enumerate(sizes):
        if k < 3:
            raise MapFormatError(f"polygon {i} has {k} corners (needs >= 3)")
        out.append(r.xy(k, f"polygon {i}"))
    return tuple(out)


def _pack_edge_list(out: bytearray, edges: np.ndarray) -> None:
    _put_varint(out, len(edges))
    prev = 0
    for i, j in edges.tolist():
        _put_varint(out, i - prev)
        _put_varint(out, j - i)
        prev = i


def _read_edge_list(r: _Reader, n_vert: int, what: str) -> np.ndarray:
    count = r.varint(what)
    if count > len(r.data):  # every edge takes >= 2 bytes
        raise MapFormatError(f"{what}: implausible edge count {count}")
    e = np.empty((count, 2), dtype=np.int64)
    i = 0
    for k in range(count):
        i += r.varint(what)
        d = r.varint(what)
        if d == 0:
            raise MapFormatError(f"{what}: self-loop edge")
        e[k] = (i, i + d)
    if count and int(e.max()) >= n_vert:
        raise MapFormatError(f"{what}: edge references a missing vertex (valid indices 0..{n_vert - 1})")
    return e


# --------------------------------------------------------------- full maps
def encode_map(m: GroundMap) -> bytes:
    """Canonical bytes of ``m`` (see the module docstring)."""
    corners = np.concatenate(m.polygons) if m.polygons else np.zeros((0, 2))
    p = len(corners)
    flags = 0
    extra = m.vertices
    if p and len(m.vertices) >= p and np.array_equal(m.vertices[:p], corners):
        flags |= _FLAG_VERTS_FROM_POLYS
        extra = m.vertices[p:]
    n = len(m.vertices)
    out = bytearray(_FULL_HDR.pack(_FULL_MAGIC, _FMT, flags, m.version, len(m.polygons), n, len(m.edges)))
    sizes, xy = _polys_bytes(m.polygons)
    out += sizes + xy + _xy_bytes(extra)
    # adjacency, neighbours j > i in increasing order (edges are sorted)
    edges = m.edges
    starts = np.searchsorted(edges[:, 0], np.arange(n + 1)) if len(edges) else np.zeros(n + 1, dtype=np.int64)
    cols = edges[:, 1].tolist()
    for i in range(n):
        a, b = int(starts[i]), int(starts[i + 1])
        _put_varint(out, b - a)
        prev = i
        for j in cols[a:b]:
            _put_varint(out, j - prev)
            prev = j
    return bytes(out)


def map_crc32(m: GroundMap) -> int:
    """Whole-map CRC-32 (zlib) of the canonical encoding."""
    return zlib.crc32(encode_map(m)) & 0xFFFFFFFF


def decode_map(data: bytes) -> GroundMap:
    """Decode and validate full-map bytes; raises :class:`MapFormatError` on anything wrong."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise MapFormatError("map data must be bytes")
    r = _Reader(bytes(data))
    magic, fmt, flags, version, n_poly, n_vert, n_edge = r.unpack(_FULL_HDR, "map header")
    if magic != _FULL_MAGIC:
        raise MapFormatError(f"not a full map (magic {magic!r})")
    if fmt != _FMT or flags & ~_FLAG_VERTS_FROM_POLYS:
        raise MapFormatError(f"unsupported map format {fmt} / flags 0x{flags:02x}")
    polys = _read_polys(r, n_poly)
    p = sum(len(q) for q in polys) if flags & _FLAG_VERTS_FROM_POLYS else 0
    if p > n_vert:
        raise MapFormatError(f"{n_vert} vertices cannot include {p} polygon corners")
    extra = r.xy(n_vert - p, "vertices")
    verts = np.concatenate(list(polys) + [extra]) if p else extra
    if n_edge > len(data):  # each edge takes >= 1 byte
        raise MapFormatError(f"implausible edge count {n_edge}")
    e = np.empty((n_edge, 2), dtype=np.int64)
    k = 0
    for i in range(n_vert):
        deg = r.varint("adjacency")
        if k + deg > n_edge:
            raise MapFormatError("adjacency lists hold more edges than the header says")
        j = i
        for _ in range(deg):
            gap = r.varint("adjacency")
            if gap == 0:
                raise MapFormatError(f"vertex {i}: repeated neighbour or self-loop")
            j += gap
            e[k] = (i, j)
            k += 1
    if k != n_edge:
        raise MapFormatError(f"header says {n_edge} edges, adjacency lists hold {k}")
    if n_edge and int(e[:, 1].max()) >= n_vert:
        raise MapFormatError(f"edge references a missing vertex (valid indices 0..{n_vert - 1})")
    r.end()
    return GroundMap(int(version), polys, verts, e)


# ------------------------------------------------------------------ deltas
def encode_delta(d: MapDelta) -> bytes:
    """Bytes of a delta (see the module docstring)."""
    out = bytearray(_DELTA_HDR.pack(_DELTA_MAGIC, _FMT, 0, d.base_version, d.new_version))
    out += struct.pack("<H", len(d.remove_polygons)) + struct.pack(f"<{len(d.remove_polygons)}H", *d.remove_polygons)
    sizes, xy = _polys_bytes([_f32(p, "added polygon") for p in d.add_polygons])
    out += struct.pack("<H", len(d.add_polygons)) + sizes + xy
    av = _f32(d.add_vertices, "added vertices") if len(d.add_vertices) else np.zeros((0, 2))
    out += struct.pack("<H", len(av)) + _xy_bytes(av)
    big = 1 << 31
    _pack_edge_list(out, _norm_edges(d.remove_edges, big, "removed edges"))
    _pack_edge_list(out, _norm_edges(d.add_edges, big, "added edges"))
    return bytes(out)


def decode_delta(data: bytes) -> MapDelta:
    """Decode delta bytes (structure only; :func:`apply_delta` checks them against a base)."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise MapFormatError("delta data must be bytes")
    r = _Reader(bytes(data))
    magic, fmt, flags, base, new = r.unpack(_DELTA_HDR, "delta header")
    if magic != _DELTA_MAGIC:
        raise MapFormatError(f"not a map delta (magic {magic!r})")
    if fmt != _FMT or flags:
        raise MapFormatError(f"unsupported delta format {fmt} / flags 0x{flags:02x}")
    (n_rm,) = r.unpack(struct.Struct("<H"), "removed polygons")
    rm = struct.unpack(f"<{n_rm}H", r.take(2 * n_rm, "removed polygons"))
    (n_add,) = r.unpack(struct.Struct("<H"), "added polygons")
    polys = _read_polys(r, n_add)
    (n_v,) = r.unpack(struct.Struct("<H"), "added vertices")
    av = r.xy(n_v, "added vertices")
    big = 1 << 40
    rme = _read_edge_list(r, big, "removed edges")
    ade = _read_edge_list(r, big, "added edges")
    r.end()
    return MapDelta(int(base), int(new), tuple(int(x) for x in rm), polys, av, rme, ade)


def apply_delta(base: GroundMap, d: MapDelta) -> GroundMap:
    """The map ``d`` turns ``base`` into; raises :class:`MapFormatError` if they do not fit."""
    if d.base_version != base.version:
        raise MapFormatError(f"delta is against version {d.base_version}, current map is {base.version}")
    if d.new_version <= base.version:
        raise MapFormatError(f"delta version {d.new_version} is not newer than {base.version}")
    rm = set(d.remove_polygons)
    if rm and max(rm) >= len(base.polygons):
        raise MapFormatError(f"delta removes polygon {max(rm)}, map has {len(base.polygons)}")
    polys = [p for i, p in enumerate(base.polygons) if i not in rm] + list(d.add_polygons)
    verts = np.concatenate([base.vertices, np.asarray(d.add_vertices, dtype=np.float64).reshape(-1, 2)])
    n = len(verts)
    edges = {(int(i), int(j)) for i, j in base.edges.tolist()}
    for i, j in _norm_edges(d.remove_edges, n, "removed edges").tolist():
        if (i, j) not in edges:
            raise MapFormatError(f"delta removes edge ({i}, {j}) that the map does not have")
        edges.discard((i, j))
    edges.update((int(i), int(j)) for i, j in _norm_edges(d.add_edges, n, "added edges").tolist())
    e = np.array(sorted(edges), dtype=np.int64).reshape(-1, 2)
    return GroundMap.build(d.new_version, polys, verts, e)


def diff_maps(old: GroundMap, new: GroundMap) -> MapDelta | None:
    """A delta turning ``old`` into ``new``, or None if ``new`` is not expressible as one.

    Expressible when ``new`` keeps ``old``'s vertices as a prefix and its polygon
    list is ``old``'s minus some, in order, plus new ones appended.
    """
    n0 = len(old.vertices)
    if len(new.vertices) < n0 or not np.array_equal(new.vertices[:n0], old.vertices):
        return None
    old_keys = [p.astype("<f4").tobytes() for p in old.polygons]
    new_keys = [p.astype("<f4").tobytes() for p in new.polygons]
    kept, removed, k = [], [], 0
    for i, key in enumerate(old_keys):
        if k < len(new_keys) and new_keys[k] == key:
            kept.append(i)
            k += 1
        else:
            removed.append(i)
    added = new.polygons[k:]
    oe = {tuple(x) for x in old.edges.tolist()}
    ne = {tuple(x) for x in new.edges.tolist()}
    d = MapDelta(
        old.version, new.version, tuple(removed), tuple(added), new.vertices[n0:],
        np.array(sorted(oe - ne), dtype=np.int64).reshape(-1, 2),
        np.array(sorted(ne - oe), dtype=np.int64).reshape(-1, 2),
    )
    if new.version <= old.version or apply_delta(old, d) != new:
        return None
    return d


# ------------------------------------------------------------ obstacle delta
@dataclass(frozen=True, eq=False)
class ObstacleDelta:
    """New raw obstacles between ``base_version`` and ``new_version``; the receiver derives the rest.

    Attributes
    ----------
    base_version, new_version:
        The map the obstacles are added to, and the resulting version.
    add_polygons:
        Raw obstacle polygons, each a (k, 2) array of ENU corners, m (float32-exact).
    """

    base_version: int
    new_version: int
    add_polygons: tuple[np.ndarray, ...]


def encode_obstacle_delta(d: ObstacleDelta) -> bytes:
    """Bytes of an obstacle delta (see the module docstring)."""
    if not d.add_polygons or len(d.add_polygons) > 65_535:
        raise MapFormatError(f"an obstacle delta carries 1..65535 polygons, got {len(d.add_polygons)}")
    polys = [_f32(p, "added obstacle") for p in d.add_polygons]
    for i, a in enumerate(polys):
        if not 3 <= len(a) <= 255:
            raise MapFormatError(f"added obstacle {i}: needs 3..255 corners, got {len(a)}")
    sizes, xy = _polys_bytes(polys)
    return _DELTA_HDR.pack(_OBST_MAGIC, _FMT, 0, d.base_version, d.new_version) + struct.pack("<H", len(polys)) + sizes + xy


def is_obstacle_delta(data: bytes) -> bool:
    """True if ``data`` starts like an obstacle delta (the decoder still validates it)."""
    return bytes(data[:4]) == _OBST_MAGIC


def decode_obstacle_delta(data: bytes) -> ObstacleDelta:
    """Decode obstacle-delta bytes; raises :class:`MapFormatError`."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise MapFormatError("obstacle delta data must be bytes")
    r = _Reader(bytes(data))
    magic, fmt, flags, base, new = r.unpack(_DELTA_HDR, "obstacle delta header")
    if magic != _OBST_MAGIC:
        raise MapFormatError(f"not an obstacle delta (magic {magic!r})")
    if fmt != _FMT or flags:
        raise MapFormatError(f"unsupported obstacle delta format {fmt} / flags 0x{flags:02x}")
    if new <= base:
        raise MapFormatError(f"obstacle delta version {new} is not newer than its base {base}")
    (n,) = r.unpack(struct.Struct("<H"), "added obstacles")
    if n == 0:
        raise MapFormatError("obstacle delta without obstacles")
    polys = _read_polys(r, n)
    r.end()
    return ObstacleDelta(int(base), int(new), polys)
