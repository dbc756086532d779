"""Scenario files: YAML with SI unit suffixes in key names, loaded into validated dataclasses.

See ``docs/scenarios.md`` for every key.  :func:`load_scenario` refuses a bad
file before anything runs, with a :class:`onboard.errors.ConfigError` naming
the file, the key and what was expected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
import yaml

from onboard.control.lqr import LqrWeights
from onboard.control.mpc import MpcSettings, VehicleLimits
from onboard.control.safety import SafetySettings
from onboard.danger.avoidance import DangerSettings
from onboard.errors import ConfigError, GeometryError
from onboard.geometry.cuboids import AltitudeLimits, Cuboid, parse_space_matrix
from onboard.geometry.planar import MITRE_LIMIT, ConvexPolygon, convex_hull, point_in_interior
from onboard.mission import carry
from onboard.mission.loader import build
from onboard.model.formation import Formation, shape_offsets
from onboard.settings import SettingError, require_nonnegative, require_positive

__all__ = [
    "VehicleConfig",
    "FormationConfig",
    "ControllerConfig",
    "ObstacleConfig",
    "DangerConfig",
    "CriteriaConfig",
    "Scenario",
    "load_scenario",
    "parse_scenario",
    "read_scenario_document",
    "MAX_FILE_BYTES",
]

#: Largest scenario file read, bytes.
MAX_FILE_BYTES = 16 * 1024 * 1024
#: Longest obstacle id (it labels plots and metrics).
MAX_OBSTACLE_ID_CHARS = 64


def _check_text(name: str, value: str, max_chars: int, *, one_line: bool) -> None:
    if len(value) > max_chars:
        raise SettingError(name, f"{len(value)} characters; at most {max_chars}")
    if one_line and any(not c.isprintable() for c in value):
        raise SettingError(name, "expected one line of printable text (no newlines or control characters)")

ShapeName = Literal["square", "line_abreast", "in_trail", "wedge", "custom", "none"]


@dataclass(frozen=True)
class VehicleConfig:
    """One UAV: ``id`` (MAVLink system id, 1..250), initial ENU state, optional priority index."""

    id: int
    position_m: list[float]
    velocity_m_s: list[float]
    priority: int | None = None

    def __post_init__(self) -> None:
        if not 1 <= self.id <= 250:
            raise SettingError("id", f"expected an integer in [1, 250], got {self.id}")


@dataclass(frozen=True)
class FormationConfig:
    """Commanded formation: shape, spacing (square side), compass course and speed."""

    shape: ShapeName = "square"
    spacing_m: float = 20.0
    course_deg: float = 90.0
    speed_m_s: float = 25.0
    wedge_half_angle_deg: float = 45.0
    offsets_m: list[list[float]] | None = None

    def __post_init__(self) -> None:
        require_positive(self, "spacing_m", "speed_m_s", "wedge_half_angle_deg")


@dataclass(frozen=True)
class ControllerConfig:
    """Control period, safe-mode LQR weights (eq. 12) and MPC settings (eq. 18)."""

    dt_s: float = 0.1
    safe_mode: LqrWeights = field(default_factory=LqrWeights)
    mpc: MpcSettings = field(default_factory=MpcSettings)

    def __post_init__(self) -> None:
        require_positive(self, "dt_s")
        if self.dt_s < carry.MIN_DT_S:
            raise SettingError("dt_s", f"expected at least {carry.MIN_DT_S:g} s (MAVLink time stamps are milliseconds), "
                                       f"got {self.dt_s:g}")


@dataclass(frozen=True)
class ObstacleConfig:
    """An obstacle: ``rectangle_m: [x_min, y_min, x_max, y_max]`` or ``polygon_m: [[x, y], ...]``.

    ``popup: true`` makes it unknown until a UAV's sensor range reaches it;
    ``hull: true`` takes the convex hull of a non-convex polygon instead of refusing it.
    """

    id: str
    rectangle_m: list[float] | None = None
    polygon_m: list[list[float]] | None = None
    popup: bool = False
    hull: bool = False

    def __post_init__(self) -> None:
        _check_text("id", self.id, MAX_OBSTACLE_ID_CHARS, one_line=True)
        if (self.rectangle_m is None) == (self.polygon_m is None):
            raise SettingError("rectangle_m", "give exactly one of rectangle_m or polygon_m")
        if self.rectangle_m is not None:
            r = self.rectangle_m
            if len(r) != 4:
                raise SettingError("rectangle_m", f"expected [x_min, y_min, x_max, y_max], got {len(r)} numbers")
            if not (r[0] < r[2] and r[1] < r[3]):
                raise SettingError("rectangle_m", f"need x_min < x_max and y_min < y_max, got {r}")
        if self.polygon_m is not None:
            if len(self.polygon_m) < 3 or any(len(v) != 2 for v in self.polygon_m):
                raise SettingError("polygon_m", "expected at least 3 vertices [x, y]")
            if len(self.polygon_m) > carry.MAX_POLYGON_CORNERS:
                raise SettingError("polygon_m", f"{len(self.polygon_m)} corners; the map codec carries at most "
                                                f"{carry.MAX_POLYGON_CORNERS} per polygon")


@dataclass(frozen=True)
class DangerConfig(DangerSettings):
    """Danger-mode settings (Section III-B): buffer width, planner, sensing, plus the
    mode-switching settings of :class:`onboard.danger.avoidance.DangerSettings`."""

    buffer_m: float = 4.0
    planner: str = "gnn"
    sensor_range_m: float = 200.0
    planner3d_variant: str = "improved"

    def __post_init__(self) -> None:
        super().__post_init__()
        require_nonnegative(self, "buffer_m")
        require_positive(self, "sensor_range_m")
        from onboard.planning.planners import PLANNERS

        if self.planner not in PLANNERS:
            raise SettingError("planner", f"expected one of {', '.join(PLANNERS)}; got {self.planner!r}")
        if self.planner3d_variant not in ("paper", "improved"):
            raise SettingError("planner3d_variant", f"expected paper or improved, got {self.planner3d_variant!r}")


@dataclass(frozen=True)
class CriteriaConfig:
    """Pass criteria of a scenario (checked by ``uavf sim`` and ``uavf run``); null = not checked."""

    form_by_s: float | None = None
    regroup_by_s: float | None = None
    rms_formation_error_max_m: float | None = None
    separation_min_m: float | None = None
    obstacle_clearance_min_m: float | None = None
    limit_tolerance: float = 0.01
    formed_glitch_s: float = 0.3

    def __post_init__(self) -> None:
        require_nonnegative(self, "limit_tolerance", "formed_glitch_s")
        for name in ("form_by_s", "regroup_by_s", "rms_formation_error_max_m", "separation_min_m", "obstacle_clearance_min_m"):
            if getattr(self, name) is not None:
                require_nonnegative(self, name)


@dataclass(frozen=True)
class LinkConfig:
    """The ground links as the fast-time simulator models them (``uavf sim``; ignored on board and by ``uavf run``,
    whose links come from ``uavf link``).

    Attributes
    ----------
    baud:
        Line rate, bit/s (8N1: 10 bits per byte; 115,200 -> 11,520 B/s).
    latency_s:
        Delay from a byte's last bit leaving the sender to its delivery, s.
    loss_prob:
        Probability that a byte is lost.
    ber:
        Probability that each data bit is flipped.
    outages:
        ``[start_s, end_s]`` intervals of simulated time (since the ground's first map) without any byte.
    seed:
        Seed of the impairments (each UAV's link draws from its own stream).
    """

    baud: int = 115_200
    latency_s: float = 0.0
    loss_prob: float = 0.0
    ber: float = 0.0
    outages: list[list[float]] = field(default_factory=list)
    seed: int = 0

    def __post_init__(self) -> None:
        if not (isinstance(self.baud, int) and 300 <= self.baud <= 100_000_000):
            raise SettingError("baud", f"expected 300..1e8 bit/s, got {self.baud}")
        if not (math.isfinite(self.latency_s) and 0.0 <= self.latency_s < 60.0):
            raise SettingError("latency_s", f"expected [0, 60) s, got {self.latency_s}")
        for name in ("loss_prob", "ber"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise SettingError(name, f"expected a probability in [0, 1], got {v}")
        for i, iv in enumerate(self.outages):
            if len(iv) != 2 or not all(math.isfinite(float(x)) for x in iv) or not 0.0 <= float(iv[0]) <= float(iv[1]):
                raise SettingError(f"outages[{i}]", f"expected [start_s, end_s] with 0 <= start <= end, got {iv}")


@dataclass(frozen=True)
class Scenario:
    """A whole scenario file."""

    name: str
    duration_s: float
    vehicles: list[VehicleConfig]
    formation: FormationConfig = field(default_factory=FormationConfig)
    description: str = ""
    dimension: int = 2
    limits: VehicleLimits = field(default_factory=VehicleLimits)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    obstacles: list[ObstacleConfig] = field(default_factory=list)
    space_matrix_m: list[Any] = field(default_factory=list)
    danger: DangerConfig = field(default_factory=DangerConfig)
    criteria: CriteriaConfig = field(default_factory=CriteriaConfig)
    link: LinkConfig = field(default_factory=LinkConfig)
    safety: SafetySettings = field(default_factory=SafetySettings)
    source: str = field(default="<memory>", compare=False)

    def __post_init__(self) -> None:
        require_positive(self, "duration_s")
        _check_text("name", self.name, carry.MAX_NAME_CHARS, one_line=True)
        if not self.name.strip():
            raise SettingError("name", "expected a non-empty name")
        _check_text("description", self.description, carry.MAX_DESCRIPTION_CHARS, one_line=False)
        if self.dimension not in (2, 3):
            raise SettingError("dimension", f"expected 2 or 3, got {self.dimension}")

    @property
    def in_formation(self) -> bool:
        """False for ``formation.shape: none`` (every UAV flies its own course)."""
        return self.formation.shape != "none"

    @property
    def n_vehicles(self) -> int:
        return len(self.vehicles)

    @property
    def steps(self) -> int:
        """Number of control periods in the flight."""
        return int(round(self.duration_s / self.controller.dt_s))

    def formation_model(self) -> Formation:
        """The :class:`onboard.model.formation.Formation` this scenario commands."""
        f = self.formation
        off = shape_offsets(
            f.shape, self.n_vehicles, f.spacing_m,
            wedge_half_angle_deg=f.wedge_half_angle_deg, offsets_m=f.offsets_m,
        )
        return Formation(offsets_m=off, course_rad=math.radians(f.course_deg), speed_m_s=f.speed_m_s, dim=self.dimension)

    def obstacle_polygons(self) -> list[ConvexPolygon]:
        """Every obstacle as a convex polygon (unbuffered), in file order."""
        return [_obstacle_polygon(o, self.source, i) for i, o in enumerate(self.obstacles)]

    def cuboids(self) -> list[Cuboid]:
        """3-D obstacles: the space configuration matrix, one row per cuboid
        ``[x_min, x_max, y_min, y_max, z_min, z_max]`` (metres, ENU)."""
        try:
            return parse_space_matrix(self.space_matrix_m, self.source)
        except ConfigError as exc:
            raise ConfigError(self.source, exc.key.replace("obstacles", "space_matrix_m", 1), exc.message) from None

    def altitude_limits(self) -> AltitudeLimits:
        """The ground-side limits the 3-D planner keeps (the MPC's altitude band)."""
        return AltitudeLimits(ground_z_m=self.limits.altitude_min_m, ceiling_z_m=self.limits.altitude_max_m)

    def initial_states(self) -> np.ndarray:
        """``(N, 2 dim)`` initial ``[p, v]`` of every UAV."""
        return np.array([list(v.position_m) + list(v.velocity_m_s) for v in self.vehicles], dtype=float)


def _obstacle_polygon(o: ObstacleConfig, source: str, i: int) -> ConvexPolygon:
    try:
        if o.rectangle_m is not None:
            r = o.rectangle_m
            return ConvexPolygon.from_rectangle(r[:2], r[2:])
        # ObstacleConfig.__post_init__: exactly one of rectangle_m, polygon_m is given
        vertices = cast("list[list[float]]", o.polygon_m)
        if o.hull:
            return convex_hull(vertices)
        return ConvexPolygon(vertices)
    except GeometryError as exc:
        key = "rectangle_m" if o.rectangle_m is not None else "polygon_m"
        hint = "" if o.hull or o.rectangle_m is not None else " (set hull: true to use its convex hull)"
        raise ConfigError(source, f"obstacles[{i}].{key}", f"{exc}{hint}") from None


def _check_semantics(s: Scenario, source: str) -> None:
    n, dim = s.n_vehicles, s.dimension
    if n < 2:
        raise ConfigError(source, "vehicles", f"a formation needs at least 2 vehicles, got {n}")
    if not carry.gains_fit(n, dim):
        raise ConfigError(source, "vehicles", f"{n} vehicles: their safe-mode gains do not fit UAVF_GAINS "
                                              f"(at most {carry.max_vehicles(dim)} UAVs in {dim}-D)")
    ids = [v.id for v in s.vehicles]
    for i, v in enumerate(s.vehicles):
        for key in ("position_m", "velocity_m_s"):
            if len(getattr(v, key)) != dim:
                raise ConfigError(
                    source, f"vehicles[{i}].{key}", f"expected {dim} numbers (ENU, dimension {dim}), got {len(getattr(v, key))}"
                )
        if ids.count(v.id) > 1:
            raise ConfigError(source, f"vehicles[{i}].id", f"duplicate vehicle id {v.id}")
        speed = math.hypot(*v.velocity_m_s)
        lim = s.limits
        if not lim.speed_min_m_s <= speed <= lim.speed_max_m_s:
            raise ConfigError(
                source, f"vehicles[{i}].velocity_m_s",
                f"initial speed {speed:.2f} m/s outside the limits [{lim.speed_min_m_s}, {lim.speed_max_m_s}] m/s",
            )
    _check_carried_extent(s, source)
    pos = np.array([v.position_m for v in s.vehicles], dtype=float)
    for i in range(n):
        for j in range(i):
            if np.linalg.norm(pos[i] - pos[j]) < 1e-3:
                raise ConfigError(source, f"vehicles[{i}].position_m", f"coincides with vehicles[{j}].position_m")
    f = s.formation
    if f.shape == "square" and n != 4:
        raise ConfigError(source, "formation.shape", f"square needs exactly 4 vehicles, the file has {n}")
    if f.shape == "custom":
        if f.offsets_m is None or len(f.offsets_m) != n:
            raise ConfigError(source, "formation.offsets_m", f"custom shape needs one offset per vehicle ({n})")
        for i, o in enumerate(f.offsets_m):
            if len(o) not in (2, dim):
                raise ConfigError(source, f"formation.offsets_m[{i}]", f"expected [forward_m, right_m], got {o}")
        off = np.array([o[:2] for o in f.offsets_m])
        for i in range(n):
            for j in range(i):
                if np.linalg.norm(off[i] - off[j]) < 1e-3:
                    raise ConfigError(source, f"formation.offsets_m[{i}]", f"coincides with offsets_m[{j}]")
    elif f.offsets_m is not None:
        raise ConfigError(source, "formation.offsets_m", "only allowed with shape: custom")
    _check_formation_extent(s, source)
    _check_slots_separated(s, source)
    if f.shape != "none" and not s.limits.speed_min_m_s <= f.speed_m_s <= s.limits.speed_max_m_s:
        raise ConfigError(source, "formation.speed_m_s", f"{f.speed_m_s} m/s outside the speed limits")
    oids = [ob.id for ob in s.obstacles]
    for i, ob in enumerate(s.obstacles):
        if oids.count(ob.id) > 1:
            raise ConfigError(source, f"obstacles[{i}].id", f"duplicate obstacle id {ob.id!r}")
    _check_obstacles_carried(s, source)
    polys = s.obstacle_polygons()
    for k, poly in enumerate(polys):
        for i, v in enumerate(s.vehicles):
            if point_in_interior(v.position_m, poly):
                raise ConfigError(source, f"vehicles[{i}].position_m",
                                  f"inside obstacles[{k}] ({s.obstacles[k].id!r}): a UAV cannot start inside an obstacle")
    if dim == 3:
        if s.obstacles:
            raise ConfigError(
                source,
                "obstacles",
                "3-D scenarios give their cuboids in space_matrix_m"
                " (one row [x_min, x_max, y_min, y_max, z_min, z_max] per obstacle)",
            )
        cubs = s.cuboids()
        for k, c in enumerate(cubs):
            far = float(np.max(np.abs(c.vertices_m)))
            if not far <= carry.MAX_EXTENT_M:
                raise ConfigError(source, f"space_matrix_m[{k}]",
                                  f"a corner {far:.3g} m from the origin; obstacles must lie within "
                                  f"{carry.MAX_EXTENT_M:.3g} m (the extent a flight may cover)")
        lim = s.limits
        for i, v in enumerate(s.vehicles):
            z = v.position_m[2]
            if z < lim.altitude_min_m or (lim.altitude_max_m is not None and z > lim.altitude_max_m):
                raise ConfigError(
                    source,
                    f"vehicles[{i}].position_m",
                    f"altitude {z} m outside [{lim.altitude_min_m}, {lim.altitude_max_m}]"
                    " (limits.altitude_min_m / altitude_max_m)",
                )
            from onboard.geometry.cuboids import point_in_interior_3d

            for k, c in enumerate(cubs):
                if point_in_interior_3d(v.position_m, c):
                    raise ConfigError(source, f"vehicles[{i}].position_m", f"inside the cuboid space_matrix_m[{k}]")
    elif s.space_matrix_m:
        raise ConfigError(source, "space_matrix_m", "only for dimension: 3 (2-D obstacles go in obstacles)")


def _check_carried_extent(s: Scenario, source: str) -> None:
    """Flight length, speeds and positions within what the simulator, the report and MAVLink carry
    (:mod:`onboard.mission.carry`)."""
    periods = s.duration_s / s.controller.dt_s
    if periods < 0.5:
        raise ConfigError(source, "duration_s", "shorter than one control period")
    if periods > carry.MAX_STEPS or periods * s.n_vehicles > carry.MAX_SAMPLES:
        raise ConfigError(
            source, "duration_s",
            f"{s.duration_s:g} s at controller.dt_s = {s.controller.dt_s:g} s is {periods:.3g} control periods "
            f"x {s.n_vehicles} UAVs; at most {carry.MAX_STEPS:,} control periods and {carry.MAX_SAMPLES:,} "
            "samples (periods x UAVs) per flight",
        )
    lim = s.limits
    if lim.speed_max_m_s > carry.MAX_SPEED_M_S:
        raise ConfigError(source, "limits.speed_max_m_s",
                          f"{lim.speed_max_m_s:g} m/s; at most {carry.MAX_SPEED_M_S} m/s "
                          "(GLOBAL_POSITION_INT carries velocities as int16 cm/s)")
    reach_m = lim.speed_max_m_s * s.duration_s
    for i, v in enumerate(s.vehicles):
        r = math.hypot(*v.position_m)
        if r + reach_m > carry.MAX_EXTENT_M:
            raise ConfigError(
                source, f"vehicles[{i}].position_m",
                f"{r:.3g} m from the origin, plus up to {reach_m:.3g} m of flight (speed_max_m_s x duration_s): "
                f"a flight must stay within {carry.MAX_EXTENT_M:.3g} m of the origin "
                "(GLOBAL_POSITION_INT altitude, map codec)",
            )


def _check_formation_extent(s: Scenario, source: str) -> None:
    """The formation's offsets must be finite and span no more than a flight may (the gains are float32)."""
    f = s.formation
    if f.shape == "none":
        return
    key = "formation.offsets_m" if f.shape == "custom" else "formation.spacing_m"
    with np.errstate(all="ignore"):
        off = np.asarray(shape_offsets(f.shape, s.n_vehicles, f.spacing_m, wedge_half_angle_deg=f.wedge_half_angle_deg,
                                       offsets_m=f.offsets_m), dtype=float)
        span = float(np.max(np.abs(off))) if off.size else 0.0
    if not math.isfinite(span) or span > carry.MAX_EXTENT_M:
        raise ConfigError(source, key, f"the formation spans {span:.3g} m; at most {carry.MAX_EXTENT_M:.3g} m "
                                       "(the extent a flight may cover)")


def _check_slots_separated(s: Scenario, source: str) -> None:
    """The formation itself must keep the safety filter's separation (slots closer would be fought over forever)."""
    f, st = s.formation, s.safety
    if f.shape == "none" or not st.enabled:
        return
    off = np.asarray(shape_offsets(f.shape, s.n_vehicles, f.spacing_m, wedge_half_angle_deg=f.wedge_half_angle_deg,
                                   offsets_m=f.offsets_m), dtype=float)
    d = np.linalg.norm(off[:, None, :] - off[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    closest = float(d.min())
    need = st.separation_min_m + st.margin_m
    if closest < need:
        key = "formation.offsets_m" if f.shape == "custom" else "formation.spacing_m"
        raise ConfigError(source, key, f"two formation slots are {closest:.3g} m apart, below safety.separation_min_m "
                                       f"+ safety.margin_m = {need:.3g} m: widen the formation or lower the separation")


def _check_obstacles_carried(s: Scenario, source: str) -> None:
    """Obstacles the map codec can carry: corners with every lane's buffer inside ``|x| <= MAX_COORD_M``,
    and (a conservative count) the polygons and planning-graph vertices of the whole map."""
    d = s.danger
    lanes = s.n_vehicles
    margin_m = MITRE_LIMIT * (d.buffer_m + d.path_margin_m + d.corridor_half_width_m + (lanes - 1) * d.lane_spacing_m)
    vertices = 0
    for i, ob in enumerate(s.obstacles):
        key = "rectangle_m" if ob.rectangle_m is not None else "polygon_m"
        coords = ob.rectangle_m if ob.rectangle_m is not None else [c for xy in (ob.polygon_m or []) for c in xy]
        far = max(abs(c) for c in coords)
        if far + margin_m > carry.MAX_COORD_M:
            raise ConfigError(source, f"obstacles[{i}].{key}",
                              f"a corner {far:.3g} m from the origin, plus {margin_m:.3g} m of buffers and lanes: "
                              f"the map codec carries coordinates within {carry.MAX_COORD_M:g} m")
        vertices += lanes * (4 if ob.rectangle_m is not None else 2 * len(ob.polygon_m or []))
    if len(s.obstacles) > carry.MAX_POLYGONS or vertices > carry.MAX_MAP_VERTICES:
        raise ConfigError(source, "obstacles",
                          f"{len(s.obstacles)} obstacles (up to {vertices} planning-graph vertices for {lanes} lanes); "
                          f"the map codec carries at most {carry.MAX_POLYGONS} polygons and {carry.MAX_MAP_VERTICES} vertices")


def parse_scenario(data: Any, source: str) -> Scenario:
    """Validate an already-parsed YAML document."""
    if isinstance(data, dict) and "source" in data:
        raise ConfigError(source, "source", "unknown key")
    scenario = build(Scenario, data, source)
    object.__setattr__(scenario, "source", source)
    _check_semantics(scenario, source)
    return scenario


def read_scenario_document(path: str | Path) -> Any:
    """Read and parse a scenario file's YAML, refusing what is not readable UTF-8 YAML with a ConfigError."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ConfigError(str(p), "", f"{size} bytes; a scenario file is at most {MAX_FILE_BYTES} bytes")
        raw = p.read_bytes()
    except FileNotFoundError:
        raise ConfigError(str(p), "", "no such file") from None
    except IsADirectoryError:
        raise ConfigError(str(p), "", "is a directory, not a scenario file") from None
    except OSError as exc:
        raise ConfigError(str(p), "", f"cannot read: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(str(p), "", f"not UTF-8 text (invalid byte 0x{raw[exc.start]:02x} at offset {exc.start}); "
                                      "save the file as UTF-8") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "?"
        problem = str(getattr(exc, "problem", None) or exc).replace("\n", " ")[:200]
        raise ConfigError(str(p), "", f"not valid YAML ({where}): {problem}") from None
    except RecursionError:
        raise ConfigError(str(p), "", "not valid YAML: nested too deeply") from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file."""
    return parse_scenario(read_scenario_document(path), str(Path(path)))
