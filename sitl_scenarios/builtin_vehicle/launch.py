"""Start built-in vehicles as separate OS processes."""

from __future__ import annotations

import logging
import os
import select
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from onboard.autopilot.frames import GeoOrigin
from onboard.errors import LinkError
from sitl_scenarios.builtin_vehicle.config import DEFAULT_ORIGIN

__all__ = ["spawn", "stop", "vehicle_argv"]

log = logging.getLogger(__name__)

READY_TAG = "uavf vehicle: ready"


def vehicle_argv(
    instance: int,
    personality: str = "px4",
    airframe: str = "multicopter",
    start_enu_m: Sequence[float] = (0.0, 0.0, 0.0),
    start_vel_enu_m_s: Sequence[float] = (0.0, 0.0, 0.0),
    origin: GeoOrigin = DEFAULT_ORIGIN,
    *,
    sysid: int = 0,
    port: int = 0,
    local_port: int = 0,
    prearm_delay_s: float = 2.0,
    speedup: float = 1.0,
    extra_args: Sequence[str] = (),
) -> list[str]:
    """Command line of one vehicle process (``python -m sitl_scenarios.builtin_vehicle ...``)."""

    def tri(v: Sequence[float]) -> str:
        return ",".join(repr(float(x)) for x in v)

    return [
        sys.executable, "-m", "sitl_scenarios.builtin_vehicle",
        "--instance", str(instance), "--personality", personality, "--airframe", airframe,
        "--sysid", str(sysid), "--port", str(port), "--local-port", str(local_port),
        "--origin=" + tri((origin.lat_deg, origin.lon_deg, origin.alt_m)),  # '=': values may start with '-'
        "--start=" + tri(start_enu_m), "--start-vel=" + tri(start_vel_enu_m_s),
        "--prearm-delay", repr(float(prearm_delay_s)), "--speedup", repr(float(speedup)), "--exit-with-parent", *extra_args,
    ]


def spawn(
    instance: int,
    personality: str = "px4",
    airframe: str = "multicopter",
    start_enu_m: Sequence[float] = (0.0, 0.0, 0.0),
    start_vel_enu_m_s: Sequence[float] = (0.0, 0.0, 0.0),
    origin: GeoOrigin = DEFAULT_ORIGIN,
    *,
    sysid: int = 0,
    port: int = 0,
    local_port: int = 0,
    prearm_delay_s: float = 2.0,
    speedup: float = 1.0,
    extra_args: Sequence[str] = (),
    log_path: Path | None = None,
    ready_timeout_s: float = 20.0,
) -> subprocess.Popen[bytes]:
    """Start one built-in vehicle and wait until its socket is bound.

    Parameters
    ----------
    instance: instance index i (default ports PX4 UDP 14540 + i, ArduPilot TCP 5760 + 10 i; sysid i + 1).
    personality: ``px4`` or ``ardupilot``.
    airframe: ``multicopter`` or ``fixedwing``.
    start_enu_m: start position in the scenario ENU frame, m (z > 0: airborne, armed).
    start_vel_enu_m_s: start velocity in scenario ENU, m/s.
    origin: scenario origin; the vehicle's own home/EKF origin is its start point on the ground.
    sysid, port, local_port: 0 = personality default (see ``uavf vehicle --help``).
    prearm_delay_s: arming fails for this long after the clock starts, s (vehicle time).
    speedup: vehicle time runs this many times faster than real time (``uavf vehicle --speedup``).
    extra_args: more ``uavf vehicle`` options.
    log_path: file for the vehicle's log (stderr); None discards it.
    ready_timeout_s: how long to wait for the ready line, s.

    Returns
    -------
    The running process; stop it with :func:`stop`. It also exits when this process dies.

    Raises
    ------
    LinkError: the vehicle did not come up (port in use, bad option); the message has its stderr.
    """
    argv = vehicle_argv(
        instance, personality, airframe, start_enu_m, start_vel_enu_m_s, origin,
        sysid=sysid, port=port, local_port=local_port, prearm_delay_s=prearm_delay_s, speedup=speedup,
        extra_args=extra_args,
    )
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    err = open(log_path, "wb") if log_path is not None else subprocess.PIPE  # noqa: SIM115
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=err, env=env, start_new_session=True)
    if not isinstance(err, int):  # our log file (the child has its own copy); subprocess.PIPE is an int
        err.close()
    assert proc.stdout is not None
    deadline = time.monotonic() + ready_timeout_s
    line = b""
    while time.monotonic() < deadline:
        r, _, _ = select.select([proc.stdout], [], [], 0.2)
        if r:
            line = proc.stdout.readline()
            if line.startswith(READY_TAG.encode()):
                log.info("vehicle %d up: %s", instance, line.decode().strip())
                if log_path is None and proc.stderr is not None:
                    proc.stderr.close()
                    proc.stderr = None
                return proc
            if not line and proc.poll() is not None:
                break
        elif proc.poll() is not None:
            break
    if proc.poll() is None:
        proc.kill()
    proc.wait(5.0)
    detail = proc.stderr.read().decode(errors="replace").strip()[-2000:] if proc.stderr is not None else f"see {log_path}"
    stop(proc)
    raise LinkError(f"vehicle instance {instance} ({personality} {airframe}) did not start: {detail or 'no output'}")


def stop(proc: subprocess.Popen[bytes], timeout_s: float = 5.0) -> int | None:
    """Stop a vehicle started by :func:`spawn` (SIGTERM, then SIGKILL); return its exit status."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout_s)
    for stream in (proc.stdout, proc.stderr):
        if stream is not None:
            stream.close()
    return proc.returncode
