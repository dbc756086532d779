"""Map delivery through the simulated serial link (pty pair + paced, impaired relay), real time.

The ground end (signed :class:`MavCodec`, :class:`LinkScheduler`,
:class:`MapSender`) and the UAV end (:class:`MapReceiver` with the onboard
validator, i.e. :func:`obstacle_map_from_ground_map`, plus its acks through
its own scheduler) talk over one :class:`SerialLinkRelay` link at 11,520 B/s.
Time = from ``send_map`` to the UAV's ``MapApplied`` (content verified and
rebuilt into an ObstacleMap).  Cases: full map of 7 and 100 obstacles (random
non-overlapping squares, 4 lanes as for the paper's 4 UAVs, of which UAV 2
receives the two it flies on, lanes 0 and 1), pop-up obstacle on a
30-obstacle map (the raw obstacle, derived on board and checked by the
whole-map CRC, as the programs do; baseline in the same run: the graph delta).  Each clean and with 5 % frame loss (per-byte
loss 1 - 0.95^(1/270) for 270-byte frames) + 1e-4 BER; ratio impaired / clean
(baseline measured in the same run).  Targets: 0.25 s, 3 s, 0.5 s.

Usage: ``python bench/bench_map_delivery.py [--repeats N]``; writes ``bench/results/map_delivery.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from onboard.danger.avoidance import DangerSettings
from onboard.danger.modes import ObstacleMap, add_obstacle, build_map
from onboard.geometry.planar import ConvexPolygon
from onboard.link.codec import MavCodec
from onboard.link.content import (
    derive_obstacle_map,
    float32_polygon,
    ground_map_from_obstacle_map,
    lanes_for_uav,
    obstacle_map_from_ground_map,
)
from onboard.link.keys import SigningKey
from onboard.link.mapcodec import GroundMap, ObstacleDelta
from onboard.link.mapsync import MapApplied, MapReceiver, MapSender
from onboard.link.scheduler import LinkScheduler
from onboard.link.transport import open_serial
from sitl_scenarios.serial_link import LinkSettings, SerialLinkRelay

BUFFER_M = 4.0
LANES = 4
#: the receiving UAV (0-based): UAV 2 of 4 holds lanes 0 and 1, the larger per-UAV content
UAV_INDEX = 1
HELD = lanes_for_uav(UAV_INDEX)
#: its system id and link id (1-based, as ``uavf onboard`` / ``uavf gcs`` use them)
UAV_ID = UAV_INDEX + 1
TARGET_S = {"full_7": 0.25, "full_100": 3.0, "popup_30": 0.5, "popup_30_graph_delta": 0.5}


def scene(n: int, seed: int) -> list[ConvexPolygon]:
    """``n`` random 40-80 m squares in a field of density ~0.1, at least 40 m apart."""
    rng = np.random.default_rng(seed)
    side = np.sqrt(n * 60.0**2 / 0.1)
    out: list[ConvexPolygon] = []
    centres: list[np.ndarray] = []
    while len(out) < n:
        c = rng.uniform(0, side, 2)
        s = rng.uniform(40, 80)
        if all(np.max(np.abs(c - d)) > (s + 80) / 2 + 40 for d in centres):
            centres.append(c)
            out.append(float32_polygon(ConvexPolygon.from_rectangle(c - s / 2, c + s / 2)))
    return out


def deliver(relay: SerialLinkRelay, ground_path: str, air_path: str, old_world: ObstacleMap | None, new_world: ObstacleMap,
            settings: DangerSettings, timeout_s: float = 30.0, popup: ConvexPolygon | None = None) -> tuple[float, int]:
    """Deliver ``new_world`` (the UAV holding ``old_world``); returns (seconds, blob bytes).

    With ``popup`` the ground sends only that raw obstacle and the UAV derives the new map
    (as ``uavf gcs`` / ``uavf onboard`` do); without, a graph delta or the full map.
    """
    key = SigningKey(bytes(range(32)))
    g_port, a_port = open_serial(ground_path), open_serial(air_path)
    try:
        # as the programs do: both ends of UAV i's link sign with link id i (and accept only it),
        # the UAV's system id is i
        gc, ac = MavCodec(255, 190, key, link_id=UAV_ID), MavCodec(UAV_ID, 191, key, link_id=UAV_ID)
        gs, as_ = LinkScheduler(gc.encode), LinkScheduler(ac.encode)
        sender = MapSender(1)
        validated: dict[int, ObstacleMap] = {}
        cur = None
        if old_world is not None:
            cur = ground_map_from_obstacle_map(old_world, 1, HELD)
            sender.acked_version = 1
            sender._maps[1] = cur  # the UAV already flies on v1 (delta base),
            sender._confirmed = {1}  # acknowledged APPLIED to this sender (only such a map is a delta base)
            validated[1] = obstacle_map_from_ground_map(cur, settings, BUFFER_M, LANES)

        def derive(base: GroundMap, d: ObstacleDelta) -> GroundMap:
            w = derive_obstacle_map(validated[1], tuple(ConvexPolygon(q) for q in d.add_polygons),
                                    settings, BUFFER_M, HELD, d.new_version)
            validated[d.new_version] = w
            return ground_map_from_obstacle_map(w, d.new_version, HELD)

        recv = MapReceiver(validator=lambda m: validated.__setitem__(
                               m.version, obstacle_map_from_ground_map(m, settings, BUFFER_M, LANES)),
                           current=cur, deriver=derive)
        gs.add_source(sender.next_message)
        as_.add_source(recv.next_message)
        content = ground_map_from_obstacle_map(new_world, 2, HELD)
        t0 = time.monotonic()
        sender.send_map(content, t0, derived=ObstacleDelta(1, 2, (popup.vertices_m,)) if popup is not None else None)
        blob = 0
        while time.monotonic() - t0 < timeout_s:
            now = time.monotonic()
            for f in gs.poll(now):
                g_port.write(f)
            for f in as_.poll(now):
                a_port.write(f)
            for m in ac.feed(a_port.read(8192)):
                for ev in recv.on_message(m, now):
                    if isinstance(ev, MapApplied):
                        blob = ev.blob_bytes
                        return time.monotonic() - t0, blob
            for m in gc.feed(g_port.read(8192)):
                if m.get_type() == "UAVF_MAP_ACK":
                    sender.on_ack(m, now)
            time.sleep(0.002)
        raise RuntimeError("map not delivered within the timeout")
    finally:
        g_port.close()
        a_port.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3, help="transfers per case and link condition")
    args = ap.parse_args()
    dz = DangerSettings()
    t = time.perf_counter()
    w7 = build_map(scene(7, 1), dz, BUFFER_M, LANES, version=1)
    w100 = build_map(scene(100, 2), dz, BUFFER_M, LANES, version=1)
    obs30 = scene(31, 3)
    w30 = build_map(obs30[:30], dz, BUFFER_M, LANES, version=1)
    w30p = add_obstacle(w30, obs30[30], dz, BUFFER_M)
    precompute_s = time.perf_counter() - t
    cases = {"full_7": (None, w7, None), "full_100": (None, w100, None), "popup_30": (w30, w30p, obs30[30]),
             "popup_30_graph_delta": (w30, w30p, None)}
    frame_loss = 0.05
    conditions = {
        "clean": LinkSettings(),
        "impaired": LinkSettings(loss_prob=1 - (1 - frame_loss) ** (1 / 270), ber=1e-4, seed=7),
    }
    results: dict[str, dict[str, Any]] = {}
    for cname, ls in conditions.items():
        for case, (old, new, popup) in cases.items():
            times, blob = [], 0
            for rep in range(args.repeats):
                s = LinkSettings(ls.baud, ls.bits_per_byte, ls.latency_s, ls.loss_prob, ls.ber, ls.outages, ls.seed + rep,
                                 ls.burst_s)
                with SerialLinkRelay(1, s) as relay:
                    relay.start()
                    p = relay.paths()[0]
                    dt, blob = deliver(relay, p["ground"], p["air"], old, new, dz, popup=popup)
                    relay.stop()
                times.append(dt)
            results.setdefault(case, {})[cname] = {"median_s": float(np.median(times)), "max_s": float(max(times)),
                                                   "times_s": times, "blob_bytes": blob}
    for case, r in results.items():
        clean, imp = r["clean"], r["impaired"]
        r["slowdown_impaired_vs_clean"] = imp["median_s"] / clean["median_s"]
        r["target_s"] = TARGET_S[case]
        r["target_met"] = imp["max_s"] <= TARGET_S[case] and clean["max_s"] <= TARGET_S[case]
        print(f"{case:9s} blob {clean['blob_bytes']:6d} B  clean median {clean['median_s']:.3f} s  "
              f"impaired median {imp['median_s']:.3f} s  slowdown x{r['slowdown_impaired_vs_clean']:.2f}  "
              f"target {TARGET_S[case]} s  {'met' if r['target_met'] else 'MISSED'}")
    out = {"benchmark": "map_delivery", "when": time.strftime("%Y-%m-%dT%H:%M:%S"), "machine": platform.platform(),
           "cpus": os.cpu_count(), "lanes": LANES, "lanes_sent": list(HELD), "ground_precompute_s": precompute_s,
           "graphs": {"7": repr(w7.lanes[0].graph), "30": repr(w30.lanes[0].graph), "100": repr(w100.lanes[0].graph)},
           "impairment": {"frame_loss": frame_loss, "byte_loss": conditions["impaired"].loss_prob, "ber": 1e-4},
           "cases": results}
    res = Path(__file__).resolve().parent / "results"
    res.mkdir(exist_ok=True)
    (res / "map_delivery.json").write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
