"""Settings of ``uavf gcs``: :class:`GcsConfig` (YAML keys = field names), one :class:`LinkConfig` per UAV."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from groundstation.core import GroundCoreSettings
from onboard.errors import ConfigError
from onboard.link.links import GroundLinkAddress, LinkAddressError, parse_ground_link, parse_link_option
from onboard.settings import SettingError

__all__ = ["LinkConfig", "GcsConfig", "load_gcs_config"]


@dataclass(frozen=True)
class LinkConfig:
    """One UAV's ground link: ``serial_device`` (a path) or ``address`` (:mod:`onboard.link.links` grammar).

    Attributes
    ----------
    serial_device:
        Ground-side serial port (radio modem, or a ``uavf link`` ground pty).
    system_id:
        The UAV's system id (its vehicle id in the mission file), 1..255.
    address:
        Instead of ``serial_device``: ``serial:/dev/ttyUSB0:115200``, ``/dev/ttyUSB0``, ``udpin:0.0.0.0:14551``, ...
    """

    serial_device: str = ""
    system_id: int = 0
    address: str = ""

    def __post_init__(self) -> None:
        if bool(self.serial_device) == bool(self.address):
            raise SettingError("address", "give exactly one of serial_device and address")
        if not 1 <= self.system_id <= 255:
            raise SettingError("system_id", f"must be 1..255, got {self.system_id}")
        self.link_address()

    def link_address(self) -> GroundLinkAddress:
        """What to open: ``address`` parsed, or ``serial_device`` at the configured baud."""
        if not self.address:
            return GroundLinkAddress("serial", self.serial_device, None)
        try:
            return parse_ground_link(self.address)
        except LinkAddressError as exc:
            raise SettingError("address", str(exc)) from None


@dataclass(frozen=True)
class GcsConfig:
    """Ground-station settings (YAML keys are the field names).

    Attributes
    ----------
    links:
        One entry per UAV.
    mission_file:
        Scenario YAML: fleet, formation, known obstacles, danger settings.
    key_file:
        32-byte signing key shared with the UAVs.
    baud:
        Serial line rate, bit/s (for serial links whose address names none).
    system_id:
        The ground station's MAVLink system id.
    log_dir:
        Directory for ``gcs_link<ID>.tlog`` and ``gcs_metrics.json``.
    journal_file:
        The map journal (``groundstation/journal.py``: every map version issued, obstacles, versions
        the UAVs applied; append-only, fsync'd).  A restarted ground station rebuilds its map from it
        and never reuses a version.  Default (empty): ``gcs_journal.jsonl`` in ``log_dir``.  A journal
        of another mission is refused (exit status 2).
    command_port:
        UDP port on 127.0.0.1 for operator commands (0: none).  Needs
        ``command_token_file`` or, explicitly, ``command_allow_unauthenticated``.
    command_token_file:
        File holding the operator's shared secret (at least 16 characters, mode 0600); every
        command datagram must start with it: ``<token> <command>`` (``docs/processes.md``).
    command_allow_unauthenticated:
        Accept commands without the token (``echo status | nc -u 127.0.0.1 PORT``): anyone with
        a shell on this machine can then command the fleet.  The port is bound to 127.0.0.1 only.
    insecure_key:
        Accept an all-zero signing key and key / token files that group or others can access (lab only).
    auto_start:
        Start the mission as soon as every UAV flies on the current map and gains.
    start_delay_s:
        Delay carried by MAV_CMD_MISSION_START, s.
    duration_s:
        Stop this long after the mission start, s (0: run until stopped).
    startup_timeout_s:
        Give up (exit status 1) if the mission has not started after this long, s (0: never).
    speedup:
        The clock runs this many times faster than real time (0 < K <= 100; 1: real time).
    """

    links: list[LinkConfig]
    mission_file: str
    key_file: str
    baud: int = 115_200
    system_id: int = 255
    log_dir: str = "."
    journal_file: str = ""
    command_port: int = 0
    command_token_file: str = ""
    command_allow_unauthenticated: bool = False
    insecure_key: bool = False
    auto_start: bool = True
    start_delay_s: float = 0.5
    duration_s: float = 0.0
    startup_timeout_s: float = 0.0
    speedup: float = 1.0

    def __post_init__(self) -> None:
        if not self.links:
            raise SettingError("links", "at least one link is needed")
        ids = [lk.system_id for lk in self.links]
        if len(set(ids)) != len(ids):
            raise SettingError("links", f"duplicate system ids {ids}")
        if not 0 <= self.command_port <= 65535:
            raise SettingError("command_port", f"must be 0..65535, got {self.command_port}")
        if self.command_port and not self.command_token_file and not self.command_allow_unauthenticated:
            raise SettingError("command_token_file", "the operator command port needs a token file (command_token_file) "
                                                     "or, explicitly, command_allow_unauthenticated: true")
        if not 0 < self.speedup <= 100:
            raise SettingError("speedup", f"must be in (0, 100], got {self.speedup}")
        self.core_settings()  # validates system_id, start_delay_s, duration_s, startup_timeout_s

    def journal_path(self) -> Path:
        """The map journal's path (``journal_file``, or ``gcs_journal.jsonl`` in ``log_dir``)."""
        return Path(self.journal_file) if self.journal_file else Path(self.log_dir) / "gcs_journal.jsonl"

    def core_settings(self) -> GroundCoreSettings:
        """The ground core's part of the settings."""
        return GroundCoreSettings(self.system_id, self.start_delay_s, self.auto_start, self.startup_timeout_s, self.duration_s,
                                  clock_rate=float(self.speedup))


def load_gcs_config(path: str | None, overrides: dict[str, Any]) -> GcsConfig:
    """Read a ground-station YAML config (optional) and apply ``overrides`` (None values ignored).

    ``overrides["links"]`` may be a list of ``"ADDRESS:SYSID"`` strings (``/dev/pts/5:1``,
    ``serial:/dev/ttyUSB0:115200:1``, ``udpin:0.0.0.0:14551:1``; :func:`onboard.link.links.parse_link_option`).
    """
    from onboard.mission.loader import build

    data: dict[str, Any] = {}
    source = "command line"
    if path is not None:
        source = str(path)
        p = Path(path)
        try:
            data = yaml.safe_load(p.read_text(encoding="utf-8")) or {}
        except FileNotFoundError:
            raise ConfigError(source, "", "no such file") from None
        except yaml.YAMLError as exc:
            raise ConfigError(source, "", f"not valid YAML: {exc}") from None
        if not isinstance(data, dict):
            raise ConfigError(source, "", "expected a mapping of settings")
        for key in ("mission_file", "key_file", "log_dir", "command_token_file", "journal_file"):
            if isinstance(data.get(key), str) and data[key] and not Path(data[key]).is_absolute():
                data[key] = str(p.resolve().parent / data[key])
    links = overrides.pop("links", None)
    if links:
        parsed = []
        for s in links:
            try:
                addr, sid = parse_link_option(str(s))
            except LinkAddressError as exc:
                raise ConfigError(source, "links", str(exc)) from None
            parsed.append({"address": addr, "system_id": sid})
        data["links"] = parsed
    data.update({k: v for k, v in overrides.items() if v is not None})
    return build(GcsConfig, data, source)
