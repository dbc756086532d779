"""Launch real autopilot SITL instances, one per UAV, homes at the scenario's start positions.

``uavf run SCENARIO --sitl BINARY`` and the ``pytest -m sitl`` tier use it: the binary is an
ArduPilot SITL build (``build/sitl/bin/arducopter`` or ``arduplane`` of an ArduPilot checkout after
``./waf configure --board sitl && ./waf copter``) or PX4 SIH (``build/px4_sitl_sih/bin/px4`` after
``make px4_sitl_sih``).  Nothing of ArduPilot or PX4 is part of this project: the user builds them with
the upstream steps (docs/sitl.md).

Per instance ``i`` (vehicles order):

* its own working directory ``DIR/i`` (ArduPilot keeps ``eeprom.bin`` there, PX4 its parameters and logs),
  its output in ``DIR/i/sitl.log``;
* its home at the UAV's start position (:func:`sitl_scenarios.runner.instance_homes`);
* ArduPilot: ``-I i --sysid i+1 --home LAT,LON,ALT,HDG -w --defaults <the tree's default parm file>[,extra]``,
  TCP 5760 + 10 i; PX4: ``PX4_SYS_AUTOSTART`` (10040 quad, 10041 plane) ``PX4_SIM_MODEL`` ``PX4_HOME_*``
  ``px4 -i i -d build/px4_sitl_sih/etc``, UDP 14540 + i.

Each instance is its own process group, stopped by :meth:`SitlFleet.stop` (SIGTERM, then SIGKILL).
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

from onboard.errors import ConfigError

__all__ = ["SitlKind", "SitlSettings", "SitlFleet", "sitl_kind", "profile_for_sitl", "ENV_BINARIES"]

SitlKind = str  # "arducopter" | "arduplane" | "px4"
KINDS = ("arducopter", "arduplane", "px4")

#: the environment variables the ``pytest -m sitl`` tier reads, per kind
ENV_BINARIES = {"arducopter": "UAVF_ARDUCOPTER", "arduplane": "UAVF_ARDUPLANE", "px4": "UAVF_PX4"}

_AP_DEFAULTS = {"arducopter": ("Tools", "autotest", "default_params", "copter.parm"),
                "arduplane": ("Tools", "autotest", "models", "plane.parm")}
_AP_MODEL = {"arducopter": "+", "arduplane": "plane"}


def sitl_kind(binary: Path) -> SitlKind:
    """``arducopter``, ``arduplane`` or ``px4`` from the binary's file name; ConfigError otherwise."""
    name = binary.name.lower()
    for k in KINDS:
        if name.startswith(k):
            return k
    raise ConfigError("--sitl", str(binary), f"the binary's name must start with one of {KINDS} (an ArduPilot "
                      "build/sitl/bin/arducopter or arduplane, or PX4's build/px4_sitl_sih/bin/px4)")


def profile_for_sitl(kind: SitlKind, airframe: str) -> str:
    """The adapter profile that flies ``kind`` (PX4: by airframe)."""
    if kind == "arducopter":
        return "ardupilot-copter"
    if kind == "arduplane":
        return "ardupilot-plane"
    return "px4-plane" if airframe == "fixedwing" else "px4-copter"


@dataclass(frozen=True)
class SitlSettings:
    """What to launch.

    Attributes
    ----------
    binary: the SITL executable.
    param_files: extra ArduPilot parameter files appended to ``--defaults`` (NAME VALUE lines).
    px4_airframe: PX4 ``PX4_SIM_MODEL`` (default by airframe: ``sihsim_quadx`` / ``sihsim_airplane``).
    """

    binary: Path
    param_files: tuple[Path, ...] = ()
    px4_airframe: str | None = None

    @property
    def kind(self) -> SitlKind:
        """The SITL kind from the binary's name."""
        return sitl_kind(self.binary)

    def validate(self) -> None:
        """ConfigError naming what is missing, before anything starts."""
        b = self.binary
        if not b.is_file() or not os.access(b, os.X_OK):
            raise ConfigError("--sitl", str(b), "not an executable file")
        k = self.kind
        if k in _AP_DEFAULTS:
            d = self.ardupilot_root / Path(*_AP_DEFAULTS[k])
            if not d.is_file():
                raise ConfigError("--sitl", str(b), f"expected the ArduPilot tree's {d} beside the binary "
                                  "(build/sitl/bin/ inside an ArduPilot checkout)")
        else:
            if not (self.px4_etc / "init.d-posix").is_dir():
                raise ConfigError("--sitl", str(b), f"expected PX4's {self.px4_etc}/init.d-posix beside the binary "
                                  "(build/px4_sitl_sih/bin/ after make px4_sitl_sih)")
        for f in self.param_files:
            if not f.is_file():
                raise ConfigError("--sitl-params", str(f), "no such parameter file")

    @property
    def ardupilot_root(self) -> Path:
        """The ArduPilot checkout of ``build/sitl/bin/<binary>``."""
        return self.binary.resolve().parents[3]

    @property
    def px4_etc(self) -> Path:
        """PX4's ``build/<target>/etc`` of ``build/<target>/bin/px4``."""
        return self.binary.resolve().parent.parent / "etc"


@dataclass
class SitlFleet:
    """Running SITL instances; :meth:`start` them, :meth:`stop` them (also as a context manager).

    ``workdir`` is the parent of the per-instance working directories (created).
    """

    settings: SitlSettings
    workdir: Path
    airframe: str = "multicopter"
    procs: list[subprocess.Popen[bytes]] = field(default_factory=list)
    addresses: list[str] = field(default_factory=list)

    def command(self, index: int, home_lat: float, home_lon: float, home_alt: float, heading_deg: float,
                speedup: float = 1.0) -> tuple[list[str], dict[str, str]]:
        """The command line and extra environment of instance ``index``."""
        s = self.settings
        k = s.kind
        if k in _AP_DEFAULTS:
            defaults = [str(s.ardupilot_root / Path(*_AP_DEFAULTS[k]))] + [str(p.resolve()) for p in s.param_files]
            cmd = [str(s.binary.resolve()), "--model", _AP_MODEL[k], "-I", str(index), "--sysid", str(index + 1),
                   "--home", f"{home_lat:.8f},{home_lon:.8f},{home_alt:.2f},{heading_deg:.0f}", "-w",
                   "--defaults", ",".join(defaults)]
            if speedup != 1.0:
                cmd += ["--speedup", f"{speedup:g}"]
            return cmd, {}
        plane = self.airframe == "fixedwing"
        model = s.px4_airframe or ("sihsim_airplane" if plane else "sihsim_quadx")
        env = {"PX4_SYS_AUTOSTART": "10041" if plane else "10040", "PX4_SIM_MODEL": model, "PX4_SIMULATOR": "sihsim",
               "PX4_HOME_LAT": f"{home_lat:.8f}", "PX4_HOME_LON": f"{home_lon:.8f}", "PX4_HOME_ALT": f"{home_alt:.2f}"}
        if speedup != 1.0:
            env["PX4_SIM_SPEED_FACTOR"] = f"{speedup:g}"
        return [str(s.binary.resolve()), "-i", str(index), "-d", str(s.px4_etc)], env

    def address(self, index: int) -> str:
        """The adapter address of instance ``index``."""
        if self.settings.kind == "px4":
            return f"udpin:0.0.0.0:{14540 + index}"
        return f"tcp:127.0.0.1:{5760 + 10 * index}"

    def start(self, homes: list[tuple[float, float, float, float]], speedup: float = 1.0) -> list[str]:
        """Start one instance per home ``(lat, lon, alt, heading_deg)``; their adapter addresses."""
        self.settings.validate()
        self.workdir.mkdir(parents=True, exist_ok=True)
        try:
            for i, (lat, lon, alt, hdg) in enumerate(homes):
                cmd, extra = self.command(i, lat, lon, alt, hdg, speedup)
                wd = self.workdir / str(i)
                wd.mkdir(exist_ok=True)
                env = dict(os.environ, **extra)
                with open(wd / "sitl.log", "wb") as log:
                    self.procs.append(subprocess.Popen(cmd, cwd=wd, env=env, stdin=subprocess.DEVNULL, stdout=log,
                                                       stderr=subprocess.STDOUT, start_new_session=True))
                self.addresses.append(self.address(i))
            time.sleep(0.5)
            for i, p in enumerate(self.procs):
                if p.poll() is not None:
                    log_tail = (self.workdir / str(i) / "sitl.log").read_text(errors="replace")[-400:]
                    raise ConfigError("--sitl", str(self.settings.binary),
                                      f"instance {i} exited at once with status {p.returncode}: {log_tail.strip()}")
        except BaseException:
            self.stop()
            raise
        return list(self.addresses)

    def alive(self) -> list[bool]:
        """Per instance: still running."""
        return [p.poll() is None for p in self.procs]

    def stop(self, timeout_s: float = 5.0) -> None:
        """SIGTERM every instance's process group, SIGKILL what is left after ``timeout_s``."""
        for p in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except (ProcessLookupError, PermissionError):
                    pass
        deadline = time.monotonic() + timeout_s
        for p in self.procs:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    p.kill()
                p.wait(5.0)

    def __enter__(self) -> SitlFleet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
