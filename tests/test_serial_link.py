"""Simulated serial link: the sans-IO wire model (fast, exact) and the pty relay (integration)."""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from onboard.errors import ConfigError, LinkError
from onboard.link.transport import open_serial
from onboard.ports import ManualClock
from sitl_scenarios.serial_link import (
    LINE_RATE_B_S,
    LinkSettings,
    SerialLinkRelay,
    WireModel,
    spawn_link_process,
)


def _run_wire(wire: WireModel, data: bytes, chunk: int, dt_s: float = 0.001) -> tuple[bytes, float]:
    """Feed ``data`` through ``wire`` as fast as its bucket allows, in simulated time."""
    out, t, i = [], 0.0, 0
    while i < len(data) or wire.next_due_s() is not None:
        n = min(wire.capacity(t), chunk, len(data) - i)
        if n > 0:
            wire.transmit(data[i : i + n], t)
            i += n
        out.append(wire.due(t))
        t += dt_s
    return b"".join(out), t


def test_line_rate_is_115200_8n1() -> None:
    assert LINE_RATE_B_S == 11_520.0
    assert LinkSettings().rate_b_s == 11_520.0


def test_wire_paces_at_line_rate_in_simulated_time() -> None:
    wire = WireModel(LinkSettings())
    data = bytes(range(256)) * 90  # 23,040 bytes = 2.0 s of line time
    out, t_end = _run_wire(wire, data, chunk=10_000)
    assert out == data
    # The last byte finishes exactly len/rate after the first one started.
    assert wire.counters.wire_time_s == pytest.approx(len(data) / 11_520.0, rel=1e-9)
    assert t_end == pytest.approx(2.0, abs=0.01)


def test_latency_delays_delivery() -> None:
    wire = WireModel(LinkSettings(latency_s=0.25))
    wire.transmit(b"x", 1.0)
    assert wire.due(1.2) == b""
    assert wire.due(1.0 + 1 / 11_520 + 0.25 + 1e-9) == b"x"


def test_impairments_are_deterministic_and_independent_of_chunking() -> None:
    s = LinkSettings(loss_prob=0.05, ber=1e-3, seed=7)
    data = os.urandom(20_000)
    a, _ = _run_wire(WireModel(s), data, chunk=7)
    b, _ = _run_wire(WireModel(s), data, chunk=5000)
    assert a == b
    c, _ = _run_wire(WireModel(LinkSettings(loss_prob=0.05, ber=1e-3, seed=8)), data, chunk=7)
    assert c != a


def test_loss_and_ber_rates_match_settings() -> None:
    n = 200_000
    wire = WireModel(LinkSettings(loss_prob=0.05, ber=1e-3, seed=1))
    data = bytes(n)
    out, _ = _run_wire(wire, data, chunk=100_000)
    c = wire.counters
    assert c.offered == n and c.sent == len(out) and c.sent + c.dropped == n
    # Binomial(n, 0.05): sd ~ 97 bytes; 6 sd bands.
    assert abs(c.dropped - 0.05 * n) < 600
    p_byte = 1 - (1 - 1e-3) ** 8
    expected = p_byte * c.sent
    assert abs(c.corrupted - expected) < 6 * np.sqrt(expected)
    # Corrupted bytes of an all-zero stream are exactly the non-zero ones.
    assert sum(1 for x in out if x) == c.corrupted


def test_outage_drops_everything_inside_the_interval() -> None:
    wire = WireModel(LinkSettings(outages=((0.5, 1.0),)))
    out, _ = _run_wire(wire, bytes(11_520 * 2), chunk=1000)
    assert wire.counters.dropped == pytest.approx(0.5 * 11_520, abs=2)
    assert len(out) == wire.counters.sent


@pytest.mark.parametrize(
    "kw", [{"loss_prob": 1.5}, {"ber": -1.0}, {"latency_s": -0.1}, {"outages": ((2.0, 1.0),)}, {"baud": 0}]
)
def test_bad_settings_are_rejected_by_name(kw: dict[str, object]) -> None:
    with pytest.raises(ConfigError) as err:
        LinkSettings(**kw)  # type: ignore[arg-type]
    assert next(iter(kw)) in str(err.value)


def test_missing_device_is_a_link_error_with_status_2(tmp_path: Path) -> None:
    with pytest.raises(LinkError) as err:
        open_serial(str(tmp_path / "ttyNOPE"))
    assert "does not exist" in str(err.value)
    assert err.value.exit_status == 2


@pytest.mark.integration
def test_busy_port_is_a_link_error() -> None:
    with SerialLinkRelay(1) as relay:
        path = relay.paths()[0]["ground"]
        with open_serial(path):
            with pytest.raises(LinkError) as err:
                open_serial(path)
        assert "busy" in str(err.value)


@pytest.mark.integration
def test_pymavlink_opens_the_pty_like_a_serial_port() -> None:
    from pymavlink import mavutil

    with SerialLinkRelay(1, LinkSettings(latency_s=0.01)) as relay:
        relay.start()
        p = relay.paths()[0]
        ground = mavutil.mavlink_connection(p["ground"], baud=115200, source_system=255)
        air = mavutil.mavlink_connection(p["air"], baud=115200, source_system=1)
        try:
            got = None
            for _ in range(20):
                ground.mav.heartbeat_send(6, 8, 0, 0, 0)
                got = air.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
                if got is not None:
                    break
            assert got is not None and got.get_srcSystem() == 255
            air.mav.statustext_send(6, b"hello ground")
            msg = ground.recv_match(type="STATUSTEXT", blocking=True, timeout=2.0)
            assert msg is not None and msg.text == "hello ground"
        finally:
            ground.close()
            air.close()
        st = relay.status()["links"][0]
        assert st["up"]["offered"] > 0 and st["down"]["sent"] > 0


@pytest.mark.integration
@pytest.mark.parametrize("speedup", [1.0, 5.0])
def test_throughput_through_pty_relay_process_is_11520_b_s(tmp_path: Path, speedup: float) -> None:
    """Saturate ground->air for a few seconds; the relay's counters over its own clock give the rate.

    With ``--speedup 5`` the rate is the same in link time, and link time runs ~5x faster than the wall clock.
    """
    lp = spawn_link_process(tmp_path, 1, LinkSettings(), status_period_s=0.1 * speedup, speedup=speedup)
    stop = threading.Event()
    received = bytearray()
    try:
        p = lp.links[0]
        tx, rx = open_serial(p["ground"]), open_serial(p["air"])
        block = bytes(range(256)) * 16

        def writer() -> None:
            while not stop.is_set():
                tx.write(block)

        def reader() -> None:
            import select

            while not stop.is_set():
                select.select([rx.fileno()], [], [], 0.05)
                received.extend(rx.read(65536))

        threads = [threading.Thread(target=writer, daemon=True), threading.Thread(target=reader, daemon=True)]
        for th in threads:
            th.start()

        def snapshot() -> tuple[float, int]:
            for _ in range(50):
                try:
                    st = lp.status()
                    return float(st["t_s"]), int(st["links"][0]["up"]["offered"])
                except (OSError, ValueError, KeyError):
                    time.sleep(0.02)
            raise AssertionError("no status from relay")

        time.sleep(1.0)  # let the link saturate
        t1, b1 = snapshot()
        w1 = time.monotonic()
        time.sleep(3.0)
        t2, b2 = snapshot()
        w2 = time.monotonic()
        stop.set()
        rate = (b2 - b1) / (t2 - t1)
        ratio = (t2 - t1) / (w2 - w1)
        print(f"speedup {speedup:g}: throughput {rate:.1f} B/s over {t2 - t1:.2f} s of link time; link time / wall {ratio:.2f}")
        for th in threads:
            th.join(timeout=2.0)
        tx.close()
        rx.close()
        assert rate == pytest.approx(11_520.0, rel=0.02)
        assert 0.8 * speedup < ratio < 1.2 * speedup  # status-file sampling jitter only
    finally:
        stop.set()
        final = lp.stop()
    up = final["links"][0]["up"]
    assert up["dropped"] == 0 and up["corrupted"] == 0
    # What arrived is an in-order prefix of the written stream.
    pattern = bytes(range(256)) * ((len(received) // 256) + 2)
    assert bytes(received) == pattern[: len(received)]


@pytest.mark.integration
def test_relay_on_a_manual_clock_paces_and_delays_in_link_time() -> None:
    """Driven step by step on a ManualClock: 2,304 bytes take 0.2 s of link time, plus the 50 ms latency."""
    clock = ManualClock(50.0)
    with SerialLinkRelay(1, LinkSettings(latency_s=0.05), clock=clock) as relay:
        p = relay.paths()[0]
        tx, rx = open_serial(p["ground"]), open_serial(p["air"])
        try:
            data = bytes(range(256)) * 9
            assert tx.write(data) == len(data)
            got, first, last = bytearray(), None, None
            for _ in range(400):  # 0.4 s of link time in 1 ms steps
                clock.advance(0.001)
                t = relay.step()
                time.sleep(0.0005)  # let the kernel move the bytes through the ptys
                chunk = rx.read(65536)
                if chunk:
                    first = t if first is None else first
                    last = t
                    got.extend(chunk)
            assert bytes(got) == data
            assert first is not None and last is not None
            assert 0.05 <= first < 0.06  # latency, then the first ~2 ms delivery group
            assert last == pytest.approx(len(data) / 11_520.0 + 0.05, abs=0.004)
            assert relay.status()["links"][0]["up"]["wire_time_s"] == pytest.approx(len(data) / 11_520.0, abs=0.002)
        finally:
            tx.close()
            rx.close()


@pytest.mark.parametrize("bad", ["0", "-2", "100.5", "nan"])
def test_bad_link_speedup_is_a_one_line_error_with_status_2(bad: str) -> None:
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "sitl_scenarios.serial_link", "--speedup", bad],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--speedup" in lines[0] and "0 < K <= 100" in lines[0]


# ------------------------------------------------------------------ issue 12, defect 7: a port lost at run time
def test_a_lost_serial_port_is_reopened_with_back_off(tmp_path: Path) -> None:
    """Real ptys behind a udev-style symlink: the 'radio' goes away, the link survives, comes back on the new device."""
    import tty

    from onboard.link.links import RECONNECT_MIN_S, ReconnectingLink, open_ground_link

    now = [0.0]
    radio = tmp_path / "radio"
    m1, s1 = os.openpty()
    tty.setraw(m1)
    radio.symlink_to(os.ttyname(s1))
    link = ReconnectingLink(str(radio), 115_200, open_ground_link, clock=lambda: now[0])
    os.close(s1)  # only the link holds the slave now
    try:
        os.write(m1, b"hello")
        got = b""
        for _ in range(100):  # bounded wait for the pty to deliver
            got += link.read()
            if got == b"hello":
                break
            time.sleep(0.01)
        assert got == b"hello"
        os.close(m1)  # the radio is unplugged / the relay killed
        assert link.read() == b"" and link.write(b"lost") == 0  # no exception: the program keeps running
        assert not link.connected and link.failures == 1
        radio.unlink()
        m2, s2 = os.openpty()
        tty.setraw(m2)
        radio.symlink_to(os.ttyname(s2))  # the device is back (under a new pty)
        os.close(s2)
        assert link.read() == b""  # too early: the back-off has not elapsed
        assert link.reconnects == 0
        now[0] += RECONNECT_MIN_S
        link.read()
        assert link.connected and link.reconnects == 1
        link.write(b"back")
        got = b""
        for _ in range(100):
            got += os.read(m2, 64)
            if got == b"back":
                break
        assert got == b"back"
        os.close(m2)
    finally:
        link.close()


def test_the_first_open_of_a_missing_port_stays_a_configuration_error(tmp_path: Path) -> None:
    from onboard.link.links import ReconnectingLink

    with pytest.raises(LinkError) as err:
        ReconnectingLink(str(tmp_path / "ttyUSB9"))
    assert err.value.exit_status == 2
