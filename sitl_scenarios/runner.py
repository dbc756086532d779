"""``uavf run``: fly a scenario in real time, every part a separate OS process.

Processes (each in its own session, each with its own log file)::

    uavf vehicle  x N   built-in MAVLink vehicles (or external SITL via --autopilot)
    uavf link           the simulated 115.2 kb/s serial links (ptys)
    uavf gcs            ground station: map, gains, neighbour relay, mission start
    onboard       x N   uavf onboard --config onboard<ID>.yaml (bring-up settings in the file)
                        (MAVLink adapter: connect, arm, take off, stream)

The runner watches them all; a part that exits early, SIGINT/SIGTERM to the
runner or a wall-clock overrun stops everything (onboard first, then the
ground station and links, then the vehicles; SIGTERM, then SIGKILL), and no
child survives.  Afterwards it turns the vehicles' telemetry, as each onboard
process recorded it in the scenario frame, into the same report as
``uavf sim`` (:func:`sitl_scenarios.metrics.compute_metrics`,
:func:`~sitl_scenarios.metrics.evaluate_criteria`,
:func:`~sitl_scenarios.report.write_report`) and adds the tlogs and logs.

The scenario file may carry a ``runner:`` section (see :class:`RunnerSection`);
it is removed before the file goes to the processes, whose schema does not know it.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from onboard.autopilot.bringup_params import ACCEL_HEADROOM
from onboard.autopilot.frames import GeoOrigin
from onboard.errors import ConfigError, UavfError
from onboard.mission.schema import Scenario, parse_scenario
from onboard.program.records import load_uav_metrics
from sitl_scenarios.fasttime.fixedwing import ALTITUDE_M as FIXEDWING_ALTITUDE_M
from sitl_scenarios.fasttime.fixedwing import max_airspeed_m_s, stall_speed_m_s
from sitl_scenarios.fasttime.simulator import SimResult
from sitl_scenarios.process_run import ProcessRun
from sitl_scenarios.sitl_launch import SitlFleet, SitlSettings, profile_for_sitl

__all__ = ["popups_seen", "RunnerSection", "RunOptions", "RunFailedError", "RunInterruptedError", "ScenarioRun", "run_scenario",
           "load_run_scenario", "profile_for", "result_from_trajectories", "mpc_metrics_from_onboard", "safety_from_onboard",
           "InstanceHome", "instance_homes", "homes_text"]

_log = logging.getLogger(__name__)

PERSONALITIES = ("px4", "ardupilot")
AIRFRAMES = ("multicopter", "fixedwing")
#: The start announced this long ahead for ground starts, s (>= uavf onboard's ENGAGE_LEAD_S, the mode switch's lead).
ENGAGE_START_DELAY_S = 2.0
#: (personality, airframe) -> adapter profile.
PROFILE_FOR = {
    ("px4", "multicopter"): "px4-copter",
    ("px4", "fixedwing"): "px4-plane",
    ("ardupilot", "multicopter"): "ardupilot-copter",
    ("ardupilot", "fixedwing"): "ardupilot-plane",
}
PROFILES = ("px4-copter", "px4-plane", "ardupilot-copter", "ardupilot-plane", "ardupilot-plane-airspeed", "mavsdk-px4")


class RunFailedError(UavfError):
    """A part of the run failed (unreachable autopilot, refused arm/mode, wrong vehicle, a crashed process)."""

    exit_status = 1


class RunInterruptedError(UavfError):
    """SIGINT/SIGTERM to the runner; everything was stopped."""

    exit_status = 130


@dataclass(frozen=True)
class RunnerSection:
    """The scenario file's optional ``runner:`` section (only ``uavf run`` reads it).

    Attributes
    ----------
    personality:
        Built-in vehicle personality: ``px4`` or ``ardupilot``.
    airframe:
        ``multicopter`` or ``fixedwing`` (the paper's UAVs are airplanes: the default).
    start:
        ``airborne`` (built-in vehicles start flying at ``altitude_m`` with the scenario's
        initial velocity) or ``ground`` (on the ground, disarmed: the onboard bring-up arms
        and takes off to ``altitude_m``).  Default: fixed-wing ``airborne``, multicopter ``ground``.
    altitude_m:
        Flight altitude above the origin (the altitude 2-D scenarios hold), m.
        Default: fixed-wing 100, multicopter 10.
    record_from_s:
        The report starts this long after the mission start, s (copters start from a hover,
        below the scenario's speed_min_m_s, which the schema requires to be > 0).
    autopilots:
        External autopilot addresses, one per UAV in ``vehicles`` order (``--autopilot`` overrides).
    profile:
        Adapter profile for external autopilots (default: from personality and airframe).
    prearm_delay_s:
        Built-in vehicles refuse arming for this long after their clock starts, s.
    arm_timeout_s:
        Onboard bring-up keeps retrying arming this long, s (real ArduPilot SITL needs ~40 s).
    """

    personality: str = "px4"
    airframe: str = "fixedwing"
    start: str | None = None
    altitude_m: float | None = None
    record_from_s: float = 0.0
    autopilots: list[str] = field(default_factory=list)
    profile: str | None = None
    prearm_delay_s: float = 2.0
    arm_timeout_s: float = 60.0

    def __post_init__(self) -> None:
        if self.personality not in PERSONALITIES:
            raise ConfigError("runner", "personality", f"expected one of {PERSONALITIES}, got {self.personality!r}")
        if self.airframe not in AIRFRAMES:
            raise ConfigError("runner", "airframe", f"expected one of {AIRFRAMES}, got {self.airframe!r}")
        if self.start not in (None, "airborne", "ground"):
            raise ConfigError("runner", "start", f"expected 'airborne' or 'ground', got {self.start!r}")
        if self.profile is not None and self.profile not in PROFILES:
            raise ConfigError("runner", "profile", f"expected one of {PROFILES}, got {self.profile!r}")
        if self.altitude_m is not None and not (math.isfinite(self.altitude_m) and 1.0 <= self.altitude_m <= 1000.0):
            raise ConfigError("runner", "altitude_m", f"expected 1..1000 m, got {self.altitude_m}")
        for name in ("record_from_s", "prearm_delay_s"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ConfigError("runner", name, f"expected a finite value >= 0, got {getattr(self, name)}")
        if not (math.isfinite(self.arm_timeout_s) and self.arm_timeout_s > 0):
            raise ConfigError("runner", "arm_timeout_s", f"expected > 0 s, got {self.arm_timeout_s}")


@dataclass(frozen=True)
class RunOptions:
    """Command-line options of ``uavf run`` (None: the scenario's ``runner:`` value or its default).

    Attributes
    ----------
    scenario: scenario YAML.
    out: report directory.
    duration_s: flight time after the mission start, s (default: the scenario's ``duration_s``).
    personality, airframe: built-in vehicle personality / airframe.
    autopilots: external autopilot addresses, one per UAV.
    profile: adapter profile for external autopilots.
    startup_timeout_s: time allowed from the start of the processes to the mission start, s.
    connect_timeout_s: TCP connect budget and HEARTBEAT wait per autopilot, s.
    plots: write the PNG plots.
    speedup: fly K times faster than real time: the built-in vehicles, the links, the ground station and the
        onboard programs all run on a clock K times faster (as ArduPilot SITL's ``--speedup``); built-in
        vehicles only (an external autopilot sets its own speed).
    sitl: launch real SITL instances (one per UAV, homes at the start positions) instead of built-in vehicles
        (:mod:`sitl_scenarios.sitl_launch`); None: built-in vehicles or ``autopilots``.
    """

    scenario: Path
    out: Path
    duration_s: float | None = None
    personality: str | None = None
    airframe: str | None = None
    autopilots: tuple[str, ...] = ()
    profile: str | None = None
    startup_timeout_s: float = 120.0
    connect_timeout_s: float = 10.0
    plots: bool = True
    speedup: float = 1.0
    #: the progress line on stderr (a live line on a terminal, else a status line every 10 s)
    progress: bool = False
    #: ``uavf console`` attached to the ground station in this terminal (instead of the progress line)
    console: bool = False
    sitl: SitlSettings | None = None


def profile_for(personality: str, airframe: str) -> str:
    """The adapter profile that flies a vehicle of this personality and airframe."""
    return PROFILE_FOR[(personality, airframe)]


def load_run_scenario(path: Path) -> tuple[Scenario, RunnerSection, dict[str, Any]]:
    """Read a scenario file: the validated scenario, its ``runner:`` section, and the document without it."""
    from onboard.mission.loader import build
    from onboard.mission.schema import read_scenario_document

    data = read_scenario_document(path)  # ConfigError for unreadable, non-UTF-8 or invalid YAML
    if not isinstance(data, dict):
        raise ConfigError(str(path), "(top level)", "expected a mapping")
    section_data = data.pop("runner", None) or {}
    section = build(RunnerSection, section_data, str(path), "runner")
    scenario = parse_scenario(data, str(path))
    return scenario, section, data


@dataclass
class _Child:
    role: str  # "vehicle", "onboard", "gcs", "link"
    uav: int | None
    proc: subprocess.Popen[bytes]
    log: Path | None
    cpu_s: float = 0.0


def _cpu_s(pid: int) -> float | None:
    """utime + stime of a running process, s (Linux /proc)."""
    try:
        parts = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(parts[11]) + int(parts[12])) / os.sysconf("SC_CLK_TCK")


def _last_error(log: Path | None) -> str:
    """The last ``error:`` line (else the last line) of a process log."""
    if log is None or not log.exists():
        return "no log"
    lines = [ln.strip() for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    errs = [ln for ln in lines if "error" in ln.lower()]
    return (errs or lines or ["empty log"])[-1][-600:]


class _Processes(ProcessRun):
    """:class:`ProcessRun` that starts ``uavf onboard --config onboard<ID>.yaml`` with the adapter bring-up settings."""

    def __init__(self, workdir: Path, mission_file: Path, ids: list[int], duration_s: float, startup_timeout_s: float,
                 autopilots: list[str], profile: str, bringups: list[dict[str, Any]], log_dir: Path,
                 speedup: float = 1.0) -> None:
        super().__init__(workdir, mission_file, ids, duration_s=duration_s)
        self.speedup = speedup
        self.startup_timeout_s = startup_timeout_s
        self.autopilots = autopilots
        self.profile = profile
        self.bringups = bringups
        self.log_dir = log_dir
        #: more ``uavf gcs`` options (the operator port)
        self.gcs_extra: list[str] = []

    def start(self) -> None:
        """Start the link relay, the ground station and one onboard process per UAV."""
        from onboard.link.keys import write_new_key
        from sitl_scenarios.serial_link import spawn_link_process

        wd = Path(self.workdir)
        key = wd / "link.key"
        write_new_key(key)
        self.links = spawn_link_process(wd / "link", len(self.ids), self.link, speedup=self.speedup)
        uavf = [sys.executable, "-m", "onboard.program.cli"]
        gcs_cmd = uavf + ["gcs", "--mission-file", str(self.mission_file), "--key-file", str(key), "--log-dir", str(wd),
                          "--duration", str(self.duration_s), "--startup-timeout", str(self.startup_timeout_s),
                          "--speedup", repr(self.speedup)]
        for sid, lk in zip(self.ids, self.links.links, strict=False):
            gcs_cmd += ["--link", f"{lk['ground']}:{sid}"]
        self.gcs = self._spawn(gcs_cmd + self.gcs_extra, self.log_dir / "gcs.log")
        for sid, lk, addr, b in zip(self.ids, self.links.links, self.autopilots, self.bringups, strict=False):
            # exactly the program deploy/ starts: uavf onboard --config FILE (deploy/onboard.example.yaml)
            cfg = wd / f"onboard{sid}.yaml"
            cfg.write_text(yaml.safe_dump({
                "serial_device": lk["air"], "system_id": sid, "mission_file": str(self.mission_file), "key_file": str(key),
                "log_dir": str(wd), "duration_s": self.duration_s + 2.0, "autopilot": addr, "autopilot_profile": self.profile,
                "speedup": self.speedup, "simulate_sensor": True, **b,
            }, sort_keys=False))
            cmd = uavf + ["onboard", "--config", str(cfg)]
            self.onboard.append(self._spawn(cmd, self.log_dir / f"onboard{sid}.log"))


class ScenarioRun:
    """One ``uavf run``: set up, fly, stop, report (see the module docstring)."""

    def __init__(self, options: RunOptions) -> None:
        self.opt = options
        self.scenario, self.section, self._doc = load_run_scenario(options.scenario)
        s, o = self.section, options
        self.personality = o.personality or s.personality
        self.airframe = o.airframe or s.airframe
        if self.personality not in PERSONALITIES:
            raise ConfigError("--personality", "", f"expected one of {PERSONALITIES}")
        if self.airframe not in AIRFRAMES:
            raise ConfigError("--airframe", "", f"expected one of {AIRFRAMES}")
        self.external = list(o.autopilots) or list(s.autopilots)
        n = self.scenario.n_vehicles
        self.sitl = o.sitl
        if self.sitl is not None:
            if self.external:
                raise ConfigError("--sitl", str(self.sitl.binary), "give either --sitl or --autopilot addresses, not both")
            self.sitl.validate()
            if self.sitl.kind == "arducopter" and o.airframe == "fixedwing" or \
                    self.sitl.kind == "arduplane" and o.airframe == "multicopter":
                raise ConfigError("--airframe", o.airframe or "", f"does not fly {self.sitl.kind}")
            if self.sitl.kind.startswith("ardu"):
                self.airframe = "fixedwing" if self.sitl.kind == "arduplane" else "multicopter"
                self.personality = "ardupilot"
            else:
                self.personality = "px4"
        if self.external and len(self.external) != n:
            raise ConfigError("--autopilot", "", f"give one address per UAV: {n} UAVs, {len(self.external)} addresses")
        from onboard.autopilot import parse_address

        for a in self.external:
            parse_address(a)  # AddressError (exit 2) before anything starts
        self.profile = o.profile or s.profile or (
            profile_for_sitl(self.sitl.kind, self.airframe) if self.sitl is not None
            else profile_for(self.personality, self.airframe))
        if self.profile not in PROFILES:
            raise ConfigError("--profile", "", f"expected one of {PROFILES}, got {self.profile!r}")
        self.start_mode = s.start or ("airborne" if self.airframe == "fixedwing" else "ground")
        self.altitude_m = s.altitude_m or (FIXEDWING_ALTITUDE_M if self.airframe == "fixedwing" else 10.0)
        self.duration_s = float(o.duration_s if o.duration_s is not None else self.scenario.duration_s)
        if not (math.isfinite(self.duration_s) and self.duration_s > s.record_from_s + 1.0):
            raise ConfigError("--duration-s", "",
                              f"expected more than record_from_s + 1 = {s.record_from_s + 1.0} s, got {self.duration_s}")
        if o.startup_timeout_s <= 0 or o.connect_timeout_s <= 0:
            raise ConfigError("--startup-timeout-s", "", "timeouts must be > 0 s")
        if not (math.isfinite(o.speedup) and 0 < o.speedup <= 100):
            raise ConfigError("--speedup", "", f"expected a finite number K with 0 < K <= 100, got {o.speedup}")
        if o.speedup != 1.0 and (self.external or self.sitl is not None):
            raise ConfigError("--speedup", "", "external autopilots run at their own speed; start them with their own "
                              "--speedup and leave this at 1 (built-in vehicles only)")
        self.children: list[_Child] = []
        self._stop_reason: str | None = None
        self.events: list[str] = []

    # ------------------------------------------------------------ processes
    def _request_stop(self, signum: int, _frame: object) -> None:
        self._stop_reason = f"interrupted by {signal.Signals(signum).name}"

    def _spawn_vehicles(self, log_dir: Path, tlog_dir: Path) -> list[str]:
        """Start one built-in vehicle per UAV on free ports; return their adapter addresses."""
        import socket

        from sitl_scenarios.builtin_vehicle import spawn
        from sitl_scenarios.builtin_vehicle.testing import connect_address, free_port

        sc, lim = self.scenario, self.scenario.limits
        extra: list[str] = []
        if self.airframe == "fixedwing":
            f = sc.formation_model()
            extra = ["--cruise-speed", repr(float(f.speed_m_s)), "--stall-speed", repr(stall_speed_m_s(lim.speed_min_m_s)),
                     "--max-airspeed", repr(max_airspeed_m_s(lim.speed_max_m_s))]
        else:
            extra = ["--max-speed", repr(max(12.0, 1.2 * lim.speed_max_m_s)),
                     # the bring-up's headroom (bringup_params.ACCEL_HEADROOM): WPNAV_ACCEL / ANGLE_MAX fit it
                     "--max-accel", repr(max(5.0, ACCEL_HEADROOM * lim.accel_max_m_s2))]
        addrs = []
        init = sc.initial_states()
        d = sc.dimension
        for i, v in enumerate(sc.vehicles):
            if self._stop_reason:
                raise RunInterruptedError(self._stop_reason)
            kind = socket.SOCK_DGRAM if self.personality == "px4" else socket.SOCK_STREAM
            port = free_port(kind, pair=self.personality == "px4")
            pos = [float(x) for x in init[i, :d]] + [0.0] * (3 - d)
            vel = [float(x) for x in init[i, d:]] + [0.0] * (3 - d)
            if self.start_mode == "airborne":
                pos[2] = self.altitude_m if d == 2 else pos[2]
            else:
                pos[2], vel = 0.0, [0.0, 0.0, 0.0]
            log = log_dir / f"vehicle{v.id}.log"
            proc = spawn(i, self.personality, self.airframe, pos, vel, sysid=v.id, port=port,
                         prearm_delay_s=self.section.prearm_delay_s, extra_args=extra, log_path=log, speedup=self.opt.speedup)
            self.children.append(_Child("vehicle", v.id, proc, log))
            addrs.append(connect_address(self.personality, port))
        return addrs

    def _spawn_sitl(self, workdir: Path) -> list[str]:
        """Start one real SITL instance per UAV (``--sitl``), home at its start position; their addresses."""
        assert self.sitl is not None
        fleet = SitlFleet(self.sitl, workdir, airframe=self.airframe)
        homes = [(h.lat_deg, h.lon_deg, h.alt_m, h.heading_deg) for h in instance_homes(self.scenario)]
        addrs = fleet.start(homes)
        for i, (v, p) in enumerate(zip(self.scenario.vehicles, fleet.procs, strict=True)):
            self.children.append(_Child("vehicle", v.id, p, workdir / str(i) / "sitl.log"))
        _log.info("started %d %s SITL instances in %s: %s", len(addrs), self.sitl.kind, workdir, addrs)
        return addrs

    def _poll_cpu(self) -> None:
        for c in self.children:
            if c.proc.poll() is None:
                t = _cpu_s(c.proc.pid)
                if t is not None:
                    c.cpu_s = t

    def _check_children(self, procs: _Processes) -> str | None:
        """A failure description if a part ended early, else None."""
        for c in self.children:
            if c.role in ("vehicle", "onboard", "link") and c.proc.poll() is not None:
                who = f"UAV {c.uav}: {c.role}" if c.uav is not None else c.role
                detail = _last_error(c.log)
                return f"{who} process (pid {c.proc.pid}) exited with status {c.proc.returncode} before the end: {detail}"
        return None

    def _stop_all(self, procs: _Processes | None) -> None:
        """Onboard (hold) -> ground station -> links -> vehicles; SIGTERM then SIGKILL; nothing left running."""
        if procs is not None:
            try:
                procs.stop()
            except Exception as exc:  # never leave the vehicles running because of a stop error
                _log.warning("stopping onboard/gcs/links: %s", exc)
        from sitl_scenarios.builtin_vehicle import stop

        for c in self.children:
            if c.role == "vehicle":
                stop(c.proc)
        for c in self.children:  # belt and braces: kill any process group still alive
            if c.proc.poll() is None:
                try:
                    os.killpg(c.proc.pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    c.proc.kill()
                c.proc.wait(5.0)

    # ------------------------------------------------------------ main
    def run(self) -> int:
        """Fly and report; returns the exit status (0 pass, 1 fail); raises RunFailedError / RunInterruptedError."""
        from sitl_scenarios.report import ReportStaging

        out = Path(self.opt.out)
        # --out checked (writable, empty or an earlier report) before anything starts; the run writes into
        # the staging directory, which becomes the report.  Absolute: the children read paths from their
        # config files (relative to the file) and run elsewhere
        self._staging = ReportStaging(out, "run-")
        work = self._staging.path
        log_dir, tlog_dir, proc_dir = work / "logs", work / "tlogs", work / "processes"
        for p in (log_dir, tlog_dir, proc_dir):
            p.mkdir()
        handler = logging.FileHandler(log_dir / "runner.log")
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        root = logging.getLogger()
        for h in root.handlers:  # the console keeps the CLI's level; the runner log gets INFO
            if h.level == logging.NOTSET:
                h.setLevel(root.level)
        root.addHandler(handler)
        root.setLevel(min(root.level, logging.INFO))
        old = {s: signal.signal(s, self._request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
        procs: _Processes | None = None
        progress = None
        failure: str | None = None
        t_wall0 = time.monotonic()
        try:
            doc = dict(self._doc)
            doc["duration_s"] = self.duration_s
            mission = work / "mission.yaml"
            mission.write_text(yaml.safe_dump(doc, sort_keys=False))
            ids = [v.id for v in self.scenario.vehicles]
            addrs = self.external or (self._spawn_sitl(work / "sitl") if self.sitl is not None
                                      else self._spawn_vehicles(log_dir, tlog_dir))
            external = bool(self.external) or self.sitl is not None
            from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN

            origin = DEFAULT_ORIGIN  # the schema has no origin key yet (see docs/runner.md)
            bring = [dict(origin_lat_deg=origin.lat_deg, origin_lon_deg=origin.lon_deg, origin_alt_m=origin.alt_m,
                          takeoff_alt_m=self.altitude_m, autopilot_timeout_s=self.opt.connect_timeout_s,
                          arm_timeout_s=self.section.arm_timeout_s, vehicle_tlog=str(tlog_dir / f"vehicle{sid}.tlog"),
                          # built-in airborne vehicles wait paused at their start state until commanded;
                          # external fixed-wing SITL circles in LOITER unless streamed to before the start
                          prestream=external) for sid in ids]
            procs = _Processes(proc_dir, mission, ids, self.duration_s, self.opt.startup_timeout_s, addrs, self.profile,
                               bring, log_dir,
                               speedup=self.opt.speedup)
            operator = self._operator_port(proc_dir)
            # copters taken off from the ground hover until the start: announce it far enough ahead that each onboard
            # process enters the guided / offboard mode before it (uavf onboard's ENGAGE_LEAD_S), not in its first
            # flying cycle (airborne built-in vehicles wait paused until commanded: the default short announcement)
            ahead = ["--start-delay", f"{ENGAGE_START_DELAY_S:g}"] if self.start_mode == "ground" else []
            procs.gcs_extra = operator + ahead
            procs.start()
            assert procs.gcs is not None and procs.links is not None
            self.children.append(_Child("link", None, procs.links.process, None))
            self.children.append(_Child("gcs", None, procs.gcs, log_dir / "gcs.log"))
            self.children += [_Child("onboard", sid, p, log_dir / f"onboard{sid}.log")
                              for sid, p in zip(ids, procs.onboard, strict=False)]
            _log.info("started %d processes: %s", len(self.children), [(c.role, c.uav, c.proc.pid) for c in self.children])
            deadline = time.monotonic() + (self.opt.startup_timeout_s + self.duration_s) / self.opt.speedup + 30.0
            start_file = proc_dir / "gcs_metrics.json"
            progress = self._start_watching(operator)
            while True:
                if self._stop_reason:
                    raise RunInterruptedError(self._stop_reason)
                time.sleep(0.2)
                if progress is not None and (self._console is None or self._console.poll() is not None):
                    progress.poll()
                self._poll_cpu()
                failure = self._check_children(procs)
                if failure:
                    break
                if procs.gcs.poll() is not None:
                    if procs.gcs.returncode != 0:
                        time.sleep(0.5)
                        failure = self._check_children(procs) or (
                            f"ground station exited with status {procs.gcs.returncode}: {_last_error(log_dir / 'gcs.log')}")
                    break
                if time.monotonic() > deadline:
                    failure = f"run did not end within {deadline - t_wall0:.0f} s"
                    break
            if failure is None and _operator_stopped(start_file):
                # the operator ended the mission before its duration: the onboard processes would fly on (without
                # a ground) until it, and the report would judge that flight; stop them now (they write their
                # metrics on SIGTERM)
                _log.info("the operator stopped the mission: stopping the onboard processes")
            elif failure is None:  # let the onboard processes write their metrics (they stop 2 s after the gcs)
                for p in procs.onboard:
                    try:
                        p.wait(timeout=5.0)
                    except subprocess.TimeoutExpired:
                        pass
            self._poll_cpu()
        finally:
            if progress is not None:
                progress.finish()
            self._stop_console()
            self._stop_all(procs)
            for s, h in old.items():
                signal.signal(s, h)
            logging.getLogger().removeHandler(handler)
            handler.close()
            left = [c.proc.pid for c in self.children if c.proc.poll() is None]
            if left:
                _log.error("processes still running after stop: %s", left)
            if failure is not None or self._stop_reason:
                self._finish_failed(work, out, failure or self._stop_reason or "")
        assert failure is None
        gcs_m = json.loads(start_file.read_text()) if start_file.exists() else {}
        return self._finish_report(work, out, proc_dir, gcs_m, t_wall0)

    def _operator_port(self, proc_dir: Path) -> list[str]:
        """A free UDP port and a fresh token file for the ground station's operator commands (console, progress)."""
        import secrets

        from sitl_scenarios.builtin_vehicle.testing import free_port

        self._command_port = free_port(socket.SOCK_DGRAM)
        self._token_file = proc_dir / "operator.token"
        fd = os.open(self._token_file, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(secrets.token_hex(16) + "\n")
        _log.info("operator port udp:127.0.0.1:%d (token %s): uavf console --gcs udp:127.0.0.1:%d --token-file %s",
                  self._command_port, self._token_file, self._command_port, self._token_file)
        return ["--command-port", str(self._command_port), "--command-token-file", str(self._token_file)]

    def _start_watching(self, operator: list[str]) -> Any:
        """``--console``: start ``uavf console`` on this terminal; the progress reporter (None without --progress)."""
        self._console = None
        gcs = f"udp:127.0.0.1:{self._command_port}"
        if self.opt.console:
            events = self._token_file.parent.parent / "logs" / "console_events.jsonl"
            self._console = subprocess.Popen([sys.executable, "-m", "onboard.program.cli", "console", "--gcs", gcs,
                                              "--token-file", str(self._token_file), "--event-log", str(events)])
            self.children.append(_Child("console", None, self._console, None))
        if not self.opt.progress:
            return None
        from groundstation.console.client import UdpGroundClient
        from groundstation.console.progress import ProgressReporter

        client = UdpGroundClient.open(gcs, self._token_file, timeout_s=0.3)
        return ProgressReporter(client, sys.stderr, live=sys.stderr.isatty())

    def _stop_console(self) -> None:
        c = getattr(self, "_console", None)
        if c is not None and c.poll() is None:
            c.terminate()
            try:
                c.wait(5.0)
            except subprocess.TimeoutExpired:
                c.kill()
                c.wait(5.0)

    def _run_info(self) -> dict[str, Any]:
        return {
            "runner": "uavf run", "personality": self.personality, "airframe": self.airframe, "profile": self.profile,
            "start": self.start_mode, "altitude_m": self.altitude_m, "external_autopilots": self.external,
            "duration_s": self.duration_s, "record_from_s": self.section.record_from_s,
            "processes": [{"role": c.role, "uav": c.uav, "pid": c.proc.pid, "exit_status": c.proc.returncode,
                           "cpu_s": round(c.cpu_s, 3)} for c in self.children],
        }

    def _arrange_outputs(self, work: Path) -> None:
        """Ground-link tlogs of both ends (written beside the processes' files) go to ``tlogs/``."""
        tlogs = work / "tlogs"
        tlogs.mkdir(exist_ok=True)
        for tl in sorted((work / "processes").glob("*.tlog")):
            shutil.move(str(tl), str(tlogs / tl.name))

    def _finish_failed(self, work: Path, out: Path, reason: str) -> None:
        """Keep the logs under ``out`` with a failed metrics.json, then raise."""
        (work / "metrics.json").write_text(json.dumps(
            {"scenario": self.scenario.name, "passed": False, "error": reason, "criteria": [], "run": self._run_info()},
            indent=2) + "\n")
        self._arrange_outputs(work)
        self._staging.commit()
        if self._stop_reason and reason == self._stop_reason:
            raise RunInterruptedError(f"{reason}; every process stopped; logs in {out / 'logs'}")
        raise RunFailedError(f"{reason} (every process stopped; logs in {out / 'logs'})")

    def _finish_report(self, work: Path, out: Path, proc_dir: Path, gcs_m: dict[str, Any], t_wall0: float) -> int:
        from sitl_scenarios.metrics import compute_metrics, judge
        from sitl_scenarios.report import write_report_files

        sc = self.scenario
        tracks = {}
        reports: dict[int, list[dict[str, Any]]] = {}
        onboard: dict[int, dict[str, Any]] = {}
        for v in sc.vehicles:
            p = proc_dir / f"uav{v.id}_metrics.json"
            if not p.exists():
                self._finish_failed(work, out, f"UAV {v.id}: onboard process wrote no metrics (no telemetry recorded)")
            doc = onboard[v.id] = load_uav_metrics(p)  # with its rows (uav<ID>_trajectory.jsonl)
            tracks[v.id] = np.asarray(doc["trajectory"], dtype=float)
            reports[v.id] = list(doc.get("reports", []))
        try:
            result = result_from_trajectories(sc, [tracks[v.id] for v in sc.vehicles], self.section.record_from_s)
        except ValueError as exc:
            self._finish_failed(work, out, str(exc))
        result.popups_seen = popups_seen(sc, reports, len(result.t_s))
        result.safety = safety_from_onboard(onboard)
        metrics = compute_metrics(sc, result, formation_changes(gcs_m))
        metrics["operator_obstacles"] = operator_obstacle_metrics(sc, result, gcs_m)
        # the onboard counters, every cycle from the mission start (as uavf sim counts), not the resampled
        # window after record_from_s, which missed the start's fallbacks (issue 16)
        metrics["mpc"] = mpc_metrics_from_onboard(onboard, metrics["mpc"], self.section.record_from_s)
        verdicts = judge(sc, metrics)
        metrics["run"] = self._run_info()
        write_report_files(work, sc, result, metrics, plots=self.opt.plots)
        wall = time.monotonic() - t_wall0
        cpu = {f"{c.role}{'' if c.uav is None else c.uav}": round(c.cpu_s, 3) for c in self.children}
        cycles = {}
        for v in sc.vehicles:
            cycles[f"uav{v.id}"] = json.loads((proc_dir / f"uav{v.id}_metrics.json").read_text())["cycles"]
        (work / "timing.json").write_text(json.dumps({
            "clock": ("wall clock: every process runs in real time (real_time_factor 1 by construction)"
                      if self.opt.speedup == 1.0
                      else f"every process runs on a clock {self.opt.speedup:g} times faster than the wall clock"),
            "real_time_factor": self.opt.speedup,
            "wall_time_s": wall,
            "flight_s": self.duration_s,
            "setup_and_stop_s": wall - self.duration_s / self.opt.speedup,
            "mission_start_after_gcs_start_s": gcs_m.get("t_start_s"),
            "onboard_cycles": cycles,
            "cpu_s": cpu,
            "cpu_fraction_of_one_core": {k: round(v / max(wall, 1e-9), 4) for k, v in cpu.items()},
        }, indent=2) + "\n")
        self._arrange_outputs(work)
        self._staging.commit()
        self.metrics, self.verdicts = metrics, verdicts
        return 0 if metrics["passed"] else 1


def popups_seen(scenario: Scenario, reports: dict[int, list[dict[str, Any]]], n_samples: int) -> list[tuple[str, float, int]]:
    """First detection of each pop-up obstacle from the onboard obstacle reports, as ``uavf sim`` records it.

    Parameters
    ----------
    reports:
        Per UAV id, its onboard metrics' ``reports`` (``{"id", "t_s"}``, mission time, s).
    n_samples:
        Length of the report's time grid; a detection past it is left out.

    Returns
    -------
    ``(obstacle id, mission time s, UAV index)`` per detected pop-up, earliest report first.
    """
    popup_ids = {o.id for o in scenario.obstacles if o.popup}
    index = {v.id: i for i, v in enumerate(scenario.vehicles)}
    first: dict[str, tuple[float, int]] = {}
    for sid, rows in reports.items():
        for r in rows:
            oid, t = str(r.get("id")), float(r.get("t_s", math.nan))
            if oid in popup_ids and math.isfinite(t) and 0.0 <= t and round(t / scenario.controller.dt_s) < n_samples:
                if oid not in first or t < first[oid][0]:
                    first[oid] = (t, index[sid])
    return sorted(((oid, t, i) for oid, (t, i) in first.items()), key=lambda x: x[1])


@dataclass(frozen=True)
class InstanceHome:
    """Where one external SITL instance must start so that it stands on its UAV's start position.

    Attributes
    ----------
    uav, instance, sysid: the scenario's vehicle id, the SITL instance index ``i`` (vehicles order) and
        the MAVLink system id the runner expects (``i + 1``, ArduPilot ``--sysid`` / PX4 ``MAV_SYS_ID``).
    east_m, north_m: the start position in the scenario frame, m.
    lat_deg, lon_deg, alt_m: that point on the origin's ground plane, WGS-84, alt AMSL (m).
    heading_deg: compass heading of the start velocity (the formation course when it is zero), deg.
    """

    uav: int
    instance: int
    sysid: int
    east_m: float
    north_m: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_deg: float

    @property
    def ardupilot_home(self) -> str:
        """ArduPilot SITL's ``--home LAT,LON,ALT,HDG``."""
        return f"{self.lat_deg:.8f},{self.lon_deg:.8f},{self.alt_m:.2f},{self.heading_deg:.0f}"


def instance_homes(scenario: Scenario, origin: GeoOrigin | None = None) -> list[InstanceHome]:
    """Per UAV (vehicles order), the home of its SITL instance: its start position converted about ``origin``.

    The same conversion as the built-in vehicle's home (:func:`onboard.autopilot.frames.enu_to_geodetic` of
    ``[east, north, 0]`` about the runner's origin, ``DEFAULT_ORIGIN`` until the schema has an origin key),
    so that an external instance and a built-in vehicle start at the same place of the scenario frame.
    """
    from onboard.autopilot.frames import enu_to_geodetic
    from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN

    o = origin if origin is not None else DEFAULT_ORIGIN
    out = []
    for i, v in enumerate(scenario.vehicles):
        e, n = float(v.position_m[0]), float(v.position_m[1])
        ve, vn = float(v.velocity_m_s[0]), float(v.velocity_m_s[1])
        hdg = math.degrees(math.atan2(ve, vn)) if math.hypot(ve, vn) > 0 else scenario.formation.course_deg
        lat, lon, alt = enu_to_geodetic([e, n, 0.0], o)
        out.append(InstanceHome(v.id, i, i + 1, e, n, lat, lon, alt, hdg % 360.0))
    return out


def homes_text(scenario: Scenario, profile: str, scenario_path: str, origin: GeoOrigin | None = None) -> str:
    """``uavf run --print-homes``: the homes, the SITL command per instance and the matching ``uavf run`` line."""
    from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN

    o = origin if origin is not None else DEFAULT_ORIGIN
    homes = instance_homes(scenario, o)
    plane = profile.endswith("-plane")
    lines = [f"# {scenario.name}: one SITL instance per UAV, home at its start position, converted about the runner's",
             f"# origin {o.lat_deg},{o.lon_deg},{o.alt_m} (lat, lon deg, alt m AMSL); profile {profile}",
             "# uav instance sysid east_m north_m lat_deg lon_deg alt_m heading_deg"]
    lines += [f"{h.uav} {h.instance} {h.sysid} {h.east_m:g} {h.north_m:g} {h.lat_deg:.8f} {h.lon_deg:.8f} {h.alt_m:.2f} "
              f"{h.heading_deg:.0f}" for h in homes]
    if profile.startswith("ardupilot"):
        binary, model, parm = (("arduplane", "plane", "Tools/autotest/models/plane.parm") if plane else
                               ("arducopter", "+", "Tools/autotest/default_params/copter.parm"))
        lines.append(f"# ArduPilot ({binary}, TCP 5760+10*i): each instance in its own working directory (its own eeprom.bin);")
        lines.append("# ARDUPILOT = your ardupilot checkout, after ./waf configure --board sitl && ./waf "
                     f"{'plane' if plane else 'copter'}; add parameter files with --defaults a.parm,b.parm")
        for h in homes:
            lines.append(f"mkdir -p sitl/{h.instance} && (cd sitl/{h.instance} && $ARDUPILOT/build/sitl/bin/{binary} "
                         f"--model {model} -I{h.instance} --sysid {h.sysid} --home {h.ardupilot_home} -w "
                         f"--defaults $ARDUPILOT/{parm}) &")
        addrs = [f"tcp:127.0.0.1:{5760 + 10 * h.instance}" for h in homes]
    else:
        model = "sihsim_airplane" if plane else "sihsim_quadx"
        autostart = 10041 if plane else 10040
        lines.append("# PX4 SIH (UDP 14540+i): each instance in its own working directory; PX4 = your PX4-Autopilot "
                     "checkout, after make px4_sitl_sih")
        for h in homes:
            lines.append(f"mkdir -p sitl/{h.instance} && (cd sitl/{h.instance} && PX4_SYS_AUTOSTART={autostart} "
                         f"PX4_SIM_MODEL={model} PX4_SIMULATOR=sihsim PX4_HOME_LAT={h.lat_deg:.8f} "
                         f"PX4_HOME_LON={h.lon_deg:.8f} PX4_HOME_ALT={h.alt_m:.2f} $PX4/build/px4_sitl_sih/bin/px4 "
                         f"-i {h.instance} -d $PX4/build/px4_sitl_sih/etc) &")
        addrs = [f"udpin:0.0.0.0:{14540 + h.instance}" for h in homes]
    lines.append("# then:")
    lines.append(f"uavf run {scenario_path} --out out/sitl --profile {profile} "
                 + " ".join(f"--autopilot {a}" for a in addrs) + " --connect-timeout-s 60")
    return "\n".join(lines) + "\n"


def mpc_metrics_from_onboard(onboard: dict[int, dict[str, Any]], window: dict[str, Any] | None = None,
                             record_from_s: float = 0.0) -> dict[str, Any]:
    """The report's ``mpc`` section from the onboard processes' own counters (``uav<ID>_metrics.json``).

    Parameters
    ----------
    onboard:
        Per UAV id, its onboard metrics (``mpc_fallbacks``, ``mpc_fallback_reasons``, ``mpc_inexact``,
        ``trajectory`` with its ``mpc_solved`` column: one row per control cycle from the mission start).
    window:
        The counts on the report's time grid after ``record_from_s`` (what :func:`compute_metrics` makes
        of :func:`result_from_trajectories`), kept as ``recorded_window``.
    record_from_s:
        Start of that window, mission time, s.

    Returns
    -------
    ``steps`` (control cycles of every UAV), ``solved``, ``fallbacks`` (the sum of the onboard
    counters), ``fallback_reasons`` (merged), ``inexact``, ``per_uav`` (per id: ``steps``, ``fallbacks``,
    ``fallback_reasons``, ``inexact``, ``first_fallback_s`` / ``last_fallback_s``, mission time of
    the first / last cycle recorded unsolved, or None) and ``recorded_window``.
    """
    per_uav: dict[str, dict[str, Any]] = {}
    reasons: dict[str, int] = {}
    for sid in sorted(onboard):
        doc = onboard[sid]
        rows = np.asarray(doc.get("trajectory", []), dtype=float)
        cols = list(doc.get("trajectory_columns", []))
        unsolved = np.empty(0)
        if rows.ndim == 2 and len(rows) and "mpc_solved" in cols:
            unsolved = rows[rows[:, cols.index("mpc_solved")] < 0.5, 0]
        fb = int(doc.get("mpc_fallbacks", 0))
        r = {str(k): int(n) for k, n in dict(doc.get("mpc_fallback_reasons", {})).items()}
        for k, n in r.items():
            reasons[k] = reasons.get(k, 0) + n
        per_uav[str(sid)] = {
            "steps": int(len(rows)) if rows.ndim == 2 else 0, "fallbacks": fb, "fallback_reasons": dict(sorted(r.items())),
            "inexact": int(doc.get("mpc_inexact", 0)),
            "first_fallback_s": float(unsolved.min()) if unsolved.size else None,
            "last_fallback_s": float(unsolved.max()) if unsolved.size else None,
        }
    steps = sum(u["steps"] for u in per_uav.values())
    fallbacks = sum(u["fallbacks"] for u in per_uav.values())
    out: dict[str, Any] = {
        "steps": steps, "solved": steps - fallbacks, "fallbacks": fallbacks, "fallback_reasons": dict(sorted(reasons.items())),
        "inexact": sum(u["inexact"] for u in per_uav.values()),
        "source": "onboard counters: every control cycle of every UAV from the mission start",
        "per_uav": per_uav,
    }
    if window is not None:
        out["recorded_window"] = {"from_s": record_from_s, "steps": window.get("steps"), "fallbacks": window.get("fallbacks")}
    return out


def safety_from_onboard(onboard: dict[int, dict[str, Any]]) -> dict[int, dict[str, Any]]:
    """Per UAV id, the safety filter's and the MPC's last-resort counters from its onboard metrics
    (the keys ``uavf sim`` records in :attr:`SimResult.safety`)."""
    return {sid: {"interventions": int(doc.get("safety_interventions", 0)),
                  "slack_steps": int(doc.get("safety_slack_steps", 0)),
                  "mpc_slack_steps": int(doc.get("mpc_slack_steps", 0)),
                  "mpc_slack_max_m": float(doc.get("mpc_slack_max_m", 0.0)),
                  "stream_reengagements": int(doc.get("stream_reengagements", 0))}
            for sid, doc in sorted(onboard.items())}


def formation_changes(gcs_metrics: dict[str, Any]) -> list[dict[str, Any]]:
    """The operator's formation commands of a run (the ground's ``formation_history``), in mission time (>= 0)."""
    t0 = gcs_metrics.get("t_start_s")
    if t0 is None:
        return []
    return [dict(h, mission_time_s=max(0.0, float(h["t_s"]) - float(t0))) for h in gcs_metrics.get("formation_history", [])]


def operator_obstacle_metrics(scenario: Scenario, result: SimResult, gcs_metrics: dict[str, Any]) -> list[dict[str, Any]]:
    """The operator's obstacles of a run: the closest any UAV came to each (raw polygon) after it was added."""
    from onboard.geometry.planar import ConvexPolygon
    from sitl_scenarios.metrics import min_distance_to_polygon_m

    t0 = gcs_metrics.get("t_start_s")
    out = []
    for o in gcs_metrics.get("operator_obstacles", []):
        poly = ConvexPolygon(np.asarray(o["corners_m"], dtype=float))
        t_add = 0.0 if t0 is None else max(0.0, float(o["t_s"]) - float(t0))
        ks = np.flatnonzero(result.t_s >= t_add - 1e-9)
        pts = result.position_m[ks][:, :, :2].reshape(-1, 2)
        d = min_distance_to_polygon_m(pts, poly)
        out.append({"added_mission_time_s": t_add, "map_version": o.get("map_version"), "corners_m": o["corners_m"],
                    "min_distance_m": d, "inside_buffer": bool(d < scenario.danger.buffer_m - 1e-6)})
    return out


def result_from_trajectories(scenario: Scenario, tracks: list[np.ndarray], record_from_s: float = 0.0) -> SimResult:
    """Put the UAVs' recorded states on one grid of mission time (``controller.dt_s``).

    Parameters
    ----------
    tracks:
        Per UAV, the onboard trajectory rows ``[t_s, p (dim), v (dim), a (dim), danger, mpc_solved]``:
        the vehicle's state (its telemetry in the scenario frame) and the command sent.
    record_from_s:
        Drop the samples before this mission time, s.

    Positions and velocities are interpolated linearly to the grid; the command,
    danger flag and solver status are the last ones sent at or before the instant.

    Raises
    ------
    ValueError: a UAV recorded nothing, or the tracks do not overlap.
    """
    d, dt = scenario.dimension, scenario.controller.dt_s
    for v, tr in zip(scenario.vehicles, tracks, strict=False):
        if tr.ndim != 2 or len(tr) < 2:
            raise ValueError(f"UAV {v.id}: fewer than 2 telemetry samples recorded")
    t0 = max(float(tr[0, 0]) for tr in tracks)
    t0 = max(t0, record_from_s)
    t1 = min(float(tr[-1, 0]) for tr in tracks)
    k0, k1 = math.ceil(t0 / dt - 1e-9), math.floor(t1 / dt + 1e-9)
    if k1 - k0 < 1:
        raise ValueError(f"the UAVs' telemetry does not overlap in time ({t0:.1f}..{t1:.1f} s)")
    t = np.arange(k0, k1 + 1) * dt
    n = len(tracks)
    pos, vel, acc = (np.empty((len(t), n, d)) for _ in range(3))
    danger = np.zeros((len(t), n), dtype=bool)
    solved = np.ones((len(t), n), dtype=bool)
    for i, tr in enumerate(tracks):
        order = np.argsort(tr[:, 0], kind="stable")
        tr = tr[order]
        for j in range(d):
            pos[:, i, j] = np.interp(t, tr[:, 0], tr[:, 1 + j])
            vel[:, i, j] = np.interp(t, tr[:, 0], tr[:, 1 + d + j])
        idx = np.clip(np.searchsorted(tr[:, 0], t + 1e-9, side="right") - 1, 0, len(tr) - 1)
        acc[:, i] = tr[idx, 1 + 2 * d : 1 + 3 * d]
        danger[:, i] = tr[idx, 1 + 3 * d] > 0.5
        solved[:, i] = tr[idx, 2 + 3 * d] > 0.5
    f = scenario.formation_model() if scenario.in_formation else None
    err = np.array([f.error_m(pos[k]) for k in range(len(t))]) if f is not None else np.zeros(len(t))
    return SimResult(t_s=t, position_m=pos, velocity_m_s=vel, accel_m_s2=acc, formation_error_m=err,
                     mpc_solved=solved[:-1], danger=danger)


def run_scenario(options: RunOptions) -> int:
    """Build and fly one run; returns 0 (criteria pass) or 1 (fail); raises UavfError on bad input or a failed part."""
    run = ScenarioRun(options)
    return run.run()


def _operator_stopped(gcs_metrics: Path) -> bool:
    """Whether the ground's metrics record the operator's ``stop`` (event ``mission_stopped``)."""
    try:
        events = json.loads(gcs_metrics.read_text()).get("events") or []
    except (OSError, ValueError):
        return False
    return any(isinstance(e, dict) and e.get("kind") == "mission_stopped" for e in events)
