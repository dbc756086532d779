"""MAVLink 2 signing on the ground link: key files, forged / unsigned / replayed frames, no key in logs."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import pytest

from onboard.errors import ConfigError
from onboard.link.codec import MavCodec
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.keys import KEY_LEN, KeyFileError, SigningKey, load_key, write_new_key
from onboard.link.tlog import TlogWriter


class Clock:
    def __init__(self, t: float = 1.7e9) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


@pytest.fixture()
def key(tmp_path: Path) -> SigningKey:
    return write_new_key(tmp_path / "link.key")


def _cmd(codec: MavCodec) -> bytes:
    return codec.encode(codec.mav.command_long_encode(1, 191, mavlink.MAV_CMD_UAVF_SET_FLIGHT_MODE, 0, 1, 0, 0, 0, 0, 0, 0))


def test_key_file_roundtrip_and_permissions(tmp_path: Path, key: SigningKey) -> None:
    p = tmp_path / "link.key"
    assert p.stat().st_size == KEY_LEN and (p.stat().st_mode & 0o077) == 0
    assert load_key(p) == key
    with pytest.raises(KeyFileError):
        write_new_key(p)  # never overwrites


@pytest.mark.parametrize("n", [0, 16, 31, 33, 64, 65])
def test_wrong_length_key_file_is_a_typed_error_naming_the_file(tmp_path: Path, n: int) -> None:
    p = tmp_path / f"bad{n}.key"
    p.write_bytes(os.urandom(n))
    with pytest.raises(KeyFileError) as err:
        load_key(p)
    assert isinstance(err.value, ConfigError) and err.value.exit_status == 2
    assert str(p) in str(err.value) and f"got {n}" in str(err.value)


def test_missing_key_file(tmp_path: Path) -> None:
    with pytest.raises(KeyFileError, match="nope.key"):
        load_key(tmp_path / "nope.key")


def test_key_never_in_repr_logs_or_tlog(tmp_path: Path, key: SigningKey, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG)
    loaded = load_key(tmp_path / "link.key")
    secret = loaded.secret
    assert secret.hex() not in repr(loaded) and str(secret) not in str(loaded)
    with TlogWriter(tmp_path / "g.tlog") as tlog:
        g = MavCodec(255, 190, loaded, tlog=tlog)
        a = MavCodec(1, 191, loaded)
        for i in range(50):
            frame = g.encode(g.mav.uavf_state_enu_encode(i, 2, 1, 2, 3, 4, 5, 6))
            assert a.feed(frame)
        g.feed(b"\xfd" + os.urandom(300))  # provoke rejections and their log lines
    blob = (tmp_path / "g.tlog").read_bytes()
    assert secret not in blob and secret.hex().encode() not in blob
    text = caplog.text
    assert secret.hex() not in text and repr(secret) not in text
    with pytest.raises(TypeError):
        import pickle

        pickle.dumps(loaded)


def test_tlog_is_readable_by_pymavlink(tmp_path: Path, key: SigningKey) -> None:
    from pymavlink import mavutil

    with TlogWriter(tmp_path / "g.tlog") as tlog:
        g = MavCodec(255, 190, key, tlog=tlog)
        for _i in range(5):
            g.encode(g.mav.heartbeat_encode(6, 8, 0, 0, 0))
    m = mavutil.mavlink_connection(str(tmp_path / "g.tlog"))
    got = [m.recv_match(type="HEARTBEAT") for _ in range(5)]
    assert all(x is not None for x in got)


def test_signed_frames_accepted_forged_and_unsigned_rejected(key: SigningKey) -> None:
    clock = Clock()
    g, a = MavCodec(255, 190, key, clock=clock), MavCodec(1, 191, key, clock=clock)
    assert len(a.feed(_cmd(g))) == 1
    # Wrong key: a forger without the key.
    forger = MavCodec(255, 190, SigningKey(os.urandom(32)), clock=clock)
    assert a.feed(_cmd(forger)) == []
    # Tampered payload with the CRC recomputed would still fail the signature: flip a payload
    # bit and fix the CRC.
    frame = bytearray(_cmd(g))
    frame[14] ^= 0x01
    from pymavlink.generator.mavcrc import x25crc

    crc = x25crc(bytes(frame[1 : 10 + frame[1]]))
    crc.accumulate(bytes([mavlink.MAVLink_command_long_message.crc_extra]))
    frame[10 + frame[1] : 12 + frame[1]] = crc.crc.to_bytes(2, "little")
    assert a.feed(bytes(frame)) == []
    # Unsigned command and unsigned map fragment.
    plain = MavCodec(255, 190, None, clock=clock)
    assert a.feed(_cmd(plain)) == []
    assert a.feed(plain.encode(plain.mav.uavf_map_fragment_encode(1, 191, 1, 0, 1, [0] * 240))) == []
    c = a.counters
    assert c.frames_ok == 1 and c.bad_signature == 2 and c.unsigned_rejected == 2 and c.security_rejects == 4


def test_unsigned_radio_status_allowed_but_commands_never(key: SigningKey) -> None:
    plain = MavCodec(3, 68, None)
    a = MavCodec(1, 191, key, allow_unsigned={mavlink.MAVLINK_MSG_ID_RADIO_STATUS, mavlink.MAVLINK_MSG_ID_COMMAND_LONG})
    assert len(a.feed(plain.encode(plain.mav.radio_status_encode(200, 190, 50, 10, 10, 0, 0)))) == 1
    assert a.feed(_cmd(plain)) == []  # COMMAND_LONG stays in NEVER_UNSIGNED
    assert a.counters.unsigned_accepted == 1 and a.counters.unsigned_rejected == 1


def test_replayed_frames_rejected_by_timestamp(key: SigningKey) -> None:
    clock = Clock()
    g, a = MavCodec(255, 190, key, clock=clock), MavCodec(1, 191, key, clock=clock)
    first = _cmd(g)
    second = _cmd(g)
    assert len(a.feed(first)) == 1
    assert len(a.feed(second)) == 1
    assert a.feed(first) == [] and a.feed(second) == []  # replays
    assert a.counters.replayed == 2
    # A recording from more than a minute ago, replayed to a fresh receiver: rejected too.
    old = _cmd(MavCodec(255, 190, key, clock=Clock(clock.t - 120.0)))
    fresh = MavCodec(1, 191, key, clock=clock)
    assert fresh.feed(old) == [] and fresh.counters.replayed == 1


def test_forged_frame_cannot_poison_the_replay_window(key: SigningKey) -> None:
    """A forged frame with a far-future timestamp must not make genuine frames look replayed."""
    clock = Clock()
    g, a = MavCodec(255, 190, key, clock=clock), MavCodec(1, 191, key, clock=clock)
    forger = MavCodec(255, 190, SigningKey(os.urandom(32)), clock=Clock(clock.t + 1e6))
    assert a.feed(_cmd(forger)) == []
    assert len(a.feed(_cmd(g))) == 1


# ------------------------------------------------------------------ issue 12, weakness 12b
def test_all_zero_key_is_refused_unless_insecure(tmp_path: Path) -> None:
    p = tmp_path / "zero.key"
    p.write_bytes(bytes(KEY_LEN))
    p.chmod(0o600)
    with pytest.raises(KeyFileError, match="all zero") as err:
        load_key(p)
    assert err.value.exit_status == 2 and "zero.key" in str(err.value)
    assert load_key(p, insecure=True).secret == bytes(KEY_LEN)


@pytest.mark.parametrize("mode", [0o644, 0o604, 0o640, 0o660])
def test_key_file_readable_by_others_is_refused_unless_insecure(tmp_path: Path, mode: int) -> None:
    p = tmp_path / "open.key"
    p.write_bytes(os.urandom(KEY_LEN))
    p.chmod(mode)
    with pytest.raises(KeyFileError, match="chmod 600"):
        load_key(p)
    assert len(load_key(p, insecure=True).secret) == KEY_LEN


def _main_err(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    from onboard.program.cli import main

    status = main(argv)
    return status, capsys.readouterr().err


ROOT = Path(__file__).resolve().parents[1]


def test_programs_refuse_an_open_key_file_with_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "open.key"
    p.write_bytes(os.urandom(KEY_LEN))
    p.chmod(0o644)
    mission = str(ROOT / "sitl_scenarios" / "paper_square.yaml")
    status, err = _main_err(["onboard", "--serial-device", "/dev/null", "--system-id", "1", "--mission-file", mission,
                             "--key-file", str(p), "--log-dir", str(tmp_path)], capsys)
    assert status == 2 and "open.key" in err and "--insecure-key" in err and "Traceback" not in err
    status, err = _main_err(["gcs", "--link", "/dev/null:1", "--mission-file", mission, "--key-file", str(p),
                             "--log-dir", str(tmp_path)], capsys)
    assert status == 2 and "open.key" in err and "--insecure-key" in err and "Traceback" not in err
    # with --insecure-key the key passes and the next check (the serial port /dev/null) fails instead
    status, err = _main_err(["onboard", "--serial-device", str(tmp_path / "nope"), "--system-id", "1",
                             "--mission-file", mission, "--key-file", str(p), "--log-dir", str(tmp_path),
                             "--insecure-key"], capsys)
    assert status == 2 and "nope" in err and "open.key" not in err


def test_operator_token_file_rules(tmp_path: Path) -> None:
    from onboard.link.keys import load_token

    p = tmp_path / "op.token"
    p.write_text("short\n")
    p.chmod(0o600)
    with pytest.raises(KeyFileError, match="at least 16"):
        load_token(p)
    p.write_text("0123456789abcdef0123\n")
    assert load_token(p) == "0123456789abcdef0123"
    p.chmod(0o644)
    with pytest.raises(KeyFileError, match="chmod 600"):
        load_token(p)
    assert load_token(p, insecure=True) == "0123456789abcdef0123"


# ------------------------------------------------------------------ issue 13: the quantised state pack
def _pack_frame(codec: MavCodec, n: int = 5) -> bytes:
    from onboard.link.statepack import pack

    states = [mavlink.MAVLink_uavf_state_enu_message(100, 2 + k, 10.0 * k, 5.0, 0.0, 25.0, 0.0, 0.0, 0.1, -0.2, 0.0)
              for k in range(n)]
    msg, used = pack(states)
    assert len(used) == n
    return codec.encode(msg)


def test_state_packs_are_signed_verified_and_replay_checked(key: SigningKey) -> None:
    from onboard.link.endpoint import LinkEndpoint

    clock = Clock()
    g = MavCodec(255, 190, key, link_id=3, clock=clock)
    uav = LinkEndpoint(MavCodec(3, 191, key, link_id=3, clock=clock))
    first = _pack_frame(g)
    assert first[2] & mavlink.MAVLINK_IFLAG_SIGNED and len(uav.receive(first)) == 5
    assert uav.receive(first) == []  # replayed: none of its states
    # forged (another key), tampered (a state's byte flipped), unsigned even where the receiver allows unsigned ids
    assert uav.receive(_pack_frame(MavCodec(255, 190, SigningKey(os.urandom(32)), link_id=3, clock=clock))) == []
    bad = bytearray(_pack_frame(g))
    bad[40] ^= 0x10  # a state's byte flipped and the CRC made good again: only the signature catches it
    from pymavlink.generator.mavcrc import x25crc

    crc = x25crc(bytes(bad[1 : 10 + bad[1]]))
    crc.accumulate(bytes([mavlink.MAVLink_uavf_state_pack_message.crc_extra]))
    bad[10 + bad[1] : 12 + bad[1]] = crc.crc.to_bytes(2, "little")
    assert uav.receive(bytes(bad)) == []
    lax = LinkEndpoint(MavCodec(3, 191, key, link_id=3, clock=clock, allow_unsigned={
        mavlink.MAVLINK_MSG_ID_UAVF_STATE_PACK, mavlink.MAVLINK_MSG_ID_UAVF_STATE_BATCH}))
    plain = MavCodec(255, 190, None)
    assert lax.receive(_pack_frame(plain)) == []
    # recorded on UAV 3's link, replayed on UAV 4's: refused (the link id is signed)
    other = LinkEndpoint(MavCodec(4, 191, key, link_id=4, clock=clock))
    assert other.receive(first) == []
    c = uav.codec.counters
    assert c.replayed == 1 and c.bad_signature == 2 and lax.codec.counters.unsigned_rejected == 1
    assert other.codec.counters.replayed == 1
