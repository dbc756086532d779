"""Physics layer of the built-in vehicle: the flight modes' built-in guidance over the dynamics models.

:class:`CopterPhysics` and :class:`PlanePhysics` turn the :class:`FlightState`
(mode, targets) into commands for :class:`~sitl_scenarios.builtin_vehicle.dynamics.Multicopter`
/ :class:`~sitl_scenarios.builtin_vehicle.dynamics.FixedWing` and integrate one step.
They are the same for every personality; autopilot-specific failsafes
(PX4 offboard loss, ArduCopter GUID_TIMEOUT) are the personality's.
Mode changes the guidance makes itself (takeoff done -> hold, RTL -> land) go
through :attr:`Physics.enter_mode`, which the personality sets.

RTL (:class:`~sitl_scenarios.builtin_vehicle.state.RtlPlan`, from the personality's parameters):
a multicopter climbs where it is to the return altitude, flies home (the local origin, below
its start position) at it, descends to the final altitude, waits there, then LANDs; a fixed
wing flies home at the return altitude and circles home at the final altitude.  LAND
(:class:`~sitl_scenarios.builtin_vehicle.state.LandPlan`): a multicopter descends where it
is, fast above the low altitude, slowly below, and disarms on touchdown.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

from sitl_scenarios.builtin_vehicle.config import VehicleConfig
from sitl_scenarios.builtin_vehicle.dynamics import G_M_S2, FixedWing, Multicopter
from sitl_scenarios.builtin_vehicle.state import FlightState, RtlPlan, Setpoint

__all__ = ["Physics", "CopterPhysics", "PlanePhysics", "physics_for", "ARDUPLANE_FULL_RUDDER_RAD", "RUDDER_YAW_RATE_RAD_S"]

#: ArduPlane GUIDED: a SET_ATTITUDE_TARGET yaw is a rudder command in centidegrees, full
#: rudder at 4500 (Plane::calc_nav_yaw_coordinated); yaw rate of full rudder in the model.
ARDUPLANE_FULL_RUDDER_RAD = math.radians(45.0)
RUDDER_YAW_RATE_RAD_S = math.radians(20.0)

log = logging.getLogger(__name__)

#: A multicopter in LAND disarms once it has been on the ground this long (PX4 COM_DISARM_LAND default 2 s), s.
LAND_DISARM_S = 2.0


class Physics:
    """One airframe's guidance and dynamics (see the module docstring)."""

    def __init__(self, cfg: VehicleConfig, state: FlightState) -> None:
        self.cfg = cfg
        self.state = state
        self.enter_mode: Callable[[str], None] = self._set_mode

    def _set_mode(self, mode: str) -> None:
        self.state.mode = mode

    def pos_vel(self) -> tuple[list[float], list[float], float]:
        """Position (NED, m; a copy), velocity (NED, m/s) and yaw (rad) in the vehicle's local frame."""
        raise NotImplementedError

    @property
    def on_ground(self) -> bool:
        """True when on the ground."""
        raise NotImplementedError

    @property
    def roll_rad(self) -> float:
        """Roll angle reported in ATTITUDE, rad."""
        return 0.0

    def step(self, dt_s: float, now_s: float) -> None:
        """Advance ``dt_s`` seconds of vehicle time at vehicle time ``now_s``."""
        raise NotImplementedError


class CopterPhysics(Physics):
    """Multicopter: position/velocity/acceleration targets through the built-in controller."""

    def __init__(self, cfg: VehicleConfig, state: FlightState) -> None:
        super().__init__(cfg, state)
        #: vehicle time since when it sits armed on the ground in LAND (the land detector's clock), s
        self._grounded_since_s: float | None = None
        _, _, sz = cfg.start_enu_m
        vx, vy, vz = cfg.start_vel_enu_m_s
        self.model = Multicopter(limits=cfg.multicopter, pos_ned_m=[0.0, 0.0, -sz], vel_ned_m_s=[vy, vx, -vz])
        #: setpoints as they arrived, (vehicle time, setpoint), while ``limits.delay_s`` > 0
        self._arrived: list[tuple[float, Setpoint]] = []
        self._now_s = 0.0

    def _delayed(self, sp: Setpoint) -> Setpoint:
        """The setpoint in effect ``limits.delay_s`` after arrival (the newest that old, else the oldest known)."""
        delay = self.model.limits.delay_s
        if delay <= 0.0:
            self._arrived.clear()
            return sp
        arrived = self._arrived
        if not arrived or arrived[-1][1] is not sp:
            arrived.append((self._now_s, sp))
        cut = self._now_s - delay
        while len(arrived) > 1 and arrived[1][0] <= cut:
            arrived.pop(0)
        return arrived[0][1]

    def pos_vel(self) -> tuple[list[float], list[float], float]:
        c = self.model
        return list(c.pos_ned_m), list(c.vel_ned_m_s), c.yaw_rad

    @property
    def on_ground(self) -> bool:
        return self.model.on_ground

    def _attitude_accel(self) -> list[float]:
        a = self.state.att
        assert a is not None
        fwd = -G_M_S2 * math.tan(a.pitch_rad)
        right = G_M_S2 * math.tan(a.roll_rad)
        cy, sy = math.cos(a.yaw_rad), math.sin(a.yaw_rad)
        return [fwd * cy - right * sy, fwd * sy + right * cy, -(a.thrust - 0.5) * 2.0 * G_M_S2]

    def _guided_accel(self) -> list[float]:
        st, c = self.state, self.model
        sp = st.setpoint
        if sp is None:
            return c.accel_for(st.hold_point, None, None)
        if st.att is not None and st.att.t_rx_s > sp.t_rx_s:
            return self._attitude_accel()
        sp = self._delayed(sp)
        return c.accel_for(sp.pos, sp.vel, sp.acc, self._now_s - c.limits.delay_s - sp.t_rx_s)

    def step(self, dt_s: float, now_s: float) -> None:
        st, c = self.state, self.model
        self._now_s = now_s
        accel = [0.0, 0.0, 0.0]
        if st.armed:
            mode = st.mode
            if mode == "guided":
                accel = self._guided_accel()
                if st.takeoff_alt_m is not None and -c.pos_ned_m[2] >= st.takeoff_alt_m - 0.2:
                    st.takeoff_alt_m = None
            elif mode == "takeoff":
                tgt = [st.hold_point[0], st.hold_point[1], -(st.takeoff_alt_m or self.cfg.takeoff_alt_m)]
                accel = c.accel_for(tgt, None, None)
                if abs(c.pos_ned_m[2] - tgt[2]) < 0.2:
                    st.takeoff_alt_m = None
                    self.enter_mode("hold")
            elif mode in ("hold", "position", "brake"):
                accel = c.accel_for(st.hold_point, None, None)
            elif mode == "land":
                lp = st.land
                v_dn = lp.speed_high_m_s if -c.pos_ned_m[2] > lp.alt_low_m else lp.speed_m_s
                v_dn = min(v_dn, c.limits.max_speed_down_m_s)
                accel = c.accel_for([st.hold_point[0], st.hold_point[1], c.pos_ned_m[2]], [0.0, 0.0, v_dn], None)
                accel[2] = c.limits.kv_1_s * (v_dn - c.vel_ned_m_s[2])
            elif mode == "rtl":
                target = self._rtl_target(now_s)
                if st.rtl is not None and st.rtl.phase == "return":
                    accel = c.accel_for([c.pos_ned_m[0], c.pos_ned_m[1], target[2]], self._return_velocity(target), None)
                else:
                    accel = c.accel_for(target, None, None)
            else:  # manual, no pilot: level, damp velocity
                accel = c.accel_for(None, [0.0, 0.0, 0.0], None)
            if st.mode == "land" and c.on_ground:
                # the land detector: disarm once on the ground for LAND_DISARM_S (PX4's COM_DISARM_LAND); a vehicle
                # armed again on the ground in LAND gets that long for its take-off command (it disarmed at once,
                # so a take-off right after the re-arm was DENIED)
                if self._grounded_since_s is None:
                    self._grounded_since_s = now_s
                elif now_s - self._grounded_since_s >= LAND_DISARM_S:
                    st.armed = False
                    self._grounded_since_s = None
                    log.info("landed, disarmed")
            else:
                self._grounded_since_s = None
            if c.on_ground and st.mode == "manual" and accel[2] > 0:
                accel[2] = 0.0
        c.step(accel, dt_s, st.armed)


    def _return_velocity(self, target: list[float]) -> list[float]:
        """Horizontal velocity toward ``target`` that can still stop there (the autopilots' square-root
        position controller, at 80 % of the acceleration limit), at most the speed limit; NED m/s."""
        c = self.model
        lim = c.limits
        dn, de = target[0] - c.pos_ned_m[0], target[1] - c.pos_ned_m[1]
        dist = math.hypot(dn, de)
        if dist < 1e-9:
            return [0.0, 0.0, 0.0]
        accel = 0.8 * lim.max_accel_m_s2
        linear_m = accel / (lim.kp_1_s * lim.kp_1_s)
        speed = lim.kp_1_s * dist if dist <= linear_m else math.sqrt(2.0 * accel * (dist - 0.5 * linear_m))
        speed = min(speed, lim.max_speed_xy_m_s)
        return [speed * dn / dist, speed * de / dist, 0.0]

    def _rtl_target(self, now_s: float) -> list[float]:
        """RTL's position target (local NED, home at the origin): climb, return, descend, loiter, then LAND."""
        st, c = self.state, self.model
        plan = st.rtl
        if plan is None:
            plan = st.rtl = RtlPlan(max(-c.pos_ned_m[2], 10.0), 0.0)
        alt = -c.pos_ned_m[2]
        dist = math.hypot(c.pos_ned_m[0], c.pos_ned_m[1])
        speed = math.hypot(c.vel_ned_m_s[0], c.vel_ned_m_s[1])
        if plan.phase == "climb":  # straight up where RTL began (hold_point) to the return altitude
            if alt >= plan.return_alt_m - 0.5:
                plan.phase, plan.t_phase_s = "return", now_s
            else:
                return [st.hold_point[0], st.hold_point[1], -plan.return_alt_m]
        if plan.phase == "return":
            if dist < 1.0 and speed < 1.0:
                plan.phase, plan.t_phase_s = "descend", now_s
            else:
                return [0.0, 0.0, -plan.return_alt_m]
        if plan.phase == "descend":
            if alt <= plan.final_alt_m + 0.5:
                plan.phase, plan.t_phase_s = "loiter", now_s
            else:
                return [0.0, 0.0, -plan.final_alt_m]
        if plan.loiter_s >= 0.0 and now_s - plan.t_phase_s >= plan.loiter_s:
            log.info("RTL: above home, landing")
            self.enter_mode("land")
            st.hold_point = [0.0, 0.0, 0.0]
        return [0.0, 0.0, -plan.final_alt_m]


class PlanePhysics(Physics):
    """Fixed wing: takeoff climb, followed attitude targets, loiter / heading hold / land guidance."""

    def __init__(self, cfg: VehicleConfig, state: FlightState) -> None:
        super().__init__(cfg, state)
        _, _, sz = cfg.start_enu_m
        vx, vy, _ = cfg.start_vel_enu_m_s
        speed = math.hypot(vx, vy)
        self.model = FixedWing(
            limits=cfg.fixedwing,
            pos_ned_m=[0.0, 0.0, -sz],
            airspeed_m_s=speed if sz > 0 else 0.0,
            heading_rad=math.atan2(vx, vy) if speed > 0 else 0.0,
        )
        if sz > 0 and speed < cfg.fixedwing.min_speed_m_s:
            self.model.airspeed_m_s = cfg.fixedwing.cruise_speed_m_s

    def pos_vel(self) -> tuple[list[float], list[float], float]:
        pl = self.model
        return list(pl.pos_ned_m), pl.vel_ned_m_s, pl.yaw_rad

    @property
    def on_ground(self) -> bool:
        return self.model.on_ground

    @property
    def roll_rad(self) -> float:
        return self.model.bank_rad

    def step(self, dt_s: float, now_s: float) -> None:
        st, pl = self.state, self.model
        lim = pl.limits
        if not st.armed:
            pl.step(0.0, 0.0, 0.0, dt_s, False)
            return
        alt = -pl.pos_ned_m[2]
        att = st.att
        if att is not None and now_s - att.t_rx_s > self.cfg.guided_timeout_s:
            st.att = att = None  # attitude target timed out: loiter
        if st.mode == "takeoff" or (st.mode == "guided" and pl.on_ground):
            target_alt = st.takeoff_alt_m or 30.0
            climb = lim.max_climb_m_s if pl.airspeed_m_s >= lim.min_speed_m_s else 0.0
            pl.step(0.0, climb, 1.0, dt_s, True)
            if alt >= target_alt - 1.0:
                st.takeoff_alt_m = None
                self.enter_mode("hold")
            return
        if st.mode == "guided" and att is not None:
            climb = pl.airspeed_m_s * math.sin(att.pitch_rad)
            rudder_rate = 0.0 if att.rudder is None else att.rudder * RUDDER_YAW_RATE_RAD_S
            thrust = att.thrust if att.thrust_forced else self._speed_thrust(dt_s)
            pl.step(att.roll_rad, climb, thrust, dt_s, True, yaw_rate_extra_rad_s=rudder_rate)
            return
        # loiter / heading hold / land: built-in guidance
        if st.mode == "rtl":  # home at the return altitude, then circle home at the final one
            st.fw_loiter_center = [0.0, 0.0]
            plan = st.rtl if st.rtl is not None else RtlPlan(max(alt, 30.0), max(alt, 30.0))
            near = math.hypot(pl.pos_ned_m[0], pl.pos_ned_m[1]) < 2.0 * lim.loiter_radius_m
            st.fw_alt_target_m = plan.final_alt_m if near else plan.return_alt_m
        if st.mode == "land":
            st.fw_alt_target_m = 0.0
        climb = max(-lim.max_climb_m_s, min(lim.max_climb_m_s, 0.5 * (st.fw_alt_target_m - alt)))
        if st.mode == "guided" and st.fw_heading_target_rad is not None:
            err = math.remainder(st.fw_heading_target_rad - pl.heading_rad, 2 * math.pi)
            bank = math.atan(pl.airspeed_m_s * 0.8 * err / G_M_S2)
        else:
            bank = self._loiter_bank()
        pl.step(bank, climb, self._speed_thrust(dt_s), dt_s, True)
        if st.mode == "land" and alt < 0.1:
            st.armed = False
            pl.airspeed_m_s = 0.0

    def _speed_thrust(self, dt_s: float) -> float:
        """The autopilot's own speed loop (ArduPlane TECS throttle): toward the airspeed demand, which slews
        to the GUIDED_CHANGE_SPEED target at its rate."""
        st, pl, lim = self.state, self.model, self.model.limits
        demand = st.fw_speed_demand_m_s
        if demand is None or not math.isfinite(st.fw_speed_slew_m_s2):
            demand = st.fw_speed_target_m_s
        else:
            step = st.fw_speed_slew_m_s2 * dt_s
            demand += max(-step, min(step, st.fw_speed_target_m_s - demand))
        st.fw_speed_demand_m_s = demand
        thrust = lim.thrust_trim + (demand - pl.airspeed_m_s) * 0.5 * (1.0 - lim.thrust_trim) / lim.thrust_accel_m_s2 * 2.0
        return max(0.05, min(1.0, thrust))

    def _loiter_bank(self) -> float:
        pl = self.model
        r_m = pl.limits.loiter_radius_m
        dn = pl.pos_ned_m[0] - self.state.fw_loiter_center[0]
        de = pl.pos_ned_m[1] - self.state.fw_loiter_center[1]
        d = math.hypot(dn, de)
        bearing = math.atan2(de, dn)
        course = bearing + math.pi / 2 + math.atan((d - r_m) / (0.5 * r_m))  # clockwise circle
        err = math.remainder(course - pl.heading_rad, 2 * math.pi)
        v = max(pl.airspeed_m_s, 1.0)
        ff = v * v / r_m if d < 2 * r_m else 0.0
        return math.atan((ff + v * 1.0 * err) / G_M_S2)


def physics_for(cfg: VehicleConfig, state: FlightState) -> Physics:
    """The physics of ``cfg.airframe``."""
    return PlanePhysics(cfg, state) if cfg.airframe == "fixedwing" else CopterPhysics(cfg, state)
