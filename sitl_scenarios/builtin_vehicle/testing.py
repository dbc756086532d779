"""Helpers for tests and benchmarks that run built-in vehicles as processes."""

from __future__ import annotations

import contextlib
import socket
from collections.abc import Iterator, Sequence
from typing import Any

from sitl_scenarios.builtin_vehicle.launch import spawn, stop

__all__ = ["free_port", "running_vehicle", "connect_address"]


def free_port(kind: int = socket.SOCK_DGRAM, pair: bool = False) -> int:
    """A currently free localhost port (``pair``: ``port`` and ``port + 40`` both free, for PX4)."""
    for _ in range(200):
        with socket.socket(socket.AF_INET, kind) as s:
            s.bind(("127.0.0.1", 0))
            port = int(s.getsockname()[1])
        if port > 65000:
            continue
        if not pair:
            return port
        try:
            with socket.socket(socket.AF_INET, kind) as s2:
                s2.bind(("127.0.0.1", port + 40))
            return port
        except OSError:
            continue
    raise RuntimeError("no free port found")


def connect_address(personality: str, port: int) -> str:
    """The adapter address for a vehicle on ``port``."""
    return f"udpin:127.0.0.1:{port}" if personality == "px4" else f"tcp:127.0.0.1:{port}"


@contextlib.contextmanager
def running_vehicle(
    personality: str = "px4", airframe: str = "multicopter", *, instance: int = 0, start_enu_m: Sequence[float] = (0.0, 0.0, 0.0),
    **kwargs: Any,
) -> Iterator[tuple[int, str]]:
    """Start a vehicle on free ports; yield ``(port, adapter address)``; always stop it."""
    kind = socket.SOCK_DGRAM if personality == "px4" else socket.SOCK_STREAM
    port = free_port(kind, pair=personality == "px4")
    proc = spawn(instance, personality, airframe, start_enu_m, port=port, **kwargs)
    try:
        yield port, connect_address(personality, port)
    finally:
        stop(proc)
