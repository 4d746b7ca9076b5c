"""`prl bench bundle`: what one message per agent host and phase would save against one message per UAV, the
question issue 21 left open (its goals were not met with per-UAV messages, and bundling was outside it).

The payload is one phase of real sensor messages: a team's world is placed, observed, and the first K UAVs' (one
host's share of the team) `Sensors` are made as the world makes them. The same content goes two ways through one
router on 127.0.0.1 to a receiver process:
- per UAV: K messages on K keys, as today (`Node.prepare`, `put_all`); the receiver drains a wildcard FIFO with
  its keys declared and checks each with the compiled codec (`Sensors.wire`) and its run, as `Node.receive` does;
- bundled: one message of the K rows as flat arrays in msgpack bin fields (`SensorsBundle`) with per-row counts;
  the receiver decodes it with a typed msgspec decoder and checks every bound, length and order in a few numpy
  passes (the same strictness as `Sensors`).
Each side's CPU is its process's (zenoh's threads included), and the router's from /proc, per phase of K UAVs.
The bundle format is this benchmark's only: nothing else sends it.

`python -m prl.bench.bundle ENDPOINT SCENARIO K BURSTS OUT.json` is the receiver.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import zenoh

from common import keys
from common.config import load_scenario
from common.errors import ScenarioError
from common.messages import VERSION, Limits, MessageError, Sensors, encoded_once
from common.observation import MOVE
from common.rng import make_rng
from common.zenoh_config import load_config
from common.zenoh_session import open_session
from prl.bench.cpu import cpu_s, drain_timed, stat_file
from prl.bench.report import report
from prl.runtime.launch import launch, stop_all, wait_alive
from world.dynamics import World
from world.sensors import listings, observe

RECEIVE_TIMEOUT_S = 60.0
RUN = "bundlebench"        # the run id of every message, and so of every key
BUNDLE_KEY = f"{keys.PREFIX}/{RUN}/bundle"
ALIVE_KEY = f"{keys.PREFIX}/{RUN}/bench-alive"
BURST_GAP_S = 0.02          # between a sender's bursts: each burst is one phase, sent back to back


class SensorsBundle(msgspec.Struct, forbid_unknown_fields=True):
    """K UAVs' sensor messages of one phase in one: every array little-endian in a bin field, rows by counts."""

    v: int
    run: str
    sender: str
    step: int
    seq: int
    sim_time: float
    wall_time: float
    phase: str
    mode: str
    episode: int
    uavs: bytes             # int64 (K,): the UAV ids, ascending
    own_pos: bytes          # float64 (K, 2)
    uav_counts: bytes       # int64 (K,): sensed peers per row
    uav_ids: bytes          # int64 (sum of uav_counts,)
    uav_pos: bytes          # float64 (sum of uav_counts, 2)
    target_counts: bytes    # int64 (K,)
    target_ids: bytes       # int64 (sum of target_counts,)
    target_pos: bytes       # float64 (sum of target_counts, 2)
    target_values: bytes    # float64 (sum of target_counts,)
    absent: list[int]


def bundle_of(obs: Any, k: int, header: tuple[str, str, int, int, float, float]) -> bytes:
    """The first k rows of a batched observation as one SensorsBundle, from its arrays (no per-row Python)."""
    peers, targets = obs.uav_seen[:k], obs.target_seen[:k]
    return msgspec.msgpack.encode(SensorsBundle(
        VERSION, *header, MOVE, "train", int(obs.episode[0]), np.arange(1, k + 1, dtype=np.int64).tobytes(),
        obs.own_pos[:k].tobytes(), peers.sum(axis=1).astype(np.int64).tobytes(), obs.uav_ids[:k][peers].tobytes(),
        obs.uav_pos[:k][peers].tobytes(), targets.sum(axis=1).astype(np.int64).tobytes(),
        obs.target_ids[:k][targets].tobytes(), obs.target_pos[:k][targets].tobytes(),
        obs.target_values[:k][targets].tobytes(), []))


_DECODE = msgspec.msgpack.Decoder(SensorsBundle)


def check_bundle(payload: bytes, limits: Limits, run: str) -> dict[str, np.ndarray]:
    """The bundle decoded and checked as strictly as K `Sensors` (types, bounds, lengths, ascending ids)."""
    try:
        b = _DECODE.decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise MessageError(f"SensorsBundle: {exc}") from None
    if b.v != VERSION or b.run != run or b.phase != MOVE:
        raise MessageError("SensorsBundle: version, run or phase")
    arrays = {}
    for name, dtype in (("uavs", np.int64), ("own_pos", np.float64), ("uav_counts", np.int64), ("uav_ids", np.int64),
                        ("uav_pos", np.float64), ("target_counts", np.int64), ("target_ids", np.int64),
                        ("target_pos", np.float64), ("target_values", np.float64)):
        raw = getattr(b, name)
        if len(raw) % 8:
            raise MessageError(f"SensorsBundle.{name}: not whole {dtype.__name__}s")
        arrays[name] = np.frombuffer(raw, dtype=dtype)
    k = len(arrays["uavs"])
    peers, targets = arrays["uav_counts"], arrays["target_counts"]
    n, t, side = limits.n_uavs, limits.n_targets, limits.arena_side
    sizes_ok = (len(arrays["own_pos"]) == 2 * k and len(peers) == k == len(targets)
                and (peers >= 0).all() and (targets >= 0).all() and len(arrays["uav_ids"]) == peers.sum()
                and len(arrays["uav_pos"]) == 2 * peers.sum() and len(arrays["target_ids"]) == targets.sum()
                and len(arrays["target_pos"]) == 2 * targets.sum() and len(arrays["target_values"]) == targets.sum())
    if not sizes_ok:
        raise MessageError("SensorsBundle: lengths do not fit the counts")
    positions = np.concatenate([arrays["own_pos"], arrays["uav_pos"], arrays["target_pos"]])
    if not (((positions >= 0) & (positions <= side)).all() and (arrays["target_values"] >= 0).all()
            and np.isfinite(arrays["target_values"]).all()):
        raise MessageError("SensorsBundle: a position off the arena or a value below 0")
    for ids, counts, low, top in ((arrays["uavs"], np.array([k]), 1, n), (arrays["uav_ids"], peers, 0, n - 1),
                                  (arrays["target_ids"], targets, 0, t - 1)):
        if len(ids) and (ids.min() < low or ids.max() > top):
            raise MessageError("SensorsBundle: an id out of range")
        starts = np.cumsum(counts)[:-1]
        rising = np.diff(ids) > 0
        rising[starts[(starts > 0) & (starts < len(ids))] - 1] = True    # a row may start below the last one's end
        if not rising.all():
            raise MessageError("SensorsBundle: ids not ascending within a row")
    arrays["own_pos"] = arrays["own_pos"].reshape(k, 2)
    return arrays


def main(endpoint: str, scenario: str, k: int, bursts: int, out: Path) -> int:
    """The receiver: K * BURSTS per-UAV samples, then BURSTS bundles; its CPU for each, as JSON."""
    limits = Limits.of(load_scenario(scenario))
    session = open_session(load_config("client", connect=[endpoint]), "bundle", threading.Event())
    names = [session.declare_keyexpr(key) for key in [keys.sensors(RUN, j) for j in range(1, k + 1)]]
    one = session.declare_subscriber(keys.all_uavs(RUN, "sensors"), zenoh.handlers.FifoChannel(k * bursts + 16))
    whole = session.declare_subscriber(BUNDLE_KEY, zenoh.handlers.FifoChannel(bursts + 16))
    token = session.liveliness().declare_token(ALIVE_KEY)

    def check_one(sample: Any) -> None:
        struct = Sensors.wire(sample.payload.to_bytes(), limits)
        if struct.run != RUN or struct.sender != keys.sender_of(str(sample.key_expr)):
            raise MessageError("run or sender")

    got_one, cpu_one = drain_timed(one.handler, k * bursts, RECEIVE_TIMEOUT_S, check_one)
    got_whole, cpu_whole = drain_timed(whole.handler, bursts, RECEIVE_TIMEOUT_S,
                                       lambda sample: check_bundle(sample.payload.to_bytes(), limits, RUN))
    out.write_text(json.dumps({"per_uav_received": got_one, "bundles_received": got_whole,
                               "per_uav_cpu_s": cpu_one, "bundle_cpu_s": cpu_whole}))
    for entity in (token, whole, one, *names):
        entity.undeclare()
    session.close()
    return 0


def _send(bursts: int, put_burst: Any, router_stat: str) -> tuple[float, float]:
    """Sender and router CPU seconds per burst."""
    router_before, mine_before = cpu_s(router_stat), time.process_time()
    for _ in range(bursts):
        put_burst()
        time.sleep(BURST_GAP_S)
    time.sleep(0.2)                                   # the router's last forwarding
    return (time.process_time() - mine_before) / bursts, ((cpu_s(router_stat) or 0.0) - (router_before or 0.0)) / bursts


def bench_bundle(scenario: str = "team1000", k: int | None = None, bursts: int = 30) -> dict[str, float]:
    """Per phase of K UAVs (default half the team: one of two hosts): sender, router and receiver CPU for K
    per-UAV Sensors messages and for one bundle of the same rows, and their ratios."""
    from common.zenoh_session import ZenohTransport
    from prl.bench.distributed import bench_router

    s = load_scenario(scenario)
    k = k or max(1, s.world.n_uavs // 2)
    if not 1 <= k <= s.world.n_uavs:
        raise ScenarioError(f"--uavs {k}: {scenario} has {s.world.n_uavs} UAVs")
    world = World(s.world, s.model.move_step, [make_rng(s.run.seed, "world")])
    obs = observe(world, MOVE)
    rows = listings(world)[:k]
    absent = encoded_once([])
    figures: dict[str, float] = {}
    with bench_router() as router:
        out, log = router.folder / "bundle.json", router.folder / "bundle.log"
        receiver = launch([sys.executable, "-m", "prl.bench.bundle", router.endpoint, scenario, str(k), str(bursts),
                           str(out)], log)
        try:
            wait_alive(router.endpoint, ALIVE_KEY, receiver, log)
            transport = ZenohTransport(open_session(load_config("client", connect=[router.endpoint]), "sender",
                                                    threading.Event()))
            pubs = [transport.publisher(key) for key in [keys.sensors(RUN, j) for j in range(1, k + 1)]]
            bundle_pub = transport.publisher(BUNDLE_KEY)
            time.sleep(1.0)                           # the receiver's subscriptions reach this session

            def per_uav_burst() -> None:
                now = time.time()
                for pub, row in zip(pubs, rows):       # as the world makes them (WorldNode.publish_sensors)
                    pub.put(Sensors.encode_row((RUN, "world", 1, 0, 1.2, now), (MOVE, "train", *row, absent)))

            def bundle_burst() -> None:
                bundle_pub.put(bundle_of(obs, k, (RUN, "world", 1, 0, 1.2, time.time())))

            router_stat = stat_file(router.pid)
            send_one, route_one = _send(bursts, per_uav_burst, router_stat)
            send_whole, route_whole = _send(bursts, bundle_burst, router_stat)
            receiver.wait(RECEIVE_TIMEOUT_S * 2 + 30)
            transport.close()
        finally:
            stop_all([receiver])
        if not out.exists():
            raise RuntimeError(f"bundle receiver wrote no result:\n{log.read_text()}")
        got = json.loads(out.read_text())
    if got["per_uav_received"] != k * bursts or got["bundles_received"] != bursts:
        raise RuntimeError(f"bundle receiver got {got} of {k * bursts} and {bursts}")
    receive_one, receive_whole = got["per_uav_cpu_s"] / bursts, got["bundle_cpu_s"] / bursts
    figures.update({
        "uavs_per_phase": k, "bundle_bytes": len(bundle_of(obs, k, (RUN, "world", 1, 0, 1.2, 0.0))),
        "per_uav_bytes": float(np.mean([len(Sensors.encode_row((RUN, "world", 1, 0, 1.2, 0.0),
                                                               (MOVE, "train", *row, absent))) for row in rows])),
        "per_uav_send_cpu_us": 1e6 * send_one, "bundle_send_cpu_us": 1e6 * send_whole,
        "per_uav_router_cpu_us": 1e6 * route_one, "bundle_router_cpu_us": 1e6 * route_whole,
        "per_uav_receive_cpu_us": 1e6 * receive_one, "bundle_receive_cpu_us": 1e6 * receive_whole,
    })
    total_one, total_whole = send_one + route_one + receive_one, send_whole + route_whole + receive_whole
    figures["per_uav_total_cpu_us"], figures["bundle_total_cpu_us"] = 1e6 * total_one, 1e6 * total_whole
    figures["per_uav_total_cpu_us_per_uav"] = 1e6 * total_one / k
    figures["bundle_total_cpu_us_per_uav"] = 1e6 * total_whole / k
    figures["per_uav_over_bundle"] = total_one / max(total_whole, 1e-9)
    report("bundle", f"prl bench bundle: one phase of {k} Sensors, per UAV and as one bundle ({scenario})", figures,
           {"scenario": scenario, "uavs": k, "bursts": bursts})
    return figures


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), Path(sys.argv[5])))
