"""No-path behaviour that fits the space (issue 11 item 3): holding patterns and retrace.

When no path to the danger-mode goal exists (an enclosure, a goal walled in),
a UAV neither holds a course into a wall nor flies a circle that does not fit:

* **holding pattern**: the largest free disc the group can reach is found on a
  world-aligned grid (:func:`fit_holding_site`): the candidate centres lie in
  the connected free region around the group's danger-mode entry positions
  (cells at least ``tracking_allowance_m`` from every buffered polygon, linked
  4-neighbour), each scored by its distance to the nearest buffered polygon
  (the radius of the free disc), refined by a pattern search.  The UAVs fly
  at ``v_min`` on the tightest circle ``r = v_min^2 / a_turn``; the swept
  annulus ``r +- tracking_allowance_m`` must clear every buffer;
* **deconfliction** inside a group: every member turns the same way.  If the
  disc is large enough, members fly *distinct concentric circles*, member of
  rank ``k`` (priority order) on ``r + k * ring_spacing_m`` with
  ``ring_spacing_m >= separation_min_m + 2 * tracking_allowance_m``; else all
  share one circle (sized for ``(1 + phase_speed_fraction) v_min``) and
  :func:`spacing_speeds` spreads them evenly in phase without ever changing
  their order on it (no overtaking);
* **retrace**: if no circle fits, the UAV flies back along its own recent
  track (:class:`PositionHistory`), which is known free.

In 3-D (:func:`fit_holding_site_3d`) the same search runs on the footprints of
the buffered cuboids that overlap the altitude span between the UAV's altitude
and each candidate level inside the altitude band; the level nearest the
current altitude with a fitting circle wins.

The references (:class:`HoldingReference`) are the predicted flight of a
virtual UAV (turn-rate limited as in
:class:`~onboard.danger.avoidance.GuidanceReference`) steered by pure pursuit
along an approach path and then by the circular-orbit vector field of Nelson
et al., "Vector field path following for miniature air vehicles", IEEE T-RO
23(3), 2007: heading ``chi = gamma + lambda (pi/2 + atan(k (d - r) / r))``.

Frame: local ENU, metres, seconds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from onboard.danger.avoidance import LoiterReference
from onboard.errors import GeometryError
from onboard.geometry.planar import ConvexPolygon
from onboard.settings import SettingError, require_nonnegative, require_positive

__all__ = [
    "HoldingSettings",
    "HoldingSite",
    "HoldingReference",
    "PositionHistory",
    "free_distance_m",
    "fit_holding_site",
    "fit_holding_sites",
    "assign_sites",
    "fit_holding_site_3d",
    "footprint_polygons",
    "holding_radius_m",
    "ring_ranks",
    "spacing_speeds",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class HoldingSettings:
    """Settings of the no-path behaviour.

    Attributes
    ----------
    grid_step_m:
        Spacing of the candidate-centre grid (world-aligned), metres.
    search_radius_m:
        Candidate centres lie within this distance of the group's entry positions
        (bounding box grown by it, then out to multiples of ``window_block_m``), metres.
    window_block_m:
        The search window's edges lie on multiples of this, metres, so processes whose
        positions differ by a little search the same window.
    max_grid_cells:
        Upper bound on grid cells; a larger window coarsens the grid.
    tracking_allowance_m:
        Half-width of the annulus the UAV sweeps about its circle (tracking error), metres;
        also the clearance of the cells the reachability search passes through.
    separation_min_m:
        Minimum distance between members of a group while holding, metres (fixed wing: 8 m).
    ring_spacing_m:
        Radial spacing of the members' concentric circles, metres; at least
        ``separation_min_m + 2 * tracking_allowance_m`` (None: exactly that).
    phase_speed_fraction:
        Shared circle: members fly between ``v_min`` and ``(1 + this) v_min`` to spread in phase.
    phase_gain_m_s_rad:
        Shared circle: speed change per radian of spacing error, m/s/rad.
    vector_field_gain:
        ``k`` of the orbit vector field (larger: steeper convergence onto the circle).
    lookahead_m:
        Pure-pursuit look-ahead along the approach path, metres.
    history_spacing_m:
        Distance between recorded track points, metres.
    history_length_m:
        Length of track kept for a retrace, metres.
    turn:
        Turn direction of every holding circle: +1 counter-clockwise (left), -1 clockwise.
    altitude_step_m:
        3-D: spacing of the candidate holding levels in the altitude band, metres.
    vertical_allowance_m:
        3-D: vertical tracking allowance: a cuboid within this of the altitude span counts, metres.
    vertical_gain_1_s:
        3-D: climb rate per metre of altitude error, 1/s (clipped at the climb/descent limits).
    """

    grid_step_m: float = 20.0
    search_radius_m: float = 1200.0
    window_block_m: float = 200.0
    max_grid_cells: int = 40000
    tracking_allowance_m: float = 8.0
    separation_min_m: float = 8.0
    ring_spacing_m: float | None = None
    phase_speed_fraction: float = 0.1
    phase_gain_m_s_rad: float = 8.0
    vector_field_gain: float = 2.0
    lookahead_m: float = 80.0
    history_spacing_m: float = 10.0
    history_length_m: float = 3000.0
    turn: int = 1
    altitude_step_m: float = 10.0
    vertical_allowance_m: float = 5.0
    vertical_gain_1_s: float = 0.2

    def __post_init__(self) -> None:
        require_positive(self, "grid_step_m", "search_radius_m", "window_block_m", "separation_min_m", "vector_field_gain",
                         "lookahead_m", "history_spacing_m", "history_length_m", "altitude_step_m",
                         "vertical_gain_1_s", "phase_gain_m_s_rad")
        require_nonnegative(self, "tracking_allowance_m", "phase_speed_fraction", "vertical_allowance_m")
        if isinstance(self.max_grid_cells, bool) or not isinstance(self.max_grid_cells, int) or self.max_grid_cells < 16:
            raise SettingError("max_grid_cells", f"must be an integer >= 16, got {self.max_grid_cells!r}")
        if self.turn not in (1, -1):
            raise SettingError("turn", f"must be +1 (counter-clockwise) or -1 (clockwise), got {self.turn!r}")
        if self.ring_spacing_m is not None and not self.ring_spacing_m >= self.min_ring_spacing_m:
            raise SettingError(
                "ring_spacing_m",
                f"must be >= separation_min_m + 2 tracking_allowance_m = {self.min_ring_spacing_m:g},"
                f" got {self.ring_spacing_m!r}",
            )

    @property
    def min_ring_spacing_m(self) -> float:
        """``separation_min_m + 2 * tracking_allowance_m``, metres."""
        return self.separation_min_m + 2.0 * self.tracking_allowance_m

    @property
    def ring_step_m(self) -> float:
        """The radial spacing of concentric circles in use, metres."""
        return self.min_ring_spacing_m if self.ring_spacing_m is None else float(self.ring_spacing_m)


def holding_radius_m(speed_m_s: float, turn_accel_m_s2: float) -> float:
    """Tightest circle at ``speed_m_s`` with lateral acceleration ``turn_accel_m_s2``: ``v^2 / a``, metres."""
    if not speed_m_s > 0.0 or not turn_accel_m_s2 > 0.0:
        raise GeometryError(f"holding radius needs speed > 0 and turn acceleration > 0, got {speed_m_s}, {turn_accel_m_s2}")
    return speed_m_s * speed_m_s / turn_accel_m_s2


def free_distance_m(points_m: FloatArray, polygons: Sequence[ConvexPolygon]) -> FloatArray:
    """Distance from each point to the nearest polygon (0 inside one), metres: the radius of its free disc.

    Parameters
    ----------
    points_m:
        ``(M, 2)`` points, metres.
    polygons:
        Closed convex polygons (normally the buffered obstacles).

    Returns
    -------
    numpy.ndarray
        ``(M,)`` distances, metres; ``inf`` without polygons.
    """
    p = np.atleast_2d(np.asarray(points_m, dtype=float))
    out = np.full(p.shape[0], np.inf)
    px, py = p[:, 0], p[:, 1]
    for poly in polygons:
        b0, b1, b2, b3 = poly.bbox_floats_m
        # the distance to the bounding box is a lower bound: only nearer points need the exact one
        lower = np.hypot(np.maximum(np.maximum(b0 - px, px - b2), 0.0), np.maximum(np.maximum(b1 - py, py - b3), 0.0))
        idx = np.flatnonzero(lower < out)
        if idx.size == 0:
            continue
        q = p[idx]
        v = poly.vertices_m
        e = np.roll(v, -1, axis=0) - v  # (k, 2) edges
        rx = q[:, :1] - v[:, 0]  # (m, k)
        ry = q[:, 1:] - v[:, 1]
        t = np.clip((rx * e[:, 0] + ry * e[:, 1]) / (e[:, 0] ** 2 + e[:, 1] ** 2), 0.0, 1.0)
        d = np.sqrt(np.min((rx - t * e[:, 0]) ** 2 + (ry - t * e[:, 1]) ** 2, axis=1))
        inside = np.all(q @ poly.normals.T - poly.offsets_m <= 0.0, axis=1)
        out[idx] = np.minimum(out[idx], np.where(inside, 0.0, d))
    return out


@dataclass(frozen=True)
class HoldingSite:
    """Where a group holds.

    Attributes
    ----------
    centre_m:
        ``(2,)`` circle centre (ENU), metres.
    free_radius_m:
        Distance from the centre to the nearest buffered polygon, metres.
    radii_m:
        Circle radius of each member rank (priority order), metres.
    shared:
        True: one circle, phase-separated (:func:`spacing_speeds`); False: distinct concentric circles.
    altitude_m:
        3-D: the holding level, metres (None in 2-D).
    """

    centre_m: FloatArray
    free_radius_m: float
    radii_m: tuple[float, ...]
    shared: bool
    altitude_m: float | None = None


def _grid(lo: FloatArray, hi: FloatArray, settings: HoldingSettings) -> tuple[FloatArray, FloatArray, float]:
    """World-aligned grid axes covering ``[lo, hi]`` (coarsened to ``max_grid_cells``)."""
    step = settings.grid_step_m
    while True:
        x = np.arange(math.floor(lo[0] / step), math.ceil(hi[0] / step) + 1) * step
        y = np.arange(math.floor(lo[1] / step), math.ceil(hi[1] / step) + 1) * step
        if x.size * y.size <= settings.max_grid_cells:
            return x, y, step
        step *= 2.0


def _component(passable: NDArray[np.bool_], seeds: list[tuple[int, int]]) -> NDArray[np.bool_]:
    """Cells 4-connected to the seeds through passable cells (iterated dilation)."""
    comp = np.zeros_like(passable)
    for i, j in seeds:
        comp[i, j] = passable[i, j]
    if not comp.any():
        return comp
    while True:
        grown = comp.copy()
        grown[1:, :] |= comp[:-1, :]
        grown[:-1, :] |= comp[1:, :]
        grown[:, 1:] |= comp[:, :-1]
        grown[:, :-1] |= comp[:, 1:]
        grown &= passable
        if np.array_equal(grown, comp):
            return comp
        comp = grown


def _radii(free_m: float, r_min_m: float, r_shared_m: float, n_members: int,
           settings: HoldingSettings) -> tuple[tuple[float, ...], bool] | None:
    """Circle radii for ``n_members`` in a free disc of radius ``free_m``; None if no circle fits."""
    allow = settings.tracking_allowance_m
    rings = tuple(r_min_m + k * settings.ring_step_m for k in range(n_members))
    if rings[-1] + allow <= free_m:
        return rings, False
    if r_shared_m + allow <= free_m:
        return (r_shared_m,) * n_members, n_members > 1
    return None


def fit_holding_site(
    keep_out: Sequence[ConvexPolygon], entry_positions_m: FloatArray, speed_m_s: float, turn_accel_m_s2: float,
    n_members: int, settings: HoldingSettings, reach_from_m: FloatArray | None = None,
) -> HoldingSite | None:
    """The holding site of a group: the largest reachable free disc, with the members' circles.

    Parameters
    ----------
    keep_out:
        Buffered obstacles (never entered).
    entry_positions_m:
        ``(P, 2)`` the group's positions when it entered danger mode, metres; the
        reachable region is the free region connected to the first free one (the
        same for every onboard process that saw the same entry).
    speed_m_s:
        Holding speed (``v_min``), m/s.
    turn_accel_m_s2:
        Lateral acceleration of the circle (the mode manager's ``a_turn``), m/s^2.
    n_members:
        Group size (one circle each, or one shared).
    settings:
        Grid, allowances and spacing.
    reach_from_m:
        Optional ``(2,)`` position that must reach the site too (a UAV that a pop-up
        has shut off from its group finds nothing here: None).

    Returns
    -------
    HoldingSite or None
        None when no circle of radius ``v_min^2 / a_turn`` plus the tracking
        allowance fits in the reachable free region (retrace instead).
    """
    st = settings
    r_min = holding_radius_m(speed_m_s, turn_accel_m_s2)
    r_shared = holding_radius_m((1.0 + st.phase_speed_fraction) * speed_m_s, turn_accel_m_s2) if n_members > 1 else r_min
    pts, free, comp, lo, hi, step = _reachable_free(keep_out, entry_positions_m, settings, reach_from_m)
    need = min(r_min, r_shared) + st.tracking_allowance_m
    score = np.where(comp & (free >= need), free, -np.inf)
    if not np.isfinite(score).any():
        return None
    k = int(np.argmax(score))  # first of equals in grid order: the same in every process
    best = pts.reshape(-1, 2)[k].copy()
    best_free = float(score.ravel()[k])
    best, best_free = _refine(best, best_free, keep_out, lo, hi, step)
    radii = _radii(best_free, r_min, r_shared, n_members, st)
    if radii is None:
        return None
    return HoldingSite(best, best_free, radii[0], radii[1])


def fit_holding_sites(
    keep_out: Sequence[ConvexPolygon], entry_positions_m: FloatArray, speed_m_s: float, turn_accel_m_s2: float,
    n_members: int, settings: HoldingSettings, reach_from_m: FloatArray | None = None,
) -> list[HoldingSite] | None:
    """Distinct holding sites, one circle each, for a group whose circles do not fit in one disc.

    The space a fixed wing has in a box or a corridor narrower than the group's shared circle may still
    hold one tight circle (``v_min^2 / turn_accel_m_s2``, the hard turn) per member in different places
    (along a corridor).  Greedy: the reachable cell with the largest free disc (refined as in
    :func:`fit_holding_site`), then the largest among the cells far enough from every site taken, and so
    on, the centres at least ``2 r + separation_min_m + 2 tracking_allowance_m`` apart, so members on
    their circles keep ``separation_min_m``.  Every circle's swept annulus clears every buffer.  Same
    parameters as :func:`fit_holding_site`; None if fewer than ``n_members`` circles fit.
    """
    st = settings
    r = holding_radius_m(speed_m_s, turn_accel_m_s2)
    apart = 2.0 * r + st.separation_min_m + 2.0 * st.tracking_allowance_m
    pts, free, comp, lo, hi, step = _reachable_free(keep_out, entry_positions_m, settings, reach_from_m)
    score = np.where(comp & (free >= r + st.tracking_allowance_m), free, -np.inf).ravel()
    flat = pts.reshape(-1, 2)
    sites: list[HoldingSite] = []
    for _ in range(n_members):
        if not np.isfinite(score).any():
            return None
        k = int(np.argmax(score))
        c, f = _refine(flat[k].copy(), float(score[k]), keep_out, lo, hi, step)
        if any(float(np.linalg.norm(c - q.centre_m)) < apart for q in sites):
            c, f = flat[k].copy(), float(score[k])  # the refinement drifted towards a site taken: the cell itself
        sites.append(HoldingSite(c, f, (r,), False))
        score[np.einsum("ij,ij->i", flat - c, flat - c) < apart * apart] = -np.inf
    return sites


def assign_sites(positions_m: FloatArray, sites: Sequence[HoldingSite], priorities: Sequence[int]) -> list[int]:
    """Each member's site (index into ``sites``): in priority order (lowest index first), the nearest site not yet
    taken to the member's position ``positions_m`` (M, 2)."""
    free = list(range(len(sites)))
    out = [0] * len(priorities)
    for m in sorted(range(len(priorities)), key=lambda m: (priorities[m], m)):
        d = [float(np.linalg.norm(np.asarray(positions_m[m], dtype=float)[:2] - sites[j].centre_m)) for j in free]
        out[m] = free.pop(int(np.argmin(d)))
    return out


def _reachable_free(
    keep_out: Sequence[ConvexPolygon], entry_positions_m: FloatArray, settings: HoldingSettings,
    reach_from_m: FloatArray | None,
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], FloatArray, FloatArray, float]:
    """The candidate-centre grid: points (X, Y, 2), their free distance (X, Y), the reachable cells (X, Y), the
    window's corners and the grid step."""
    st = settings
    starts = np.atleast_2d(np.asarray(entry_positions_m, dtype=float))[:, :2]
    extra = starts if reach_from_m is None else np.vstack([starts, np.asarray(reach_from_m, dtype=float)[None, :2]])
    b = st.window_block_m
    lo = np.floor((extra.min(axis=0) - st.search_radius_m) / b) * b
    hi = np.ceil((extra.max(axis=0) + st.search_radius_m) / b) * b
    x, y, step = _grid(lo, hi, st)
    gx, gy = np.meshgrid(x, y, indexing="ij")
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    free = free_distance_m(pts, keep_out).reshape(gx.shape)
    free = np.minimum(free, _window_distance(pts, lo, hi).reshape(gx.shape))  # the window bounds the search
    passable = free >= max(st.tracking_allowance_m, 1e-6)
    def cell(q: FloatArray) -> tuple[int, int]:
        return (int(np.clip(round((q[0] - x[0]) / step), 0, x.size - 1)),
                int(np.clip(round((q[1] - y[0]) / step), 0, y.size - 1)))

    seeds = [c for c in (cell(q) for q in starts) if passable[c]][:1]
    comp = _component(passable, seeds)
    if reach_from_m is not None:
        comp &= _component(passable, [cell(np.asarray(reach_from_m, dtype=float))])
    return pts.reshape(gx.shape + (2,)), free, comp, lo, hi, step


def _window_distance(points_m: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
    """Distance from each point to the outside of the search window (0 outside it)."""
    d = np.minimum(points_m - lo, hi - points_m).min(axis=1)
    out: FloatArray = np.maximum(d, 0.0)
    return out


def _refine(
    centre_m: FloatArray, free_m: float, keep_out: Sequence[ConvexPolygon], lo: FloatArray, hi: FloatArray, step_m: float
) -> tuple[FloatArray, float]:
    """Pattern search from a grid cell for a larger free disc (8 directions, step halved to 0.25 m)."""
    dirs = np.array([[1, 0], [-1, 0], [0, 1], [0, -1], [1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=float)
    dirs[4:] /= math.sqrt(2.0)
    c, best = centre_m.copy(), free_m
    h = 0.5 * step_m
    while h >= 0.25:
        cand = c + h * dirs
        f = np.minimum(free_distance_m(cand, keep_out), _window_distance(cand, lo, hi))
        j = int(np.argmax(f))
        if f[j] > best + 1e-9:
            c, best = cand[j], float(f[j])
        else:
            h *= 0.5
    return c, best


def footprint_polygons(lo_m: FloatArray, hi_m: FloatArray, z_low_m: float, z_high_m: float) -> list[ConvexPolygon]:
    """Horizontal footprints of the boxes ``(K, 3)`` corners that overlap the altitude span ``[z_low, z_high]``."""
    out = []
    for a, b in zip(np.asarray(lo_m).reshape(-1, 3), np.asarray(hi_m).reshape(-1, 3), strict=True):
        if b[2] >= z_low_m and a[2] <= z_high_m:
            out.append(ConvexPolygon.from_rectangle(a[:2], b[:2]))
    return out


def fit_holding_site_3d(
    lo_m: FloatArray, hi_m: FloatArray, entry_positions_m: FloatArray, altitude_now_m: float,
    band_m: tuple[float, float], speed_m_s: float, turn_accel_m_s2: float, n_members: int, settings: HoldingSettings,
) -> HoldingSite | None:
    """3-D holding site: a level inside ``band_m`` where a circle fits, nearest to ``altitude_now_m``.

    A level counts the buffered cuboids (``lo_m``, ``hi_m`` corners) that reach
    into the span from the current altitude to that level +- ``vertical_allowance_m``,
    so the climb or descent to it (made on the circle) is clear too.
    """
    st = settings
    z_lo, z_hi = band_m[0] + st.vertical_allowance_m, band_m[1] - st.vertical_allowance_m
    if not z_lo <= z_hi:
        return None
    now = float(np.clip(altitude_now_m, z_lo, z_hi))
    levels = np.concatenate([[now], np.arange(z_lo, z_hi + 1e-9, st.altitude_step_m), [z_hi]])
    levels = levels[np.argsort(np.abs(levels - now), kind="stable")]
    tried: set[float] = set()
    for z in levels:
        zr = round(float(z), 3)
        if zr in tried:
            continue
        tried.add(zr)
        # the level's own allowance, and the climb or descent from the current altitude (clear now)
        a, b = min(altitude_now_m, zr - st.vertical_allowance_m), max(altitude_now_m, zr + st.vertical_allowance_m)
        polys = footprint_polygons(lo_m, hi_m, a, b)
        site = fit_holding_site(polys, entry_positions_m, speed_m_s, turn_accel_m_s2, n_members, st)
        if site is not None:
            return HoldingSite(site.centre_m, site.free_radius_m, site.radii_m, site.shared, zr)
    return None


def ring_ranks(entry_positions_m: FloatArray, centre_m: FloatArray, priorities: Sequence[int]) -> list[int]:
    """Each member's circle rank (0: the innermost): by distance of its entry position from the centre.

    The member that entered danger mode nearest the centre flies the innermost
    circle, so the members' approaches do not cross each other's circles
    radially; ties go by priority, then index (the same in every process).
    """
    e = np.atleast_2d(np.asarray(entry_positions_m, dtype=float))[:, :2]
    d = np.linalg.norm(e - np.asarray(centre_m, dtype=float)[:2], axis=1)
    order = sorted(range(len(d)), key=lambda j: (round(float(d[j]), 3), priorities[j], j))
    ranks = [0] * len(d)
    for r, j in enumerate(order):
        ranks[j] = r
    return ranks


def spacing_speeds(
    positions_m: FloatArray, centre_m: FloatArray, turn: int, speed_min_m_s: float, speed_max_m_s: float,
    gain_m_s_rad: float,
) -> FloatArray:
    """Speeds that spread UAVs sharing one circle evenly in phase, keeping their order.

    Each UAV's speed is ``v_mid + gain * (gap_ahead - gap_behind) / 2``
    (clipped to the band), the gaps being the angles to its neighbours on the
    circle in the turning direction: a UAV closing on the one ahead slows down
    while that one speeds up, so the order never changes (no overtaking) and
    equal gaps are the equilibrium.

    Parameters
    ----------
    positions_m:
        ``(n, >=2)`` positions, metres.
    centre_m:
        Circle centre, metres.
    turn:
        +1 counter-clockwise, -1 clockwise.
    speed_min_m_s, speed_max_m_s:
        Speed band on the circle, m/s.
    gain_m_s_rad:
        Speed per radian of gap difference, m/s/rad.

    Returns
    -------
    numpy.ndarray
        ``(n,)`` speeds, m/s (the band's middle for a single UAV).
    """
    p = np.atleast_2d(np.asarray(positions_m, dtype=float))[:, :2]
    n = p.shape[0]
    mid = 0.5 * (speed_min_m_s + speed_max_m_s)
    if n < 2:
        return np.full(n, mid)
    rel = p - np.asarray(centre_m, dtype=float)[:2]
    phase = (turn * np.arctan2(rel[:, 1], rel[:, 0])).tolist()  # increasing in the direction of motion
    # the rest on the few members as Python floats (the same operations as numpy's, in the same order)
    order = sorted(range(n), key=phase.__getitem__)  # stable, as argsort(kind="stable")
    ph = [phase[j] for j in order]
    two_pi = 2.0 * math.pi
    ahead = [(ph[(k + 1) % n] - ph[k]) % two_pi for k in range(n)]  # to the next UAV in the direction of motion
    ahead = [a if a != 0.0 else two_pi / n for a in ahead]
    k_gain = 0.5 * gain_m_s_rad
    out = np.empty(n)
    for k, j in enumerate(order):
        out[j] = min(max(mid + k_gain * (ahead[k] - ahead[k - 1]), speed_min_m_s), speed_max_m_s)
    return out


class PositionHistory:
    """The UAV's own recent track, one point every ``spacing_m``, at most ``length_m`` long (for a retrace)."""

    def __init__(self, spacing_m: float, length_m: float) -> None:
        self.spacing_m = spacing_m
        self._max = max(2, int(math.ceil(length_m / spacing_m)) + 1)
        self._pts: list[FloatArray] = []

    def add(self, position_m: FloatArray) -> None:
        """Record ``position_m`` if it is ``spacing_m`` from the last recorded point."""
        p = np.asarray(position_m, dtype=float).copy()
        if not self._pts or float(np.linalg.norm(p - self._pts[-1])) >= self.spacing_m:
            self._pts.append(p)
            if len(self._pts) > self._max:
                del self._pts[0]

    def __len__(self) -> int:
        return len(self._pts)

    def retrace_waypoints(self, position_m: FloatArray) -> FloatArray | None:
        """The track flown backwards from ``position_m``: ``(k, dim)`` waypoints, None if shorter than two points."""
        if len(self._pts) < 2:
            return None
        w = np.vstack([np.asarray(position_m, dtype=float)[None, :]] + self._pts[::-1])
        keep = np.concatenate([[True], np.linalg.norm(np.diff(w, axis=0), axis=1) > 1e-6])
        w = w[keep]
        return w if w.shape[0] >= 2 else None

    def clear(self) -> None:
        """Forget the track (after a retrace has flown it)."""
        self._pts.clear()


class HoldingReference(LoiterReference):
    """MPC references onto and around a fitted holding circle (2-D or 3-D), at ``speed_m_s``.

    A virtual UAV started from the UAV's state (speed relaxing to ``speed_m_s``
    within ``turn_accel_m_s2``, turn rate ``turn_accel_m_s2 / speed``) follows
    the approach path by pure pursuit until its last leg (which ends at the
    centre), then the orbit vector field of the circle.  In 3-D the altitude
    goes to ``altitude_m`` at ``vertical_gain_1_s`` per metre, within the
    climb and descent limits.  A subclass of
    :class:`~onboard.danger.avoidance.LoiterReference` (what the controller accepts).

    Parameters
    ----------
    centre_m:
        ``(2,)`` circle centre, metres.
    radius_m:
        Circle radius, metres.
    speed_m_s:
        Holding speed, m/s (:func:`spacing_speeds` may change :attr:`speed_m_s` every cycle).
    dt_s, horizon_steps:
        Control period and MPC horizon.
    turn_accel_m_s2:
        Lateral acceleration the virtual UAV may use, m/s^2.
    turn:
        +1 counter-clockwise, -1 clockwise.
    settings:
        Vector-field gain, look-ahead, vertical gain.
    approach_m:
        Optional ``(k, 2)`` approach path from the UAV to the centre (planned round obstacles).
    altitude_m:
        3-D: holding level, metres (None: 2-D).
    climb_max_m_s, descent_max_m_s:
        3-D: vertical speed limits, m/s.
    """

    def __init__(
        self, centre_m: FloatArray, radius_m: float, speed_m_s: float, dt_s: float, horizon_steps: int,
        turn_accel_m_s2: float, turn: int, settings: HoldingSettings, *, approach_m: FloatArray | None = None,
        altitude_m: float | None = None, climb_max_m_s: float = math.inf, descent_max_m_s: float = math.inf,
    ) -> None:
        if not radius_m > 0.0:
            raise GeometryError(f"holding radius must be > 0, got {radius_m}")
        self.turn = 1 if turn >= 0 else -1
        self.radius_m = float(radius_m)
        self.centre_m = np.asarray(centre_m, dtype=float)[:2].copy()
        self.speed_m_s = speed_m_s
        self.dt_s = dt_s
        self.horizon_steps = horizon_steps
        self.turn_accel_m_s2 = turn_accel_m_s2
        self.settings = settings
        self.altitude_m = altitude_m
        self.climb_max_m_s = climb_max_m_s
        self.descent_max_m_s = descent_max_m_s
        w = None if approach_m is None else np.asarray(approach_m, dtype=float)[:, :2]
        if w is not None:
            keep = np.concatenate([[True], np.linalg.norm(np.diff(w, axis=0), axis=1) > 1e-9])
            w = w[keep]
        self._approach: list[list[float]] = w.tolist() if w is not None and w.shape[0] >= 3 else []
        #: current approach leg (the last leg, ending at the centre, is flown by the vector field)
        self.leg = 0
        self.waypoints_m = self.centre_m[None, :]  # for reports: a circle about this point

    @property
    def on_circle_phase(self) -> bool:
        """True once the approach path is done (the vector field steers)."""
        return self.leg >= len(self._approach) - 2

    def _advance(self, leg: int, x: float, y: float) -> int:
        w = self._approach
        while leg < len(w) - 2:
            (ax, ay), (bx, by) = w[leg], w[leg + 1]
            if (x - bx) * (bx - ax) + (y - by) * (by - ay) >= 0.0 or math.hypot(x - bx, y - by) <= 5.0:
                leg += 1
            else:
                break
        return leg

    def _desired(self, leg: int, x: float, y: float) -> tuple[float, float]:
        """Unit desired heading at ``(x, y)``."""
        w = self._approach
        if leg < len(w) - 2:
            (ax, ay), (bx, by) = w[leg], w[leg + 1]
            dx, dy = bx - ax, by - ay
            length = math.hypot(dx, dy)
            ux, uy = dx / length, dy / length
            s = min((x - ax) * ux + (y - ay) * uy + self.settings.lookahead_m, length)
            tx, ty = ax + s * ux - x, ay + s * uy - y
            n = math.hypot(tx, ty)
            if n > 1e-9:
                return tx / n, ty / n
        cx, cy = float(self.centre_m[0]), float(self.centre_m[1])
        rx, ry = x - cx, y - cy
        d = math.hypot(rx, ry)
        gamma = math.atan2(ry, rx)
        r = self.radius_m
        chi = gamma + self.turn * (0.5 * math.pi + math.atan(self.settings.vector_field_gain * (d - r) / r))
        return math.cos(chi), math.sin(chi)

    def step(self, position_m: FloatArray, velocity_m_s: FloatArray | None = None) -> FloatArray:
        """``(H_z, 2 dim)`` references ``[p, v]`` predicted from the UAV's state."""
        p = [float(a) for a in np.asarray(position_m, dtype=float)]
        vel_in = np.zeros(len(p)) if velocity_m_s is None else np.asarray(velocity_m_s, dtype=float)
        v = [float(a) for a in vel_in]
        dim = len(p)
        x, y = p[0], p[1]
        z = p[2] if dim == 3 else 0.0
        self.leg = leg = self._advance(self.leg, x, y)
        vh = math.hypot(v[0], v[1])
        if vh > 1e-6:
            hx, hy = v[0] / vh, v[1] / vh
        else:
            hx, hy = self._desired(leg, x, y)
        speed = math.sqrt(sum(a * a for a in v))
        out = np.empty((self.horizon_steps, 2 * dim))
        dt = self.dt_s
        turn = self.turn_accel_m_s2
        half = 0.5 * turn * dt
        for i in range(self.horizon_steps):
            speed += min(max(self.speed_m_s - speed, -half), half)
            vz = 0.0
            if dim == 3 and self.altitude_m is not None:
                vz = min(max(self.settings.vertical_gain_1_s * (self.altitude_m - z), -0.9 * self.descent_max_m_s),
                         0.9 * self.climb_max_m_s)
                vz = min(max(vz, -0.5 * speed), 0.5 * speed)
            sh = math.sqrt(max(speed * speed - vz * vz, 0.0))
            wx, wy = self._desired(leg, x, y)
            c = min(max(hx * wx + hy * wy, -1.0), 1.0)
            max_angle = turn / max(sh, 1e-3) * dt
            if math.acos(c) <= max_angle:
                hx, hy = wx, wy
            else:
                cross = hx * wy - hy * wx
                sgn = 1.0 if cross > 0.0 or (cross == 0.0 and self.turn > 0) else -1.0
                cs, sn = math.cos(max_angle), sgn * math.sin(max_angle)
                hx, hy = cs * hx - sn * hy, sn * hx + cs * hy
            x, y, z = x + sh * hx * dt, y + sh * hy * dt, z + vz * dt
            leg = self._advance(leg, x, y)
            out[i, 0], out[i, 1] = x, y
            if dim == 3:
                out[i, 2] = z
                out[i, 3], out[i, 4], out[i, 5] = sh * hx, sh * hy, vz
            else:
                out[i, 2], out[i, 3] = sh * hx, sh * hy
        return out
