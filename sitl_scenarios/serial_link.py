"""Simulated RS232 radio-modem links over pseudo-terminal pairs (paper Sec. IV-F).

Each simulated link owns **two** pseudo-terminals.  Their slave ends, e.g.
``/dev/pts/5`` (ground) and ``/dev/pts/6`` (air), are ordinary serial device
paths: ``serial.Serial('/dev/pts/5', 115200)`` or
``mavutil.mavlink_connection('/dev/pts/5', baud=115200)`` open them exactly as
they would open ``/dev/ttyS0``.  A relay holds the two master ends and moves
bytes between them through a :class:`WireModel`, which

* paces each direction at the line rate, ``baud / bits_per_byte`` bytes per
  second (115,200 baud 8N1: 10 bits per byte -> 11,520 B/s), with a token
  bucket whose depth is ``burst_s`` seconds of line time; while the sender is
  backlogged the line never idles, so a relay delayed by the OS scheduler
  catches up (up to 1 s) instead of losing line time, as a UART's hardware
  would;
* delays every byte by ``latency_s`` after its last bit left the sender;
* drops bytes with probability ``loss_prob`` and during ``outages``
  (``[start_s, end_s]`` intervals of relay time since start);
* flips each of a byte's 8 data bits independently with probability ``ber``;
* counts, per direction, bytes ``offered`` (taken from the sending end onto the
  wire), ``sent`` (delivered, including corrupted ones), ``dropped`` (lost on the
  wire), ``corrupted`` (delivered with at least one flipped bit) and ``overrun``
  (delivered while the receiving end's buffer was full, hence discarded, as a
  UART overrun would).

All of these are in *link time*, read from an :class:`onboard.ports.Clock`:
real time by default; with ``uavf link --speedup K`` (a
:class:`onboard.ports.ScaledClock`) the link runs K times faster than real
time: 11,520 B/s of link time is 11,520 K B/s of real time, and latency and
outages are K times shorter in real time (as for ``uavf vehicle --speedup``).

The relay does not read more from the sending end than the line can carry, so a
writer that outpaces the line fills the pty's kernel buffer and then blocks,
as it would on a real UART; nothing is queued beyond what the line can carry.

:class:`WireModel` is sans-IO (bytes and times in, timed bytes out) and is also
what the fast-time tests use; :class:`SerialLinkRelay` adds the ptys and runs
in a thread or, through :func:`spawn_link_process` / ``uavf link``, in its own
OS process.
"""

from __future__ import annotations

import dataclasses
import errno
import json
import logging
import os
import select
import signal
import subprocess
import sys
import threading
import time
import tty
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from onboard.errors import ConfigError, LinkError
from onboard.ports import Clock, MonotonicClock, ScaledClock

__all__ = [
    "LINE_RATE_B_S",
    "LinkSettings",
    "DirectionCounters",
    "WireModel",
    "PtyEndpoint",
    "SerialLinkRelay",
    "LinkProcess",
    "spawn_link_process",
    "read_info_file",
    "link_clock",
    "MAX_SPEEDUP",
]

_log = logging.getLogger(__name__)

#: Longest gap of the relay's own scheduling that a backlogged line makes up for, s.
_MAX_CATCHUP_S = 1.0

#: Largest accepted ``--speedup``.
MAX_SPEEDUP = 100.0

#: Shortest real-time loop period of the relay, s (at high speedups).
_MIN_REAL_TICK_S = 0.0002

#: 115,200 baud, 8N1 (start + 8 data + stop = 10 bits per byte), in bytes per second.
LINE_RATE_B_S: float = 115_200 / 10


@dataclass(frozen=True)
class LinkSettings:
    """Impairments and pacing of one simulated link (both directions alike).

    Attributes
    ----------
    baud:
        Line rate in bit/s (symbols per second on the wire).
    bits_per_byte:
        Bits on the wire per data byte (8N1: 10).
    latency_s:
        Delay from a byte's last bit leaving the sender to its delivery, seconds.
    loss_prob:
        Probability in [0, 1] that a byte is lost.
    ber:
        Bit-error rate in [0, 1]: probability that each data bit is flipped.
    outages:
        ``(start_s, end_s)`` intervals of relay time (seconds since the relay
        started) during which every byte is lost.
    seed:
        Seed of the impairment random generators (deterministic per byte index).
    burst_s:
        Token-bucket depth in seconds of line time: how far the relay may catch
        up after its thread was delayed.  Does not change the long-run rate.
    """

    baud: int = 115_200
    bits_per_byte: int = 10
    latency_s: float = 0.0
    loss_prob: float = 0.0
    ber: float = 0.0
    outages: tuple[tuple[float, float], ...] = ()
    seed: int = 0
    burst_s: float = 0.05

    def __post_init__(self) -> None:
        src = "link settings"
        if self.baud <= 0:
            raise ConfigError(src, "baud", f"must be > 0 bit/s, got {self.baud}")
        if self.bits_per_byte < 8:
            raise ConfigError(src, "bits_per_byte", f"must be >= 8, got {self.bits_per_byte}")
        if not (0.0 <= self.latency_s < 60.0):
            raise ConfigError(src, "latency_s", f"must be in [0, 60) s, got {self.latency_s}")
        if not (0.0 <= self.loss_prob <= 1.0):
            raise ConfigError(src, "loss_prob", f"must be in [0, 1], got {self.loss_prob}")
        if not (0.0 <= self.ber <= 1.0):
            raise ConfigError(src, "ber", f"must be in [0, 1], got {self.ber}")
        if not (0.0 < self.burst_s <= 1.0):
            raise ConfigError(src, "burst_s", f"must be in (0, 1] s, got {self.burst_s}")
        for i, iv in enumerate(self.outages):
            if len(iv) != 2 or not (0.0 <= float(iv[0]) <= float(iv[1])):
                raise ConfigError(src, f"outages[{i}]", f"expected [start_s, end_s] with 0 <= start <= end, got {iv}")

    @property
    def rate_b_s(self) -> float:
        """Line rate in data bytes per second."""
        return self.baud / self.bits_per_byte


@dataclass
class DirectionCounters:
    """Byte counters of one direction of a link (see the module docstring)."""

    offered: int = 0
    sent: int = 0
    dropped: int = 0
    corrupted: int = 0
    overrun: int = 0
    #: relay time (s since start) at which the wire finished the last offered byte
    wire_time_s: float = 0.0

    def as_dict(self) -> dict[str, float]:
        """Counters as a JSON-ready dict."""
        return dataclasses.asdict(self)


class WireModel:
    """Sans-IO model of one direction of a serial line.

    Times are seconds on the caller's clock, starting at 0 when the link starts.

    Parameters
    ----------
    settings:
        Pacing and impairments.
    stream:
        Index of the direction (0 ground->air, 1 air->ground); selects an
        independent random stream derived from ``settings.seed``.
    """

    def __init__(self, settings: LinkSettings, stream: int = 0) -> None:
        self.settings = settings
        seq = np.random.SeedSequence([settings.seed, stream])
        self._rng = np.random.default_rng(seq)
        self._wire_t = 0.0  # time the wire finishes the last byte
        self._dt = 1.0 / settings.rate_b_s
        self.counters = DirectionCounters()
        self._delay: deque[tuple[float, bytes]] = deque()
        #: set by the caller when the sender had more bytes than the last capacity
        self.backlogged = False

    def _start_s(self, now_s: float) -> float:
        # While the sender is backlogged the wire never idles: a late relay
        # catches up (up to _MAX_CATCHUP_S), as a UART's hardware buffer would.
        slack = _MAX_CATCHUP_S if self.backlogged else self.settings.burst_s
        return max(self._wire_t, now_s - slack)

    def capacity(self, now_s: float) -> int:
        """Bytes the wire can take right now (token bucket), >= 0."""
        start = self._start_s(now_s)
        return max(0, int((now_s - start) * self.settings.rate_b_s + 1e-9))

    def transmit(self, data: bytes, now_s: float) -> None:
        """Put ``data`` on the wire at ``now_s``; call with at most :meth:`capacity` bytes.

        Bytes beyond capacity are still accepted but serialized later (their wire
        times run ahead of ``now_s``), so pacing is preserved either way.
        """
        n = len(data)
        if n == 0:
            return
        s = self.settings
        start = self._start_s(now_s)
        done = start + self._dt * np.arange(1, n + 1)
        self._wire_t = float(done[-1])
        c = self.counters
        c.offered += n
        c.wire_time_s = self._wire_t
        # Per-byte draws in a fixed order so results do not depend on chunking.
        draws = self._rng.random((n, 9))  # column 0: loss, columns 1..8: data bits
        u_loss = draws[:, 0]
        flips = draws[:, 1:] < s.ber if s.ber > 0.0 else None
        keep = u_loss >= s.loss_prob if s.loss_prob > 0.0 else np.ones(n, dtype=bool)
        for a, b in s.outages:
            keep &= ~((done >= a) & (done <= b))
        arr = np.frombuffer(data, dtype=np.uint8).copy()
        if flips is not None:
            masks = np.packbits(flips, axis=1, bitorder="little")[:, 0]
            bad = (masks != 0) & keep
            arr ^= masks
            c.corrupted += int(np.count_nonzero(bad))
        nkeep = int(np.count_nonzero(keep))
        c.dropped += n - nkeep
        if nkeep == 0:
            return
        due = done[keep] + s.latency_s
        out = arr[keep]
        # Group into chunks delivered together: everything is due by the last byte's time.
        # Deliver byte-accurately in groups of at most ~2 ms of line time.
        step = max(1, int(0.002 * s.rate_b_s))
        for i in range(0, nkeep, step):
            self._delay.append((float(due[min(i + step, nkeep) - 1]), out[i : i + step].tobytes()))

    def due(self, now_s: float) -> bytes:
        """Bytes whose delivery time is <= ``now_s`` (removed from the delay line)."""
        parts: list[bytes] = []
        while self._delay and self._delay[0][0] <= now_s:
            parts.append(self._delay.popleft()[1])
        out = b"".join(parts)
        self.counters.sent += len(out)
        return out

    def next_due_s(self) -> float | None:
        """Delivery time of the next byte in flight, or None."""
        return self._delay[0][0] if self._delay else None

    def in_flight(self) -> int:
        """Bytes on the wire or in the latency line, not yet delivered."""
        return sum(len(b) for _, b in self._delay)


@dataclass
class PtyEndpoint:
    """One pseudo-terminal: the relay keeps the master and the slave fds open.

    Keeping the slave open means the master never reads EIO when the user
    closes and reopens the device path.
    """

    master_fd: int
    slave_fd: int
    path: str

    @classmethod
    def open(cls) -> PtyEndpoint:
        """Create a raw pty pair (8-bit clean, no echo, no line discipline)."""
        try:
            master, slave = os.openpty()
        except OSError as exc:
            raise LinkError(f"cannot create a pseudo-terminal: {exc}") from exc
        tty.setraw(slave)
        tty.setraw(master)
        os.set_blocking(master, False)
        return cls(master, slave, os.ttyname(slave))

    def close(self) -> None:
        """Close both fds (the device path disappears)."""
        for fd in (self.master_fd, self.slave_fd):
            try:
                os.close(fd)
            except OSError:
                pass


@dataclass
class _Link:
    ground: PtyEndpoint
    air: PtyEndpoint
    up: WireModel  # ground -> air
    down: WireModel  # air -> ground


class SerialLinkRelay:
    """One or more simulated links, relayed by one loop (a thread or the caller's).

    Parameters
    ----------
    n_links:
        Number of links (one per UAV).
    settings:
        Pacing and impairments, the same for every link (seeds differ per link).
    status_file:
        If given, a JSON status (see :meth:`status`) is rewritten there every
        ``status_period_s`` and at stop.
    status_period_s:
        Period of status-file updates, seconds of link time.
    clock:
        Time source of the link (default real time; :func:`link_clock` for a
        speedup; a :class:`onboard.ports.ManualClock` with :meth:`step` in tests).

    Examples
    --------
    >>> relay = SerialLinkRelay(1)            # doctest: +SKIP
    >>> relay.start()                          # doctest: +SKIP
    >>> relay.paths()                          # doctest: +SKIP
    [{'ground': '/dev/pts/5', 'air': '/dev/pts/6'}]
    """

    def __init__(
        self,
        n_links: int = 1,
        settings: LinkSettings | None = None,
        status_file: str | Path | None = None,
        status_period_s: float = 0.5,
        clock: Clock | None = None,
    ) -> None:
        if n_links < 1:
            raise ConfigError("uavf link", "links", f"must be >= 1, got {n_links}")
        self.settings = settings or LinkSettings()
        self._links: list[_Link] = []
        try:
            for i in range(n_links):
                s = dataclasses.replace(self.settings, seed=self.settings.seed + 1000 * i)
                self._links.append(
                    _Link(PtyEndpoint.open(), PtyEndpoint.open(), WireModel(s, 0), WireModel(s, 1))
                )
        except BaseException:
            self.close()
            raise
        self._status_file = Path(status_file) if status_file else None
        self._status_period_s = status_period_s
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self._t0 = self.clock.now_s()
        self._next_status = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    # ----------------------------------------------------------------- info
    def paths(self) -> list[dict[str, str]]:
        """Device paths per link: ``[{"ground": "/dev/pts/N", "air": "/dev/pts/M"}, ...]``."""
        return [{"ground": lk.ground.path, "air": lk.air.path} for lk in self._links]

    def now_s(self) -> float:
        """Link time: seconds of the relay's clock since the relay was created."""
        return self.clock.now_s() - self._t0

    def real_interval_s(self, interval_s: float) -> float:
        """How long ``interval_s`` of link time lasts in real time."""
        conv = getattr(self.clock, "real_interval_s", None)
        return float(conv(interval_s)) if callable(conv) else interval_s

    def status(self) -> dict[str, Any]:
        """Counters per link and direction, with the relay clock ``t_s``.

        Returns
        -------
        dict
            ``{"t_s": float, "rate_b_s": float, "links": [{"ground": path,
            "air": path, "up": counters, "down": counters}, ...]}`` where ``up``
            is ground -> air and counters are :class:`DirectionCounters` fields.
        """
        with self._lock:
            return {
                "t_s": self.now_s(),
                "rate_b_s": self.settings.rate_b_s,
                "links": [
                    {
                        "ground": lk.ground.path,
                        "air": lk.air.path,
                        "up": lk.up.counters.as_dict(),
                        "down": lk.down.counters.as_dict(),
                    }
                    for lk in self._links
                ],
            }

    def write_status(self) -> None:
        """Atomically rewrite the status file (if configured)."""
        if self._status_file is None:
            return
        tmp = self._status_file.with_suffix(self._status_file.suffix + ".tmp")
        tmp.write_text(json.dumps(self.status(), indent=1))
        os.replace(tmp, self._status_file)

    # ------------------------------------------------------------- running
    def start(self) -> None:
        """Run the relay loop in a daemon thread."""
        if self._thread is not None:
            return
        self._thread = threading.Thread(target=self.run, name="serial-link-relay", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the loop (thread or :meth:`run`) and write a last status."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
            self._thread = None

    def close(self) -> None:
        """Stop and close every pty."""
        self.stop()
        for lk in self._links:
            lk.ground.close()
            lk.air.close()

    def __enter__(self) -> SerialLinkRelay:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def step(self) -> float:
        """One relay pass at the clock's current time: read what the lines can take, deliver what is due.

        Returns the link time of the pass.  :meth:`run` calls it in a loop; with a
        :class:`onboard.ports.ManualClock` a test calls it after each ``advance``.
        """
        with self._lock:
            now = self.now_s()
            for lk in self._links:
                self._pump(lk.ground.master_fd, lk.up, now)
                self._pump(lk.air.master_fd, lk.down, now)
                self._deliver(lk.up, lk.air.master_fd, now)
                self._deliver(lk.down, lk.ground.master_fd, now)
        if self._status_file is not None and now >= self._next_status:
            self.write_status()
            self._next_status = now + self._status_period_s
        return now

    def run(self, tick_s: float = 0.002) -> None:
        """Relay until :meth:`stop` (blocking; runs in the calling thread).

        Parameters
        ----------
        tick_s:
            Loop period when idle, seconds of link time (well below ``burst_s``);
            in real time at least 0.2 ms.
        """
        real_tick_s = max(self.real_interval_s(tick_s), _MIN_REAL_TICK_S)
        masters = [fd for lk in self._links for fd in (lk.ground.master_fd, lk.air.master_fd)]
        try:
            while not self._stop.is_set():
                # Sleep until any master has data or the tick elapses.
                try:
                    select.select(masters, [], [], real_tick_s)
                except (OSError, ValueError):
                    break
                self.step()
                # Avoid a busy loop when data waits but the bucket is empty.
                time.sleep(real_tick_s)
        finally:
            self.write_status()

    @staticmethod
    def _pump(fd: int, wire: WireModel, now: float) -> None:
        n = wire.capacity(now)
        if n <= 0:
            return
        try:
            data = os.read(fd, n)
        except BlockingIOError:
            return
        except OSError as exc:
            if exc.errno in (errno.EIO, errno.EAGAIN):
                return
            raise
        wire.transmit(data, now)
        wire.backlogged = len(data) == n

    @staticmethod
    def _deliver(wire: WireModel, fd: int, now: float) -> None:
        data = wire.due(now)
        if not data:
            return
        c = wire.counters
        try:
            k = os.write(fd, data)
        except BlockingIOError:
            k = 0
        except OSError as exc:
            if exc.errno not in (errno.EIO, errno.EAGAIN):
                raise
            k = 0
        c.overrun += len(data) - k


# --------------------------------------------------------------------------- processes
def read_info_file(path: str | Path) -> list[dict[str, str]]:
    """Read the ``--info-file`` written by ``uavf link``: device paths per link."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise LinkError(f"{path}: cannot read link info file: {exc}") from exc
    if not isinstance(data, list) or not all(isinstance(d, dict) and "ground" in d and "air" in d for d in data):
        raise LinkError(f"{path}: expected a JSON list of {{'ground': path, 'air': path}}")
    return data


@dataclass
class LinkProcess:
    """A ``uavf link`` relay running as a separate OS process."""

    process: subprocess.Popen[bytes]
    links: list[dict[str, str]]
    info_file: Path
    status_file: Path

    def status(self) -> dict[str, Any]:
        """Last status written by the relay (see :meth:`SerialLinkRelay.status`)."""
        status: dict[str, Any] = json.loads(self.status_file.read_text())
        return status

    def stop(self, timeout_s: float = 5.0) -> dict[str, Any]:
        """SIGTERM the relay, wait, and return its final status."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        return self.status()


def spawn_link_process(
    workdir: str | Path,
    n_links: int = 1,
    settings: LinkSettings | None = None,
    timeout_s: float = 10.0,
    status_period_s: float = 0.2,
    speedup: float = 1.0,
) -> LinkProcess:
    """Start ``uavf link`` in its own process and wait until its ptys exist.

    Parameters
    ----------
    workdir:
        Directory for ``links.json`` (device paths) and ``link_status.json``.
    n_links:
        Number of links.
    settings:
        Pacing and impairments.
    timeout_s:
        How long to wait for the info file, seconds.
    status_period_s:
        Status-file period, seconds of link time.
    speedup:
        Link time runs this many times faster than real time (``uavf link --speedup``).
    """
    s = settings or LinkSettings()
    wd = Path(workdir)
    wd.mkdir(parents=True, exist_ok=True)
    info, status = wd / "links.json", wd / "link_status.json"
    for p in (info, status):
        p.unlink(missing_ok=True)
    cmd = [
        sys.executable, "-m", "sitl_scenarios.serial_link",
        "--links", str(n_links), "--info-file", str(info), "--status-file", str(status),
        "--status-period", str(status_period_s), "--baud", str(s.baud),
        "--latency", str(s.latency_s), "--loss", str(s.loss_prob), "--ber", str(s.ber),
        "--seed", str(s.seed), "--burst", str(s.burst_s), "--speedup", repr(float(speedup)), "--quiet",
    ]
    for a, b in s.outages:
        cmd += ["--outage", str(a), str(b)]
    proc = subprocess.Popen(cmd)
    deadline = time.monotonic() + timeout_s
    while not info.exists():
        if proc.poll() is not None:
            raise LinkError(f"uavf link exited with status {proc.returncode} before creating its ptys")
        if time.monotonic() > deadline:
            proc.kill()
            raise LinkError(f"uavf link did not write {info} within {timeout_s} s")
        time.sleep(0.02)
    return LinkProcess(proc, read_info_file(info), info, status)


# --------------------------------------------------------------------------- CLI
def add_arguments(p: Any) -> None:
    """Add the ``uavf link`` options to an argparse parser."""
    p.add_argument("--links", type=int, default=1, help="number of links (one per UAV) [count]")
    p.add_argument("--baud", type=int, default=115_200, help="line rate [bit/s], 8N1 (10 bits per byte)")
    p.add_argument("--latency", type=float, default=0.0, metavar="S", help="one-way latency [s]")
    p.add_argument("--loss", type=float, default=0.0, metavar="P", help="byte loss probability [0..1]")
    p.add_argument("--ber", type=float, default=0.0, metavar="P", help="bit-error rate per data bit [0..1]")
    p.add_argument("--outage", nargs=2, type=float, action="append", default=[], metavar=("START_S", "END_S"),
                   help="outage interval [s since start]; repeatable")
    p.add_argument("--seed", type=int, default=0, help="seed of the impairment generators")
    p.add_argument("--burst", type=float, default=0.05, metavar="S", help="token-bucket depth [s of line time]")
    p.add_argument("--info-file", default=None, help="write the device paths here as JSON [path]")
    p.add_argument("--status-file", default=None, help="rewrite the counters here as JSON [path]")
    p.add_argument("--status-period", type=float, default=0.5, metavar="S", help="status-file period [s of link time]")
    p.add_argument("--speedup", type=float, default=1.0, metavar="K",
                   help="link time runs K times faster than real time (byte rate, latency, outages), "
                        f"0 < K <= {MAX_SPEEDUP:g} [ratio]")
    p.add_argument("--duration", type=float, default=0.0, metavar="S",
                   help="stop after this long, 0 = until signal [s of link time]")
    p.add_argument("--quiet", action="store_true", help="do not print paths and counters")


def link_clock(speedup: float) -> Clock:
    """The relay's clock for ``--speedup``: real time at 1, else a :class:`ScaledClock`.

    Raises
    ------
    ConfigError: ``speedup`` is not a finite number in (0, :data:`MAX_SPEEDUP`] (exit status 2).
    """
    if not (np.isfinite(speedup) and 0.0 < speedup <= MAX_SPEEDUP):
        raise ConfigError("--speedup", "", f"expected a finite number K with 0 < K <= {MAX_SPEEDUP:g}, got {speedup}")
    return MonotonicClock() if speedup == 1.0 else ScaledClock(speedup)


def run_cli(args: Any) -> int:
    """Body of ``uavf link``: create the ptys, print/write their paths, relay until a signal."""
    clock = link_clock(args.speedup)
    settings = LinkSettings(
        baud=args.baud, latency_s=args.latency, loss_prob=args.loss, ber=args.ber,
        outages=tuple((float(a), float(b)) for a, b in args.outage), seed=args.seed, burst_s=args.burst,
    )
    relay = SerialLinkRelay(args.links, settings, args.status_file, args.status_period, clock=clock)

    def _on_signal(signum: int, frame: object) -> None:
        relay.stop()

    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)
    paths = relay.paths()
    if args.info_file:
        tmp = Path(args.info_file + ".tmp")
        tmp.write_text(json.dumps(paths))
        os.replace(tmp, args.info_file)
    if not args.quiet:
        for i, p in enumerate(paths):
            print(f"link {i}: ground {p['ground']}  air {p['air']}", flush=True)
    if args.duration > 0:
        threading.Timer(relay.real_interval_s(args.duration), relay.stop).start()
    try:
        relay.run()
    finally:
        status = relay.status()
        relay.close()
    if not args.quiet:
        print(json.dumps(status, indent=1), flush=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sitl_scenarios.serial_link``: same as ``uavf link``."""
    import argparse

    parser = argparse.ArgumentParser(prog="serial_link", description=__doc__.splitlines()[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run_cli(args)
    except (LinkError, ConfigError) as exc:
        print(f"serial_link: error: {exc}", file=sys.stderr)
        return exc.exit_status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
