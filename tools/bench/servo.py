"""Servo bus: the servo driver's cost per mirror cycle beside bare SDK calls, and what it leaves the viewer.

    tools/bench.py servo [--json] [--cycles N] [--servos N]


A cycle is one GroupSyncWrite of 12 goals and one GroupSyncRead of 12 present positions through
kinrig's Driver, against the emulator running in its own process (a pty adds no wire delay). Beside it:
the time the same bytes take on the wire at 1 and 4 Mbaud, bare SDK calls (the peer), and a viewer-like
loop's rate alone and with a 100 Hz Mirror thread running, with our select() wait and with the SDK's spin.
``--json`` prints only {"servos", "cycles_per_s", "overhead_ms_per_cycle", "sdk_ms_per_cycle",
"driver_vs_sdk", "wire_ms_1M", "wire_ms_4M"} (medians; the driver's and the bare SDK's cycles taken in turns
in the same run, 15 blocks each, so that drifting machine load hits both alike). Goal: driver / SDK ≤ 0.9.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import dynamixel_sdk as sdk
import mujoco
import numpy as np

from bench import characters
from bench.figures import Table, cell, pick, ratio
from bench.timing import loop_rate
from kinrig.core.mjcf import build_model
from kinrig.servo import EmulatedBus, Mirror
from kinrig.servo import models as m
from kinrig.servo import protocol as p
from kinrig.servo.config import PuppetConfig
from kinrig.servo.driver import Driver

BLOCKS = 15  # driver and bare SDK take turns, so that drifting machine load hits both alike
WARM_UP = 100  # cycles before the timed ones


def puppet(folder: Path, servos: int, latency_ms: float = 1.0) -> PuppetConfig:
    """A puppet config of ``servos`` XL430s on joint_i_x (the tests' helper writes it)."""
    write_config = characters.test_helper("servo_testing").write_config
    rows = [{"id": i, "dof": f"joint_{i}_x"} for i in range(1, servos + 1)]
    config: PuppetConfig = write_config(folder / f"bench_{latency_ms:g}.toml", rows, bus={"latency_ms": latency_ms})
    return config


def driver_cycles(port: str, config: PuppetConfig, cycles: int) -> tuple[list[float], dict[str, int]]:
    """(seconds per cycle (sync write + sync read) through the Driver, faults seen)."""
    driver = Driver(config, port)
    driver.open()
    driver.check()
    driver.configure()
    driver.set_torque(True)
    ids = config.ids
    times = []
    try:
        for k in range(cycles + WARM_UP):
            goals = {i: 2048 + (k % 64) for i in ids}
            start = time.perf_counter()
            driver.write_goals(goals)
            values = driver.read_positions()
            elapsed = time.perf_counter() - start
            if k >= WARM_UP and len(values) == len(ids):  # after warm-up; a faulted cycle is not a cycle's cost
                times.append(elapsed)
        driver.set_torque(False)
    finally:
        driver.close()
    return times, dict(driver.faults)


def bare_sdk_cycles(port: str, ids: list[int], cycles: int) -> list[float]:
    """The peer: stock PortHandler/GroupSyncWrite/GroupSyncRead (SDK timeout and busy poll), with torque on as
    in the driver's cycles (the emulator's work for a goal differs with torque off)."""
    handler = sdk.PacketHandler(2.0)
    port_handler = sdk.PortHandler(port)
    port_handler.openPort()
    for i in ids:  # the driver left the Bus Watchdog armed; the bare SDK's loop does not keep one fed
        for item, value in ((m.BUS_WATCHDOG, 0), (m.TORQUE_ENABLE, 1)):
            result, error = handler.write1ByteTxRx(port_handler, i, item.address, value)
            if result != sdk.COMM_SUCCESS or error:
                raise SystemExit(f"bench: servo {i}: writing address {item.address} failed ({result}, error {error})")
    writer = sdk.GroupSyncWrite(port_handler, handler, m.GOAL_POSITION.address, 4)
    reader = sdk.GroupSyncRead(port_handler, handler, m.PRESENT_POSITION.address, 4)
    for i in ids:
        writer.addParam(i, list(p.u32(2048)))
        reader.addParam(i)
    times = []
    for k in range(cycles + WARM_UP):
        for i in ids:
            writer.changeParam(i, list(p.u32(2048 + k % 64)))
        start = time.perf_counter()
        writer.txPacket()
        result = reader.txRxPacket()
        elapsed = time.perf_counter() - start
        if result != sdk.COMM_SUCCESS:
            port_handler.clearPort()
        elif k >= WARM_UP:
            times.append(elapsed)
    for i in ids:
        handler.write1ByteTxRx(port_handler, i, m.TORQUE_ENABLE.address, 0)
    port_handler.closePort()
    return times


def viewer_rate(model: mujoco.MjModel, seconds: float) -> float:
    """Frames a second of a viewer-like loop: kinematics plus a little numpy, all on this thread."""
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)

    def frame(_: float) -> None:
        data.qpos[:] = rng.uniform(-0.1, 0.1, model.nq)
        mujoco.mj_kinematics(model, data)
        np.einsum("nij,nj->ni", data.xmat.reshape(-1, 3, 3), data.xpos)

    return loop_rate(frame, seconds)


def viewer_with_mirror(
    port: str, config: PuppetConfig, model: mujoco.MjModel, seconds: float, wait_s: float
) -> tuple[float, float]:
    """(viewer frames/s, mirror cycles/s) with a 100 Hz Mirror fed from the viewer loop."""
    stop = threading.Event()
    with Mirror(config, port, rate_hz=100.0, wait_s=wait_s) as mirror:
        angles = np.zeros(len(config.servos))

        def feed() -> None:
            while not stop.is_set():
                mirror.submit_angles(angles)
                time.sleep(0.005)

        feeder = threading.Thread(target=feed, daemon=True)
        feeder.start()
        before = mirror.cycles
        rate = viewer_rate(model, seconds)
        cycles = (mirror.cycles - before) / seconds
        stop.set()
        feeder.join()
    return rate, cycles


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="tools/bench.py servo", description=__doc__)
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    parser.add_argument("--cycles", type=int, default=3000, help="timed cycles (default 3000)")
    parser.add_argument("--servos", type=int, default=12, help="servos on the bus (default 12)")
    parser.add_argument("--viewer-seconds", type=float, default=6.0, help="viewer-rate time per configuration")
    parser.add_argument("--rounds", type=int, default=6, help="interleaved rounds of the viewer-rate runs")
    args = parser.parse_args(argv)
    ids = list(range(1, args.servos + 1))
    with tempfile.TemporaryDirectory() as folder:
        config = puppet(Path(folder), args.servos)
        times: list[float] = []
        bare: list[float] = []
        faults: dict[str, int] = {}
        with EmulatedBus(ids, process=True) as bus:
            for _ in range(BLOCKS):
                block, block_faults = driver_cycles(bus.port, config, args.cycles // BLOCKS)
                times += block
                for kind, count in block_faults.items():
                    faults[kind] = faults.get(kind, 0) + count
                bare += bare_sdk_cycles(bus.port, ids, args.cycles // BLOCKS)
        viewer = None
        if not args.json:
            model = build_model(characters.rig("critter"), mesh=False)
            # a bus as slow as a real one (replies wait for their 1 Mbaud wire time): that is where the
            # SDK's busy poll costs, ~2.8 ms a cycle
            slow = puppet(Path(folder), args.servos, latency_ms=16.0)  # the SDK's default timeout
            with EmulatedBus(ids, process=True, wire_baud=1_000_000) as bus:
                # interleaved rounds, medians: the machine's other load drifts over seconds
                runs: dict[str, list] = {"alone": [], "wait": [], "spin": []}
                seconds = args.viewer_seconds / args.rounds
                for _ in range(args.rounds):
                    runs["alone"].append((viewer_rate(model, seconds), 0.0))
                    runs["wait"].append(viewer_with_mirror(bus.port, slow, model, seconds, wait_s=0.002))
                    runs["spin"].append(viewer_with_mirror(bus.port, slow, model, seconds, wait_s=0.0))
            viewer = {k: tuple(float(np.median(c)) for c in zip(*v, strict=True)) for k, v in runs.items()}
    cycle_bytes = p.mirror_cycle_bytes(list(ids))
    median = statistics.median(times) * 1000.0
    sdk_median = statistics.median(bare) * 1000.0
    figures = {
        "servos": args.servos,
        "cycles_per_s": round(len(times) / sum(times), 1),
        "overhead_ms_per_cycle": round(median, 4),
        "sdk_ms_per_cycle": round(sdk_median, 4),
        "driver_vs_sdk": round(median / sdk_median, 3),
        "wire_ms_1M": round(p.wire_ms(cycle_bytes, 1_000_000), 4),
        "wire_ms_4M": round(p.wire_ms(cycle_bytes, 4_000_000), 4),
    }
    if args.json:
        print(json.dumps(figures))
        return 0
    print(
        f"servo bus, {args.servos} servos, emulator in its own process, {args.cycles} cycles "
        f"(sync write + sync read, {cycle_bytes} bytes a cycle)"
    )
    print(
        f"  kinrig Driver : {figures['cycles_per_s']:8.1f} cycles/s, median {median:.3f} ms/cycle, "
        f"p99 {np.percentile(times, 99) * 1000:.3f} ms, faults {faults or 'none'}"
    )
    print(
        f"  bare SDK      : {len(bare) / sum(bare):8.1f} cycles/s, median {sdk_median:.3f} ms/cycle "
        f"(driver/SDK {figures['driver_vs_sdk']:.2f})"
    )
    print(
        f"  on the wire   : {figures['wire_ms_1M']:.2f} ms at 1 Mbaud, {figures['wire_ms_4M']:.2f} ms at 4 Mbaud "
        "(plus each servo's Return Delay Time)"
    )
    assert viewer is not None
    alone = viewer["alone"][0]
    (with_wait, cycles_wait), (with_spin, cycles_spin) = viewer["wait"], viewer["spin"]
    print(
        f"viewer-like loop (mj_kinematics + numpy on the main thread) beside a 100 Hz Mirror thread on a bus "
        f"with 1 Mbaud wire delays "
        f"(medians of {args.rounds} interleaved rounds):"
    )
    print(f"  alone                       : {alone:8.0f} frames/s")
    print(
        f"  mirror, select() wait (ours): {with_wait:8.0f} frames/s ({with_wait / alone:.0%}), "
        f"mirror at {cycles_wait:.0f} cycles/s"
    )
    print(
        f"  mirror, SDK busy poll       : {with_spin:8.0f} frames/s ({with_spin / alone:.0%}), "
        f"mirror at {cycles_spin:.0f} cycles/s"
    )
    return 0


def table(result: dict[str, Any]) -> Table:
    row = [str(result["servos"]), cell(result["overhead_ms_per_cycle"], 3), cell(result["sdk_ms_per_cycle"], 3),
           ratio(result["driver_vs_sdk"]), cell(result["cycles_per_s"], 0), cell(result["wire_ms_1M"], 2),
           cell(result["wire_ms_4M"], 2)]  # fmt: skip
    return Table(
        ["servos", "driver ms/cycle", "bare SDK ms/cycle", "driver / SDK", "driver cycles/s", "wire ms at 1 Mbaud",
         "at 4 Mbaud"],
        [row],
        "One cycle: a sync write of goals and a sync read of positions, against the emulator in its own process "
        "(no wire delay); medians over 15 interleaved blocks each. Goal: driver / SDK ≤ 0.9.",
    )  # fmt: skip


def headline(result: dict[str, Any]) -> dict[str, float]:
    return pick(result, "driver_vs_sdk", "overhead_ms_per_cycle", "sdk_ms_per_cycle")
