"""Run a mission as separate OS processes: ``uavf link``, ``uavf gcs``, one ``uavf onboard`` per UAV.

Used by the integration tests and the link benchmarks.  Every process is
started in its own session and stopped (SIGTERM, then SIGKILL) by
:meth:`ProcessRun.stop`, also when the caller fails (use it as a context
manager).  Logs (stderr of each process), tlogs and metrics files end up in
``workdir``.  For fault tests a process can be killed (:meth:`ProcessRun.kill_onboard`,
:meth:`ProcessRun.kill_gcs`) and started again with the same command line
(:meth:`ProcessRun.restart_onboard`, :meth:`ProcessRun.restart_gcs`; its log is appended to);
:attr:`ProcessRun.spawned` keeps every process ever started, for a "none left running" check.

Afterwards :func:`read_tlog` and :func:`fleet_track` read the ground
station's tlogs: the UAVs' own states as the ground received them.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from onboard.link.keys import write_new_key
from onboard.program.records import load_uav_metrics
from sitl_scenarios.serial_link import LinkProcess, LinkSettings, spawn_link_process

__all__ = ["ProcessRun", "read_tlog", "fleet_track", "window_peak_b_s"]

_log = logging.getLogger(__name__)
_ROOT = Path(__file__).resolve().parents[1]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(_ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


@dataclass
class ProcessRun:
    """A ground station, ``len(ids)`` onboard processes and their simulated links.

    Parameters
    ----------
    workdir:
        Directory for links.json, the key, logs, tlogs, metrics.
    mission_file:
        Mission scenario YAML.
    ids:
        Vehicle / system ids to fly (one onboard process each).
    link:
        Impairments of every link.
    duration_s:
        Flight time after the mission start, s.
    gcs_args, onboard_args:
        Extra command-line options.
    autopilots:
        Per-UAV ``--autopilot`` address (same order as ``ids``; empty: the
        direct vehicle model), e.g. the built-in vehicles of ``uavf vehicle``.
    """

    workdir: Path
    mission_file: Path
    ids: list[int]
    link: LinkSettings = field(default_factory=LinkSettings)
    duration_s: float = 30.0
    gcs_args: list[str] = field(default_factory=list)
    onboard_args: list[str] = field(default_factory=list)
    links: LinkProcess | None = None
    gcs: subprocess.Popen[bytes] | None = None
    onboard: list[subprocess.Popen[bytes]] = field(default_factory=list)
    autopilots: list[str] = field(default_factory=list)
    #: every process started (restarts included), in start order
    spawned: list[subprocess.Popen[bytes]] = field(default_factory=list)
    _commands: dict[str, list[str]] = field(default_factory=dict)

    def start(self) -> None:
        """Start the link relay, the ground station and the onboard processes."""
        wd = Path(self.workdir)
        wd.mkdir(parents=True, exist_ok=True)
        key = wd / "link.key"
        if not key.exists():
            write_new_key(key)
        self.links = spawn_link_process(wd / "link", len(self.ids), self.link)
        uavf = [sys.executable, "-m", "onboard.program.cli"]
        gcs_cmd = uavf + ["gcs", "--mission-file", str(self.mission_file), "--key-file", str(key),
                          "--log-dir", str(wd), "--duration", str(self.duration_s), "--startup-timeout", "60"]
        for sid, lk in zip(self.ids, self.links.links, strict=False):
            gcs_cmd += ["--link", f"{lk['ground']}:{sid}"]
        self._commands["gcs"] = gcs_cmd + self.gcs_args
        self.gcs = self._spawn(self._commands["gcs"], wd / "gcs.log")
        if self.autopilots and len(self.autopilots) != len(self.ids):
            raise ValueError(f"{len(self.autopilots)} autopilot addresses for {len(self.ids)} UAVs")
        for k, (sid, lk) in enumerate(zip(self.ids, self.links.links, strict=False)):
            cmd = uavf + ["onboard", "--simulate-sensor", "--serial-device", lk["air"], "--system-id", str(sid),
                          "--mission-file", str(self.mission_file), "--key-file", str(key), "--log-dir", str(wd),
                          "--duration", str(self.duration_s + 2.0)]
            if self.autopilots:
                cmd += ["--autopilot", self.autopilots[k]]
            self._commands[f"onboard{sid}"] = cmd + self.onboard_args
            self.onboard.append(self._spawn(self._commands[f"onboard{sid}"], wd / f"onboard{sid}.log"))

    def _spawn(self, cmd: list[str], log_path: Path, append: bool = False) -> subprocess.Popen[bytes]:
        with open(log_path, "ab" if append else "wb") as err:
            proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, env=_env(), start_new_session=True, cwd=_ROOT)
        self.spawned.append(proc)
        return proc

    @staticmethod
    def _kill(proc: subprocess.Popen[bytes], sig: int = signal.SIGKILL) -> int:
        """Send ``sig`` to the process's group (its session) and wait for it; returns its status."""
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            pass
        return proc.wait(timeout=30.0)

    def kill_onboard(self, sid: int, sig: int = signal.SIGKILL) -> int:
        """Kill UAV ``sid``'s onboard process (default SIGKILL: no shutdown, no final metrics)."""
        return self._kill(self.onboard[self.ids.index(sid)], sig)

    def restart_onboard(self, sid: int) -> subprocess.Popen[bytes]:
        """Start UAV ``sid``'s onboard process again with its first command line (same config)."""
        k = self.ids.index(sid)
        if self.onboard[k].poll() is None:
            raise RuntimeError(f"onboard process of UAV {sid} is still running")
        self.onboard[k] = self._spawn(self._commands[f"onboard{sid}"], Path(self.workdir) / f"onboard{sid}.log", append=True)
        return self.onboard[k]

    def kill_gcs(self, sig: int = signal.SIGKILL) -> int:
        """Kill the ground station (default SIGKILL)."""
        assert self.gcs is not None
        return self._kill(self.gcs, sig)

    def restart_gcs(self) -> subprocess.Popen[bytes]:
        """Start the ground station again with its first command line (same links, journal and logs)."""
        if self.gcs is not None and self.gcs.poll() is None:
            raise RuntimeError("the ground station is still running")
        self.gcs = self._spawn(self._commands["gcs"], Path(self.workdir) / "gcs.log", append=True)
        return self.gcs

    def wait(self, timeout_s: float) -> int:
        """Wait for the ground station to end (it stops ``duration_s`` after the start); returns its status."""
        assert self.gcs is not None
        try:
            return self.gcs.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return -1

    def stop(self) -> dict[str, Any]:
        """Stop everything (onboard first), return the relay's final counters."""
        procs = [p for p in self.onboard + ([self.gcs] if self.gcs else []) if p is not None]
        for p in procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 10.0
        for p in procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait()
        status: dict[str, Any] = {}
        if self.links is not None:
            try:
                status = self.links.stop()
            except (OSError, ValueError):
                status = {}
        return status

    def __enter__(self) -> ProcessRun:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------ results
    def onboard_metrics(self) -> dict[int, dict[str, Any]]:
        """``uav<ID>_metrics.json`` of every UAV that wrote one."""
        out = {}
        for sid in self.ids:
            p = Path(self.workdir) / f"uav{sid}_metrics.json"
            if p.exists():
                out[sid] = load_uav_metrics(p)  # with its trajectory rows (uav<ID>_trajectory.jsonl)
        return out

    def gcs_metrics(self) -> dict[str, Any]:
        """``gcs_metrics.json``."""
        metrics: dict[str, Any] = json.loads((Path(self.workdir) / "gcs_metrics.json").read_text())
        return metrics


def read_tlog(path: str | Path) -> list[tuple[float, Any]]:
    """Every message of a ``.tlog`` as ``(unix time, message)`` (common + project messages, unsigned parse).

    The onboard dialect holds only the standard messages of the ground link
    (:mod:`onboard.link.dialect.generate`); a tlog of an autopilot link carries many
    more, so the reader parses with pymavlink's whole ``common`` dialect to
    which the project's messages are added.
    """
    from pymavlink import mavutil

    dialect = _reader_dialect()
    mavutil.mavlink = dialect
    f = mavutil.mavlink_connection(str(path), dialect=None, robust_parsing=True)
    f.mav = dialect.MAVLink(None)
    f.mav.robust_parsing = True
    out = []
    while True:
        m = f.recv_match()
        if m is None:
            break
        if m.get_type() != "BAD_DATA":
            out.append((float(getattr(m, "_timestamp", 0.0)), m))
    f.close()
    return out


def _reader_dialect() -> Any:
    """pymavlink's MAVLink 2 ``common`` module with the project's message classes added to its id map."""
    from pymavlink.dialects.v20 import common

    from onboard.link.dialect import uavf_mavlink

    for mid, cls in uavf_mavlink.mavlink_map.items():
        common.mavlink_map.setdefault(mid, cls)  # ids 43000-43006: free in common (tests/test_dialect.py)
    return common


def fleet_track(tlog_paths: dict[int, Path], ids: list[int], dim: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """The UAVs' own states as received on their links, on a common 0.1 s grid of mission time.

    The UAVs' control cycles are not in phase, and a state's stamp is its position's own time,
    so each grid instant takes every UAV's latest state at or before it (at most
    :data:`TRACK_MAX_AGE_S` old) moved to the instant with its own velocity.  (Rounding each
    stamp to the nearest slot instead put two states of a UAV whose phase sat near 50 ms into one
    slot and left the next empty: a clean-clone CI run kept 63 of 100 samples.)

    Returns
    -------
    t_s, states:
        ``(K,)`` mission times and ``(K, N, 2dim)`` states of the grid instants every UAV covers.
    """
    per: list[tuple[np.ndarray, np.ndarray]] = []
    for sid in ids:
        rows = []
        for _, m in read_tlog(tlog_paths[sid]):
            if m.get_type() == "UAVF_STATE_ENU" and m.get_srcSystem() == sid and m.source_system == sid and m.time_boot_ms > 0:
                rows.append((m.time_boot_ms / 1000.0, m.x_m, m.y_m, m.z_m, m.vx_m_s, m.vy_m_s, m.vz_m_s))
        a = np.array(sorted(rows), dtype=float).reshape(-1, 7)
        per.append((a[:, 0], a[:, 1:]))
    if not per or any(len(ts) == 0 for ts, _ in per):
        return np.zeros(0), np.zeros((0, len(ids), 2 * dim))
    lo = max(float(ts[0]) for ts, _ in per)
    hi = min(float(ts[-1]) for ts, _ in per)
    grid = np.arange(np.ceil(lo / 0.1 - 1e-9), np.floor(hi / 0.1 + 1e-9) + 1) * 0.1
    keep = np.ones(len(grid), dtype=bool)
    st = np.zeros((len(grid), len(ids), 2 * dim))
    for j, (ts, xs) in enumerate(per):
        i = np.searchsorted(ts, grid + 1e-9, side="right") - 1  # latest state at or before each instant
        age = grid - ts[i]
        keep &= (i >= 0) & (age <= TRACK_MAX_AGE_S)
        x = xs[i]
        st[:, j, :dim] = x[:, :dim] + x[:, 3 : 3 + dim] * age[:, None]
        st[:, j, dim:] = x[:, 3 : 3 + dim]
    return grid[keep], st[keep]


#: A state older than this at a grid instant leaves the instant out of :func:`fleet_track`, s.
TRACK_MAX_AGE_S = 0.15


def window_peak_b_s(times_s: np.ndarray, sizes_b: np.ndarray, window_s: float = 1.0) -> float:
    """Largest number of bytes in any ``window_s`` window, divided by ``window_s`` (B/s)."""
    if len(times_s) == 0:
        return 0.0
    order = np.argsort(times_s)
    t, s = np.asarray(times_s)[order], np.asarray(sizes_b)[order]
    c = np.concatenate([[0], np.cumsum(s)])
    j = np.searchsorted(t, t + window_s, side="left")
    return float(np.max(c[j] - c[np.arange(len(t))]) / window_s)
