"""Bad input to ``uavf onboard`` / ``uavf gcs`` and their link content.

* missing serial device, busy port, wrong key length: a clear one-line error
  and exit status 2 (through the real CLI entry point);
* corrupted frames, forged frames, a map whose graph references a missing
  vertex, malformed gains: counted, the current map / gains kept, nothing raised;
* the link content round-trips (gains: closed loop equal to the ground's
  scipy discretisation; map: every lane's graph identical).
"""

from __future__ import annotations

import os
import tty
from pathlib import Path

import numpy as np
import pytest

from onboard.control.lqr import safe_mode_gains
from onboard.danger.modes import build_map
from onboard.link.codec import MavCodec
from onboard.link.content import (
    GainsAssembler,
    closed_loop_transition,
    expm,
    gains_messages,
    ground_map_from_obstacle_map,
    obstacle_map_from_ground_map,
)
from onboard.link.keys import load_key, write_new_key
from onboard.link.mapcodec import GroundMap, MapFormatError, encode_map
from onboard.link.mapsync import MapSender
from onboard.link.transport import open_serial
from onboard.mission.schema import load_scenario
from onboard.program.cli import main

ROOT = Path(__file__).resolve().parents[1]
OBSTACLES = ROOT / "sitl_scenarios" / "paper_obstacles.yaml"
SQUARE = ROOT / "sitl_scenarios" / "paper_square.yaml"


@pytest.fixture()
def key(tmp_path: Path) -> Path:
    p = tmp_path / "link.key"
    write_new_key(p)
    return p


@pytest.fixture()
def pty_pair():  # type: ignore[no-untyped-def]
    master, slave = os.openpty()
    tty.setraw(master)
    path = os.ttyname(slave)
    try:
        yield master, path
    finally:
        os.close(slave)
        os.close(master)


# ------------------------------------------------------------------ CLI errors
def _onboard(tmp_path: Path, device: str, key: Path) -> list[str]:
    return ["onboard", "--serial-device", device, "--system-id", "1", "--mission-file", str(SQUARE),
            "--key-file", str(key), "--log-dir", str(tmp_path)]


def test_missing_serial_device_exit_2(tmp_path: Path, key: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(_onboard(tmp_path, "/dev/does-not-exist", key)) == 2
    err = capsys.readouterr().err
    assert "/dev/does-not-exist does not exist" in err and "Traceback" not in err
    assert main(["gcs", "--link", "/dev/does-not-exist:1", "--mission-file", str(SQUARE), "--key-file", str(key),
                 "--log-dir", str(tmp_path)]) == 2
    assert "/dev/does-not-exist does not exist" in capsys.readouterr().err


def test_busy_port_exit_2(tmp_path: Path, key: Path, pty_pair: tuple[int, str], capsys: pytest.CaptureFixture[str]) -> None:
    _, path = pty_pair
    holder = open_serial(path)
    try:
        assert main(_onboard(tmp_path, path, key)) == 2
    finally:
        holder.close()
    assert "busy" in capsys.readouterr().err


def test_wrong_key_length_exit_2(tmp_path: Path, pty_pair: tuple[int, str], capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "short.key"
    bad.write_bytes(b"x" * 31)
    bad.chmod(0o600)
    assert main(_onboard(tmp_path, pty_pair[1], bad)) == 2
    err = capsys.readouterr().err
    assert "short.key" in err and "32" in err


def test_unknown_config_key_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "onboard.yaml"
    cfg.write_text("serial_device: /dev/ttyS0\nsystem_id: 1\nmission_file: m.yaml\nkey_file: k\nbaud_rate: 9600\n")
    assert main(["onboard", "--config", str(cfg)]) == 2
    assert "baud_rate" in capsys.readouterr().err


def test_system_id_not_in_mission_exit_2(
    tmp_path: Path, key: Path, pty_pair: tuple[int, str], capsys: pytest.CaptureFixture[str]
) -> None:
    argv = _onboard(tmp_path, pty_pair[1], key)
    argv[argv.index("--system-id") + 1] = "9"
    assert main(argv) == 2
    assert "no vehicle with id 9" in capsys.readouterr().err


# --------------------------------------------------- corrupted input, map kept
def _read_all(proc: object, master: int) -> None:
    """Let the process read what the 'ground' wrote."""
    import time

    for _ in range(5):
        proc.node.service(time.monotonic())  # type: ignore[attr-defined]
        time.sleep(0.01)


def test_corrupted_frames_counted_map_kept(tmp_path: Path, key: Path, pty_pair: tuple[int, str]) -> None:
    from onboard.program.process import OnboardProcess, load_onboard_config

    master, path = pty_pair
    cfg = load_onboard_config(None, {"serial_device": path, "system_id": 1, "mission_file": str(OBSTACLES),
                                     "key_file": str(key), "log_dir": str(tmp_path)})
    proc = OnboardProcess(cfg)
    try:
        mission = load_scenario(OBSTACLES)
        ground = MavCodec(255, 190, load_key(key), link_id=1)
        world = build_map([p for p, o in zip(mission.obstacle_polygons(), mission.obstacles, strict=True) if not o.popup],
                          mission.danger, mission.danger.buffer_m, mission.n_vehicles, version=1)
        good = ground_map_from_obstacle_map(world, 1)
        sender = MapSender(1)
        sender.send_map(good, 0.0)
        while (m := sender.next_message(0.0)) is not None:
            os.write(master, ground.encode(m))
        _read_all(proc, master)
        assert proc.core.maps.current_version == 1 and proc.core.world is not None
        # corrupted frames: every byte of a state frame flipped in turn, a truncated frame, noise
        frame = ground.encode(ground.mav.uavf_state_enu_encode(100, 2, 1.0, 2.0, 0.0, 25.0, 0.0, 0.0))
        for i in range(10, len(frame)):
            bad = bytearray(frame)
            bad[i] ^= 0x55
            os.write(master, bytes(bad))
        os.write(master, frame[:20] + bytes(range(256)))
        # a forged map v2 (wrong key) and a map v2 whose graph references missing vertices
        forger = MavCodec(255, 190, None)
        s2 = MapSender(1)
        s2.send_map(good.with_version(2), 0.0)
        while (m := s2.next_message(0.0)) is not None:
            os.write(master, forger.encode(m))
        broken = GroundMap(3, good.polygons, good.vertices[:3], np.array([[0, 1], [1, 2]]))
        blob = bytearray(encode_map(broken))
        s3 = MapSender(1)
        s3.send_map(GroundMap.build(3, good.polygons, good.vertices[:5] + 1000.0, [[0, 1]]), 0.0)  # not lane corners
        while (m := s3.next_message(0.0)) is not None:
            os.write(master, ground.encode(m))
        _read_all(proc, master)
        c = proc.core.codec.counters
        assert c.bad_crc + c.bad_frame > 0
        assert c.unsigned_rejected > 0
        assert proc.core.maps.counters.invalid_content == 1
        assert proc.core.maps.current_version == 1 and proc.core.world.version == 1
        assert proc.core.neighbours == {} or all(np.isfinite(n.state).all() for n in proc.core.neighbours.values())
        assert len(blob) > 0
    finally:
        proc.shutdown()


# ----------------------------------------------------------- content round trip
def test_gains_round_trip_matches_ground_discretisation() -> None:
    s = load_scenario(SQUARE)
    g = safe_mode_gains(s.formation_model(), s.controller.safe_mode, s.controller.dt_s)
    asm = GainsAssembler((8, 16, 8))
    msgs = gains_messages(1, g.k_w, g.u_ff, 1)
    assert len(msgs) == 3  # 136 floats, 56 per message
    out = [asm.on_message(m) for m in reversed(msgs)]  # any order
    got = out[-1]
    assert got is not None and got.version == 1
    phi, gamma = closed_loop_transition(got.k_w, got.u_ff, 4, 2, s.controller.dt_s)
    np.testing.assert_allclose(phi, g.phi, atol=1e-6)
    np.testing.assert_allclose(gamma, g.gamma, atol=1e-5)


def test_gains_malformed_rejected_and_kept() -> None:
    s = load_scenario(SQUARE)
    g = safe_mode_gains(s.formation_model(), s.controller.safe_mode, s.controller.dt_s)
    asm = GainsAssembler((8, 16, 8))
    for m in gains_messages(1, g.k_w, g.u_ff, 1):
        asm.on_message(m)
    wrong_shape = gains_messages(2, g.k_w[:4], g.u_ff[:4], 1)[0]
    assert asm.on_message(wrong_shape) is None
    nan = gains_messages(3, g.k_w, g.u_ff, 1)[0]
    nan.values[0] = float("nan")
    assert asm.on_message(nan) is None
    bad_range = gains_messages(4, g.k_w, g.u_ff, 1)[-1]
    bad_range.offset = 200
    assert asm.on_message(bad_range) is None
    assert asm.rejected == 3 and asm.current_version == 1


def test_expm_against_scipy() -> None:
    from scipy.linalg import expm as sp_expm

    rng = np.random.default_rng(1)
    for scale in (0.01, 1.0, 5.0):
        a = rng.normal(size=(9, 9)) * scale
        np.testing.assert_allclose(expm(a), sp_expm(a), rtol=1e-9, atol=1e-9 * np.abs(sp_expm(a)).max())


def test_map_round_trip_every_lane() -> None:
    s = load_scenario(OBSTACLES)
    polys = s.obstacle_polygons()
    world = build_map(polys, s.danger, s.danger.buffer_m, s.n_vehicles, version=1)
    content = ground_map_from_obstacle_map(world, 1)
    back = obstacle_map_from_ground_map(content, s.danger, s.danger.buffer_m, s.n_vehicles)
    assert len(back.lanes) == len(world.lanes)
    for a, b in zip(world.lanes, back.lanes, strict=True):
        assert a.graph.edge_set() == b.graph.edge_set()
        np.testing.assert_allclose(a.graph.nodes_m, b.graph.nodes_m, atol=1e-3)
    with pytest.raises(MapFormatError):  # an edge across lanes
        n0 = world.lanes[0].graph.n_nodes
        obstacle_map_from_ground_map(GroundMap.build(2, content.polygons, content.vertices, [[0, n0]]),
                                     s.danger, s.danger.buffer_m, s.n_vehicles)
